"""The problems ``torchagent run NAME`` knows, with their default configurations.

Each entry builds a fresh :class:`torchagent.evolution.Problem` and says which AgentConfig
fields it changes from the library defaults (the paper's population size for the task, for
example). Command-line options override both.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from torchagent.problem import Problem


@dataclass(frozen=True)
class ProblemSpec:
    """A named problem.

    Attributes:
        name: what ``torchagent run`` takes.
        description: one line for ``torchagent problems``.
        make: builds the problem (keyword arguments: run settings such as ``scenarios``).
        config: AgentConfig fields that differ from the library defaults for this problem.
        env_id: the Gymnasium env behind it, if any.
    """

    name: str
    description: str
    make: Callable[..., Problem]
    config: Mapping[str, Any] = field(default_factory=dict)
    env_id: str | None = None


def _xor(**_: Any) -> Problem:
    from problems.supervised import XOR

    return XOR()


def _uav(**kwargs: Any) -> Problem:
    from problems.uav import make_problem

    return make_problem(**kwargs)


def _env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> Callable[..., Problem]:
    def make(**kwargs: Any) -> Problem:
        from problems.control import make_problem

        return make_problem(env_id, env_kwargs=env_kwargs, **kwargs)

    return make


def _env_spec(
    name: str,
    env_id: str,
    description: str,
    config: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> ProblemSpec:
    return ProblemSpec(name, description, _env(env_id, env_kwargs), config or {}, env_id)


# Where a paper benchmark's default differs from the paper's own settings, and why.
_PAPER_OVERRIDES: dict[str, dict[str, Any]] = {
    # Full evaluation: measured over seeds 0-2 (population 200, 50 generations), the
    # champions of progressive runs average -103.0, -92.6, -103.0 on 100 unseen starts,
    # those of full runs -94.6, -84.7, -87.2 (training fitness -65, the paper's -65.2):
    # with rewards < 0, one lucky first episode decides too much.
    "acrobot": {"progressive": False},
    # Raw observations: LunarLander's bounds (+-10 for the velocities, +-2 pi for the
    # angle) are far wider than its values, so scaling them to [-1, 1] shrinks most
    # inputs to ~0.1. Seeds 0-2 (population 200, 50 generations, progressive): training
    # fitness 184.4, 47.3, 49.4 raw against 26.9, 42.8, 3.2 scaled (the paper: 86.69 +-
    # 18.28). On 100 unseen starts both are poor (-109, -315, -94 raw; -98, -304, -275).
    "lunar_lander": {"scale_observations": False},
    # The same observations; seeds 0-2: 45.5, 276.1, 37.7 raw against 21.0, 14.6, 3.8
    # scaled (unseen -220, 225, -199 raw; -138, -153, -157 scaled).
    "lunar_lander_continuous": {"scale_observations": False},
}


def _paper_specs() -> dict[str, ProblemSpec]:
    """The paper's Gym benchmarks, with its population sizes and generation counts."""
    from problems.gym_envs import PAPER_BENCHMARKS

    specs = {}
    for b in PAPER_BENCHMARKS.values():
        config = {"population_size": b.population_size, "generations": b.generations}
        config.update(_PAPER_OVERRIDES.get(b.name, {}))
        kwargs = f" {b.env_kwargs}" if b.env_kwargs else ""
        description = f"{b.env_id}{kwargs}: {b.description}"
        specs[b.name] = _env_spec(b.name, b.env_id, description, config, b.env_kwargs)
    return specs


_SPECS: dict[str, ProblemSpec] = {
    "xor": ProblemSpec(
        "xor",
        "XOR, the classic NEAT check (stateless, so memory is off)",
        _xor,
        {"population_size": 150, "generations": 100, "memory": False},
    ),
    **_paper_specs(),
    "mountain_car_discrete": _env_spec(
        "mountain_car_discrete",
        "MountainCar-v0",
        "MountainCar-v0, the discrete-action hill climb",
        {"population_size": 200, "generations": 50},
    ),
    "cartpole": _env_spec(
        "cartpole",
        "CartPole-v1",
        "CartPole-v1, balance the pole for 500 steps",
        {"population_size": 100, "generations": 30},
    ),
    "pendulum": _env_spec(
        "pendulum",
        "Pendulum-v1",
        "Pendulum-v1, swing up and hold",
        {"population_size": 200, "generations": 50},
    ),
    "uav": ProblemSpec(
        "uav",
        "UAV-UAV reciprocal collision avoidance, minimum detection range (paper V)",
        _uav,
        # Population 100 as in the paper's section V. Memory off: every evaluation is an
        # episode's first step, where a memory node sees a zero derivative and only
        # outputs a constant (as for XOR).
        {"population_size": 100, "generations": 30, "memory": False},
    ),
}


def register(spec: ProblemSpec) -> None:
    """Add a problem under ``spec.name``.

    Raises:
        ValueError: the name is taken.
    """
    if spec.name in _SPECS:
        raise ValueError(f"a problem named {spec.name!r} is already registered")
    _SPECS[spec.name] = spec


def names() -> list[str]:
    """Every registered name, sorted."""
    return sorted(_SPECS)


def get(name: str) -> ProblemSpec:
    """The problem called ``name``.

    Raises:
        ValueError: no such problem (the message lists the known ones). Any registered
            Gymnasium env id is also accepted, with the library's default config.
    """
    spec = _SPECS.get(name)
    if spec is not None:
        return spec
    if _is_env_id(name):
        return _env_spec(name, name, f"Gymnasium env {name}")
    raise ValueError(
        f"unknown problem {name!r}; known problems: {', '.join(names())}, "
        "or any registered Gymnasium env id (run 'torchagent problems' to list them)"
    )


def _is_env_id(name: str) -> bool:
    import gymnasium

    try:
        gymnasium.spec(name)
    except Exception:  # gymnasium raises several error types for unknown ids
        return False
    return True
