"""Genome pools shared by the evaluator tests (GenomeModule, PopulationNet, exports)."""

from __future__ import annotations

import numpy as np

from torchagent.genome import Genome
from torchagent.initialization import initial_genome
from torchagent.innovation import InnovationRegistry
from torchagent.mutation import MutationRates, mutate, remove_nodes


def evolved_genomes(
    rng: np.random.Generator, count: int, n_in: int = 3, n_out: int = 2
) -> tuple[list[Genome], int]:
    """Genomes grown and pruned by the real mutation operators, and how many hidden nodes
    were removed on the way (removed nodes leave id gaps and rewired edges)."""
    registry = InnovationRegistry(n_in, n_out)
    rates = MutationRates(
        weight=0.5,
        add_edge=0.03,
        add_node=0.08,
        remove_edge=0.02,
        remove_node=0.0,
        activation=0.3,
        memory=0.3,
    )
    genomes: list[Genome] = []
    removed = 0
    for _ in range(count):
        g = initial_genome(n_in, n_out, registry, rng)
        for _ in range(6):
            g = mutate(g, rates, 0.5, registry, rng)
            before = g.num_hidden
            g = remove_nodes(g, 0.15, registry, rng)
            removed += before - g.num_hidden
        genomes.append(g.validate())
    return genomes, removed
