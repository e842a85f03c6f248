"""A whole population compiled into one program: :class:`PopulationNet`.

Fitness evaluation steps many genomes on many environments at once. ``PopulationNet``
merges every genome's network (paper section II.A: a DAG of nodes with the activations of
Eq. 1 and the memory of Eq. 2) into one block-diagonal program over ``B = n_genomes *
envs_per_genome`` rows. Rows are genome-major: row ``b`` is environment
``b % envs_per_genome`` of genome ``b // envs_per_genome``, so genome ``g`` owns rows
``g * E .. g * E + E - 1``. One call is one time step of every row, each row an episode
with its own memory history; the numbers are those of :mod:`torchagent.reference` and of
each genome's :class:`~torchagent.nn.GenomeModule`.

Two backends compute the same thing:

- ``"torch"``: the merged graph evaluated depth by depth. Every node of a depth, across the
  population, is formed in one step: the weighted sums (one sparse CSR matrix product on
  the CPU; gather / multiply / ``index_add`` on CUDA and whenever autograd is recording,
  because the sparse product saves its dense input for backward and the node values are
  written in place), then the memory of Eq. 2 and the activations of Eq. 1 as a few
  elementwise ops. It runs on CPU or
  CUDA and is differentiable with respect to :attr:`PopulationNet.weight` (or any weight
  tensor passed to :meth:`PopulationNet.forward`), through time as well: the memory history
  keeps its graph until :meth:`PopulationNet.reset_state` or
  :meth:`PopulationNet.detach_state`.
- ``"numba"``: compiled CPU loops, parallel over genomes, that walk each genome's incoming
  edges in topological order for all of its environments at once (see
  :mod:`torchagent.nn._population_kernels`). The fast path for CPU rollouts, without
  autograd. numba is optional: it is imported when a numba net is first built, and a kernel
  compiles on its first call (a few seconds, once per process, dtype and kernel;
  :func:`warm_up_numba` does it ahead of time and reports the time).

``backend="auto"`` picks numba on CPU when numba is installed, else torch.

Building is vectorised numpy over the flat arrays of all genomes (one attribute sweep over
the nodes and edges, no per-edge Python objects afterwards), because a population is
recompiled every generation.
"""

from __future__ import annotations

import importlib.util
import itertools
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from operator import attrgetter
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor, nn

from torchagent import graph
from torchagent.genome import Activation, Genome
from torchagent.nn.activations import SIGMOID_SCALE

__all__ = ["Backend", "PopulationNet", "numba_available", "warm_up_numba"]

Backend = Literal["auto", "torch", "numba"]
"""Which evaluator runs a :class:`PopulationNet`."""

_BACKENDS: tuple[str, ...] = ("auto", "torch", "numba")

_SCALE = np.array([SIGMOID_SCALE[a] for a in Activation])

# The logistic nodes of a depth: all modified sigmoid, all sigmoid, or both (Eq. 1).
_ALL_MOD_SIGMOID = 0
_ALL_SIGMOID = 1
_LOGISTIC_MIX = 2

# Up to this many environments per genome the CPU torch program keeps its per-node
# coefficients as full (nodes, envs) arrays rather than broadcast columns.
_FULL_COLUMNS_MAX_ENVS = 64


def numba_available() -> bool:
    """Whether numba is installed (checked without importing it)."""
    return importlib.util.find_spec("numba") is not None


# --------------------------------------------------------------------------- program
@dataclass(frozen=True)
class _Program:
    """The population as flat arrays, the form both backends are built from.

    Computed nodes (every node but inputs and bias) are listed genome by genome, in a
    topological order within a genome (by depth, then slot); a node's *slot* is the rank of
    its id within its genome, so inputs, bias and outputs have slot = id. Edges are in CSR
    order: grouped by target node in that order, by innovation within a target. The
    weights of :class:`PopulationNet` follow this edge order.
    """

    n_genomes: int
    n_inputs: int
    n_outputs: int
    max_slots: int
    node_ptr: np.ndarray  # (n_genomes + 1,) each genome's range of computed nodes
    node_slot: np.ndarray  # (n_nodes,)
    node_act: np.ndarray  # (n_nodes,) Activation index
    node_mem: np.ndarray  # (n_nodes,) memory type M
    node_depth: np.ndarray  # (n_nodes,) >= 1; inputs and bias are depth 0
    node_genome: np.ndarray  # (n_nodes,)
    edge_ptr: np.ndarray  # (n_nodes + 1,) each computed node's range of incoming edges
    edge_src: np.ndarray  # (n_edges,) source slot
    edge_weight: np.ndarray  # (n_edges,) float64
    edge_genome: np.ndarray  # (n_edges,)
    edge_innovation: np.ndarray  # (n_edges,)


def _check_genomes(genomes: Sequence[Genome]) -> tuple[int, int]:
    if len(genomes) == 0:
        raise ValueError("a PopulationNet needs at least one genome")
    for i, g in enumerate(genomes):
        if not isinstance(g, Genome):
            raise TypeError(f"genome {i} is a {type(g).__name__}, not a Genome")
    n_in, n_out = genomes[0].n_inputs, genomes[0].n_outputs
    for i, g in enumerate(genomes):
        if g.n_inputs != n_in or g.n_outputs != n_out:
            raise ValueError(
                f"genome {i} has {g.n_inputs} inputs and {g.n_outputs} outputs but genome 0 "
                f"has {n_in} inputs and {n_out} outputs; one PopulationNet needs one "
                f"observation and action size"
            )
    if n_in < 1 or n_out < 1:
        raise ValueError(f"genomes need n_inputs >= 1 and n_outputs >= 1, got {n_in}, {n_out}")
    return n_in, n_out


