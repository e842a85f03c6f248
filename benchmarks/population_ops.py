"""Milliseconds per call of the speciation pieces of a generation, at N = 200, 2000, 10000.

Populations are realistic for an Acrobot-like task (6 inputs, 3 outputs): the AGENT
initialization followed by a few rounds of mutation at the default rates, as after a few
generations. Timed: count_vectors (genomes -> Eq. 5 count vectors), spanning_tree (the MST
of Eq. 6, which also gives the uniqueness of Eq. 3), speciate (anchors and assignment,
reusing the tree as the generation does) and niche_sizes. Each figure is the median of
REPEATS runs. U is the number of distinct count vectors, which sets the MST cost.

The whole per-generation overhead of the evolution loop should stay within 20 ms at
N = 200, 0.5 s at 2000 and 5 s at 10000 on a 2-core machine, so these must stay well
below that.

Run: ``python benchmarks/population_ops.py``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

from torchagent import speciation
from torchagent.config import AgentConfig
from torchagent.genome import Genome
from torchagent.initialization import initial_population
from torchagent.innovation import InnovationRegistry
from torchagent.mutation import MutationRates, mutate

N_INPUTS, N_OUTPUTS = 6, 3
SIZES = (200, 2000, 10000)
MUTATION_ROUNDS = 5
REPEATS = 5
BUDGET_S = {200: 0.02, 2000: 0.5, 10000: 5.0}


def default_rates() -> MutationRates:
    """The mutation rates of a run's first generation under the default AgentConfig."""
    return MutationRates.of(AgentConfig())


def population(size: int, rng: np.random.Generator) -> list[Genome]:
    """``size`` genomes: the initial population after MUTATION_ROUNDS rounds of mutate."""
    registry = InnovationRegistry(N_INPUTS, N_OUTPUTS)
    genomes = initial_population(size, N_INPUTS, N_OUTPUTS, registry, rng)
    rates = default_rates()
    for _ in range(MUTATION_ROUNDS):
        genomes = [mutate(g, rates, 0.2, registry, rng) for g in genomes]
    return genomes


def median_s(fn: Callable[[], object]) -> float:
    """Median wall time of REPEATS calls of ``fn``, in seconds."""
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    rng = np.random.default_rng(0)
    print(
        f"{'N':>6} {'U':>6} {'nodes':>6} {'edges':>6} | {'count_vectors':>13} "
        f"{'spanning_tree':>13} {'speciate':>9} {'niche_sizes':>11} | {'sum':>8} {'budget':>7}"
    )
    for size in SIZES:
        genomes = population(size, rng)
        fitness = rng.normal(-100.0, 30.0, size)
        vectors = speciation.count_vectors(genomes)
        tree = speciation.spanning_tree(vectors)
        n_niches = AgentConfig(population_size=size).niche_count
        niches = speciation.speciate(vectors, fitness, n_niches, tree=tree)
        t_count = median_s(lambda: speciation.count_vectors(genomes))  # noqa: B023
        t_tree = median_s(lambda: speciation.spanning_tree(vectors))  # noqa: B023
        t_spec = median_s(
            lambda: speciation.speciate(vectors, fitness, n_niches, tree=tree)  # noqa: B023
        )
        t_sizes = median_s(
            lambda: speciation.niche_sizes(niches.assignment, fitness, size)  # noqa: B023
        )
        total = t_count + t_tree + t_spec + t_sizes
        mean_nodes = np.mean([len(g.nodes) for g in genomes])
        mean_edges = np.mean([len(g.edges) for g in genomes])
        print(
            f"{size:>6} {len(tree.rows):>6} {mean_nodes:>6.1f} {mean_edges:>6.1f} | "
            f"{t_count * 1e3:>10.2f} ms {t_tree * 1e3:>10.2f} ms {t_spec * 1e3:>6.2f} ms "
            f"{t_sizes * 1e3:>8.2f} ms | {total * 1e3:>5.1f} ms {BUDGET_S[size] * 1e3:>5.0f} ms"
        )
    # The worst case for the MST: every count vector distinct (U = N).
    for size in SIZES[1:]:
        vectors = rng.integers(0, 40, (size, speciation.N_COUNTS))
        t_tree = median_s(lambda: speciation.spanning_tree(vectors))  # noqa: B023
        print(f"spanning_tree, {size} distinct random vectors: {t_tree * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
