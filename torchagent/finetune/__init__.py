"""Fine-tuning an evolved genome's weights (evolve-then-finetune).

- :mod:`torchagent.finetune.gradient`: gradient descent on a regression loss
  (:func:`finetune_supervised`) or through a differentiable batched env
  (:func:`finetune_control`).
- :mod:`torchagent.finetune.ppo`: PPO (stable-baselines3, the ``finetune`` extra) with the
  genome's network as the actor, on any Gymnasium env (:func:`finetune_ppo`).
- :mod:`torchagent.finetune.widen`: sigmoid layers added beside an evolved genome without
  changing what it computes (:func:`widen`), the capacity the gradient needs on Pendulum.

Every function returns a :class:`FinetuneResult` whose genome has the tuned weights and the
topology it was given, so it exports, plays in the batched evaluator and seeds further
evolution.
"""

from typing import Any

from torchagent.finetune.gradient import FinetuneResult, finetune_control, finetune_supervised
from torchagent.finetune.widen import widen

__all__ = ["FinetuneResult", "finetune_control", "finetune_ppo", "finetune_supervised", "widen"]


def __getattr__(name: str) -> Any:
    # PPO needs stable-baselines3, an optional dependency: imported when asked for.
    if name == "finetune_ppo":
        from torchagent.finetune.ppo import finetune_ppo

        return finetune_ppo
    raise AttributeError(f"module 'torchagent.finetune' has no attribute {name!r}")
