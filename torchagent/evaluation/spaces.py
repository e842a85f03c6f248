"""Between a network and a Gymnasium space: observations in, actions out.

* :class:`ObservationScaler`: observations to [-1, 1] on every dimension whose bounds are
  finite (the others pass unchanged), or raw.
* :class:`ActionMap`: network outputs in [0, 1] to actions (``start + argmax`` for
  ``Discrete``, ``low + y (high - low)`` for ``Box``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces


class ActionMap:
    """Network outputs in [0, 1] to the actions a Gymnasium space takes.

    ``Discrete(n, start)``: one output per action, the action is ``start + argmax`` (ties
    to the lowest index). ``Box``: one output per action dimension, ``low + y (high - low)``
    (a dimension without two finite bounds gets ``2 y - 1``).

    Raises:
        ValueError: any other space, or a Box of more than one dimension.
    """

    def __init__(self, space: spaces.Space[Any]) -> None:
        self.space = space
        if isinstance(space, spaces.Discrete):
            self.kind = "discrete"
            self.n_outputs = int(space.n)
            self.start = int(space.start)
        elif isinstance(space, spaces.Box):
            if len(space.shape) != 1:
                raise ValueError(f"only 1-D Box action spaces are supported, got {space}")
            self.kind = "box"
            self.n_outputs = int(space.shape[0])
            low = np.asarray(space.low, dtype=np.float64)
            high = np.asarray(space.high, dtype=np.float64)
            both = np.isfinite(low) & np.isfinite(high)
            self.offset = np.where(both, low, -1.0)
            self.scale = np.where(both, high - low, 2.0)
            self.dtype = space.dtype
        else:
            raise ValueError(
                f"action space {space} is neither Discrete nor Box; torchagent cannot map "
                "network outputs to it"
            )

    def __call__(self, y: np.ndarray) -> np.ndarray:
        """Actions for outputs ``y`` of shape ``(B, n_outputs)``."""
        if self.kind == "discrete":
            a = y.argmax(axis=1).astype(np.int64, copy=False)
            return a + self.start if self.start else a
        return (self.offset + y * self.scale).astype(self.dtype)


class ObservationScaler:
    """Observations to [-1, 1]: ``2 (x - low) / (high - low) - 1`` on each dimension with
    finite bounds; dimensions with an infinite bound are passed unchanged. With
    ``scale=False`` every dimension is passed unchanged (as float64).

    Raises:
        ValueError: a space that is not a 1-D Box.
    """

    def __init__(self, space: spaces.Space[Any], scale: bool = True) -> None:
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"the observation space must be a 1-D Box, got {space}")
        low = np.asarray(space.low, dtype=np.float64)
        high = np.asarray(space.high, dtype=np.float64)
        finite = np.isfinite(low) & np.isfinite(high) & (high > low) & bool(scale)
        self.n_inputs = int(space.shape[0])
        self.scale = np.where(finite, 2.0 / np.where(finite, high - low, 1.0), 1.0)
        self.shift = np.where(finite, -low * self.scale - 1.0, 0.0)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=np.float64) * self.scale + self.shift
