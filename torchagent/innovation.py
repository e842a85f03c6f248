"""Innovation numbers and hidden-node ids shared by one run (paper section II.A, II.E).

NEAT's historical markings: every structural novelty gets a number the first time any genome
of the run makes it, and the same novelty made later, in any genome, gets the same number.
Crossover aligns two parents by these numbers, so they must be consistent across the run:

- an edge ``source -> target`` has one innovation number for the whole run;
- the hidden node made by splitting the edge ``source -> target`` has one id for the whole
  run, so two genomes that split the same edge grow the same node and their edges
  ``source -> k -> target`` align. A genome that already holds that id (it split the edge,
  the edge came back and is split again) gets a second id for the same split, shared in turn
  by every genome in that situation.

The registry is the only mutable object of the operators; it lives in the run's state and
is checkpointed as plain data (:meth:`InnovationRegistry.to_state`).
"""

from __future__ import annotations

from collections.abc import Container, Mapping
from typing import Any

from torchagent.genome import Genome

STATE_FORMAT = "torchagent.innovation/1"
"""The version tag written by :meth:`InnovationRegistry.to_state` and checked on load."""


class InnovationRegistry:
    """Innovation numbers of edges and ids of split nodes for one run.

    Innovation numbers start at 0 and hidden-node ids at ``n_inputs + 1 + n_outputs`` (the
    first id after the fixed input, bias and output nodes); both only grow.

    Args:
        n_inputs: observation size of the run's genomes (the bias is extra).
        n_outputs: output size of the run's genomes.

    Raises:
        ValueError: a size is not an integer >= 1.
    """

    __hash__ = None  # type: ignore[assignment]  # mutable: equal by state, not hashable

    def __init__(self, n_inputs: int, n_outputs: int) -> None:
        for name, value in (("n_inputs", n_inputs), ("n_outputs", n_outputs)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        self.n_inputs = n_inputs
        self.n_outputs = n_outputs
        self._edges: dict[tuple[int, int], int] = {}
        self._pairs: dict[int, tuple[int, int]] = {}
        self._splits: dict[tuple[int, int], list[int]] = {}
        self._next_innovation = 0
        self._next_node = n_inputs + 1 + n_outputs

    # ------------------------------------------------------------------- queries
    @property
    def next_innovation(self) -> int:
        """The innovation number the next new edge will get."""
        return self._next_innovation

    @property
    def next_node(self) -> int:
        """The id the next new hidden node will get."""
        return self._next_node

    def __len__(self) -> int:
        """The number of edges (source, target pairs) registered so far."""
        return len(self._edges)

    def lookup(self, source: int, target: int) -> int | None:
        """The innovation number of ``source -> target``, or None if no genome made it yet."""
        return self._edges.get((source, target))

    def pair(self, innovation: int) -> tuple[int, int] | None:
        """The ``(source, target)`` pair of an innovation number, or None if unknown."""
        return self._pairs.get(innovation)

    # ------------------------------------------------------------------ allocation
    def edge(self, source: int, target: int) -> int:
        """The innovation number of the edge ``source -> target`` (section II.A).

        The same pair gets the same number for the whole run; a new pair gets the next
        number.
        """
        key = (source, target)
        innov = self._edges.get(key)
        if innov is None:
            innov = self._next_innovation
            self._next_innovation += 1
            self._edges[key] = innov
            self._pairs[innov] = key
        return innov

    def split(self, source: int, target: int, taken: Container[int]) -> int:
        """The id of the hidden node that splits the edge ``source -> target`` (section II.F,
        addition of a node).

        The same split in two genomes gets the same id, so crossover aligns the node and its
        two edges. If every id made so far for this split is in ``taken`` (the genome
        already holds it, e.g. the edge was split, re-added and is split again), a fresh id
        is made and remembered as the next choice for this split.

        Args:
            source: the split edge's source node id.
            target: the split edge's target node id.
            taken: node ids the genome already has (a genome's ``nodes`` mapping will do).
        """
        ids = self._splits.setdefault((source, target), [])
        for nid in ids:
            if nid not in taken:
                return nid
        nid = self._next_node
        # A genome that the registry never observed may hold ids beyond the counter.
        while nid in taken:
            nid += 1
        self._next_node = nid + 1
        ids.append(nid)
        return nid

    def observe(self, genome: Genome) -> None:
        """Register a prescribed genome's edges and node ids (e.g. a seed genome).

        Its innovation numbers become the run's numbers for its pairs, and new hidden ids
        are allocated above its largest node id. Nothing is registered when it raises.

        Raises:
            ValueError: the genome has other sizes than the registry, or one of its
                innovation numbers conflicts with the registry (the pair already has
                another number, or the number already belongs to another pair).
        """
        if genome.n_inputs != self.n_inputs or genome.n_outputs != self.n_outputs:
            raise ValueError(
                f"genome has {genome.n_inputs} inputs and {genome.n_outputs} outputs; the "
                f"registry is for {self.n_inputs} inputs and {self.n_outputs} outputs"
            )
        new: dict[tuple[int, int], int] = {}
        for innov, e in genome.edges.items():
            key = (e.source, e.target)
            known = self._edges.get(key)
            if known is not None and known != innov:
                raise ValueError(
                    f"edge {e.source}->{e.target} has innovation {innov} in the genome but "
                    f"{known} in the registry"
                )
            owner = self._pairs.get(innov)
            if owner is not None and owner != key:
                raise ValueError(
                    f"innovation {innov} is edge {e.source}->{e.target} in the genome but "
                    f"{owner[0]}->{owner[1]} in the registry"
                )
            if known is None:
                new[key] = innov
        for key, innov in new.items():
            self._edges[key] = innov
            self._pairs[innov] = key
            self._next_innovation = max(self._next_innovation, innov + 1)
        if genome.nodes:
            self._next_node = max(self._next_node, max(genome.nodes) + 1)

    # ------------------------------------------------------------------ checkpoint
    def to_state(self) -> dict[str, Any]:
        """The registry as plain JSON-ready data (ints and lists), for checkpoints."""
        return {
            "format": STATE_FORMAT,
            "n_inputs": self.n_inputs,
            "n_outputs": self.n_outputs,
            "next_innovation": self._next_innovation,
            "next_node": self._next_node,
            "edges": [[s, t, i] for i, (s, t) in sorted(self._pairs.items())],
            "splits": [[s, t, list(ids)] for (s, t), ids in sorted(self._splits.items())],
        }

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> InnovationRegistry:
        """The registry saved by :meth:`to_state`, exactly as it was.

        Raises:
            ValueError: the state has another format version, a missing or mistyped field,
                or inconsistent contents.
        """
        if not isinstance(state, Mapping):
            raise ValueError(f"registry state must be a mapping, got {type(state).__name__}")
        fmt = state.get("format")
        if fmt != STATE_FORMAT:
            raise ValueError(f"unsupported registry state {fmt!r}; expected {STATE_FORMAT!r}")
        try:
            reg = cls(_int(state["n_inputs"]), _int(state["n_outputs"]))
            for entry in state["edges"]:
                s, t, i = _triple(entry, "edges")
                key, innov = (_int(s), _int(t)), _int(i)
                if key in reg._edges or innov in reg._pairs:
                    raise ValueError(f"registry state repeats edge {s}->{t} or innovation {i}")
                reg._edges[key] = innov
                reg._pairs[innov] = key
            for entry in state["splits"]:
                s, t, ids = _triple(entry, "splits")
                key = (_int(s), _int(t))
                if key in reg._splits:
                    raise ValueError(f"registry state repeats split {s}->{t}")
                reg._splits[key] = [_int(n) for n in ids]
            reg._next_innovation = _int(state["next_innovation"])
            reg._next_node = _int(state["next_node"])
        except KeyError as err:
            raise ValueError(f"registry state is missing the field {err.args[0]!r}") from None
        except TypeError as err:
            raise ValueError(f"registry state has a malformed field: {err}") from None
        if reg._pairs and reg._next_innovation <= max(reg._pairs):
            raise ValueError("registry state: next_innovation is not above every innovation")
        split_ids = [n for ids in reg._splits.values() for n in ids]
        if len(set(split_ids)) != len(split_ids):
            raise ValueError("registry state: a node id belongs to two splits")
        if split_ids and min(split_ids) < reg.n_inputs + 1 + reg.n_outputs:
            raise ValueError("registry state: a split node id is below the first hidden id")
        if split_ids and reg._next_node <= max(split_ids):
            raise ValueError("registry state: next_node is not above every split node id")
        if reg._next_node < reg.n_inputs + 1 + reg.n_outputs:
            raise ValueError("registry state: next_node is below the first hidden id")
        return reg

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, InnovationRegistry):
            return NotImplemented
        return self.to_state() == other.to_state()

    def __repr__(self) -> str:
        return (
            f"InnovationRegistry(n_inputs={self.n_inputs}, n_outputs={self.n_outputs}, "
            f"edges={len(self._edges)}, next_innovation={self._next_innovation}, "
            f"next_node={self._next_node})"
        )


def _int(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"expected an integer, got {value!r}")
    return value


def _triple(entry: Any, field: str) -> tuple[Any, Any, Any]:
    if isinstance(entry, (str, bytes)) or not isinstance(entry, (list, tuple)) or len(entry) != 3:
        raise TypeError(f"each {field!r} entry must be a list of 3 items, got {entry!r}")
    return entry[0], entry[1], entry[2]