def _build_program(genomes: Sequence[Genome]) -> _Program:
    """Flatten and check the genomes, order each one topologically, lay out the CSR.

    Raises:
        ValueError: mismatched sizes, a missing input/bias/output node, a node with an
            invalid activation or memory type, a dangling edge, an edge into an input or
            the bias, a non-finite weight, or a cycle (naming the genome).
    """
    n_in, n_out = _check_genomes(genomes)
    n_gen = len(genomes)
    n_fixed = n_in + 1 + n_out
    chain = itertools.chain.from_iterable

    # One sweep over the genes into flat arrays; everything after is numpy.
    node_count = np.fromiter(map(len, (g.nodes for g in genomes)), np.int64, n_gen)
    edge_count = np.fromiter(map(len, (g.edges for g in genomes)), np.int64, n_gen)
    n_all, n_edges = int(node_count.sum()), int(edge_count.sum())
    node_ids = np.fromiter(chain(g.nodes for g in genomes), np.int64, n_all)
    nodes = list(chain(g.nodes.values() for g in genomes))
    act = np.fromiter(
        (-1 if n.activation is None else n.activation for n in nodes), np.int64, n_all
    )
    mem = np.fromiter(map(attrgetter("memory"), nodes), np.int64, n_all)
    edges = list(chain(g.edges.values() for g in genomes))
    src = np.fromiter(map(attrgetter("source"), edges), np.int64, n_edges)
    tgt = np.fromiter(map(attrgetter("target"), edges), np.int64, n_edges)
    weight = np.fromiter(map(attrgetter("weight"), edges), np.float64, n_edges)
    innovation = np.fromiter(chain(g.edges for g in genomes), np.int64, n_edges)

    node_start = np.zeros(n_gen + 1, np.int64)
    np.cumsum(node_count, out=node_start[1:])
    node_genome = np.repeat(np.arange(n_gen, dtype=np.int64), node_count)
    if n_all and node_ids.min() < 0:
        g = int(node_genome[np.argmin(node_ids)])
        raise ValueError(f"genome {g} has a negative node id {int(node_ids.min())}")
    span = int(node_ids.max()) + 1 if n_all else 1
    key = node_genome * span + node_ids
    if np.any(key[1:] <= key[:-1]):
        # Genome.build keeps nodes sorted by id; anything else is sorted here.
        perm = np.argsort(key, kind="stable")
        key, node_ids, act, mem = key[perm], node_ids[perm], act[perm], mem[perm]
    slot = np.arange(n_all, dtype=np.int64) - node_start[node_genome]

    # Inputs, bias and outputs must be ids 0 .. n_fixed - 1, so slot = id for them.
    bad = (slot < n_fixed) & (node_ids != slot)
    short = np.flatnonzero(node_count < n_fixed)
    if bad.any() or short.size:
        g = int(short[0]) if short.size else int(node_genome[np.argmax(bad)])
        present = set(genomes[g].nodes)
        missing = next(i for i in range(n_fixed) if i not in present)
        raise ValueError(
            f"genome {g} is missing node {missing}: ids 0..{n_fixed - 1} must be its "
            f"{n_in} inputs, the bias and its {n_out} outputs"
        )
    computed = slot > n_in
    bad = computed & ((act < 0) | (act >= len(Activation)) | (mem < 0) | (mem > 2))
    if bad.any():
        p = int(np.argmax(bad))
        raise ValueError(
            f"genome {int(node_genome[p])}: node {int(node_ids[p])} has activation "
            f"{int(act[p])} and memory {int(mem[p])}; expected an Activation and 0, 1 or 2"
        )

    edge_genome = np.repeat(np.arange(n_gen, dtype=np.int64), edge_count)
    src_pos = _locate(key, span, edge_genome, src, "source")
    tgt_pos = _locate(key, span, edge_genome, tgt, "target")
    into_input = slot[tgt_pos] <= n_in
    if into_input.any():
        k = int(np.argmax(into_input))
        raise ValueError(
            f"genome {int(edge_genome[k])}: edge {int(src[k])}->{int(tgt[k])} ends on "
            f"input node {int(tgt[k])}"
        )
    if not np.all(np.isfinite(weight)):
        k = int(np.argmax(~np.isfinite(weight)))
        raise ValueError(
            f"genome {int(edge_genome[k])}: edge {int(src[k])}->{int(tgt[k])} has "
            f"non-finite weight {weight[k]}"
        )

    depth = _depths(genomes, computed, src_pos, tgt_pos, node_genome, int(node_count.max()))

    # Computed nodes genome by genome, by depth within a genome: a topological order.
    cpos = np.flatnonzero(computed)
    cpos = cpos[np.lexsort((slot[cpos], depth[cpos], node_genome[cpos]))]
    n_nodes = cpos.size
    j_of = np.full(n_all, -1, np.int64)
    j_of[cpos] = np.arange(n_nodes)
    node_ptr = np.zeros(n_gen + 1, np.int64)
    np.cumsum(node_count - (n_in + 1), out=node_ptr[1:])
    edge_j = j_of[tgt_pos]
    # Stable, so edges keep innovation order within a target (Genome keeps them sorted).
    eperm = np.argsort(edge_j, kind="stable")
    edge_ptr = np.zeros(n_nodes + 1, np.int64)
    np.cumsum(np.bincount(edge_j, minlength=n_nodes), out=edge_ptr[1:])
    return _Program(
        n_genomes=n_gen,
        n_inputs=n_in,
        n_outputs=n_out,
        max_slots=int(node_count.max()),
        node_ptr=node_ptr,
        node_slot=slot[cpos].astype(np.int32),
        node_act=act[cpos].astype(np.int32),
        node_mem=mem[cpos].astype(np.int32),
        node_depth=depth[cpos],
        node_genome=node_genome[cpos],
        edge_ptr=edge_ptr,
        edge_src=slot[src_pos[eperm]].astype(np.int32),
        edge_weight=weight[eperm],
        edge_genome=edge_genome[eperm],
        edge_innovation=innovation[eperm],
    )


