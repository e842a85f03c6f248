"""Gymnasium's classic control tasks, re-implemented over arrays of environments.

``make_batched(env_id, num_envs)`` returns ``num_envs`` copies of one of
MountainCarContinuous-v0, MountainCar-v0, Acrobot-v1, CartPole-v1 or Pendulum-v1, stepped
together. Each copy behaves as ``gymnasium.make(env_id)`` (Gymnasium 1.x, with its
``TimeLimit``) would:

- Reset: copy ``i`` reset with ``seed[i]`` draws its initial state from its own generator,
  ``gymnasium.utils.seeding.np_random(seed[i])``, exactly as ``env.reset(seed=seed[i])``
  does, so the initial observations are Gymnasium's bit for bit (both backends draw on the
  CPU with numpy and the torch backend then copies the state to its device).
  ``reset(seed=None)`` continues each copy's generator, as ``env.reset()`` does.
- Dynamics, rewards and termination: Gymnasium's equations in Gymnasium's order of
  operations, with Acrobot's ``book`` equations (the registered default, not ``nips``),
  RK4 over one ``dt = 0.2`` step, ``wrap`` of the angles and ``bound`` of the velocities.
- Truncation: ``truncated`` is true once a copy has taken ``max_episode_steps`` steps since
  its reset (the registry's values: 999, 200, 500, 500, 200).
- Past the end: a copy that has terminated or been truncated keeps stepping exactly as an
  unwrapped-in-time Gymnasium env does when ``step`` is called without ``reset``: the
  dynamics go on, ``truncated`` stays true, and CartPole pays reward 0 for every terminated
  step after the first (its ``steps_beyond_terminated`` rule). Nothing is frozen; a rollout
  engine masks or resets such copies (``reset(seed=..., mask=...)``).

Two backends, chosen by measurement (``benchmarks/envs.py``: 1000 copies, one CPU thread;
figures vary by about 2x with the machine's load, ratios less):

- ``"numpy"``, the fast CPU one: 3 M (Acrobot) to 14-22 M (CartPole, MountainCar)
  env-steps/s, 30 to 240 times one Gymnasium env. It reproduces Gymnasium's arithmetic bit
  for bit, which takes some care because Gymnasium mixes precisions and calls scalar
  functions: a numpy ``float64`` scalar ``x ** 2`` is libm ``pow``, not ``x * x`` (they
  differ in about 1 case in 1000, which Acrobot's chaos makes visible), hence libm ``pow``
  in Acrobot; a ``float32`` scalar ``u ** 2`` (Pendulum's torque cost) is ``powf``, reproduced as
  ``u * u`` except for the few squares within 1 % of an ulp of a rounding midpoint, which
  are recomputed as numpy scalars; MountainCarContinuous computes its first step after a
  reset in float64 and every later one from its float32 state, mixing float32 and Python
  floats under NEP 50, followed operation by operation. So observations (float32), rewards
  (float64), ``terminated``, ``truncated`` and the float64 state equal Gymnasium's exactly.
  Acrobot, the costliest task, and CartPole step in per-copy loops compiled by numba on
  first use (about 1.5 s; run as plain Python without numba). Measured against the numpy
  array steps they replaced (the same bits): at 1000 copies 1.5 to 3 times faster
  (Acrobot's time is in the libm ``pow``/``sin``/``cos`` calls), at 10 copies 5 (CartPole)
  to 90 (Acrobot) times, where numpy's per-call overhead was everything (the later rounds
  of a progressive evaluation). The other three tasks are cheap enough in numpy.
- ``"torch"``, differentiable and device-agnostic: the same equations in one torch dtype
  (float32 by default, float64 on request), written functionally (no in-place update of
  anything autograd may need), so gradients flow from observations and rewards back to
  the actions. On one CPU thread it runs at 0.3 to 1.7 times the numpy backend (faster
  only for Pendulum, where numpy's exact ``pow`` costs most); its use is gradients and
  GPUs. Clipping (torque, speed, position) has zero gradient beyond its bounds; Acrobot's
  ``wrap`` is one conditional shift of 2 pi, as Gymnasium's loop, with a ``remainder``
  fallback for larger excursions. Where Gymnasium computes in float32 (MountainCarContinuous,
  Pendulum's ``3.0 * u``) the values are rounded to float32 (a no-op in float32, identity
  for the gradient), so in float64 the observations cast to float32 equal Gymnasium's in
  all but a few steps, and within 1e-7 relative there; only last-ulp differences of
  torch's ``sin``/``cos`` remain, which chaotic Acrobot amplifies past 1e-6 after some 150
  steps of a swinging policy. In float32, trajectories drift from Gymnasium's by about
  1e-5 within 100 steps. Invalid discrete actions are checked, at the cost of one device
  synchronisation per step on a GPU.

Actions are what Gymnasium's env takes, one per copy: integers of shape ``(num_envs,)``
for ``Discrete`` spaces, floats of shape ``(num_envs, action_dim)`` for ``Box`` spaces
(converted to ``float32`` in the numpy backend, the space's dtype, and clipped where and as
the Gymnasium env clips them: MountainCarContinuous's reward uses the unclipped action).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, Literal, overload

import gymnasium
import numpy as np
import numpy.typing as npt
import torch
from gymnasium import spaces
from gymnasium.envs.classic_control.acrobot import AcrobotEnv
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gymnasium.envs.classic_control.continuous_mountain_car import Continuous_MountainCarEnv
from gymnasium.envs.classic_control.mountain_car import MountainCarEnv
from gymnasium.envs.classic_control.pendulum import PendulumEnv
from gymnasium.utils import seeding

from problems._batch import F32, F64, Bools, Ints, check_seeds, keep_rows, mask_rows
from torchagent._jit import jit

__all__ = [
    "KNOWN_ENV_IDS",
    "NumpyClassicControl",
    "TorchClassicControl",
    "make_batched",
]


_PI = math.pi
_F32_HALF_ULP_MARGIN = 0.49
"""Pendulum's ``u ** 2``: squares whose exact value lies farther than this (in ulps) from
the float32 result ``u * u`` are recomputed as numpy scalars (libm ``powf``); measured
``powf`` departures from ``u * u`` all lie beyond 0.498."""


def _scalar_f32_square(u: F32) -> F32:
    """``np.float32`` scalar ``u ** 2`` (libm ``powf``) for each element, vectorised.

    ``powf(u, 2)`` equals the correctly rounded ``u * u`` except when the exact square lies
    within a hair of a rounding midpoint, where ``powf``'s own rounding may pick the other
    neighbour. The exact square is representable in float64, so those near-midpoint
    elements are found exactly and only they are recomputed as scalars.

    Args:
        u: float32 values.

    Returns:
        float32 array equal element by element to ``np.float32(u[i]) ** 2``.
    """
    sq = u * u
    exact = u.astype(np.float64) * u.astype(np.float64)
    # The ulp below |sq|: at a power of two that is the finer one, so the test errs on the
    # side of recomputing.
    ulp = np.spacing(np.nextafter(np.abs(sq), np.float32(0))).astype(np.float64)
    near = np.abs(exact - sq.astype(np.float64)) > _F32_HALF_ULP_MARGIN * ulp
    for i in np.flatnonzero(near):
        sq[i] = np.float32(u[i]) ** 2
    return sq


def _torch_wrap(x: torch.Tensor, m: float, big_m: float) -> torch.Tensor:
    """Acrobot's ``wrap`` without a host loop: one shift as Gymnasium's loop does, then
    ``remainder`` for anything still outside (rounds differently from repeated shifts)."""
    diff = big_m - m
    x = torch.where(x > big_m, x - diff, x)
    x = torch.where(x < m, x + diff, x)
    outside = (x > big_m) | (x < m)
    return torch.where(outside, torch.remainder(x - m, diff) + m, x)


_F32_POWER = float(np.float32(0.0015))


def _round_f32(x: torch.Tensor) -> torch.Tensor:
    """Rounds to float32 values where Gymnasium computes in float32, keeping the dtype
    (a no-op in float32; the gradient passes through unchanged)."""
    return x if x.dtype == torch.float32 else x.to(torch.float32).to(x.dtype)


def _identity(x: torch.Tensor) -> torch.Tensor:
    return x


def _f32_value(x: float) -> float:
    """The float32 nearest ``x``, as a Python float (how NEP 50 compares float32 with a
    Python float)."""
    return float(np.float32(x))


class _Physics:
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


def _cartpole_loop(
    state: F64,
    action: npt.NDArray[np.int64],
    c: F64,
    new_state: F64,
    obs: F32,
    terminated: Bools,
) -> None:
    """CartPole's step for each copy: Gymnasium's Euler step operation for operation, in
    its order (``np.square`` is ``x * x``), so the same bits."""
    force_mag, pml, total, gravity, length, four_thirds, masspole, tau, x_thr, th_thr = (
        c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9],
    )  # fmt: skip
    for j in range(state.shape[1]):
        x, x_dot, theta, theta_dot = state[0, j], state[1, j], state[2, j], state[3, j]
        force = force_mag if action[j] == 1 else -force_mag
        costheta = math.cos(theta)
        sintheta = math.sin(theta)
        temp = (force + pml * (theta_dot * theta_dot) * sintheta) / total
        thetaacc = (gravity * sintheta - costheta * temp) / (
            length * (four_thirds - masspole * (costheta * costheta) / total)
        )
        xacc = temp - pml * thetaacc * costheta / total
        x = x + tau * x_dot
        x_dot = x_dot + tau * xacc
        theta = theta + tau * theta_dot
        theta_dot = theta_dot + tau * thetaacc
        new_state[0, j] = x
        new_state[1, j] = x_dot
        new_state[2, j] = theta
        new_state[3, j] = theta_dot
        terminated[j] = x < -x_thr or x > x_thr or theta < -th_thr or theta > th_thr
        obs[j, 0] = x
        obs[j, 1] = x_dot
        obs[j, 2] = theta
        obs[j, 3] = theta_dot


class _CartPole(_Physics):
    """CartPole-v1 (Barto, Sutton and Anderson 1983), Euler integration as Gymnasium."""

    env_id = "CartPole-v1"
    state_dim = 4
    gravity = 9.8
    masscart = 1.0
    masspole = 0.1
    total_mass = masspole + masscart
    length = 0.5
    polemass_length = masspole * length
    force_mag = 10.0
    tau = 0.02
    theta_threshold_radians = 12 * 2 * math.pi / 360
    x_threshold = 2.4

    def gym_env(self) -> gymnasium.Env[Any, Any]:
        return CartPoleEnv()

    def initial_state(self, rng: np.random.Generator) -> F64:
        return rng.uniform(low=-0.05, high=0.05, size=(4,))

    def np_step(
        self, state: F64, flag: Bools, action: npt.NDArray[Any]
    ) -> tuple[F64, Bools, F32, F64, Bools]:
        new_state, obs, terminated = _run_loop(
            _cartpole_loop, state, action, 4, self._kernel_constants
        )
        reward = np.where(terminated & flag, 0.0, 1.0)
        return new_state, flag | terminated, obs, reward, terminated

    @functools.cached_property
    def _kernel_constants(self) -> F64:
        """The constants of :func:`_cartpole_loop`."""
        return np.array(
            [
                self.force_mag,
                self.polemass_length,
                self.total_mass,
                self.gravity,
                self.length,
                4.0 / 3.0,
                self.masspole,
                self.tau,
                self.x_threshold,
                self.theta_threshold_radians,
            ]
        )

    def torch_step(
        self, state: torch.Tensor, flag: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x, x_dot, theta, theta_dot = state.unbind(0)
        force = (2.0 * action.to(state.dtype) - 1.0) * self.force_mag
        costheta = torch.cos(theta)
        sintheta = torch.sin(theta)
        temp = (force + self.polemass_length * theta_dot * theta_dot * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * costheta * costheta / self.total_mass)
        )
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        x = x + self.tau * x_dot
        x_dot = x_dot + self.tau * xacc
        theta = theta + self.tau * theta_dot
        theta_dot = theta_dot + self.tau * thetaacc
        new_state = torch.stack((x, x_dot, theta, theta_dot))
        terminated = (
            (x < -self.x_threshold)
            | (x > self.x_threshold)
            | (theta < -self.theta_threshold_radians)
            | (theta > self.theta_threshold_radians)
        )
        reward = (~(terminated & flag)).to(state.dtype)
        return new_state, flag | terminated, self.torch_reset_obs(new_state), reward, terminated


class _MountainCar(_Physics):
    """MountainCar-v0 (Moore 1990), discrete pushes left, none, right."""

    env_id = "MountainCar-v0"
    state_dim = 2
    min_position = -1.2
    max_position = 0.6
    max_speed = 0.07
    goal_position = 0.5
    goal_velocity = 0
    force = 0.001
    gravity = 0.0025

    def gym_env(self) -> gymnasium.Env[Any, Any]:
        return MountainCarEnv()

    def initial_state(self, rng: np.random.Generator) -> F64:
        return np.array([rng.uniform(low=-0.6, high=-0.4), 0])

    def np_step(
        self, state: F64, flag: Bools, action: npt.NDArray[Any]
    ) -> tuple[F64, Bools, F32, F64, Bools]:
        position, velocity = state
        velocity = velocity + ((action - 1) * self.force + np.cos(3 * position) * (-self.gravity))
        velocity = np.clip(velocity, -self.max_speed, self.max_speed)
        position = position + velocity
        position = np.clip(position, self.min_position, self.max_position)
        velocity = np.where((position == self.min_position) & (velocity < 0), 0.0, velocity)
        terminated = (position >= self.goal_position) & (velocity >= self.goal_velocity)
        new_state = np.stack((position, velocity))
        reward = np.full(position.shape, -1.0)
        obs = np.ascontiguousarray(new_state.T.astype(np.float32))
        return new_state, flag, obs, reward, terminated

    def torch_step(
        self, state: torch.Tensor, flag: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        position, velocity = state.unbind(0)
        push = (action.to(state.dtype) - 1.0) * self.force
        velocity = velocity + (push + torch.cos(3 * position) * (-self.gravity))
        velocity = velocity.clamp(-self.max_speed, self.max_speed)
        position = (position + velocity).clamp(self.min_position, self.max_position)
        velocity = torch.where(
            (position <= self.min_position) & (velocity < 0), torch.zeros_like(velocity), velocity
        )
        terminated = (position >= self.goal_position) & (velocity >= self.goal_velocity)
        new_state = torch.stack((position, velocity))
        reward = torch.full_like(position, -1.0)
        return new_state, flag, self.torch_reset_obs(new_state), reward, terminated


class _ContinuousMountainCar(_Physics):
    """MountainCarContinuous-v0: force in [-1, 1], reward 100 at the goal minus 0.1 a^2.

    Gymnasium computes the first step after a reset from its float64 reset state and every
    later one from the float32 state it stores, mixing float32 with Python floats (NEP 50:
    the Python float is rounded to float32 first). The numpy backend follows both paths;
    ``flag`` says which one a copy is on.
    """

    env_id = "MountainCarContinuous-v0"
    state_dim = 2
    min_action = -1.0
    max_action = 1.0
    min_position = -1.2
    max_position = 0.6
    max_speed = 0.07
    goal_position = 0.45
    goal_velocity = 0
    power = 0.0015

    def gym_env(self) -> gymnasium.Env[Any, Any]:
        return Continuous_MountainCarEnv()

    def initial_state(self, rng: np.random.Generator) -> F64:
        return np.array([rng.uniform(low=-0.6, high=-0.4), 0])

    def _np_step_from_f64(self, position: F64, velocity: F64, a: F32) -> tuple[F64, F64]:
        """Gymnasium's first step after reset: float64 state, float32 action."""
        clipped = (a < self.min_action) | (a > self.max_action)
        c = 0.0025 * np.cos(3 * position)
        # force * power is float32 unless min/max returned the Python bound.
        in_range = (a * np.float32(self.power) - c.astype(np.float32)).astype(np.float64)
        at_bound = np.where(a > 0, self.max_action, self.min_action) * self.power - c
        velocity = velocity + np.where(clipped, at_bound, in_range)
        velocity = np.clip(velocity, -self.max_speed, self.max_speed)
        position = np.clip(position + velocity, self.min_position, self.max_position)
        velocity = np.where((position == self.min_position) & (velocity < 0), 0.0, velocity)
        return position, velocity

    def _np_step_from_f32(self, position: F32, velocity: F32, a: F32) -> tuple[F32, F32]:
        """Gymnasium's later steps: float32 state, all arithmetic in float32 except
        ``math.cos`` (float64) and the clipped-action branch's subtraction."""
        f32 = np.float32
        clipped = (a < self.min_action) | (a > self.max_action)
        c = 0.0025 * np.cos((f32(3) * position).astype(np.float64))
        in_range = a * f32(self.power) - c.astype(np.float32)
        at_bound = (np.where(a > 0, self.max_action, self.min_action) * self.power - c).astype(
            np.float32
        )
        velocity = velocity + np.where(clipped, at_bound, in_range)
        velocity = np.clip(velocity, f32(-self.max_speed), f32(self.max_speed))
        position = np.clip(position + velocity, f32(self.min_position), f32(self.max_position))
        velocity = np.where(
            (position == f32(self.min_position)) & (velocity < 0), f32(0), velocity
        ).astype(np.float32)
        return position, velocity

    def np_step(
        self, state: F64, flag: Bools, action: npt.NDArray[Any]
    ) -> tuple[F64, Bools, F32, F64, Bools]:
        a = action[:, 0]
        pos32, vel32 = self._np_step_from_f32(
            state[0].astype(np.float32), state[1].astype(np.float32), a
        )
        new32 = np.stack((pos32, vel32))
        terminated = (new32[0] >= np.float32(self.goal_position)) & (new32[1] >= self.goal_velocity)
        fresh = np.flatnonzero(~flag)
        if fresh.size:
            p64, v64 = self._np_step_from_f64(state[0, fresh], state[1, fresh], a[fresh])
            new32[:, fresh] = np.stack((p64, v64)).astype(np.float32)
            # Gymnasium tests termination on the float64 values, before storing float32.
            terminated[fresh] = (p64 >= self.goal_position) & (v64 >= self.goal_velocity)
        a64 = a.astype(np.float64)
        reward = np.where(terminated, 100.0, 0.0) - a64 * a64 * 0.1
        obs = np.ascontiguousarray(new32.T)
        return new32.astype(np.float64), np.ones_like(flag), obs, reward, terminated

    def torch_step(
        self, state: torch.Tensor, flag: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        position, velocity = state.unbind(0)
        a = action[:, 0]
        p32, v32, goal32 = self._torch_path(position, velocity, a, stored_f32=True)
        p64, v64, goal64 = self._torch_path(position, velocity, a, stored_f32=False)
        position = torch.where(flag, p32, _round_f32(p64))
        velocity = torch.where(flag, v32, _round_f32(v64))
        terminated = torch.where(flag, goal32, goal64)
        reward = 100.0 * terminated.to(state.dtype) - a * a * 0.1
        new_state = torch.stack((position, velocity))
        return new_state, torch.ones_like(flag), self.torch_reset_obs(new_state), reward, terminated

    def _torch_path(
        self, position: torch.Tensor, velocity: torch.Tensor, a: torch.Tensor, stored_f32: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One of Gymnasium's two paths: ``stored_f32`` for the steps after the first, in
        float32 arithmetic. Each float32 operation is rounded to float32, which emulates it
        exactly in float64 (double rounding is harmless for + - * of float32 operands).

        Returns:
            The new position and velocity (before the final rounding) and the goal flag.
        """
        r = _round_f32 if stored_f32 else _identity
        bound = _f32_value if stored_f32 else float
        force = a.clamp(self.min_action, self.max_action)
        clipped = (a < self.min_action) | (a > self.max_action)
        c = 0.0025 * torch.cos(r(3 * position))
        # force * power is a float32 product unless min/max returned the Python bound.
        in_range = _round_f32(_round_f32(force * _F32_POWER) - _round_f32(c))
        t = torch.where(clipped, r(force * self.power - c), in_range)
        max_speed = bound(self.max_speed)
        velocity = r(velocity + t).clamp(-max_speed, max_speed)
        position = r(position + velocity)
        position = position.clamp(bound(self.min_position), bound(self.max_position))
        velocity = torch.where(
            (position <= bound(self.min_position)) & (velocity < 0),
            torch.zeros_like(velocity),
            velocity,
        )
        goal = (position >= bound(self.goal_position)) & (velocity >= self.goal_velocity)
        return position, velocity, goal


class _Pendulum(_Physics):
    """Pendulum-v1: swing-up with torque in [-2, 2], cost th^2 + 0.1 thdot^2 + 0.001 u^2."""

    env_id = "Pendulum-v1"
    state_dim = 2
    max_speed = 8
    max_torque = 2.0
    dt = 0.05
    g = 10.0
    m = 1.0
    l = 1.0

    def gym_env(self) -> gymnasium.Env[Any, Any]:
        return PendulumEnv()

    def initial_state(self, rng: np.random.Generator) -> F64:
        high = np.array([np.pi, 1.0])
        return rng.uniform(low=-high, high=high)

    def np_reset_obs(self, state: F64) -> F32:
        th, thdot = state
        return np.ascontiguousarray(np.stack((np.cos(th), np.sin(th), thdot), 1), np.float32)

    def np_step(
        self, state: F64, flag: Bools, action: npt.NDArray[Any]
    ) -> tuple[F64, Bools, F32, F64, Bools]:
        th, thdot = state
        g, m, l, dt = self.g, self.m, self.l, self.dt
        u = np.clip(action[:, 0], -self.max_torque, self.max_torque)
        normalized = ((th + np.pi) % (2 * np.pi)) - np.pi
        # th ** 2 on numpy float64 scalars is libm pow; u ** 2 on float32 scalars is powf.
        costs = (
            np.float_power(normalized, 2.0)
            + 0.1 * np.float_power(thdot, 2.0)
            + np.float32(0.001) * _scalar_f32_square(u)
        )
        torque_term = (np.float32(3.0 / (m * l**2)) * u).astype(np.float64)
        newthdot = thdot + (3 * g / (2 * l) * np.sin(th) + torque_term) * dt
        newthdot = np.clip(newthdot, -self.max_speed, self.max_speed)
        newth = th + newthdot * dt
        new_state = np.stack((newth, newthdot))
        terminated = np.zeros(th.shape, dtype=np.bool_)
        return new_state, flag, self.np_reset_obs(new_state), -costs, terminated

    def torch_reset_obs(self, state: torch.Tensor) -> torch.Tensor:
        th, thdot = state.unbind(0)
        return torch.stack((torch.cos(th), torch.sin(th), thdot), 1)

    def torch_step(
        self, state: torch.Tensor, flag: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        th, thdot = state.unbind(0)
        g, m, l, dt = self.g, self.m, self.l, self.dt
        u = action[:, 0].clamp(-self.max_torque, self.max_torque)
        normalized = torch.remainder(th + _PI, 2 * _PI) - _PI
        # Gymnasium's 0.001 * u ** 2 is float32 too; its rounding (< 1e-9) is not emulated.
        costs = normalized * normalized + 0.1 * thdot * thdot + 0.001 * (u * u)
        # Gymnasium's 3.0 * u is a float32 product (u is float32 there).
        torque_term = _round_f32(3.0 / (m * l**2) * u)
        newthdot = thdot + (3 * g / (2 * l) * torch.sin(th) + torque_term) * dt
        newthdot = newthdot.clamp(-self.max_speed, self.max_speed)
        newth = th + newthdot * dt
        new_state = torch.stack((newth, newthdot))
        terminated = torch.zeros_like(th, dtype=torch.bool)
        return new_state, flag, self.torch_reset_obs(new_state), -costs, terminated


def _acrobot_loop(
    state: F64,
    action: npt.NDArray[np.int64],
    torques: F64,
    c: F64,
    two: float,
    new_state: F64,
    obs: F32,
    terminated: Bools,
) -> None:
    """Acrobot's step for each copy: Gymnasium's ``book`` ``_dsdt`` and ``rk4`` over one
    ``dt``, then ``wrap`` and ``bound``, operation for operation in its order with the
    constants of :attr:`_Acrobot._kernel_constants` and libm ``cos``/``sin``/``pow``, so
    the same bits. Gymnasium squares numpy float64 scalars with ``x ** 2``, which is libm
    ``pow``, not ``x * x`` (they differ in about 1 case in 1000, which the chaos makes
    visible); ``two`` is that 2.0 passed at run time, since a literal exponent would let
    LLVM rewrite ``pow(x, 2.0)`` as ``x * x``."""
    k_a, k_b, k_c, k_d, k_e, k_f, k_1, k_2, k_3, k_4, k_den = (
        c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9], c[10],
    )  # fmt: skip
    m2, i1, i2, half_pi, dt, dt2, dt6, mv1, mv2, pi = (
        c[11], c[12], c[13], c[14], c[15], c[16], c[17], c[18], c[19], c[20],
    )  # fmt: skip
    diff = pi - (-pi)
    ks = np.empty((4, 4))
    y = np.empty(4)
    for j in range(state.shape[1]):
        a = torques[action[j]]
        for stage in range(4):
            h = 0.0 if stage == 0 else (dt if stage == 3 else dt2)
            for q in range(4):
                y[q] = state[q, j] if stage == 0 else state[q, j] + h * ks[stage - 1, q]
            theta1, theta2, dtheta1, dtheta2 = y[0], y[1], y[2], y[3]
            cos2 = math.cos(theta2)
            sin2 = math.sin(theta2)
            d1 = k_a + m2 * (k_b + k_c * cos2) + i1 + i2
            d2 = m2 * (k_d + k_e * cos2) + i2
            phi2 = k_f * math.cos(theta1 + theta2 - half_pi)
            phi1 = (
                k_1 * math.pow(dtheta2, two) * sin2
                - k_2 * dtheta2 * dtheta1 * sin2
                + k_3 * math.cos(theta1 - half_pi)
                + phi2
            )
            ddtheta2 = (a + d2 / d1 * phi1 - k_4 * math.pow(dtheta1, two) * sin2 - phi2) / (
                k_den - math.pow(d2, two) / d1
            )
            ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
            ks[stage, 0] = dtheta1
            ks[stage, 1] = dtheta2
            ks[stage, 2] = ddtheta1
            ks[stage, 3] = ddtheta2
        for q in range(4):
            y[q] = state[q, j] + dt6 * (ks[0, q] + 2 * ks[1, q] + 2 * ks[2, q] + ks[3, q])
        for q in range(2):  # wrap, as Gymnasium's loops (never ending on an infinity)
            x = y[q]
            if math.isfinite(x):
                while x > pi:
                    x = x - diff
                while x < -pi:
                    x = x + diff
            y[q] = x
        for q, bound in ((2, mv1), (3, mv2)):  # np.clip, NaN passing through
            x = y[q]
            if x < -bound:
                x = -bound
            elif x > bound:
                x = bound
            y[q] = x
        theta1, theta2 = y[0], y[1]
        for q in range(4):
            new_state[q, j] = y[q]
        terminated[j] = -math.cos(theta1) - math.cos(theta2 + theta1) > 1.0
        obs[j, 0] = math.cos(theta1)
        obs[j, 1] = math.sin(theta1)
        obs[j, 2] = math.cos(theta2)
        obs[j, 3] = math.sin(theta2)
        obs[j, 4] = y[2]
        obs[j, 5] = y[3]


def _run_loop(
    loop: Callable[..., None], state: F64, action: npt.NDArray[Any], obs_dim: int, *params: Any
) -> tuple[F64, F32, Bools]:
    """One step of every copy by a task's ``loop(state, action, *params, new_state, obs,
    terminated)``, compiled (:func:`torchagent._jit.jit`; run as Python without numba):
    ``(new_state, obs, terminated)``."""
    n = state.shape[1]
    new_state = np.empty((state.shape[0], n))
    obs = np.empty((n, obs_dim), dtype=np.float32)
    terminated = np.empty(n, dtype=np.bool_)
    state, action = np.ascontiguousarray(state), np.ascontiguousarray(action, dtype=np.int64)
    (jit(loop) or loop)(state, action, *params, new_state, obs, terminated)
    return new_state, obs, terminated


class _Acrobot(_Physics):
    """Acrobot-v1 (Sutton 1996; Sutton and Barto 2018): the book's equations of motion,
    integrated by RK4 over one step of 0.2 s, in float64 in the numpy backend as Gymnasium.
    """

    env_id = "Acrobot-v1"
    state_dim = 4
    dt = 0.2
    m1 = AcrobotEnv.LINK_MASS_1
    m2 = AcrobotEnv.LINK_MASS_2
    l1 = AcrobotEnv.LINK_LENGTH_1
    lc1 = AcrobotEnv.LINK_COM_POS_1
    lc2 = AcrobotEnv.LINK_COM_POS_2
    i1 = i2 = AcrobotEnv.LINK_MOI
    max_vel_1 = AcrobotEnv.MAX_VEL_1
    max_vel_2 = AcrobotEnv.MAX_VEL_2
    torques = np.array(AcrobotEnv.AVAIL_TORQUE, dtype=np.float64)
    g = 9.8  # a literal inside Gymnasium's _dsdt

    def gym_env(self) -> gymnasium.Env[Any, Any]:
        return AcrobotEnv()

    def _constants(self) -> tuple[float, float, float, float, float, float, float, float]:
        """``m1, m2, l1, lc1, lc2, I1, I2, g`` as Gymnasium's ``_dsdt`` names them."""
        return self.m1, self.m2, self.l1, self.lc1, self.lc2, self.i1, self.i2, self.g

    def initial_state(self, rng: np.random.Generator) -> F64:
        return rng.uniform(low=-0.1, high=0.1, size=(4,)).astype(np.float32).astype(np.float64)

    def np_reset_obs(self, state: F64) -> F32:
        # Gymnasium's reset state is float32, so its first observation uses float32 cos/sin.
        s = state.astype(np.float32)
        cols = (np.cos(s[0]), np.sin(s[0]), np.cos(s[1]), np.sin(s[1]), s[2], s[3])
        return np.ascontiguousarray(np.stack(cols, 1), np.float32)

    def np_step(
        self, state: F64, flag: Bools, action: npt.NDArray[Any]
    ) -> tuple[F64, Bools, F32, F64, Bools]:
        args = (self.torques, self._kernel_constants, 2.0)
        new_state, obs, terminated = _run_loop(_acrobot_loop, state, action, 6, *args)
        return new_state, flag, obs, np.where(terminated, 0.0, -1.0), terminated

    @functools.cached_property
    def _kernel_constants(self) -> F64:
        """The Python-float constants of :func:`_acrobot_loop`, each computed by the
        expression of Gymnasium's ``_dsdt`` and ``rk4`` it stands for (Python floats, left
        to right), so to the same bits."""
        m1, m2, l1, lc1, lc2, i1, i2, g = self._constants()
        dt = self.dt - 0
        return np.array(
            [
                m1 * lc1**2,  # d1 = (A + m2 (B + C cos2)) + I1 + I2
                l1**2 + lc2**2,
                2 * l1 * lc2,
                lc2**2,  # d2 = m2 (D + E cos2) + I2
                l1 * lc2,
                m2 * lc2 * g,  # phi2 = F cos(theta1 + theta2 - pi / 2)
                -m2 * l1 * lc2,  # phi1's three terms
                2 * m2 * l1 * lc2,
                (m1 * lc1 + m2 * l1) * g,
                m2 * l1 * lc2,  # ddtheta2's numerator
                m2 * lc2**2 + i2,  # and denominator
                m2,
                i1,
                i2,
                _PI / 2.0,
                dt,
                dt / 2.0,
                dt / 6.0,
                self.max_vel_1,
                self.max_vel_2,
                _PI,
            ]
        )

    def torch_reset_obs(self, state: torch.Tensor) -> torch.Tensor:
        theta1, theta2, dtheta1, dtheta2 = state.unbind(0)
        cols = (torch.cos(theta1), torch.sin(theta1), torch.cos(theta2), torch.sin(theta2))
        return torch.stack((*cols, dtheta1, dtheta2), 1)

    def _torch_dsdt(
        self, s: tuple[torch.Tensor, ...], a: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        m1, m2, l1, lc1, lc2, i1, i2, g = self._constants()
        theta1, theta2, dtheta1, dtheta2 = s
        cos2 = torch.cos(theta2)
        sin2 = torch.sin(theta2)
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * cos2) + i1 + i2
        d2 = m2 * (lc2**2 + l1 * lc2 * cos2) + i2
        phi2 = m2 * lc2 * g * torch.cos(theta1 + theta2 - _PI / 2.0)
        phi1 = (
            -m2 * l1 * lc2 * dtheta2 * dtheta2 * sin2
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin2
            + (m1 * lc1 + m2 * l1) * g * torch.cos(theta1 - _PI / 2)
            + phi2
        )
        ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1 * dtheta1 * sin2 - phi2) / (
            m2 * lc2**2 + i2 - d2 * d2 / d1
        )
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        return dtheta1, dtheta2, ddtheta1, ddtheta2

    def torch_step(
        self, state: torch.Tensor, flag: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        a = action.to(state.dtype) - 1.0  # torques -1, 0, +1
        y0 = tuple(state.unbind(0))
        dt = self.dt
        dt2 = dt / 2.0
        k1 = self._torch_dsdt(y0, a)
        k2 = self._torch_dsdt(tuple(y + dt2 * k for y, k in zip(y0, k1, strict=True)), a)
        k3 = self._torch_dsdt(tuple(y + dt2 * k for y, k in zip(y0, k2, strict=True)), a)
        k4 = self._torch_dsdt(tuple(y + dt * k for y, k in zip(y0, k3, strict=True)), a)
        ns = [
            y + dt / 6.0 * (q1 + 2 * q2 + 2 * q3 + q4)
            for y, q1, q2, q3, q4 in zip(y0, k1, k2, k3, k4, strict=True)
        ]
        theta1 = _torch_wrap(ns[0], -_PI, _PI)
        theta2 = _torch_wrap(ns[1], -_PI, _PI)
        dtheta1 = ns[2].clamp(-self.max_vel_1, self.max_vel_1)
        dtheta2 = ns[3].clamp(-self.max_vel_2, self.max_vel_2)
        new_state = torch.stack((theta1, theta2, dtheta1, dtheta2))
        terminated = -torch.cos(theta1) - torch.cos(theta2 + theta1) > 1.0
        reward = terminated.to(state.dtype) - 1.0
        return new_state, flag, self.torch_reset_obs(new_state), reward, terminated


_PHYSICS: dict[str, type[_Physics]] = {
    cls.env_id: cls
    for cls in (_ContinuousMountainCar, _MountainCar, _Acrobot, _CartPole, _Pendulum)
}
KNOWN_ENV_IDS: tuple[str, ...] = tuple(sorted(_PHYSICS))
"""The Gymnasium ids ``make_batched`` knows."""


def _check_num_envs(num_envs: int) -> int:
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    return int(num_envs)


_SEEDED: dict[tuple[str, int], F64] = {}
"""Initial states by (env id, seed): the first draw of ``seeding.np_random(seed)``."""


def _seeded_initial_state(physics: _Physics, seed: int) -> F64:
    """The initial state ``env.reset(seed=seed)`` draws, cached (a few thousand entries
    at most: the cache is emptied when it grows past that)."""
    key = (physics.env_id, seed)
    state = _SEEDED.get(key)
    if state is None:
        if len(_SEEDED) >= 4096:
            _SEEDED.clear()
        state = physics.initial_state(seeding.np_random(seed)[0])
        state.setflags(write=False)
        _SEEDED[key] = state
    return state


class _BatchedBase:
    """What both backends share: the task, the spaces, the per-copy generators and step
    counters, and the checks of seeds, masks and actions."""

    def __init__(self, env_id: str, num_envs: int) -> None:
        if env_id not in _PHYSICS:
            raise ValueError(f"unknown env_id {env_id!r}; known ids: {', '.join(KNOWN_ENV_IDS)}")
        self.env_id = env_id
        """The Gymnasium id of the task."""
        self.num_envs = _check_num_envs(num_envs)
        """How many copies are stepped together."""
        self._physics = _PHYSICS[env_id]()
        spec = gymnasium.spec(env_id)
        if spec.max_episode_steps is None:  # pragma: no cover - every classic task has one
            raise ValueError(f"{env_id} has no max_episode_steps in Gymnasium's registry")
        self.max_episode_steps: int = int(spec.max_episode_steps)
        """Gymnasium's ``TimeLimit``: a copy is truncated once it has taken this many steps."""
        gym_env = self._physics.gym_env()
        assert isinstance(gym_env.observation_space, spaces.Box)
        self.observation_space: spaces.Box = gym_env.observation_space
        """One copy's observation space (Gymnasium's own)."""
        self.action_space: spaces.Space[Any] = gym_env.action_space
        """One copy's action space (Gymnasium's own)."""
        gym_env.close()
        # Per copy: None (never seeded), its seed (seeded, the first draw taken from the
        # cache), or its generator (after an unseeded reset).
        self._rngs: list[np.random.Generator | int | None] = [None] * self.num_envs
        self._ever_reset = np.zeros(self.num_envs, dtype=np.bool_)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.env_id!r}, num_envs={self.num_envs})"

    def _reset_rows(
        self, seed: Sequence[int] | npt.ArrayLike | None, mask: Any
    ) -> tuple[Ints, F64]:
        """The copies a reset touches and their initial states ``(state_dim, rows)``.

        A seeded copy keeps its seed, not a generator: its first draw depends on the seed
        alone and is cached (:func:`_seeded_initial_state`; a run resets from the same
        few scenario seeds every generation, and building a generator costs some 16 us).
        An unseeded reset later builds the generator and replays that draw first, so it
        continues exactly as ``env.reset()`` after ``env.reset(seed=s)`` does.
        """
        rows = mask_rows(mask, self.num_envs)
        out = np.empty((self._physics.state_dim, len(rows)))
        if seed is None:
            unseeded = [int(i) for i in rows if self._rngs[i] is None]
            if unseeded:
                raise ValueError(
                    f"copies {unseeded[:10]} have never been seeded; pass seed=[one int per env]"
                )
            for j, i in enumerate(rows):
                rng = self._rngs[i]
                if isinstance(rng, int):  # seeded, first draw taken: rebuild and replay it
                    rng = seeding.np_random(rng)[0]
                    self._physics.initial_state(rng)
                    self._rngs[i] = rng
                assert isinstance(rng, np.random.Generator)
                out[:, j] = self._physics.initial_state(rng)
            return rows, out
        seeds = check_seeds(seed, rows, self.num_envs)
        for j, (i, s) in enumerate(zip(rows, seeds, strict=True)):
            self._rngs[i] = s
            out[:, j] = _seeded_initial_state(self._physics, s)
        return rows, out

    def _keep_rows(self, rows: Any) -> Ints:
        """Checks ``rows`` (:func:`problems._batch.keep_rows`) and keeps those copies'
        generators and reset flags; the backend keeps its arrays."""
        idx = keep_rows(rows, self.num_envs)
        self._rngs = [self._rngs[i] for i in idx]
        self._ever_reset = self._ever_reset[idx]
        self.num_envs = int(idx.size)
        return idx

    def _action_error(self, what: str) -> ValueError:
        return ValueError(f"{self.env_id}: invalid actions, {what}")

    def _check_stepable(self) -> None:
        if not self._ever_reset.all():
            never = np.flatnonzero(~self._ever_reset)[:10].tolist()
            raise RuntimeError(f"copies {never} were never reset; call reset(seed=...) first")


