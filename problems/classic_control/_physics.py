"""What every task module provides: :class:`Physics`, one task's constants and equations
for both backends, and :func:`run_loop`, which runs a task's per-copy loop compiled."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt
import torch

from problems._batch import F32, F64, Bools
from torchagent._jit import block_threads, jit


class Physics:
    """One task's constants and equations, for both backends; holds no per-copy state.

    The state is ``(state_dim, num_envs)``: one contiguous row per state variable. ``flag``
    is one boolean per copy with a task-specific meaning, false after reset (CartPole: has
    terminated before; MountainCarContinuous: has stepped since reset, so the state is
    float32 as in Gymnasium).
    """

    env_id: str
    state_dim: int

    def gym_env(self) -> gymnasium.Env[Any, Any]:
        """A bare Gymnasium env of this task (used for its spaces)."""
        raise NotImplementedError

    def initial_state(self, rng: np.random.Generator) -> F64:
        """One copy's initial state, drawn exactly as Gymnasium's ``reset`` draws it."""
        raise NotImplementedError

    def np_reset_obs(self, state: F64) -> F32:
        """Observations of freshly reset states ``(state_dim, k)``, as ``(k, obs_dim)``."""
        return np.ascontiguousarray(state.T.astype(np.float32))

    def np_step(
        self, state: F64, flag: Bools, action: npt.NDArray[Any]
    ) -> tuple[F64, Bools, F32, F64, Bools]:
        """One step of every copy: ``(state, flag, obs, reward, terminated)``."""
        raise NotImplementedError

    def torch_reset_obs(self, state: torch.Tensor) -> torch.Tensor:
        """Observations of freshly reset states ``(state_dim, k)``, as ``(k, obs_dim)``."""
        return state.T.contiguous()

    def torch_step(
        self, state: torch.Tensor, flag: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One differentiable step of every copy: ``(state, flag, obs, reward, terminated)``."""
        raise NotImplementedError


def run_loop(
    loop: Callable[..., None], state: F64, action: npt.NDArray[Any], obs_dim: int, *params: Any
) -> tuple[F64, F32, Bools]:
    """One step of every copy by a task's ``loop(state, action, *params, new_state, obs,
    terminated)``, compiled (:func:`torchagent._jit.jit`): ``(new_state, obs, terminated)``.

    The loop runs its copies in ``_jit.prange``: split over numba's threads inside a
    :class:`~torchagent._jit.thread_count` block of more than one thread (a rollout with
    ``threads``), one after the other otherwise. Each copy's arithmetic is the same either
    way, so are the bits.
    """
    n = state.shape[1]
    new_state = np.empty((state.shape[0], n))
    obs = np.empty((n, obs_dim), dtype=np.float32)
    terminated = np.empty(n, dtype=np.bool_)
    state, action = np.ascontiguousarray(state), np.ascontiguousarray(action, dtype=np.int64)
    parallel = (block_threads() or 1) > 1
    jit(loop, parallel=parallel)(state, action, *params, new_state, obs, terminated)
    return new_state, obs, terminated
