"""Learned agents (above ``baselines`` and ``otd_gym``; nothing below imports them).

* :mod:`agents.policy`: :class:`~agents.policy.SB3Agent`, the one policy agent, and
  :func:`~agents.policy.load_policy` (a run directory or its ``model.zip``; no unpickling);
* :mod:`agents.run_config`: the run format (``config.json``'s dataclass and its loader,
  ``normalization.npz``);
* :mod:`agents.residual`: residual policies on top of OTD;
* :mod:`agents.wrappers`: single-env wrappers (residual, action repeat, shaping) for RL Zoo;
* :mod:`agents.sb3_vec`: the native vector env as a stable-baselines3 ``VecEnv``;
* :mod:`agents.training`: ``train.py``'s command line, run builder, callbacks and curves;
* :mod:`agents.report`: ``agents/trained/REPORT.md``; :mod:`agents.convert_runs`: a run's
  statistics as plain arrays, RL Zoo log folders as runs;
* ``agents/hyperparams``: the recipes (RL Zoo format); ``agents/trained``: the committed runs.
"""
