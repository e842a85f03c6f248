"""Speciation (paper section II.C): the distance of Eq. 5, uniqueness (Eq. 3), anchors,
niche assignment and niche sizing.

Every genome is summarised by a fixed-length *count vector* (:func:`count_vectors`), so the
distance of Eq. 5 is a weighted L1 distance between two integer vectors and everything here
is vectorised numpy. The expensive part, the nearest other genome of every genome, comes
out of the minimum spanning tree of the population (:func:`spanning_tree`) that the
diversity measure of Eq. 6 needs anyway, computed on the distinct count vectors only.

Count vector layout (``N_COUNTS = 15`` integers):

=========  ===============================================================
column     what is counted
=========  ===============================================================
0, 1, 2    non-input nodes (outputs and hidden) whose activation is
           mod_sigmoid, ramp, sigmoid (the ``Activation`` index)
3 + 3s + t edges from a source of type ``s`` to a target of activation ``t``,
           ``s`` in {0: input or bias, 1: mod_sigmoid, 2: ramp, 3: sigmoid},
           ``t`` in {0: mod_sigmoid, 1: ramp, 2: sigmoid}
=========  ===============================================================

Input and bias nodes carry no activation and their number is fixed by the task, so they
would add the same constant to every genome's node counts; they are left out of the node
part. Edges out of them are kept (as source type 0), since where the inputs feed is part
of the topology. The first three columns are the ``P_i`` of Eq. 5, the other twelve the
``E_{i->j}``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from torchagent.genome import Activation, Genome

N_COUNTS = 15
"""Length of a count vector: 3 node counts and 12 edge counts (see the module docstring)."""
N_NODE_COUNTS = 3
"""The first ``N_NODE_COUNTS`` columns are node counts (weighted by alpha_P in Eq. 5)."""
MAX_NICHES = 8
"""The paper's cap on the number of niches (section II.C)."""

# Node type code: 0 for input/bias, 1 + activation index otherwise.
_CODE: dict[Activation | None, int] = {None: 0, **{a: 1 + int(a) for a in Activation}}


# ----------------------------------------------------------------------- count vectors
def count_vectors(genomes: Sequence[Genome]) -> np.ndarray:
    """The count vector of every genome (layout in the module docstring).

    Args:
        genomes: the population.

    Returns:
        An ``(N, 15)`` int64 array; row ``i`` describes ``genomes[i]``.

    Raises:
        ValueError: a node other than the inputs and bias without an activation (or an
            input with one), an edge that names a node the genome does not have or ends on
            an input or bias node.
    """
    n = len(genomes)
    node_codes: list[int] = []
    edge_codes: list[int] = []
    node_len: list[int] = []
    edge_len: list[int] = []
    n_sources: list[int] = []
    for gi, g in enumerate(genomes):
        try:
            code = {nid: _CODE[node.activation] for nid, node in g.nodes.items()}
        except (KeyError, TypeError):
            bad = next(nd for nd in g.nodes.values() if nd.activation not in _CODE)
            raise ValueError(
                f"genome {gi}: node {bad.id} has activation {bad.activation!r}, not an Activation"
            ) from None
        n_sources.append(g.n_inputs + 1)
        codes = list(code.values())
        node_codes += codes
        node_len.append(len(codes))
        try:
            # 4 * source code + target code, a cell of a 4 x 4 table.
            pairs = [4 * code[e.source] + code[e.target] for e in g.edges.values()]
        except KeyError as err:
            raise ValueError(
                f"genome {gi}: an edge names node {err.args[0]}, which it lacks"
            ) from None
        edge_codes += pairs
        edge_len.append(len(pairs))
    # One bincount for the whole population instead of one per genome.
    gid_n = np.repeat(np.arange(n, dtype=np.int64), node_len)
    gid_e = np.repeat(np.arange(n, dtype=np.int64), edge_len)
    nodes = np.bincount(gid_n * 4 + np.asarray(node_codes, dtype=np.int64), minlength=4 * n)
    edges = np.bincount(gid_e * 16 + np.asarray(edge_codes, dtype=np.int64), minlength=16 * n)
    nodes = nodes.reshape(n, 4)
    edges = edges.reshape(n, 4, 4)
    # Only input and bias nodes lack an activation: anything else is a broken genome that
    # would be miscounted silently.
    wrong = nodes[:, 0] != np.asarray(n_sources, dtype=np.int64)
    if wrong.any():
        gi = int(np.flatnonzero(wrong)[0])
        raise ValueError(
            f"genome {gi}: {int(nodes[gi, 0])} nodes without an activation, expected "
            f"{n_sources[gi]} (its inputs and bias)"
        )
    if edges[:, :, 0].any():
        gi = int(np.flatnonzero(edges[:, :, 0].any(axis=1))[0])
        raise ValueError(f"genome {gi}: an edge ends on an input or bias node")
    return np.concatenate([nodes[:, 1:], edges[:, :, 1:].reshape(n, 12)], axis=1)


