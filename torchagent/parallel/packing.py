"""Genomes in a compact form for sending to workers: six flat numpy arrays for a whole
chunk, instead of a pickle of thousands of small Python objects.

Input and bias nodes are implied by the sizes (their ids are fixed); every other node is
an int32 id and two bytes (activation, memory), every edge three int32 (source, target,
innovation) and a float64 weight: about 20 bytes an edge. Measured on an Acrobot population
(7 hidden nodes, 29 edges a genome), pack plus unpack costs about what pickle.dumps plus
loads does, and pickle's memo, which shares the gene objects a child has from its parent,
makes its bytes fewer; what the flat form buys is that the payload is a few contiguous
buffers (Ray hands numpy arrays to a worker without copying them out of its object store)
and holds no torchagent class, so nothing depends on a worker unpickling genome objects.

The weights travel as float64, so a genome unpacked in a worker computes bit for bit what
it computes in the driver; fitness does not travel (workers compute it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from torchagent.genome import Activation, EdgeGene, Genome, NodeGene, NodeKind


@dataclass(frozen=True)
class PackedGenomes:
    """Genomes of one run (same input and output sizes) as flat arrays.

    Attributes:
        n_inputs, n_outputs: the genomes' sizes.
        node_offsets: ``(G + 1,)``; genome ``g``'s nodes are rows
            ``node_offsets[g]:node_offsets[g + 1]`` of ``node_ids`` and ``node_props``.
        node_ids: ``(N,)`` int32, the output and hidden nodes (input and bias nodes are
            implied by ``n_inputs``).
        node_props: ``(N, 2)`` uint8: activation, memory.
        edge_offsets: ``(G + 1,)``, likewise for ``edges`` and ``weights``.
        edges: ``(E, 3)`` int32: source, target, innovation.
        weights: ``(E,)`` float64.
    """

    n_inputs: int
    n_outputs: int
    node_offsets: np.ndarray
    node_ids: np.ndarray
    node_props: np.ndarray
    edge_offsets: np.ndarray
    edges: np.ndarray
    weights: np.ndarray

    def __len__(self) -> int:
        return int(self.node_offsets.shape[0] - 1)

    @property
    def nbytes(self) -> int:
        """The size of the arrays, in bytes."""
        arrays = (
            self.node_offsets,
            self.node_ids,
            self.node_props,
            self.edge_offsets,
            self.edges,
            self.weights,
        )
        return sum(a.nbytes for a in arrays)


def pack(genomes: Sequence[Genome]) -> PackedGenomes:
    """``genomes`` as a :class:`PackedGenomes`.

    Raises:
        ValueError: no genomes, or genomes of different sizes.
    """
    if not genomes:
        raise ValueError("no genomes to pack")
    n_in, n_out = genomes[0].n_inputs, genomes[0].n_outputs
    node_ids: list[int] = []
    node_props: list[tuple[int, int]] = []
    edge_rows: list[tuple[int, int, int]] = []
    weights: list[float] = []
    node_offsets = [0]
    edge_offsets = [0]
    for i, g in enumerate(genomes):
        if (g.n_inputs, g.n_outputs) != (n_in, n_out):
            raise ValueError(
                f"genome {i} has {g.n_inputs} inputs and {g.n_outputs} outputs, "
                f"genome 0 {n_in} and {n_out}: one pack holds one run's genomes"
            )
        for n in g.nodes.values():
            if n.activation is not None:  # input and bias nodes have none
                node_ids.append(n.id)
                node_props.append((int(n.activation), n.memory))
        for e in g.edges.values():
            edge_rows.append((e.source, e.target, e.innovation))
            weights.append(e.weight)
        node_offsets.append(len(node_ids))
        edge_offsets.append(len(edge_rows))
    return PackedGenomes(
        n_in,
        n_out,
        np.asarray(node_offsets, dtype=np.int64),
        np.asarray(node_ids, dtype=np.int32),
        np.asarray(node_props, dtype=np.uint8).reshape(-1, 2),
        np.asarray(edge_offsets, dtype=np.int64),
        np.asarray(edge_rows, dtype=np.int32).reshape(-1, 3),
        np.asarray(weights, dtype=np.float64),
    )


def unpack(packed: PackedGenomes) -> list[Genome]:
    """The genomes of ``packed``, equal to those packed (fitness aside)."""
    out: list[Genome] = []
    ids, props = packed.node_ids.tolist(), packed.node_props.tolist()
    n_in = packed.n_inputs
    fixed = {i: NodeGene(i, "input") for i in range(n_in)}
    fixed[n_in] = NodeGene(n_in, "bias")
    first_hidden = n_in + 1 + packed.n_outputs
    edges = packed.edges.tolist()
    weights = packed.weights.tolist()
    no, eo = packed.node_offsets.tolist(), packed.edge_offsets.tolist()
    for g in range(len(packed)):
        node_map = dict(fixed)
        for nid, (act, memory) in zip(
            ids[no[g] : no[g + 1]], props[no[g] : no[g + 1]], strict=True
        ):
            kind: NodeKind = "hidden" if nid >= first_hidden else "output"
            node_map[nid] = NodeGene(nid, kind, Activation(act), memory)
        edge_map = {}
        for (source, target, innovation), w in zip(
            edges[eo[g] : eo[g + 1]], weights[eo[g] : eo[g + 1]], strict=True
        ):
            edge_map[innovation] = EdgeGene(source, target, w, innovation)
        out.append(Genome(packed.n_inputs, packed.n_outputs, node_map, edge_map))
    return out
