"""Crossover of two AGENT genomes (paper section II.E).

A pure function of two parents, their fitness and an explicit ``np.random.Generator``; the
child shares the parents' frozen genes instead of copying them.
"""

from __future__ import annotations

import math

import numpy as np

from torchagent.genome import EdgeGene, Genome


def crossover(
    parent_a: Genome,
    fitness_a: float,
    parent_b: Genome,
    fitness_b: float,
    rng: np.random.Generator,
) -> Genome:
    """AGENT crossover (section II.E): one child from two parents.

    Edges are aligned by innovation number; an innovation number that both parents hold
    with different endpoints (genomes of different registries) counts as unique. A common
    edge takes the weight of either parent with probability 1/2; node properties (activation,
    memory) and unique edges come from the fitter parent, so the child has the fitter
    parent's topology. On equal fitness the fitter parent is picked at random.

    Args:
        parent_a: one parent.
        fitness_a: its fitness (higher is better).
        parent_b: the other parent.
        fitness_b: its fitness.
        rng: the random generator.

    Returns:
        The child, with no fitness.

    Raises:
        ValueError: the parents have different sizes or a fitness is NaN.
    """
    if parent_a.n_inputs != parent_b.n_inputs or parent_a.n_outputs != parent_b.n_outputs:
        raise ValueError(
            f"parent_b has {parent_b.n_inputs} inputs and {parent_b.n_outputs} outputs, "
            f"parent_a {parent_a.n_inputs} and {parent_a.n_outputs}"
        )
    for name, f in (("fitness_a", fitness_a), ("fitness_b", fitness_b)):
        if math.isnan(f):
            raise ValueError(f"{name} must be a number, got NaN")
    if fitness_a > fitness_b:
        fitter, other = parent_a, parent_b
    elif fitness_b > fitness_a:
        fitter, other = parent_b, parent_a
    elif rng.random() < 0.5:
        fitter, other = parent_a, parent_b
    else:
        fitter, other = parent_b, parent_a
    coins: list[float] = rng.random(len(fitter.edges)).tolist()
    theirs = other.edges
    edges: dict[int, EdgeGene] = {}
    for (innov, e), c in zip(fitter.edges.items(), coins, strict=True):
        if c < 0.5:
            o = theirs.get(innov)
            if o is not None and o.source == e.source and o.target == e.target:
                e = o
        edges[innov] = e
    return Genome(fitter.n_inputs, fitter.n_outputs, fitter.nodes, edges)
