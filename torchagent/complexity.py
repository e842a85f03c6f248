"""Network complexity (paper section III.E, Eq. 12): the quadratic approximation of the von
Neumann entropy of a directed graph's normalised Laplacian,

    S = 1 - 1/n - (1/n^2) sum_{(u, v) in E} 1 / (d_out(u) d_in(v)),

with n the number of nodes (inputs and bias included: they are vertices of the graph) and
d_out, d_in the out- and in-degrees. More nodes and a more even spread of the edges give a
larger S; S lies in [0, 1).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from torchagent.genome import Genome


def genome_complexity(genome: Genome) -> float:
    """S of Eq. 12 for one genome.

    Args:
        genome: the network.

    Returns:
        The complexity; for a graph without edges, ``1 - 1/n``.
    """
    n = len(genome.nodes)
    if n == 0:
        return 0.0
    d_out: dict[int, int] = {}
    d_in: dict[int, int] = {}
    for e in genome.edges.values():
        d_out[e.source] = d_out.get(e.source, 0) + 1
        d_in[e.target] = d_in.get(e.target, 0) + 1
    total = sum(1.0 / (d_out[e.source] * d_in[e.target]) for e in genome.edges.values())
    return 1.0 - 1.0 / n - total / (n * n)


def population_complexity(genomes: Sequence[Genome]) -> np.ndarray:
    """Eq. 12 for every genome.

    Args:
        genomes: the population.

    Returns:
        ``(N,)`` float64 complexities.
    """
    return np.array([genome_complexity(g) for g in genomes], dtype=np.float64)
