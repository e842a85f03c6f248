"""The activation functions of Eq. 1 as torch functions.

The modified sigmoid and the sigmoid are both ``sigmoid(scale * v)`` (scale 4.9 and 1), so a
layer mixing them needs one ``torch.sigmoid`` with a per-node scale; only the ramp is a
different function.
"""

from __future__ import annotations

import torch
from torch import Tensor

from torchagent.genome import Activation

SIGMOID_SCALE: dict[Activation, float] = {
    Activation.MOD_SIGMOID: 4.9,
    Activation.RAMP: 1.0,  # unused: ramp nodes take the clamp branch
    Activation.SIGMOID: 1.0,
}
"""The factor inside the logistic function: 4.9 is NEAT's modified sigmoid (Eq. 1)."""


def mod_sigmoid(v: Tensor) -> Tensor:
    """``1 / (1 + exp(-4.9 v))`` (Eq. 1, NEAT's modified sigmoid)."""
    return torch.sigmoid(4.9 * v)


def ramp(v: Tensor) -> Tensor:
    """``clip(v, 0, 1)`` (Eq. 1, the saturated linear function)."""
    return torch.clamp(v, 0.0, 1.0)


def sigmoid(v: Tensor) -> Tensor:
    """``1 / (1 + exp(-v))`` (Eq. 1)."""
    return torch.sigmoid(v)


def activate(activation: Activation, v: Tensor) -> Tensor:
    """Apply one activation of Eq. 1 elementwise.

    Args:
        activation: which function.
        v: the memory-transformed node input V.

    Returns:
        ``phi(v)``, same shape as ``v``.
    """
    if activation == Activation.RAMP:
        return ramp(v)
    return torch.sigmoid(SIGMOID_SCALE[activation] * v)
