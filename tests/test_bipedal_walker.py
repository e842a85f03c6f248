"""problems.bipedal_walker's FastBipedalWalker against Gymnasium's own BipedalWalker-v3.

Both are made by ``gymnasium.make`` (wrappers and time limit included) and driven by the
same actions from the same seeds; every observation, reward and flag must be equal, and
the reward's dtype too (NumPy 2 computes the torque cost of a float32 action in float32).
The policies reach the ways an episode ends: random actions fall (-100), Gymnasium's
heuristic walks until a time limit of 300 steps, and walkers moved near the end of the
terrain walk off it. Actions go past the bounds so that the clipping is exercised, in float32 (what
``make_vector`` gives) and float64.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from _box2d import Log, Policy, assert_same, play
from gymnasium.envs.box2d.bipedal_walker import BipedalWalker, BipedalWalkerHeuristics

from problems import bipedal_walker
from problems.bipedal_walker import FastBipedalWalker
from problems.gym_envs import make_vector

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")


def _random(dtype: type) -> Callable[[], Policy]:
    return lambda: lambda env, obs, t, rng: rng.uniform(-1.3, 1.3, 4).astype(dtype)


def _heuristic() -> Policy:
    """Gymnasium's walking heuristic (a fresh one for each env: it keeps a state)."""
    walker = BipedalWalkerHeuristics()
    return lambda env, obs, t, rng: np.clip(walker.step_heuristic(obs), -1, 1).astype(np.float32)


def _endings(log: Log) -> Counter[str]:
    out: Counter[str] = Counter()
    for r, (te, tr) in zip(log.rewards, log.flags, strict=True):
        if tr:
            out["time limit"] += 1
        elif te and r == -100:
            out["fell"] += 1
        elif te:
            out["finished"] += 1
    return out


def _original(**kwargs: Any) -> Callable[[], Any]:
    return lambda: gym.make("BipedalWalker-v3", **kwargs)


def _fast(**kwargs: Any) -> Callable[[], Any]:
    return lambda: gym.make(bipedal_walker.spec(), **kwargs)


@pytest.mark.parametrize(
    ("policy", "kwargs", "ending"),
    [
        (_random(np.float32), {}, "fell"),
        (_random(np.float64), {"hardcore": True}, "fell"),
        # The heuristic walks (legs on and off the ground, the lidar sweeping the terrain).
        (_heuristic, {"max_episode_steps": 300}, "time limit"),
    ],
)
def test_fast_step_equals_gymnasium(
    policy: Callable[[], Policy], kwargs: dict[str, Any], ending: str
) -> None:
    endings: Counter[str] = Counter()
    for seed in range(3):
        want = play(_original(**kwargs), policy(), seed, 2)
        got = play(_fast(**kwargs), policy(), seed, 2)
        assert_same(got, want, f"{ending}, seed {seed}", reward_dtype=True)
        endings += _endings(want)
    assert endings[ending] >= 3, (ending, endings)


def test_walking_off_the_end_of_the_terrain_is_gymnasiums() -> None:
    # Both envs' walkers are moved near the end, so that the finish is a few steps away.
    def move(env: Any, t: int) -> None:
        if t == 50:
            for body in [env.unwrapped.hull, *env.unwrapped.legs]:
                body.position = (body.position[0] + 95.0, body.position[1])

    want = play(_original(), _heuristic(), 4, 1, before_step=move)
    got = play(_fast(), _heuristic(), 4, 1, before_step=move)
    assert_same(got, want, "the end", reward_dtype=True)
    assert _endings(want)["finished"] == 1, _endings(want)


def test_other_actions_are_gymnasiums() -> None:
    # reset's own first step is an int vector; a list takes Gymnasium's path too.
    for action in ([0.5, -0.5, 1.5, -2.0], np.array([1, 0, -1, 0])):
        got, want = _fast()(), _original()()
        got.reset(seed=3), want.reset(seed=3)
        g, w = got.step(action), want.step(action)
        np.testing.assert_array_equal(g[0], w[0])
        assert g[1:4] == w[1:4]


def test_vector_env_plays_the_fast_class() -> None:
    for kwargs in ({}, {"hardcore": True}):
        with make_vector("BipedalWalker-v3", 2, asynchronous=False, env_kwargs=kwargs) as vec:
            assert all(isinstance(e.unwrapped, FastBipedalWalker) for e in vec._vec.envs)
            assert vec.max_episode_steps == 1600
            assert vec._vec.envs[0].unwrapped.hardcore == bool(kwargs)
    with make_vector("BipedalWalkerHardcore-v3", 1, asynchronous=False) as vec:
        assert isinstance(vec._vec.envs[0].unwrapped, FastBipedalWalker)
        assert vec._vec.envs[0].unwrapped.hardcore and vec.max_episode_steps == 2000
    probe = gym.make(bipedal_walker.spec())
    assert probe.spec is not None and probe.spec.id == "BipedalWalker-v3"
    assert isinstance(probe.unwrapped, BipedalWalker)
    probe.close()
    with pytest.raises(ValueError, match="LunarLander-v3"):
        bipedal_walker.spec("LunarLander-v3")