def _locate(
    key: np.ndarray, span: int, genome: np.ndarray, ids: np.ndarray, end: str
) -> np.ndarray:
    """Positions in the flat node arrays of the nodes ``ids`` of genomes ``genome``."""
    ekey = genome * span + np.clip(ids, 0, span - 1)
    pos = np.minimum(np.searchsorted(key, ekey), key.size - 1)
    bad = (ids < 0) | (ids >= span) | (key[pos] != ekey)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(
            f"genome {int(genome[k])}: dangling edge, its {end} node {int(ids[k])} does not exist"
        )
    return pos


def _depths(
    genomes: Sequence[Genome],
    computed: np.ndarray,
    src_pos: np.ndarray,
    tgt_pos: np.ndarray,
    node_genome: np.ndarray,
    max_nodes: int,
) -> np.ndarray:
    """Longest-path depth of every node, all genomes at once: 0 for inputs and bias, else
    ``max(1, 1 + deepest source)``. Nodes without incoming edges get depth 1 (they compute
    phi(0)), so every computed node lives in some depth of the torch program.

    Jacobi relaxation over all edges: each sweep is one gather and one segmented max, and
    it settles after (longest path + 1) sweeps; one that has not settled after
    ``max_nodes`` sweeps has a cycle.
    """
    depth = computed.astype(np.int64)
    if tgt_pos.size == 0:
        return depth
    order = np.argsort(tgt_pos, kind="stable")
    ts, ss = tgt_pos[order], src_pos[order]
    starts = np.flatnonzero(np.concatenate(([True], ts[1:] != ts[:-1])))
    targets = ts[starts]
    for _ in range(max_nodes + 1):
        deepest = np.maximum.reduceat(depth[ss] + 1, starts)
        moved = deepest != depth[targets]
        if not moved.any():
            return depth
        depth[targets] = deepest
    g = int(node_genome[targets[np.argmax(moved)]])
    cycle = graph.find_cycle(genomes[g].nodes, genomes[g].edge_pairs())
    path = " -> ".join(str(i) for i in cycle) if cycle else "?"
    raise ValueError(f"genome {g} has a cycle: {path}")


# ----------------------------------------------------------------------- torch levels
@dataclass(frozen=True)
class _Level:
    """One depth of the torch program: its ranges of the level-ordered nodes and edges.

    Within a depth the logistic nodes (modified sigmoid and sigmoid) come first, ``n_logistic``
    of them, then the ramps, so each activation is one op on one slice.
    """

    n0: int
    n1: int
    e0: int
    e1: int
    n_logistic: int
    logistic: int
    memory: bool


_LevelViews = tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]


def _logistic_kind(act: np.ndarray) -> int:
    if (act == int(Activation.MOD_SIGMOID)).all():
        return _ALL_MOD_SIGMOID
    if (act == int(Activation.SIGMOID)).all():
        return _ALL_SIGMOID
    return _LOGISTIC_MIX


def _torch_levels(p: _Program) -> tuple[list[_Level], dict[str, np.ndarray]]:
    """The depth-by-depth layout.

    Computed nodes are sorted by (depth, ramp or not, genome, slot), edges grouped by their
    target's position in that order, so that each depth is a contiguous range of both and
    its edges are the CSR form of its (nodes x node values) matrix. The memory history is
    kept for the memory nodes only (``mem_pos``: their positions in that order), M = 2
    nodes first, so that Eq. 2's history term is two slices.
    """
    is_ramp = p.node_act == int(Activation.RAMP)
    lv = np.lexsort((p.node_slot, p.node_genome, is_ramp, p.node_depth))
    inv = np.empty_like(lv)
    inv[lv] = np.arange(lv.size)
    depth = p.node_depth[lv]
    n_depths = int(depth[-1])
    node_bounds = np.searchsorted(depth, np.arange(1, n_depths + 2))
    edge_target = np.repeat(np.arange(lv.size), np.diff(p.edge_ptr))
    edge_lpos = inv[edge_target]
    eorder = np.argsort(edge_lpos, kind="stable")
    edge_depth = p.node_depth[edge_target[eorder]]
    edge_bounds = np.searchsorted(edge_depth, np.arange(1, n_depths + 2))
    tpos = edge_lpos[eorder] - node_bounds[edge_depth - 1]
    act, mem, ramp = p.node_act[lv], p.node_mem[lv], is_ramp[lv]
    levels: list[_Level] = []
    crows: list[np.ndarray] = []
    for d in range(n_depths):
        n0, n1 = int(node_bounds[d]), int(node_bounds[d + 1])
        e0, e1 = int(edge_bounds[d]), int(edge_bounds[d + 1])
        crow = np.zeros(n1 - n0 + 1, np.int64)
        np.cumsum(np.bincount(tpos[e0:e1], minlength=n1 - n0), out=crow[1:])
        crows.append(crow)
        n_logistic = int(np.count_nonzero(~ramp[n0:n1]))
        kind = _logistic_kind(act[n0 : n0 + n_logistic])
        levels.append(_Level(n0, n1, e0, e1, n_logistic, kind, bool(mem[n0:n1].any())))
    mem_pos = np.concatenate([np.flatnonzero(mem == 2), np.flatnonzero(mem == 1)])
    arrays = {
        "lvl_widx": eorder,
        "lvl_src": (p.edge_genome * p.max_slots + p.edge_src)[eorder],
        "lvl_tpos": tpos,
        "lvl_crow": np.concatenate(crows),
        "lvl_nodes": (p.node_genome * p.max_slots + p.node_slot)[lv],
        "lvl_scale": _SCALE[act][:, None],
        "mem_pos": mem_pos,
        "mem_genome": p.node_genome[lv][mem_pos],
    }
    return levels, arrays