class NumpyClassicControl(_BatchedBase):
    """``num_envs`` copies of a classic control task in numpy, bit-exact with Gymnasium.

    Observations are float32 ``(num_envs, obs_dim)``, rewards float64 ``(num_envs,)``,
    ``terminated`` and ``truncated`` boolean ``(num_envs,)``.
    """

    backend = "numpy"

    def __init__(self, env_id: str, num_envs: int) -> None:
        super().__init__(env_id, num_envs)
        n, d = self.num_envs, self._physics.state_dim
        self._state: F64 = np.zeros((d, n))
        self._flag: Bools = np.zeros(n, dtype=np.bool_)
        self._elapsed: Ints = np.zeros(n, dtype=np.int64)
        self._obs: F32 = np.zeros((n, self.observation_space.shape[0]), dtype=np.float32)

    def reset(
        self, seed: Sequence[int] | npt.ArrayLike | None = None, mask: npt.ArrayLike | None = None
    ) -> F32:
        """Resets all copies, or those where ``mask`` is true.

        Args:
            seed: One non-negative int per env (``env.reset(seed=seed[i])``), or, with a
                mask, one per masked env; ``None`` continues each copy's generator
                (``env.reset()``), which needs a seeded reset before.
            mask: Optional boolean array ``(num_envs,)``; only those copies are reset.

        Returns:
            The observations of all copies (unreset ones keep their last observation).

        Raises:
            ValueError: On a wrong number of seeds, a negative or non-int seed, a bad mask,
                or ``seed=None`` for a copy never seeded.
        """
        rows, init = self._reset_rows(seed, mask)
        self._state[:, rows] = init
        self._flag[rows] = False
        self._elapsed[rows] = 0
        self._obs[rows] = self._physics.np_reset_obs(init)
        self._ever_reset[rows] = True
        return self._obs.copy()

    def keep(self, rows: Any) -> None:
        """Drop every copy but ``rows`` (strictly increasing indices): copy ``rows[j]``
        becomes copy ``j`` and goes on exactly where it was (state, step count, generator),
        and ``num_envs`` becomes ``len(rows)``. A rollout calls this once most episodes
        have ended, so that it steps the live ones only.

        Raises:
            ValueError: ``rows`` is empty, not 1-D integers, unsorted, repeated or out of
                range (nothing is dropped).
        """
        idx = self._keep_rows(rows)
        self._state = np.ascontiguousarray(self._state[:, idx])
        self._flag = self._flag[idx]
        self._elapsed = self._elapsed[idx]
        self._obs = self._obs[idx]

    @property
    def state(self) -> F64:
        """A copy of each copy's internal state, ``(num_envs, state_dim)`` float64, with the
        values Gymnasium keeps in ``env.unwrapped.state`` (the observation is computed from
        it)."""
        return self._state.T.copy()

    def _check_actions(self, actions: npt.ArrayLike) -> npt.NDArray[Any]:
        a = np.asarray(actions)
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            if a.shape != (self.num_envs,):
                raise self._action_error(f"expected shape ({self.num_envs},), got {a.shape}")
            if a.dtype.kind not in "iu":
                raise self._action_error(f"expected integers, got dtype {a.dtype}")
            if a.size and (a.min() < 0 or a.max() >= space.n):
                bad = a[(a < 0) | (a >= space.n)][:5].tolist()
                raise self._action_error(f"values must lie in 0..{space.n - 1}, got {bad}")
            return a.astype(np.int64)
        assert isinstance(space, spaces.Box)
        expected = (self.num_envs, *space.shape)
        if a.shape != expected:
            raise self._action_error(f"expected shape {expected}, got {a.shape}")
        if a.dtype.kind not in "fiu":
            raise self._action_error(f"expected real numbers, got dtype {a.dtype}")
        return a.astype(np.float32)

    def step(self, actions: npt.ArrayLike) -> tuple[F32, F64, Bools, Bools]:
        """Steps every copy once.

        Args:
            actions: ``(num_envs,)`` ints for Discrete tasks, ``(num_envs, action_dim)``
                floats for Box tasks (taken as float32).

        Returns:
            ``(obs, reward, terminated, truncated)``.

        Raises:
            ValueError: On a wrong action shape or dtype, or an invalid discrete action.
            RuntimeError: If some copy was never reset.
        """
        self._check_stepable()
        a = self._check_actions(actions)
        state, flag, obs, reward, terminated = self._physics.np_step(self._state, self._flag, a)
        self._state, self._flag, self._obs = np.ascontiguousarray(state), flag, obs
        self._elapsed += 1
        truncated = self._elapsed >= self.max_episode_steps
        return obs.copy(), reward, terminated, truncated


