"""The problems ``torchagent run NAME`` knows, with their default configurations.

Each entry builds a fresh :class:`torchagent.evolution.Problem` and says which AgentConfig
fields it changes from the library defaults (the paper's population size for the task, for
example). Command-line options override both.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from torchagent.evolution import Problem


@dataclass(frozen=True)
class ProblemSpec:
    """A named problem.

    Attributes:
        name: what ``torchagent run`` takes.
        description: one line for ``torchagent problems``.
        make: builds the problem (keyword arguments: run settings such as ``scenarios``).
        config: AgentConfig fields that differ from the library defaults for this problem.
    """

    name: str
    description: str
    make: Callable[..., Problem]
    config: Mapping[str, Any] = field(default_factory=dict)


def _xor(**_: Any) -> Problem:
    from problems.supervised import XOR

    return XOR()


_SPECS: dict[str, ProblemSpec] = {
    "xor": ProblemSpec(
        "xor",
        "XOR, the classic NEAT check (stateless, so memory is off)",
        _xor,
        {"population_size": 150, "generations": 100, "memory": False},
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
        ValueError: no such problem (the message lists the known ones).
    """
    try:
        return _SPECS[name]
    except KeyError:
        raise ValueError(
            f"unknown problem {name!r}; known problems: {', '.join(names())}"
        ) from None