def _silence_csr_beta_warning() -> None:
    # torch warns once per process that sparse CSR support is in beta; trigger that one
    # warning here, swallowed, so that it never surfaces from a forward call.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        zero = torch.zeros(1, dtype=torch.long)
        torch.sparse_csr_tensor(torch.zeros(2, dtype=torch.long), zero, torch.zeros(1), (1, 1))


# ------------------------------------------------------------------------- the module
class PopulationNet(nn.Module):
    """Every genome of a population on every one of its environments, one step per call.

    Layout: with ``E = envs_per_genome``, row ``b`` of the inputs and outputs is
    environment ``b % E`` of genome ``b // E`` (rows ``g * E .. g * E + E - 1`` belong to
    ``genomes[g]``). Each row is an independent episode with its own memory history
    (Eq. 2): :meth:`reset_state` starts a new episode on every row or on a mask of rows
    (environments whose episode ended), and the next call is its first step.

    Input and output types: :meth:`forward` answers in the kind it was given. A numpy array
    (or anything ``np.asarray`` takes) gives a numpy array, a tensor gives a tensor (on the
    net's device for the torch backend, on the CPU for numba; a fresh array each call, never
    overwritten by a later one). Outputs are in the net's dtype. Only the torch backend
    records autograd; the numba backend is inference only.

    Attributes:
        weight: every edge weight of every genome, one ``nn.Parameter`` in the net's dtype,
            genome by genome (genome ``g``'s weights are
            ``weight[edge_offsets[g]:edge_offsets[g + 1]]``), identified by
            :attr:`edge_genome` and :attr:`edge_innovation`. Both backends read it at every
            call, so in-place changes (an optimiser step) take effect on both.
        edge_genome: ``(n_edges,)`` numpy int64, the genome index of each weight.
        edge_innovation: ``(n_edges,)`` numpy int64, the innovation number of each weight.
        edge_offsets: ``(n_genomes + 1,)`` numpy int64, each genome's range of weights.
        backend: the backend in use, ``"torch"`` or ``"numba"``.
        threads: the numba thread setting it was built with (see Args).
        n_genomes, envs_per_genome, batch_size, n_inputs, n_outputs: the sizes, with
            ``batch_size = n_genomes * envs_per_genome``.

    Args:
        genomes: the genomes; all with the same ``n_inputs`` and ``n_outputs``; of any
            sizes otherwise. They are checked for what evaluation needs (node ids,
            properties, dangling edges, edges into inputs, finite weights, cycles); run
            :meth:`Genome.validate` for the rest.
        envs_per_genome: environments (rows) per genome, ``E >= 1``.
        backend: ``"torch"``, ``"numba"`` or ``"auto"`` (numba on CPU when installed).
        dtype: ``torch.float32`` or ``torch.float64``, for weights and computation.
        device: where the torch backend runs (CPU by default); numba needs the CPU.
        threads: numba only. None runs the parallel kernel on numba's thread count
            (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``); 1 a serial kernel that never
            starts numba's threading layer (the choice inside process-pool workers or
            several Python threads); ``n > 1`` the parallel kernel on ``n`` threads.

    Raises:
        TypeError: an element of ``genomes`` is not a Genome.
        ValueError: an empty list, an invalid genome (naming it and what is wrong),
            genomes of different sizes, a bad ``envs_per_genome``, ``backend``, ``dtype``
            or ``threads``, or numba asked off the CPU.
        ImportError: ``backend="numba"`` without numba installed.
    """

    weight: nn.Parameter
    fresh: Tensor
    u1: Tensor
    u2: Tensor
    lvl_widx: Tensor
    lvl_src: Tensor
    lvl_tpos: Tensor
    lvl_crow: Tensor
    lvl_col: Tensor
    lvl_nodes: Tensor
    lvl_scale: Tensor
    mem_pos: Tensor
    mem_genome: Tensor

    def __init__(
        self,
        genomes: Sequence[Genome],
        envs_per_genome: int = 1,
        *,
        backend: Backend = "auto",
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
        threads: int | None = None,
    ) -> None:
        super().__init__()
        if isinstance(envs_per_genome, bool) or not isinstance(envs_per_genome, int):
            raise ValueError(f"envs_per_genome must be an int >= 1, got {envs_per_genome!r}")
        if envs_per_genome < 1:
            raise ValueError(f"envs_per_genome must be >= 1, got {envs_per_genome}")
        if backend not in _BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(_BACKENDS)}; got {backend!r}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if threads is not None and (
            isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
        ):
            raise ValueError(f"threads must be None or an int >= 1, got {threads!r}")
        dev = torch.device("cpu") if device is None else torch.device(device)
        if backend == "auto":
            backend = "numba" if dev.type == "cpu" and numba_available() else "torch"
        if backend == "numba":
            if dev.type != "cpu":
                raise ValueError(f"the numba backend runs on the CPU, not on {dev}")
            if not numba_available():
                raise ImportError(
                    "backend='numba' needs numba (pip install numba); "
                    "backend='torch' works without it"
                )
        self.backend: str = backend
        program = _build_program(genomes)
        self._program = program
        self.n_genomes = program.n_genomes
        self.envs_per_genome = envs_per_genome
        self.batch_size = program.n_genomes * envs_per_genome
        self.n_inputs = program.n_inputs
        self.n_outputs = program.n_outputs
        self.edge_genome = program.edge_genome
        self.edge_innovation = program.edge_innovation
        self.edge_offsets = program.edge_ptr[program.node_ptr]
        self.threads = threads
        self.weight = nn.Parameter(torch.as_tensor(program.edge_weight, dtype=dtype).to(dev))
        if backend == "torch":
            self._init_torch(dtype, dev)
        else:
            self._init_numba(dtype, threads)

    # ------------------------------------------------------------------------ setup
    def _init_torch(self, dtype: torch.dtype, dev: torch.device) -> None:
        levels, arrays = _torch_levels(self._program)
        self._levels = levels
        envs = self.envs_per_genome
        if dev.type == "cpu" and envs <= _FULL_COLUMNS_MAX_ENVS:
            # Broadcasting a (nodes, 1) column over the environments runs several times
            # slower than a same-shape operand in torch's CPU kernels; CUDA does not care.
            arrays["lvl_scale"] = np.repeat(arrays["lvl_scale"], envs, axis=1)
        for name, arr in arrays.items():
            self.register_buffer(name, _to_tensor(arr, dtype, dev), persistent=False)
        self._scale = arrays["lvl_scale"]
        # MKL's sparse product takes 32-bit indices; int64 ones are converted every call.
        self.lvl_crow = self.lvl_crow.int()
        self.register_buffer("lvl_col", self.lvl_src.int(), persistent=False)
        self._n_m2 = int(np.count_nonzero(self._program.node_mem == 2))
        self._n_mem = int(arrays["mem_pos"].size)
        self.register_buffer(
            "fresh",
            torch.ones(self.n_genomes, envs, dtype=torch.bool, device=dev),
            persistent=False,
        )
        zeros = torch.zeros(self._n_mem, envs, dtype=dtype, device=dev)
        self.register_buffer("u1", zeros, persistent=False)
        self.register_buffer("u2", zeros, persistent=False)
        self._any_fresh = True
        _silence_csr_beta_warning()
        self._views: list[_LevelViews] | None = None

    def _init_numba(self, dtype: torch.dtype, threads: int | None) -> None:
        from torchagent.nn import _population_kernels as kernels

        if threads is not None and threads > kernels.max_threads():
            raise ValueError(
                f"threads={threads} exceeds numba's maximum of {kernels.max_threads()} "
                f"(NUMBA_NUM_THREADS)"
            )
        self._all = np.arange(self.n_genomes, dtype=np.int64)  # the kernel's "every genome"
        # A numpy view of ``weight`` (key: storage, dtype, size); in-place updates show.
        self._np_weight: tuple[tuple[int, torch.dtype, int], np.ndarray] | None = None
        self._lanes = (
            1
            if self.envs_per_genome == 1
            else -(-self.envs_per_genome // kernels.LANES) * kernels.LANES
        )
        self._alloc_numba_state(np.dtype(_numpy_dtype(dtype)))

    def _alloc_numba_state(self, dtype: np.dtype) -> None:
        p, lanes = self._program, self._lanes
        tail = () if lanes == 1 else (lanes,)
        self._np_vals = np.zeros((p.n_genomes, p.max_slots, *tail), dtype)
        self._np_u1 = np.zeros((p.node_slot.size, *tail), dtype)
        self._np_u2 = np.zeros((p.node_slot.size, *tail), dtype)
        self._np_fresh = np.ones((p.n_genomes, *tail), np.uint8)

    def _apply(self, fn: Callable[[Tensor], Tensor], recurse: bool = True) -> PopulationNet:
        # .to() / .double() replace the buffers: the per-depth views must be remade, and
        # the scales re-derived, since 4.9 converted from float32 is not 4.9 in float64.
        super()._apply(fn, recurse)
        if self.backend == "torch":
            old = self.lvl_scale
            self.lvl_scale = torch.as_tensor(self._scale, dtype=old.dtype).to(old.device)
            self._views = None
        return self

    def _level_views(self) -> list[_LevelViews]:
        """Per depth: its edge sources, local targets, CSR row pointers and columns, node
        value rows and logistic scales, sliced once and kept until the buffers move."""
        if self._views is None:
            views: list[_LevelViews] = []
            crow0 = 0
            for lv in self._levels:
                n0, n1, e0, e1 = lv.n0, lv.n1, lv.e0, lv.e1
                views.append(
                    (
                        self.lvl_src[e0:e1],
                        self.lvl_tpos[e0:e1],
                        self.lvl_crow[crow0 : crow0 + n1 - n0 + 1],
                        self.lvl_col[e0:e1],
                        self.lvl_nodes[n0:n1],
                        self.lvl_scale[n0 : n0 + lv.n_logistic],
                    )
                )
                crow0 += n1 - n0 + 1
            self._views = views
            return views
        return self._views

    # ----------------------------------------------------------------------- state
    def reset_state(self, mask: Any = None) -> None:
        """Start new episodes: the next call is the first step (U(t-1) = U(t-2) = U(t),
        Eq. 2) of every row, or of the rows where ``mask`` is True; the others go on.

        Args:
            mask: None for all rows, or a boolean numpy array, tensor or sequence of shape
                ``(batch_size,)``, genome-major like the rows.

        Raises:
            ValueError: ``mask`` has the wrong shape or is not boolean (nothing is reset).
        """
        if mask is None:
            if self.backend == "torch":
                self.fresh.fill_(True)
                # Fresh zeros drop the autograd graph the old history carried.
                self.u1 = torch.zeros_like(self.u1, requires_grad=False)
                self.u2 = torch.zeros_like(self.u2, requires_grad=False)
                self._any_fresh = True
            else:
                self._np_fresh[:] = 1
            return
        if not isinstance(mask, Tensor):
            mask = np.asarray(mask)
        shape = tuple(mask.shape)
        if shape != (self.batch_size,):
            raise ValueError(
                f"reset mask has shape {shape} but this population net has "
                f"({self.batch_size},) rows (n_genomes * envs_per_genome = "
                f"{self.n_genomes} * {self.envs_per_genome})"
            )
        if mask.dtype not in (torch.bool, np.bool_):
            raise ValueError(f"reset mask must be boolean, got {mask.dtype}")
        if self.backend == "torch":
            m = torch.as_tensor(mask, device=self.fresh.device)
            m = m.view(self.n_genomes, self.envs_per_genome)
            self.fresh |= m
            self._any_fresh = True
            if self._n_mem:
                # A cleared history is what lets the first step skip it arithmetically.
                rows = m.index_select(0, self.mem_genome)
                self.u1 = self.u1.masked_fill(rows, 0.0)
                self.u2 = self.u2.masked_fill(rows, 0.0)
            return
        m_np = mask.detach().cpu().numpy() if isinstance(mask, Tensor) else mask
        if self._lanes == 1:
            self._np_fresh[m_np] = 1
        else:
            used = self._np_fresh[:, : self.envs_per_genome]
            used[m_np.reshape(self.n_genomes, self.envs_per_genome)] = 1

    def detach_state(self) -> None:
        """Cut the autograd graph through the memory history (truncated BPTT); the values
        are kept, so the episodes go on unchanged. A no-op for numba."""
        if self.backend == "torch":
            self.u1 = self.u1.detach()
            self.u2 = self.u2.detach()

    # --------------------------------------------------------------------- forward
    def forward(self, obs: Any, weight: Tensor | None = None, *, genomes: Any = None) -> Any:
        """One time step of every row, or of the rows of some genomes only.

        Args:
            obs: observations ``(batch_size, n_inputs)``, genome-major rows; a numpy array
                (or array-like) or a tensor. With ``genomes``, ``(len(genomes) *
                envs_per_genome, n_inputs)``: the rows of those genomes, in their order.
            weight: weights to use instead of :attr:`weight` for this call, shaped and
                ordered like it (for instance a differentiable function of other
                tensors); the numba backend reads its values only.
            genomes: None for all genomes, or the strictly increasing indices of the genomes
                to step (a 1-D integer array or sequence). The other genomes are not
                stepped: their memory history and first-step flags stay as they are, so
                they go on later as if no time had passed. The numba backend computes the
                given genomes only (a rollout whose other episodes have ended pays for the
                live ones alone); the torch backend computes every genome and keeps the
                state of the others (the same results, no saving).

        Returns:
            Output node values ``(rows, n_outputs)`` in [0, 1] for the rows of ``obs``, in
            the net's dtype: a numpy array for numpy input (computed without autograd), a
            tensor for tensor input (recording autograd for the torch backend unless under
            ``torch.no_grad()``, which is also the faster path on CPU).

        Raises:
            ValueError: ``obs`` has the wrong shape (both shapes are named), ``genomes`` is
                not strictly increasing valid indices, ``weight`` has the wrong shape,
                dtype or device, or the numba backend was given tensors off the CPU.
        """
        as_numpy = not isinstance(obs, Tensor)
        if as_numpy:
            obs = np.asarray(obs)
        active = None if genomes is None else self._check_genomes(genomes)
        n = self.n_genomes if active is None else active.size
        expected = (n * self.envs_per_genome, self.n_inputs)
        if tuple(obs.shape) != expected:
            what = "n_genomes" if active is None else "len(genomes)"
            raise ValueError(
                f"obs has shape {tuple(obs.shape)} but this population net expects "
                f"{expected} = ({what} * envs_per_genome, n_inputs)"
            )
        if active is not None and active.size == self.n_genomes:
            active = None  # every genome: the plain call
        w = self.weight if weight is None else self._check_weight(weight)
        if self.backend == "numba":
            return self._forward_numba(obs, w, as_numpy, active)
        if not as_numpy:
            return self._forward_subset(obs.to(device=w.device, dtype=w.dtype), w, active)
        # Numbers in, numbers out: no graph is recorded (nor carried by the history).
        with torch.no_grad():
            x = torch.from_numpy(np.ascontiguousarray(obs)).to(device=w.device, dtype=w.dtype)
            return self._forward_subset(x, w, active).cpu().numpy()

    def _check_genomes(self, genomes: Any) -> np.ndarray:
        g = genomes.detach().cpu().numpy() if isinstance(genomes, Tensor) else genomes
        g = np.asarray(g)
        if g.ndim != 1 or (g.size and g.dtype.kind not in "iu"):
            raise ValueError(
                f"genomes must be a 1-D array of genome indices, got shape {g.shape} of {g.dtype}"
            )
        g = g.astype(np.int64, copy=False)
        if g.size and (g[0] < 0 or g[-1] >= self.n_genomes or not (g[1:] > g[:-1]).all()):
            raise ValueError(
                f"genomes must be strictly increasing indices in 0..{self.n_genomes - 1}, "
                f"got {g[:10].tolist()}{' ...' if g.size > 10 else ''}"
            )
        return g

    def _forward_subset(self, x: Tensor, w: Tensor, active: np.ndarray | None) -> Tensor:
        """The torch backend on the rows of the ``active`` genomes: every genome is
        computed (the inactive ones on zero inputs) and the inactive ones' state restored."""
        if active is None:
            return self._forward_torch(x, w)
        e = self.envs_per_genome
        on = torch.zeros(self.n_genomes, dtype=torch.bool, device=x.device)
        on[torch.as_tensor(active, device=x.device)] = True
        rows = on.repeat_interleave(e)
        full = x.new_zeros((self.batch_size, self.n_inputs))
        full[rows] = x
        fresh, u1, u2 = self.fresh.clone(), self.u1, self.u2
        out = self._forward_torch(full, w)
        self.fresh = torch.where(on[:, None], self.fresh, fresh)
        self._any_fresh = bool(self.fresh.any())
        if self._n_mem:
            stepped = on.index_select(0, self.mem_genome)[:, None]
            self.u1 = torch.where(stepped, self.u1, u1)
            self.u2 = torch.where(stepped, self.u2, u2)
        return out[rows]

    def _check_weight(self, weight: Any) -> Tensor:
        if not isinstance(weight, Tensor):
            raise ValueError(f"weight must be a tensor, got {type(weight).__name__}")
        ref = self.weight
        if weight.shape != ref.shape or weight.dtype != ref.dtype or weight.device != ref.device:
            raise ValueError(
                f"weight has shape {tuple(weight.shape)}, {weight.dtype} on {weight.device}; "
                f"this population net needs {tuple(ref.shape)}, {ref.dtype} on {ref.device}"
            )
        return weight

    def _forward_numba(self, obs: Any, w: Tensor, as_numpy: bool, active: Any) -> Any:
        from torchagent.nn import _population_kernels as kernels

        if w.device.type != "cpu":
            raise ValueError(f"the numba backend runs on the CPU; the weights are on {w.device}")
        if not as_numpy:
            if obs.device.type != "cpu":
                raise ValueError(f"the numba backend runs on the CPU; obs is on {obs.device}")
            obs = obs.detach().numpy()
        if w is self.weight and w.is_contiguous():  # the usual case: one kept numpy view
            key = (w.data_ptr(), w.dtype, w.numel())
            if self._np_weight is None or self._np_weight[0] != key:
                self._np_weight = (key, w.detach().numpy())
            weight = self._np_weight[1]
        else:  # a copy, made at every call (a kept one would miss in-place updates)
            weight = np.ascontiguousarray(w.detach().numpy())
        dt = weight.dtype
        if self._np_vals.dtype != dt:
            # The weights changed dtype (``.double()``): the history restarts in the new one.
            self._alloc_numba_state(dt)
        x = np.ascontiguousarray(obs, dtype=dt)
        out = np.empty((x.shape[0], self.n_outputs), dt)
        genomes = self._all if active is None else active
        p = self._program
        t = dt.type
        structure = (p.node_ptr, p.node_slot, p.node_act, p.node_mem, p.edge_ptr, p.edge_src)
        state = (self._np_vals, self._np_u1, self._np_u2, self._np_fresh)
        consts = (t(0.0), t(1.0), t(2.0), t(SIGMOID_SCALE[Activation.MOD_SIGMOID]))
        lanes = self._lanes > 1
        kernel = kernels.kernel(lanes=lanes, parallel=self.threads != 1)
        extra = (self.envs_per_genome,) if lanes else ()
        with kernels.thread_count(self.threads):
            kernel(x, out, *state, *structure, weight, genomes, *extra, *consts)
        if active is None:
            self._np_fresh[:] = 0
        else:
            self._np_fresh[active] = 0
        return out if as_numpy else torch.from_numpy(out)

    def _forward_torch(self, x: Tensor, w: Tensor) -> Tensor:
        n_gen, envs, n_in = self.n_genomes, self.envs_per_genome, self.n_inputs
        slots = self._program.max_slots
        record = torch.is_grad_enabled() and (
            w.requires_grad or x.requires_grad or self.u1.requires_grad
        )
        # On the CPU the sparse product forms a depth's sums in one op, several times
        # faster than gather / multiply / index_add. Not under autograd: it saves its
        # dense input for backward, which the in-place writes below would invalidate
        # (index_select saves only its indices). CUDA keeps the gather path, whose four
        # kernels need no per-call cuSPARSE descriptor and workspace (not timed there).
        sparse = x.device.type == "cpu" and not record
        views = self._level_views()
        # Weights in depth order: one gather per call, then one slice per depth.
        wl = w.index_select(0, self.lvl_widx)
        # Node values laid out (genome, slot, env): every edge gathers the E values of its
        # source as one row. Slots past a genome's nodes are never read.
        vals = x.new_empty((n_gen, slots, envs))
        vals[:, :n_in, :] = x.view(n_gen, envs, n_in).transpose(1, 2)
        vals[:, n_in, :] = 1.0
        flat = vals.view(n_gen * slots, envs)
        n_rows = n_gen * slots
        n_nodes = self.lvl_nodes.numel()

        # Eq. 2 as V = U * keep + h: h = -U(t-1) for M = 1, U(t-2) - 2 U(t-1) for M = 2,
        # 0 for M = 0; keep = 1 except at a memory node's first step, where V = 0 (the
        # missing history equals U(t)) and h = 0 (reset_state cleared the history).
        history = keep = first = None
        if self._n_mem:
            k2 = self._n_m2
            u1, u2 = self.u1, self.u2
            h = torch.cat([torch.sub(u2[:k2], u1[:k2], alpha=2), u1[k2:].neg()])
            history = x.new_zeros((n_nodes, envs)).index_copy_(0, self.mem_pos, h)
            if self._any_fresh:
                first = self.fresh.index_select(0, self.mem_genome)
                keep_mem = first.logical_not().to(x.dtype)
                keep = x.new_ones((n_nodes, envs)).index_copy_(0, self.mem_pos, keep_mem)

        sums: list[Tensor] = []
        for lv, (src, tpos, crow, col, nodes, scale) in zip(self._levels, views, strict=True):
            wd = wl[lv.e0 : lv.e1]
            if sparse:
                a = torch.sparse_csr_tensor(crow, col, wd, (lv.n1 - lv.n0, n_rows))
                u = a @ flat
            else:
                contrib = flat.index_select(0, src) * wd.unsqueeze(1)
                u = x.new_zeros((lv.n1 - lv.n0, envs)).index_add_(0, tpos, contrib)
            sums.append(u)
            v = u
            if lv.memory:
                assert history is not None
                h_l = history[lv.n0 : lv.n1]
                v = u + h_l if keep is None else torch.addcmul(h_l, u, keep[lv.n0 : lv.n1])
            r = lv.n_logistic
            if r == 0:
                o = torch.clamp(v, 0.0, 1.0)
            else:
                z = v if r == lv.n1 - lv.n0 else v[:r]
                if lv.logistic == _ALL_MOD_SIGMOID:
                    o = torch.sigmoid(z * SIGMOID_SCALE[Activation.MOD_SIGMOID])
                elif lv.logistic == _ALL_SIGMOID:
                    o = torch.sigmoid(z)
                else:
                    o = torch.sigmoid(z * scale)
                if r < lv.n1 - lv.n0:
                    o = torch.cat([o, torch.clamp(v[r:], 0.0, 1.0)])
            # In place: when autograd records, the gathers above saved only their indices.
            flat.index_copy_(0, nodes, o)

        if self._n_mem:
            u_now = torch.cat(sums).index_select(0, self.mem_pos)
            # U(t-2) <- U(t-1), U(t-1) <- U(t); at a first step the old U(t-1) is U(t).
            self.u2 = self.u1 if first is None else torch.where(first, u_now, self.u1)
            self.u1 = u_now
        if self._any_fresh:
            self.fresh.fill_(False)
            self._any_fresh = False
        outs = vals[:, n_in + 1 : n_in + 1 + self.n_outputs, :]
        return outs.transpose(1, 2).reshape(self.batch_size, self.n_outputs)

    def extra_repr(self) -> str:
        p = self._program
        return (
            f"n_genomes={p.n_genomes}, envs_per_genome={self.envs_per_genome}, "
            f"n_inputs={p.n_inputs}, n_outputs={p.n_outputs}, nodes={p.node_slot.size}, "
            f"edges={p.edge_src.size}, backend={self.backend!r}, dtype={self.weight.dtype}"
        )


def _numpy_dtype(dtype: torch.dtype) -> type[np.floating[Any]]:
    return np.float32 if dtype == torch.float32 else np.float64


def _to_tensor(arr: np.ndarray, dtype: torch.dtype, device: torch.device) -> Tensor:
    """Index arrays as long, masks as bool, coefficients in the net's dtype."""
    if arr.dtype == np.bool_:
        return torch.as_tensor(arr, dtype=torch.bool).to(device)
    if np.issubdtype(arr.dtype, np.integer):
        return torch.as_tensor(arr.astype(np.int64)).to(device)
    return torch.as_tensor(arr, dtype=dtype).to(device)


def warm_up_numba(
    dtype: torch.dtype = torch.float32, envs_per_genome: int = 1, threads: int | None = None
) -> float:
    """Compile now the numba kernel that a net of these settings runs (it compiles lazily on
    its first call otherwise), e.g. before timing or before forking workers.

    Args:
        dtype: ``torch.float32`` or ``torch.float64``.
        envs_per_genome: 1 for the one-environment kernel, more for the lane kernel.
        threads: 1 for the serial kernel, else the parallel one (see
            :class:`PopulationNet`).

    Returns:
        The seconds it took: the import and compile time on the first call for a kernel
        and dtype, about zero afterwards.

    Raises:
        ImportError: numba is not installed.
        ValueError: a bad argument, as :class:`PopulationNet` raises it.
    """
    from torchagent.genome import EdgeGene, NodeGene

    start = time.perf_counter()
    genome = Genome.build(
        1,
        1,
        [
            NodeGene(0, "input"),
            NodeGene(1, "bias"),
            NodeGene(2, "output", Activation.SIGMOID, 1),
        ],
        [EdgeGene(0, 2, 1.0, 0)],
    )
    net = PopulationNet([genome], envs_per_genome, backend="numba", dtype=dtype, threads=threads)
    net(np.zeros((envs_per_genome, 1)))
    return time.perf_counter() - start
