"""Learned agents: the stable-baselines3 adapter, the residual-on-OTD option, the
hyperparameter files and the trained policies (``agents/trained``)."""
