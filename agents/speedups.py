"""Speed-ups of stable-baselines3's training and prediction that change no result.

Each one leaves every number the same, to the bit (``tests/agents/test_speedups.py`` trains
with and without them and compares every parameter, every action and every loss):

* :func:`cache_training_mode`: SB3 calls ``policy.set_training_mode`` before every
  ``predict`` and every ``train``, and each call walks every submodule (``nn.Module.train``,
  about 0.1-0.2 ms on this machine, as long as a forward pass of the small MLP). It is
  skipped when the mode asked is the one the policy is in already. Only for policies whose
  forward does not read ``training`` anyway (no dropout, no batch norm).
* :func:`freeze_critic_for_actor_loss` (SAC): SB3's actor loss runs through the critic with
  the critic's weights still requiring gradients, so its backward computes weight gradients
  of both Q-networks that nothing reads (they are cleared before the next critic update).
  The critic's weights are frozen from the critic's optimizer step to the actor's: the same
  actor gradient, a third less backward work in the actor's loss.
* :func:`foreach_optimizers`: Adam's multi-tensor implementation (``foreach``), one call over
  all of a network's tensors instead of a Python loop over them; its arithmetic is the
  loop's, element for element (the fused one's is not, and is not used).
* distribution argument checks off (:func:`apply`): ``torch.distributions`` validates every
  distribution's parameters when it is built (each action and each gradient step); the
  check only raises on bad input, it computes nothing.

:func:`apply` turns on all that fit the model; train.py applies it to the model it trains
(the native backend), :class:`agents.policy.SB3Agent` the first to the policies it evaluates.
"""

from __future__ import annotations

from typing import Any


def _reads_training_flag(module: Any) -> bool:
    """Whether any submodule behaves differently in training and evaluation mode."""
    from torch import nn

    flagged = (nn.modules.batchnorm._BatchNorm, nn.modules.dropout._DropoutNd, nn.modules.instancenorm._InstanceNorm)
    return any(isinstance(m, flagged) or type(m).__name__.lower().startswith(("dropout", "batchnorm"))
               for m in module.modules())


def cache_training_mode(policy: Any) -> bool:
    """Make ``policy.set_training_mode(mode)`` a no-op when ``mode`` is the mode it set last
    (see the module docstring). Returns whether it was applied."""
    if getattr(policy, "_training_mode_cached", False):
        return True
    if not hasattr(policy, "set_training_mode") or _reads_training_flag(policy):
        return False
    set_mode = policy.set_training_mode
    last: list[bool | None] = [None]

    def set_training_mode(mode: bool) -> None:
        mode = bool(mode)
        if last[0] is not mode or policy.training is not mode:
            set_mode(mode)
            last[0] = mode

    policy.set_training_mode = set_training_mode  # an instance attribute: not saved, not in the state dict
    policy._training_mode_cached = True
    return True


def freeze_critic_for_actor_loss(model: Any) -> bool:
    """SAC: the critic's weights need no gradient between the critic's optimizer step and
    the actor's (see the module docstring). Hooks on the two optimizers; returns whether they
    were installed (a model without the two, or one that has them already: no)."""
    actor, critic = getattr(model, "actor", None), getattr(model, "critic", None)
    if actor is None or critic is None or getattr(critic, "_frozen_for_actor_loss", False):
        return False
    params = [p for p in critic.parameters() if p.requires_grad]

    def freeze(*_: Any) -> None:
        for p in params:
            p.requires_grad_(False)

    def unfreeze(*_: Any) -> None:
        for p in params:
            p.requires_grad_(True)

    critic.optimizer.register_step_post_hook(freeze)
    actor.optimizer.register_step_post_hook(unfreeze)
    critic._frozen_for_actor_loss = True
    return True


def _optimizers(model: Any) -> list[Any]:
    found = []
    for owner in (model.policy, getattr(model, "actor", None), getattr(model, "critic", None)):
        opt = getattr(owner, "optimizer", None)
        if opt is not None and opt not in found:
            found.append(opt)
    ent = getattr(model, "ent_coef_optimizer", None)
    if ent is not None and ent not in found:
        found.append(ent)
    return found


def foreach_optimizers(model: Any) -> bool:
    """Adam's ``foreach`` implementation for every torch optimizer of ``model`` (see the
    module docstring). Returns whether any optimizer was switched."""
    import torch

    opts = [o for o in _optimizers(model) if isinstance(o, torch.optim.Adam)]
    for opt in opts:
        for group in opt.param_groups:
            if not group.get("fused") and not group.get("differentiable"):
                group["foreach"] = True
    return bool(opts)


def apply(model: Any) -> list[str]:
    """Every speed-up of this module that fits ``model`` (an SB3 algorithm); returns the
    names of those applied. Call again after a ``load`` (it rebuilds the optimizers)."""
    import torch

    done = []
    torch.distributions.Distribution.set_default_validate_args(False)
    done.append("no distribution argument checks")
    if cache_training_mode(model.policy):
        done.append("training mode cached")
    if foreach_optimizers(model):
        done.append("foreach Adam")
    if type(model).__name__ == "SAC" and type(model).__module__.startswith("stable_baselines3") and \
            freeze_critic_for_actor_loss(model):
        done.append("critic frozen for the actor loss")
    return done