# ---------------------------------------------------------------------------- distance
def _check_alphas(alpha_p: float, alpha_e: float) -> None:
    for name, value in (("alpha_p", alpha_p), ("alpha_e", alpha_e)):
        is_number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
            value, (bool, np.bool_)
        )
        if not (is_number and math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def _as_integers(vectors: np.ndarray | Sequence[Sequence[int]], name: str) -> np.ndarray:
    try:
        arr = np.asarray(vectors)
    except ValueError:  # ragged rows
        raise ValueError(f"{name} must be an (N, {N_COUNTS}) array of counts") from None
    if arr.ndim != 2 or arr.shape[1] != N_COUNTS:
        raise ValueError(f"{name} must have shape (N, {N_COUNTS}), got {arr.shape}")
    if np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_:
        return arr.astype(np.int64, copy=False)
    if not np.issubdtype(arr.dtype, np.floating):
        raise ValueError(f"{name} must hold integer counts, got dtype {arr.dtype}")
    if arr.size and not (np.isfinite(arr).all() and (arr == np.round(arr)).all()):
        raise ValueError(f"{name} must hold integer counts")
    return arr.astype(np.int64)


def _as_counts(vectors: np.ndarray | Sequence[Sequence[int]], name: str = "vectors") -> np.ndarray:
    arr = _as_integers(vectors, name)
    if arr.size and arr.min() < 0:
        raise ValueError(f"{name} must hold counts >= 0, got {int(arr.min())}")
    return arr


def _one_vector(x: np.ndarray | Sequence[int], name: str) -> np.ndarray:
    arr = np.asarray(x)
    if arr.shape != (N_COUNTS,):
        raise ValueError(f"{name} must be one count vector of {N_COUNTS} integers, got {arr.shape}")
    return _as_counts(arr[None], name)[0]


def _combine(
    l1_nodes: np.ndarray, l1_edges: np.ndarray, alpha_p: float, alpha_e: float
) -> np.ndarray:
    """Eq. 5 from its two exact integer parts.

    Every distance in this module goes through here, so two pairs with the same integer
    parts get bit-identical distances whichever function computed them (uniqueness ties and
    the anchor order depend on that).
    """
    if alpha_p == alpha_e:
        return alpha_p * (l1_nodes + l1_edges).astype(np.float64)
    return alpha_p * l1_nodes.astype(np.float64) + alpha_e * l1_edges.astype(np.float64)


def distance(
    a: np.ndarray | Sequence[int],
    b: np.ndarray | Sequence[int],
    alpha_p: float = 0.5,
    alpha_e: float = 0.5,
) -> float:
    """The distance d_AB of Eq. 5 between two count vectors.

    ``d_AB = alpha_P * sum_i |P_iA - P_iB| + alpha_E * sum_ij |E_i->j,A - E_i->j,B|``.

    Args:
        a: count vector of genome A (15 integers).
        b: count vector of genome B.
        alpha_p: weight alpha_P of the node-count differences.
        alpha_e: weight alpha_E of the edge-count differences.

    Returns:
        The distance, >= 0.

    Raises:
        ValueError: a vector not of 15 non-negative integers, or a negative or non-finite
            weight.
    """
    _check_alphas(alpha_p, alpha_e)
    va, vb = _one_vector(a, "a"), _one_vector(b, "b")
    diff = np.abs(va - vb)
    lp = np.asarray(diff[:N_NODE_COUNTS].sum())
    le = np.asarray(diff[N_NODE_COUNTS:].sum())
    return float(_combine(lp, le, alpha_p, alpha_e))


def distance_weights(alpha_p: float = 0.5, alpha_e: float = 0.5) -> np.ndarray:
    """The weight of every count-vector column in Eq. 5: ``alpha_P`` for the node counts,
    ``alpha_E`` for the edge counts, so ``np.abs(a - b) @ distance_weights(...)`` is d_AB.

    Args:
        alpha_p: weight alpha_P of the node-count differences.
        alpha_e: weight alpha_E of the edge-count differences.

    Returns:
        A ``(15,)`` float64 array.

    Raises:
        ValueError: a negative or non-finite weight.
    """
    _check_alphas(alpha_p, alpha_e)
    w = np.full(N_COUNTS, float(alpha_e))
    w[:N_NODE_COUNTS] = alpha_p
    return w


def distance_matrix(
    vectors: np.ndarray | Sequence[Sequence[int]], alpha_p: float = 0.5, alpha_e: float = 0.5
) -> np.ndarray:
    """All pairwise distances of Eq. 5, as a dense ``(N, N)`` matrix.

    Meant for small populations and tests: it allocates ``N * N * 15`` integers. The
    per-generation code uses :func:`spanning_tree`, which never builds the matrix.

    Args:
        vectors: ``(N, 15)`` count vectors.
        alpha_p: weight alpha_P of the node counts.
        alpha_e: weight alpha_E of the edge counts.

    Returns:
        A symmetric float64 matrix with a zero diagonal.
    """
    _check_alphas(alpha_p, alpha_e)
    v = _as_counts(vectors)
    diff = np.abs(v[:, None, :] - v[None, :, :])
    return _combine(
        diff[:, :, :N_NODE_COUNTS].sum(axis=2),
        diff[:, :, N_NODE_COUNTS:].sum(axis=2),
        alpha_p,
        alpha_e,
    )


# ------------------------------------------------------------------- spanning tree
DENSE_MAX = 512
"""Up to this many distinct count vectors, :func:`spanning_tree` builds the whole distance
matrix (at most 2 MiB) and runs Prim's algorithm on its rows, which needs fewer numpy calls
per step; above it, each step computes one row and no matrix is built."""


def _work_dtype(span: int) -> type[np.signedinteger]:
    """The narrowest integer type that holds every L1 distance of a population whose
    per-column ranges add up to ``span``, with room for a larger sentinel. int16 halves the
    memory traffic of the float32 alternative and is exact."""
    if span < np.iinfo(np.int16).max:
        return np.int16
    if span < np.iinfo(np.int32).max:
        return np.int32
    return np.int64


@dataclass(frozen=True, eq=False)
class SpanningTree:
    """A minimum spanning tree of the complete distance graph of a population (Eq. 6),
    built on its distinct count vectors.

    Genomes with equal count vectors are at distance 0 (Eq. 5 sees only counts), so a
    group of duplicates joins the tree at zero cost and the tree of the distinct vectors
    has the same total length as the tree of the whole population.

    Attributes:
        rows: ``(U, 15)`` the distinct count vectors.
        inverse: ``(N,)`` for every genome, the index of its row in ``rows``.
        counts: ``(U,)`` how many genomes share each row.
        parent: ``(U,)`` the tree parent of each row, -1 for the root.
        weight: ``(U,)`` the length of the edge to the parent (0 for the root).
        alpha_p: the weight alpha_P the distances were computed with.
        alpha_e: the weight alpha_E the distances were computed with.
    """

    rows: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray
    parent: np.ndarray
    weight: np.ndarray
    alpha_p: float = 0.5
    alpha_e: float = 0.5

    @property
    def length(self) -> float:
        """The total tree length: the diversity D_t of Eq. 6 (0 for fewer than 2 genomes)."""
        return float(self.weight.sum())

    def uniqueness(self) -> np.ndarray:
        """u_A = min over B != A of d_AB (Eq. 3) for every genome.

        It comes from the tree: the lightest tree edge at a vertex is as light as the
        lightest graph edge there (were a lighter graph edge left out, swapping it for the
        tree edge on its cycle through the vertex would shorten the tree). A genome with a
        duplicate has uniqueness 0; a population of one genome has uniqueness inf (the
        minimum over no other genome).
        """
        u = np.full(len(self.rows), np.inf)
        child = np.flatnonzero(self.parent >= 0)
        np.minimum.at(u, child, self.weight[child])
        np.minimum.at(u, self.parent[child], self.weight[child])
        u[self.counts > 1] = 0.0
        return u[self.inverse]


def _dedup(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distinct rows of ``v``, shifted to start at 0 per column and in the work dtype, the
    same rows as given, and the inverse and counts of the deduplication."""
    shifted = v - v.min(axis=0)
    span = int(shifted.max(axis=0).sum())
    work = np.ascontiguousarray(shifted.astype(_work_dtype(span)))
    # Rows as opaque byte strings: a 1-D unique is several times faster than axis=0.
    keys = work.view(np.dtype((np.void, work.dtype.itemsize * N_COUNTS))).ravel()
    _, first, inverse, counts = np.unique(
        keys, return_index=True, return_inverse=True, return_counts=True
    )
    return work[first], v[first], inverse.ravel(), counts


def spanning_tree(
    vectors: np.ndarray | Sequence[Sequence[int]], alpha_p: float = 0.5, alpha_e: float = 0.5
) -> SpanningTree:
    """A minimum spanning tree of the complete graph of Eq. 5 distances (Eq. 6).

    The paper uses Kruskal's algorithm on the complete graph; this is Prim's algorithm on
    the distinct count vectors, which gives a tree of the same total length (every minimum
    spanning tree of a graph has the same length) in O(U^2) time. Up to
    :data:`DENSE_MAX` distinct vectors the distance matrix is built once; above, each step
    computes the distances from the vertex just added to the vertices still outside the
    tree, in O(U) memory.

    Args:
        vectors: ``(N, 15)`` count vectors of the population.
        alpha_p: weight alpha_P of the node counts.
        alpha_e: weight alpha_E of the edge counts.

    Returns:
        The tree; ``.length`` is D_t and ``.uniqueness()`` is Eq. 3.

    Raises:
        ValueError: bad vectors (not ``(N, 15)`` non-negative integers) or weights.
    """
    _check_alphas(alpha_p, alpha_e)
    v = _as_counts(vectors)
    alphas = {"alpha_p": float(alpha_p), "alpha_e": float(alpha_e)}
    if len(v) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return SpanningTree(v, empty, empty, empty, np.zeros(0), **alphas)
    work, rows, inverse, counts = _dedup(v)
    n_rows = len(work)
    parent = np.full(n_rows, -1, dtype=np.int64)
    weight = np.zeros(n_rows)
    if n_rows > 1:
        prim = _prim_dense if n_rows <= DENSE_MAX else _prim_rows
        prim(work, alpha_p, alpha_e, parent, weight)
        if alpha_p == alpha_e:
            # The keys were integer L1 distances: the same arithmetic as _combine.
            weight *= alpha_p
    return SpanningTree(rows, inverse, counts, parent, weight, **alphas)


def _prim_dense(
    work: np.ndarray, alpha_p: float, alpha_e: float, parent: np.ndarray, weight: np.ndarray
) -> None:
    """Prim's algorithm on the full distance matrix, filling ``parent`` and ``weight``.

    With equal weights the matrix holds integer L1 distances (scaled by the caller).
    """
    n = len(work)
    cols = work.T
    if alpha_p == alpha_e:
        d = np.zeros((n, n), dtype=work.dtype)
        for c in range(N_COUNTS):
            d += np.abs(cols[c][:, None] - cols[c][None, :])
        big: float = int(np.iinfo(d.dtype).max)
    else:
        lp = np.zeros((n, n), dtype=work.dtype)
        le = np.zeros((n, n), dtype=work.dtype)
        for c in range(N_COUNTS):
            part = lp if c < N_NODE_COUNTS else le
            part += np.abs(cols[c][:, None] - cols[c][None, :])
        d = _combine(lp, le, alpha_p, alpha_e)
        big = math.inf
    # A column is set to the sentinel once its vertex is in the tree, so a row never
    # offers an edge back into the tree.
    d[:, 0] = big
    key = d[0].copy()
    near = np.zeros(n, dtype=np.int64)
    for _ in range(n - 1):
        j = int(key.argmin())
        parent[j] = near[j]
        weight[j] = key[j]
        d[:, j] = big
        key[j] = big
        row = d[j]
        closer = row < key
        near[closer] = j
        np.minimum(key, row, out=key)


def _distance_row(
    cols: np.ndarray, v: np.ndarray, buf: np.ndarray, alpha_p: float, alpha_e: float
) -> np.ndarray:
    """Distances from ``v`` (15,) to every column of ``cols`` (15, m), in the Prim key
    unit: integer L1 when the weights are equal (scaled once at the end), else Eq. 5."""
    np.subtract(cols, v[:, None], out=buf)
    np.abs(buf, out=buf)
    if alpha_p == alpha_e:
        return np.add.reduce(buf, axis=0, dtype=buf.dtype)
    lp = np.add.reduce(buf[:N_NODE_COUNTS], axis=0, dtype=buf.dtype)
    le = np.add.reduce(buf[N_NODE_COUNTS:], axis=0, dtype=buf.dtype)
    return _combine(lp, le, alpha_p, alpha_e)


def _prim_rows(
    work: np.ndarray, alpha_p: float, alpha_e: float, parent: np.ndarray, weight: np.ndarray
) -> None:
    """Prim's algorithm computing one distance row per step, filling ``parent`` and
    ``weight`` (indexed by row of ``work``); integer keys with equal weights."""
    n = len(work)
    cols = np.ascontiguousarray(work.T)  # (15, n): a distance row is 15 contiguous passes
    buf = np.empty_like(cols)
    if alpha_p == alpha_e:
        key = np.full(n, np.iinfo(cols.dtype).max, dtype=cols.dtype)
    else:
        key = np.full(n, np.inf)
    near = np.full(n, -1, dtype=np.int64)  # the tree vertex each outside vertex is nearest
    ids = np.arange(n)
    m, j = n, 0
    # Vertices outside the tree live in positions [0, m); the one that joins is swapped
    # with the last, so every step works on contiguous slices that shrink by one.
    for _ in range(n - 1):
        v = cols[:, j].copy()
        vid = ids[j]
        m -= 1
        cols[:, j] = cols[:, m]
        key[j], ids[j], near[j] = key[m], ids[m], near[m]
        row = _distance_row(cols[:, :m], v, buf[:, :m], alpha_p, alpha_e)
        closer = row < key[:m]
        np.copyto(near[:m], vid, where=closer)
        np.minimum(key[:m], row, out=key[:m])
        j = int(np.argmin(key[:m]))
        parent[ids[j]] = near[j]
        weight[ids[j]] = key[j]


def uniqueness(
    vectors: np.ndarray | Sequence[Sequence[int]], alpha_p: float = 0.5, alpha_e: float = 0.5
) -> np.ndarray:
    """The uniqueness of every genome, u_A = min over B != A of d_AB (Eq. 3).

    Genomes with identical count vectors are at distance 0, so they get 0; the others get
    their distance to the nearest distinct vector, read off the minimum spanning tree of
    the distinct vectors (see :meth:`SpanningTree.uniqueness`). Call :func:`spanning_tree`
    once and reuse it when the diversity (Eq. 6) is needed as well.

    Args:
        vectors: ``(N, 15)`` count vectors.
        alpha_p: weight alpha_P of the node counts.
        alpha_e: weight alpha_E of the edge counts.

    Returns:
        ``(N,)`` float64; inf for a population of one.
    """
    return spanning_tree(vectors, alpha_p, alpha_e).uniqueness()


# ---------------------------------------------------------------------------- niches
def niche_count(population_size: int) -> int:
    """The number of niches, min(ceil(N / 10), 8) (section II.C).

    Raises:
        ValueError: a negative population size.
    """
    if not _is_int(population_size) or population_size < 0:
        raise ValueError(f"population_size must be an integer >= 0, got {population_size!r}")
    return min(-(-int(population_size) // 10), MAX_NICHES)


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True, eq=False)
class Niches:
    """The outcome of speciation.

    Attributes:
        assignment: ``(N,)`` the niche of every genome, in ``0 .. n_niches - 1``.
        anchors: ``(n_niches,)`` the genome that anchors each niche, most unique first.
        uniqueness: ``(N,)`` the uniqueness of every genome (Eq. 3).
    """

    assignment: np.ndarray
    anchors: np.ndarray
    uniqueness: np.ndarray

    @property
    def n_niches(self) -> int:
        return len(self.anchors)

    def members(self, niche: int) -> np.ndarray:
        """Indices of the genomes in ``niche``, increasing."""
        return np.flatnonzero(self.assignment == niche)


def _clean_fitness(fitness: np.ndarray | Sequence[float], n: int) -> np.ndarray:
    f = np.asarray(fitness, dtype=np.float64)
    if f.shape != (n,):
        raise ValueError(f"fitness must have shape ({n},), got {f.shape}")
    return f


def speciate(
    vectors: np.ndarray | Sequence[Sequence[int]],
    fitness: np.ndarray | Sequence[float] | None = None,
    n_niches: int | None = None,
    *,
    alpha_p: float = 0.5,
    alpha_e: float = 0.5,
    tree: SpanningTree | None = None,
) -> Niches:
    """Split a population into niches around its most unique genomes (section II.C).

    Step 1 orders the genomes by uniqueness (Eq. 3); step 2 takes the ``n_niches`` most
    unique as anchors; step 3 puts every other genome in the niche of its nearest anchor
    (Eq. 5). Anchor order, which is also the niche numbering:

    1. higher uniqueness first;
    2. among equals (in practice, duplicates at uniqueness 0), the first genome of each
       distinct count vector before later copies, so the anchors have distinct vectors
       whenever there are at least ``n_niches`` of them; with fewer, copies are still
       distinct genomes and anchor niches of their own;
    3. then higher fitness (when given; NaN counts as -inf);
    4. then lower index.

    A genome at equal distance from several anchors joins the lowest-numbered niche; an
    anchor always stays in its own niche, even when an earlier anchor has the same vector.

    Args:
        vectors: ``(N, 15)`` count vectors.
        fitness: ``(N,)`` fitness, used only to order equally unique anchor candidates.
        n_niches: the number of niches; default :func:`niche_count` of N.
        alpha_p: weight alpha_P of the node counts.
        alpha_e: weight alpha_E of the edge counts.
        tree: the :func:`spanning_tree` of these vectors, to reuse it instead of building
            it again (the generation needs it for Eq. 6 too).

    Returns:
        The niches.

    Raises:
        ValueError: bad shapes, a tree of other vectors, or ``n_niches`` outside
            ``1 .. N`` (0 is accepted for an empty population).
    """
    v = _as_counts(vectors)
    n = len(v)
    if n_niches is not None and not _is_int(n_niches):
        raise ValueError(f"n_niches must be an integer, got {n_niches!r}")
    k = niche_count(n) if n_niches is None else int(n_niches)
    if not (1 <= k <= n or k == n == 0):
        raise ValueError(f"n_niches must be in 1..{n} for {n} genomes, got {k}")
    if tree is None:
        tree = spanning_tree(v, alpha_p, alpha_e)
    elif tree.inverse.shape != (n,) or not np.array_equal(tree.rows[tree.inverse], v):
        raise ValueError("tree was built from other count vectors")
    elif (tree.alpha_p, tree.alpha_e) != (alpha_p, alpha_e):
        raise ValueError(
            f"tree was built with alpha_p={tree.alpha_p}, alpha_e={tree.alpha_e}, "
            f"not {alpha_p}, {alpha_e}"
        )
    u = tree.uniqueness()
    f = np.full(n, -np.inf) if fitness is None else _clean_fitness(fitness, n)
    f = np.where(np.isnan(f), -np.inf, f)
    index = np.arange(n)
    first = np.full(len(tree.rows), n, dtype=np.int64)
    np.minimum.at(first, tree.inverse, index)
    repeat = (first[tree.inverse] != index).astype(np.int8)
    # np.lexsort sorts by the last key first.
    order = np.lexsort((index, -f, repeat, -u))
    anchors = order[:k].astype(np.int64)
    # Distances from each distinct row to each anchor's row: U x k, never N x N.
    anchor_rows = tree.rows[tree.inverse[anchors]]
    diff = np.abs(tree.rows[:, None, :] - anchor_rows[None, :, :])
    d = _combine(
        diff[:, :, :N_NODE_COUNTS].sum(axis=2),
        diff[:, :, N_NODE_COUNTS:].sum(axis=2),
        alpha_p,
        alpha_e,
    )
    assignment = np.argmin(d, axis=1)[tree.inverse] if k else np.zeros(0, dtype=np.int64)
    assignment[anchors] = np.arange(k)
    return Niches(assignment.astype(np.int64), anchors, u)


def niche_sizes(
    assignment: np.ndarray | Sequence[int],
    fitness: np.ndarray | Sequence[float],
    total: int,
    min_size: int = 2,
    n_niches: int | None = None,
) -> np.ndarray:
    """How many genomes each niche gets in the next generation (fitness sharing, II.C).

    Rule:

    1. Fitness values are cleaned: NaN and -inf (a genome whose evaluation failed) count
       as the population's lowest finite fitness, +inf as its highest.
    2. A niche's share is its mean fitness minus the population's lowest fitness, so the
       shares are >= 0 whatever the sign of the fitness (explicit fitness sharing: the sum
       of f / niche size over a niche is its mean).
    3. Every non-empty niche first gets ``min_size`` (when ``total`` allows; otherwise
       ``total`` is spread as evenly as possible, the extra units going to the niches with
       the largest shares), and what is left is split in proportion to the shares by
       largest-remainder rounding (ties to the lower niche number).
    4. When the shares are all zero (all fitness equal, or no finite fitness at all), the
       split is in proportion to the niches' current sizes instead.

    Empty niches get nothing. The result always sums exactly to ``total``.

    Args:
        assignment: ``(N,)`` the niche of every genome.
        fitness: ``(N,)`` fitness of every genome.
        total: the number of genomes to distribute (the population size).
        min_size: the smallest size a non-empty niche keeps.
        n_niches: the number of niches (default ``max(assignment) + 1``).

    Returns:
        ``(n_niches,)`` int64 sizes summing to ``total``.

    Raises:
        ValueError: bad shapes, negative niche numbers, ``total < 0`` or ``min_size < 0``,
            or genomes to distribute but no genome to take the shares from.
    """
    a = np.asarray(assignment)
    if a.ndim != 1 or (a.size and not np.issubdtype(a.dtype, np.integer)):
        raise ValueError("assignment must be a 1-D array of integer niche numbers")
    a = a.astype(np.int64, copy=False)
    f = _clean_fitness(fitness, len(a))
    for name, value in (("total", total), ("min_size", min_size)):
        if not _is_int(value) or value < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    if n_niches is not None and (not _is_int(n_niches) or n_niches < 0):
        raise ValueError(f"n_niches must be an integer >= 0, got {n_niches!r}")
    if a.size and a.min() < 0:
        raise ValueError(f"niche numbers must be >= 0, got {int(a.min())}")
    k = (int(a.max()) + 1 if a.size else 0) if n_niches is None else int(n_niches)
    if a.size and a.max() >= k:
        raise ValueError(f"niche number {int(a.max())} is >= n_niches = {k}")
    total, min_size = int(total), int(min_size)
    sizes = np.bincount(a, minlength=k)
    out = np.zeros(k, dtype=np.int64)
    if total == 0:
        return out
    if not a.size:
        raise ValueError(f"cannot distribute {total} genomes: the assignment is empty")

    occupied = np.flatnonzero(sizes > 0)
    share = np.zeros(len(occupied))
    finite = np.isfinite(f)
    if finite.any():
        low, high = f[finite].min(), f[finite].max()
        f = np.where(np.isnan(f) | (f == -np.inf), low, np.minimum(f, high))
        share = np.bincount(a, weights=f - low, minlength=k)[occupied] / sizes[occupied]
    if not share.sum() > 0:
        share = sizes[occupied].astype(np.float64)

    # Ranking of the occupied niches: larger share first, then lower niche number.
    if total < min_size * len(occupied):
        out[occupied] = total // len(occupied)
        extra = total - int(out.sum())
        by_share = np.lexsort((occupied, -share))
        out[occupied[by_share[:extra]]] += 1
        return out
    rest = total - min_size * len(occupied)
    quota = rest * share / share.sum()
    base = np.floor(quota).astype(np.int64)
    left = rest - int(base.sum())
    # Largest remainder; ties go to the lower niche number.
    winners = np.lexsort((occupied, -(quota - base)))[:left]
    base[winners] += 1
    out[occupied] = min_size + base
    return out
