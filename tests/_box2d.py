"""Playing two Box2D envs side by side (tests/test_lunar_lander.py, test_bipedal_walker.py):
a log of what each gave and the check that two logs are equal."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Policy = Callable[[Any, np.ndarray, int, np.random.Generator], Any]
"""``policy(env, obs, t, rng)``: the action at step ``t`` of an episode."""


@dataclass
class Log:
    """What an env gave over some episodes: each reset's observation, then each step's
    observation, reward and (terminated, truncated)."""

    resets: list[np.ndarray] = field(default_factory=list)
    obs: list[np.ndarray] = field(default_factory=list)
    rewards: list[Any] = field(default_factory=list)
    flags: list[tuple[bool, bool]] = field(default_factory=list)


def play(
    make: Callable[[], Any],
    policy: Policy,
    seed: int,
    episodes: int,
    before_step: Callable[[Any, int], None] | None = None,
) -> Log:
    """``episodes`` episodes of ``make()``'s env (reset seeds ``100 seed + e``), the policy's
    generator seeded with ``seed``; ``before_step(env, t)`` may move the env's bodies."""
    env = make()
    rng = np.random.default_rng(seed)
    log = Log()
    try:
        for e in range(episodes):
            obs, _ = env.reset(seed=seed * 100 + e)
            log.resets.append(obs)
            for t in range(2000):
                if before_step is not None:
                    before_step(env, t)
                obs, r, te, tr, _ = env.step(policy(env, obs, t, rng))
                log.obs.append(obs)
                log.rewards.append(r)
                log.flags.append((te, tr))
                if te or tr:
                    break
    finally:
        env.close()
    return log


def assert_same(got: Log, want: Log, what: str, *, reward_dtype: bool) -> None:
    """Every observation (float32), reward and flag equal; with ``reward_dtype`` each
    reward's numpy dtype too."""
    assert len(got.obs) == len(want.obs), f"{what}: episode lengths differ"
    for name in ("resets", "obs"):
        g, w = np.stack(getattr(got, name)), np.stack(getattr(want, name))
        np.testing.assert_array_equal(g, w, err_msg=f"{what}: {name}")
        assert g.dtype == w.dtype == np.float32, (what, name)
    assert got.flags == want.flags, f"{what}: flags differ"
    for t, (g, w) in enumerate(zip(got.rewards, want.rewards, strict=True)):
        assert g == w, (what, t, g, w)
        if reward_dtype:
            assert np.asarray(g).dtype == np.asarray(w).dtype, (what, t, g, w)