class TorchClassicControl(_BatchedBase):
    """``num_envs`` copies of a classic control task in torch: differentiable, any device.

    Observations ``(num_envs, obs_dim)`` and rewards ``(num_envs,)`` are in ``dtype``;
    ``terminated`` and ``truncated`` are boolean tensors; all live on ``device``. Gradients
    flow through the dynamics and the reward from the actions (Box tasks) and the state.
    """

    backend = "torch"

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__(env_id, num_envs)
        dtype = torch.float32 if dtype is None else dtype
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise ValueError(f"dtype must be a torch floating dtype, got {dtype!r}")
        self.dtype = dtype
        """The dtype of state, observations and rewards."""
        self.device = torch.device("cpu" if device is None else device)
        """Where every tensor lives."""
        n, d = self.num_envs, self._physics.state_dim
        self._state = torch.zeros((d, n), dtype=dtype, device=self.device)
        self._flag = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._elapsed = torch.zeros(n, dtype=torch.int64, device=self.device)
        obs_dim = self.observation_space.shape[0]
        self._obs = torch.zeros((n, obs_dim), dtype=dtype, device=self.device)

    def reset(
        self, seed: Sequence[int] | npt.ArrayLike | None = None, mask: Any = None
    ) -> torch.Tensor:
        """Resets all copies, or those where ``mask`` is true (without in-place writes, so
        a graph built through earlier steps stays valid).

        Args:
            seed: One non-negative int per env, or with a mask one per masked env; ``None``
                continues each copy's generator.
            mask: Optional boolean array or tensor ``(num_envs,)``.

        Returns:
            The observations of all copies (unreset ones keep their last observation).

        Raises:
            ValueError: On a wrong number of seeds, a bad seed, a bad mask, or ``seed=None``
                for a copy never seeded.
        """
        rows, init = self._reset_rows(seed, mask)
        new = torch.as_tensor(init, dtype=self.dtype).to(self.device)
        if len(rows) == self.num_envs:
            self._state = new
            self._obs = self._physics.torch_reset_obs(new)
            self._flag = torch.zeros_like(self._flag)
            self._elapsed = torch.zeros_like(self._elapsed)
        else:
            idx = torch.as_tensor(rows, dtype=torch.int64, device=self.device)
            hit = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
            hit[idx] = True
            full = torch.zeros_like(self._state).index_copy(1, idx, new)
            self._state = torch.where(hit, full, self._state)
            obs_full = torch.zeros_like(self._obs).index_copy(
                0, idx, self._physics.torch_reset_obs(new)
            )
            self._obs = torch.where(hit[:, None], obs_full, self._obs)
            self._flag = self._flag & ~hit
            self._elapsed = torch.where(hit, 0, self._elapsed)
        self._ever_reset[rows] = True
        return self._obs

    @property
    def state(self) -> torch.Tensor:
        """Each copy's internal state, ``(num_envs, state_dim)`` (a view; part of the graph
        when the steps were differentiated), as Gymnasium's ``env.unwrapped.state``."""
        return self._state.T

    def _check_actions(self, actions: Any) -> torch.Tensor:
        if isinstance(actions, torch.Tensor):
            a = actions.to(self.device)
        else:
            a = torch.as_tensor(np.asarray(actions), device=self.device)
        space = self.action_space
        if isinstance(space, spaces.Discrete):
            if tuple(a.shape) != (self.num_envs,):
                raise self._action_error(f"expected shape ({self.num_envs},), got {tuple(a.shape)}")
            if a.dtype.is_floating_point or a.dtype.is_complex or a.dtype == torch.bool:
                raise self._action_error(f"expected integers, got dtype {a.dtype}")
            bad_mask = (a < 0) | (a >= int(space.n))
            if bool(bad_mask.any()):
                bad = a[bad_mask][:5].tolist()
                raise self._action_error(f"values must lie in 0..{space.n - 1}, got {bad}")
            return a
        assert isinstance(space, spaces.Box)
        expected = (self.num_envs, *space.shape)
        if tuple(a.shape) != expected:
            raise self._action_error(f"expected shape {expected}, got {tuple(a.shape)}")
        if a.dtype.is_complex or a.dtype == torch.bool:
            raise self._action_error(f"expected real numbers, got dtype {a.dtype}")
        return a.to(self.dtype)

    def step(self, actions: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Steps every copy once.

        Args:
            actions: ``(num_envs,)`` integer tensor for Discrete tasks, ``(num_envs,
                action_dim)`` float tensor for Box tasks (may require grad). Arrays are
                converted.

        Returns:
            ``(obs, reward, terminated, truncated)`` tensors.

        Raises:
            ValueError: On a wrong action shape or dtype, or an invalid discrete action.
            RuntimeError: If some copy was never reset.
        """
        self._check_stepable()
        a = self._check_actions(actions)
        state, flag, obs, reward, terminated = self._physics.torch_step(self._state, self._flag, a)
        self._state, self._flag, self._obs = state, flag, obs
        self._elapsed = self._elapsed + 1
        truncated = self._elapsed >= self.max_episode_steps
        return obs, reward, terminated, truncated

    def keep(self, rows: Any) -> None:
        """Drop every copy but ``rows``, as :meth:`NumpyClassicControl.keep` (the tensors'
        autograd history is kept)."""
        idx = torch.as_tensor(self._keep_rows(rows), device=self.device)
        self._state = self._state.index_select(1, idx)
        self._flag = self._flag.index_select(0, idx)
        self._elapsed = self._elapsed.index_select(0, idx)
        self._obs = self._obs.index_select(0, idx)

    def detach_(self) -> None:
        """Cuts the autograd history of the state in place (for long rollouts whose early
        steps no longer need gradients)."""
        self._state = self._state.detach()
        self._obs = self._obs.detach()


@overload
def make_batched(
    env_id: str,
    num_envs: int,
    *,
    backend: Literal["numpy"] = ...,
    device: None = ...,
    dtype: None = ...,
) -> NumpyClassicControl: ...


@overload
def make_batched(
    env_id: str,
    num_envs: int,
    *,
    backend: Literal["torch"],
    device: torch.device | str | None = ...,
    dtype: torch.dtype | None = ...,
) -> TorchClassicControl: ...


@overload
def make_batched(
    env_id: str,
    num_envs: int,
    *,
    backend: str,
    device: torch.device | str | None = ...,
    dtype: torch.dtype | None = ...,
) -> NumpyClassicControl | TorchClassicControl: ...


def make_batched(
    env_id: str,
    num_envs: int,
    *,
    backend: str = "numpy",
    device: torch.device | str | None = None,
    dtype: torch.dtype | None = None,
) -> NumpyClassicControl | TorchClassicControl:
    """``num_envs`` copies of a Gymnasium classic control task, stepped together.

    Args:
        env_id: One of ``KNOWN_ENV_IDS``.
        num_envs: How many copies, at least 1.
        backend: ``"numpy"`` (bit-exact with Gymnasium, CPU) or ``"torch"``
            (differentiable, any device).
        device: Torch backend only: where the tensors live (default CPU).
        dtype: Torch backend only: floating dtype of state, observations and rewards
            (default ``torch.float32``).

    Returns:
        The batched environments; call ``reset(seed=[...])`` before ``step``.

    Raises:
        ValueError: On an unknown ``env_id`` (the message lists the known ones), a bad
            ``num_envs``, an unknown backend, or ``device``/``dtype`` given to numpy.
    """
    if backend == "numpy":
        if device is not None or dtype is not None:
            raise ValueError(
                "device and dtype apply to the torch backend only; the numpy backend "
                "always computes as Gymnasium does (float64 state, float32 observations)"
            )
        return NumpyClassicControl(env_id, num_envs)
    if backend == "torch":
        return TorchClassicControl(env_id, num_envs, device=device, dtype=dtype)
    raise ValueError(f"unknown backend {backend!r}; expected 'numpy' or 'torch'")
