"""Environment steps per second of the batched classic control tasks against Gymnasium's.

For each task: one ``gymnasium.make`` env stepped with random actions (reset when an
episode ends), the baseline; then 1000 copies in ``problems.classic_control`` for each
backend (numpy; torch in float32 and float64 on the CPU, or on ``--device``), stepped with
random actions (copies that ended keep stepping, as the batched envs allow). Env-steps per
second count every copy's step; the ratio is against the single Gymnasium env.

Last, LunarLander-v3 and BipedalWalker-v3: one Gymnasium env against one of the
bit-identical classes ``make_vector`` plays (``problems.lunar_lander``'s FastLunarLander,
``problems.bipedal_walker``'s FastBipedalWalker), both made by ``gymnasium.make`` and
stepped with the same random actions, resets included.

Run: ``python benchmarks/envs.py [--num-envs 1000] [--seconds 1.0] [--device cpu]``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch

from problems import bipedal_walker, lunar_lander
from problems.classic_control import KNOWN_ENV_IDS, make_batched


def _random_actions(space: gym.Space, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` random actions of one copy's ``space`` (stacked along axis 0)."""
    if isinstance(space, gym.spaces.Discrete):
        return rng.integers(0, int(space.n), size=count)
    assert isinstance(space, gym.spaces.Box)
    return rng.uniform(space.low, space.high, size=(count, *space.shape)).astype(np.float32)


def _rate(step: Callable[[int], None], seconds: float) -> float:
    """Calls of ``step(i)`` per second, timed over at least ``seconds`` after a warm-up."""
    for i in range(5):
        step(i)
    calls, start = 0, time.perf_counter()
    while True:
        for _ in range(20):
            step(calls)
            calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls / elapsed


def gymnasium_rate(
    env_id: str | gym.envs.registration.EnvSpec, seconds: float, rng: np.random.Generator
) -> float:
    """Steps per second of one ``gymnasium.make(env_id)`` env."""
    env = gym.make(env_id)
    env.reset(seed=0)
    actions = _random_actions(env.action_space, 4096, rng)
    actions_list = [int(a) for a in actions] if actions.ndim == 1 else list(actions)

    def step(i: int) -> None:
        _, _, terminated, truncated, _ = env.step(actions_list[i % len(actions_list)])
        if terminated or truncated:
            env.reset()

    rate = _rate(step, seconds)
    env.close()
    return rate


def batched_rate(
    env_id: str,
    num_envs: int,
    seconds: float,
    rng: np.random.Generator,
    backend: str,
    device: str = "cpu",
    dtype: torch.dtype | None = None,
) -> float:
    """Env-steps per second of ``num_envs`` batched copies."""
    if backend == "numpy":
        envs_np = make_batched(env_id, num_envs)
        envs_np.reset(seed=list(range(num_envs)))
        pool = [_random_actions(envs_np.action_space, num_envs, rng) for _ in range(8)]
        step: Callable[[int], None] = lambda i: envs_np.step(pool[i % 8]) and None  # noqa: E731
    else:
        envs_t = make_batched(env_id, num_envs, backend="torch", device=device, dtype=dtype)
        envs_t.reset(seed=list(range(num_envs)))
        pool_t = [
            torch.as_tensor(_random_actions(envs_t.action_space, num_envs, rng), device=device)
            for _ in range(8)
        ]
        sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)

        def step(i: int) -> None:
            envs_t.step(pool_t[i % 8])
            if i % 20 == 19:
                sync()

    return num_envs * _rate(step, seconds)


def main() -> None:
    """Prints one table row per task and backend."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=1.0, help="timing per measurement")
    parser.add_argument("--device", default="cpu", help="device of the torch backend")
    args = parser.parse_args()
    warnings.filterwarnings("ignore", module="gymnasium")
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    print(f"{args.num_envs} copies; torch on {args.device} with 1 CPU thread; env-steps/s")
    print(f"{'task':<26}{'backend':<16}{'env-steps/s':>14}{'x gymnasium':>13}")
    for env_id in KNOWN_ENV_IDS:
        base = gymnasium_rate(env_id, args.seconds, rng)
        print(f"{env_id:<26}{'gymnasium x1':<16}{base:>14,.0f}{1.0:>13.1f}")
        runs: list[tuple[str, str, torch.dtype | None]] = [
            ("numpy", "numpy", None),
            ("torch float32", "torch", torch.float32),
            ("torch float64", "torch", torch.float64),
        ]
        for label, backend, dtype in runs:
            rate = batched_rate(
                env_id, args.num_envs, args.seconds, rng, backend, args.device, dtype
            )
            print(f"{'':<26}{label:<16}{rate:>14,.0f}{rate / base:>13.1f}")
    box2d = [
        (lunar_lander.ENV_ID, lunar_lander.spec(), "FastLunarLander"),
        (bipedal_walker.ENV_IDS[0], bipedal_walker.spec(), "FastBipedalWalker"),
    ]
    for env_id, fast_spec, label in box2d:
        # The same actions for both (a generator of its own, seeded alike).
        base = gymnasium_rate(env_id, args.seconds, np.random.default_rng(1))
        fast = gymnasium_rate(fast_spec, args.seconds, np.random.default_rng(1))
        print(f"{env_id:<26}{'gymnasium x1':<16}{base:>14,.0f}{1.0:>13.1f}")
        print(f"{'':<26}{label:<16}{fast:>14,.0f}{fast / base:>13.2f}")


if __name__ == "__main__":
    main()
