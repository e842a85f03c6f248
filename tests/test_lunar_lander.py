"""problems.lunar_lander's FastLunarLander against Gymnasium's own LunarLander-v3.

Both are made by ``gymnasium.make`` (wrappers and time limit included) and driven by the
same actions from the same seeds; every observation, reward and flag must be equal. The
policies reach every way an episode ends: Gymnasium's heuristic lands (the lander falls
asleep, +100), random actions crash (-100), a side engine fired every other step flies
out of bounds (-100), and a time limit of 60 steps stops the heuristic before it lands.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from _box2d import Log, Policy, assert_same, play
from gymnasium.envs.box2d.lunar_lander import LunarLander, heuristic

from problems import lunar_lander
from problems.gym_envs import make_vector
from problems.lunar_lander import FastLunarLander

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")


def _heuristic(env: Any, obs: np.ndarray, t: int, rng: np.random.Generator) -> Any:
    return np.int64(heuristic(env.unwrapped, obs))


def _random(env: Any, obs: np.ndarray, t: int, rng: np.random.Generator) -> Any:
    return np.int64(rng.integers(4))


def _side(env: Any, obs: np.ndarray, t: int, rng: np.random.Generator) -> Any:
    return 2 if t % 2 else 1  # a Python int, the type a single env is usually given


def _endings(log: Log) -> Counter[str]:
    out: Counter[str] = Counter()
    for obs, r, (te, tr) in zip(log.obs, log.rewards, log.flags, strict=True):
        if tr:
            out["time limit"] += 1
        elif te and r == 100:
            out["landed"] += 1
        elif te and abs(obs[0]) >= 1.0:
            out["out of bounds"] += 1
        elif te:
            out["crashed"] += 1
    return out


def _original(**kwargs: Any) -> Callable[[], Any]:
    return lambda: gym.make("LunarLander-v3", **kwargs)


def _fast(**kwargs: Any) -> Callable[[], Any]:
    return lambda: gym.make(lunar_lander.spec(), **kwargs)


@pytest.mark.parametrize(
    ("policy", "kwargs", "ending"),
    [
        (_heuristic, {}, "landed"),
        (_random, {}, "crashed"),
        (_side, {}, "out of bounds"),
        # The heuristic takes a few hundred steps to land.
        (_heuristic, {"max_episode_steps": 60}, "time limit"),
    ],
)
def test_fast_step_equals_gymnasium(policy: Policy, kwargs: dict[str, Any], ending: str) -> None:
    endings: Counter[str] = Counter()
    for seed in range(3):
        want = play(_original(**kwargs), policy, seed, 3)
        got = play(_fast(**kwargs), policy, seed, 3)
        # Gymnasium's reward is np.float64 (np.sqrt of a float), the fast one a float.
        assert_same(got, want, f"{ending}, seed {seed}", reward_dtype=False)
        endings += _endings(want)
    # The policy reaches the ending it is there for (else this test would check less).
    assert endings[ending] >= 3, (ending, endings)


@pytest.mark.parametrize(
    "kwargs",
    [{"continuous": True}, {"enable_wind": True, "wind_power": 15.0, "turbulence_power": 1.5}],
)
def test_other_settings_are_gymnasiums(kwargs: dict[str, Any]) -> None:
    def policy(env: Any, obs: np.ndarray, t: int, rng: np.random.Generator) -> Any:
        if kwargs.get("continuous"):
            return rng.uniform(-1.5, 1.5, 2).astype(np.float32)
        return np.int64(rng.integers(4))

    got, want = play(_fast(**kwargs), policy, 5, 2), play(_original(**kwargs), policy, 5, 2)
    assert_same(got, want, str(kwargs), reward_dtype=True)


def test_bad_actions_fail_as_in_gymnasium() -> None:
    for bad in (4, -1, np.int64(7), 2.0, "2"):
        for make in (_original(), _fast()):
            env = make()
            env.reset(seed=0)
            with pytest.raises(AssertionError):
                env.step(bad)
            env.close()


def test_vector_env_plays_the_fast_class() -> None:
    with make_vector("LunarLander-v3", 2, asynchronous=False) as vec:
        assert all(isinstance(e.unwrapped, FastLunarLander) for e in vec._vec.envs)
        assert vec.max_episode_steps == 1000
    probe = gym.make(lunar_lander.spec())
    assert probe.spec is not None and probe.spec.id == "LunarLander-v3"
    assert isinstance(probe.unwrapped, LunarLander)
    probe.close()
