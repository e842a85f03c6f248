"""Checkpoints: an :class:`~torchagent.state.EvolutionState` as plain data.

Format 3 (written since issue #15) stores the population's genomes as one JSON string (the
genome format's dicts, as format 2 held them as a list): ``torch.save`` visits every
Python object it pickles through a Python callback, and some 100 000 small objects made a
save of a population of 200 take 0.13 s, every generation; one string takes 0.01 s plus
the JSON encoding, 0.06 s. Formats 1 and 2 load as before.

The file is a ``torch.save`` of dicts, lists, strings and numbers only (genomes in the
DESIGN.md genome format, the RNG as its bit-generator state), loaded back with
``weights_only=True`` so a checkpoint can never run code. It is written atomically (temp
file in the same folder, then ``os.replace``), so a crash mid-save leaves the previous
checkpoint intact, and carries a format version checked on load.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchagent.config import LEGACY, AgentConfig
from torchagent.genome import Genome, atomic_write
from torchagent.innovation import InnovationRegistry
from torchagent.state import EvolutionState

FORMAT = "torchagent.checkpoint/3"
_FORMAT_2 = "torchagent.checkpoint/2"
"""The format of :func:`state_to_data` (the genomes a list of dicts), and of the files
written before format 3."""
_FORMAT_1 = "torchagent.checkpoint/1"
"""torchagent 0.1's format. The seed genome, the problem's settings, the new-evaluated count,
the timings and D_0's size reference were not run state yet, and its config predates the
fields of :data:`torchagent.config.LEGACY`: such a checkpoint loads with those empty and the
config's missing fields at their legacy values (exact for runs without a seed genome saved
at a generation's end, as the CLI saves them)."""
_ADDED_IN_2: dict[str, Any] = {
    "seed_genome": None,
    "problem_settings": {},
    "new_evaluated": 0,
    "timings": {},
    "size0": 0.0,
    "diversity_controlled": 0.0,
}

_ADDED_LATER: dict[str, Any] = {
    "resampled": 0,
    "samples": {},
    "validated": None,
    "validated_score": -float("inf"),
    "validation_scores": {},
    "validation_episodes": 0,
    "validation_env_steps": 0,
}
"""Fields added to format 2 since it was first written (scenario schedules and validation,
issue #12), at the values a run written without them had."""

_PLAIN_FIELDS = (
    "n_inputs",
    "n_outputs",
    "generation",
    "phase",
    "awaiting",
    "niche",
    "anchor_vectors",
    "elite",
    "rates",
    "tournament_ratio",
    "n_t",
    "n_w",
    "d0",
    "size0",
    "diversity_controlled",
    "diversity",
    "best_history",
    "mean_history",
    "evaluations",
    "episodes",
    "env_steps",
    "problem_state",
    "problem_settings",
    "new_evaluated",
    "timings",
    "resampled",
    "samples",
    "validated_score",
    "validation_scores",
    "validation_episodes",
    "validation_env_steps",
)


def state_to_data(state: EvolutionState) -> dict[str, Any]:
    """The state as plain data (no class instances)."""
    data: dict[str, Any] = {"format": _FORMAT_2, "config": state.config.to_dict()}
    for name in _PLAIN_FIELDS:
        data[name] = getattr(state, name)
    data["genomes"] = [g.to_dict() for g in state.genomes]
    data["champion"] = None if state.champion is None else state.champion.to_dict()
    data["seed_genome"] = None if state.seed_genome is None else state.seed_genome.to_dict()
    data["validated"] = None if state.validated is None else state.validated.to_dict()
    data["registry"] = state.registry.to_state()
    data["rng"] = state.rng.bit_generator.state
    return data


def state_from_data(data: Any) -> EvolutionState:
    """Rebuild a state from :func:`state_to_data` output.

    Raises:
        ValueError: wrong format version or a malformed field.
    """
    if not isinstance(data, dict):
        raise ValueError("not a torchagent checkpoint (expected a dict of plain data)")
    fmt = data.get("format")
    if fmt == _FORMAT_1:
        data = {**_ADDED_IN_2, **data}
        if isinstance(data.get("config"), dict):
            data["config"] = {**LEGACY, **data["config"]}
    elif fmt == FORMAT:
        genomes = data.get("genomes")
        if not isinstance(genomes, str):
            raise ValueError("checkpoint has a malformed field: genomes is not a JSON string")
        try:
            data = {**data, "format": _FORMAT_2, "genomes": json.loads(genomes)}
        except json.JSONDecodeError as err:
            raise ValueError(f"checkpoint has a malformed field: genomes ({err})") from None
    elif fmt != _FORMAT_2:
        raise ValueError(f"unsupported checkpoint format {fmt!r}; expected {FORMAT!r}")
    data = {**_ADDED_LATER, **data}
    try:
        rng = np.random.default_rng(0)  # replaced by the saved state just below
        rng.bit_generator.state = data["rng"]
        state = EvolutionState(
            config=AgentConfig.from_dict(data["config"]),
            n_inputs=int(data["n_inputs"]),
            n_outputs=int(data["n_outputs"]),
            registry=InnovationRegistry.from_state(data["registry"]),
            rng=rng,
        )
        for name in _PLAIN_FIELDS:
            setattr(state, name, data[name])
        state.genomes = [Genome.from_dict(g) for g in data["genomes"]]
        champion = data["champion"]
        state.champion = None if champion is None else Genome.from_dict(champion)
        seed_genome = data["seed_genome"]
        state.seed_genome = None if seed_genome is None else Genome.from_dict(seed_genome)
        validated = data["validated"]
        state.validated = None if validated is None else Genome.from_dict(validated)
    except KeyError as err:
        raise ValueError(f"checkpoint is missing the field {err.args[0]!r}") from None
    except (TypeError, AttributeError) as err:
        raise ValueError(f"checkpoint has a malformed field: {err}") from None
    n = len(state.genomes)
    for name in ("niche", "elite"):
        if len(getattr(state, name)) not in (0, n):
            raise ValueError(f"checkpoint field {name!r} does not match {n} genomes")
    return state


def save_checkpoint(state: EvolutionState, path: str | os.PathLike[str]) -> Path:
    """Write the state atomically (format 3); returns the path."""
    data = state_to_data(state)
    data["format"] = FORMAT
    data["genomes"] = json.dumps(data["genomes"], separators=(",", ":"))
    return atomic_write(Path(path), lambda fh: torch.save(data, fh))


def load_checkpoint(path: str | os.PathLike[str]) -> EvolutionState:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is truncated, corrupted, of another format or version.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no checkpoint at {p}")
    try:
        data = torch.load(p, weights_only=True, map_location="cpu")
    except Exception as err:  # torch raises many types for a damaged zip/pickle
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ValueError(f"{p}: corrupt or truncated checkpoint ({msg})") from None
    try:
        return state_from_data(data)
    except ValueError as err:
        raise ValueError(f"{p}: {err}") from None
