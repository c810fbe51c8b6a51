"""Training: the command line (:mod:`.train`), the run builder (:mod:`.exp_manager`), the
callbacks (:mod:`.callbacks`) and the learning-curve figure (:mod:`.curves`)."""

from agents.training.train import main

__all__ = ["main"]
