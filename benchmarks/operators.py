"""Microseconds per mutate() and per crossover() on population-like genomes.

Genomes of about 20 nodes and 70 edges (6 inputs, 3 outputs, like Acrobot) are grown from
the AGENT initialization by mutation with raised addition rates; then mutate() at the
paper's default rates and crossover() of random pairs are timed over that population.
The evolution loop needs population 10000 in a few seconds per generation, so the pair
should stay well under 100 us.

Run: ``python benchmarks/operators.py``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from torchagent.config import AgentConfig
from torchagent.crossover import crossover
from torchagent.genome import Genome
from torchagent.initialization import initial_population
from torchagent.innovation import InnovationRegistry
from torchagent.mutation import MutationRates, mutate

N_INPUTS, N_OUTPUTS = 6, 3
POPULATION = 1000
TARGET_NODES, TARGET_EDGES = 20, 70
REPEATS = 5


def default_rates() -> MutationRates:
    """The mutation rates of a run's first generation under the default AgentConfig."""
    return MutationRates.of(AgentConfig())


def grow_population(registry: InnovationRegistry, rng: np.random.Generator) -> list[Genome]:
    """A population whose genomes have about TARGET_NODES nodes and TARGET_EDGES edges."""
    grow = MutationRates(
        weight=0.1,
        add_edge=0.05,
        add_node=0.02,
        remove_edge=0.0,
        remove_node=0.0,
        activation=0.01,
        memory=0.01,
    )
    population = initial_population(POPULATION, N_INPUTS, N_OUTPUTS, registry, rng)
    out: list[Genome] = []
    for g in population:
        while len(g.edges) < TARGET_EDGES or len(g.nodes) < TARGET_NODES:
            g = mutate(g, grow, 0.2, registry, rng, removal=False)
            if len(g.nodes) > TARGET_NODES + 2:  # too many nodes: start over from a small one
                g = population[0]
        out.append(g.validate())
    return out


def time_per_call(fn: object, calls: int) -> float:
    """Best of REPEATS runs of ``fn()`` (which makes ``calls`` calls), in us per call."""
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        best = min(best, time.perf_counter() - t0)
    return best / calls * 1e6


def main() -> None:
    rng = np.random.default_rng(0)
    registry = InnovationRegistry(N_INPUTS, N_OUTPUTS)
    t0 = time.perf_counter()
    init = initial_population(10000, N_INPUTS, N_OUTPUTS, registry, rng)
    t_init = time.perf_counter() - t0
    print(
        f"initial_population(10000): {t_init * 1e3:.0f} ms "
        f"(mean {statistics.mean(len(g.nodes) for g in init):.1f} nodes)"
    )

    population = grow_population(registry, rng)
    nodes = statistics.mean(len(g.nodes) for g in population)
    edges = statistics.mean(len(g.edges) for g in population)
    print(f"population: {len(population)} genomes, mean {nodes:.1f} nodes, {edges:.1f} edges")

    rates = default_rates()
    fitness = rng.normal(size=len(population)).tolist()
    pairs = rng.integers(len(population), size=(len(population), 2)).tolist()

    def run_mutate() -> None:
        for g in population:
            mutate(g, rates, 0.2, registry, rng)

    def run_crossover() -> None:
        for i, j in pairs:
            crossover(population[i], fitness[i], population[j], fitness[j], rng)

    def run_both() -> None:
        for i, j in pairs:
            child = crossover(population[i], fitness[i], population[j], fitness[j], rng)
            mutate(child, rates, 0.2, registry, rng)

    n = len(population)
    t_mut = time_per_call(run_mutate, n)
    t_cx = time_per_call(run_crossover, n)
    t_both = time_per_call(run_both, n)
    print(f"mutate():              {t_mut:6.1f} us per call (default rates)")
    print(f"crossover():           {t_cx:6.1f} us per call")
    print(
        f"crossover + mutate:    {t_both:6.1f} us per child "
        f"-> {t_both * 10000 / 1e6:.2f} s for 10000 children"
    )


if __name__ == "__main__":
    main()
