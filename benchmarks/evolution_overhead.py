"""Evolution overhead per generation: everything AGENT does except evaluating fitness
(speciation, niche sizing, selection, crossover, mutation, the MST diversity, the
controllers, statistics), at population 200, 2 000 and 10 000.

Targets on the 2-core development machine: <= 20 ms, 0.5 s and 5 s per generation.

The fitness is a cheap stand-in (a saturating function of the weights, minus a size
penalty) so that the population has realistic sizes and the evaluation time is negligible;
the evaluation time is measured separately and subtracted anyway. Networks have the
Acrobot-v1 shape (6 inputs, 3 outputs).

Usage: python benchmarks/evolution_overhead.py [--sizes 200 2000 10000] [--generations 5]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence

from torchagent.config import AgentConfig
from torchagent.evolution import Agent
from torchagent.genome import Genome
from torchagent.problem import Evaluation

TARGETS = {200: 0.020, 2000: 0.5, 10000: 5.0}


def cheap_fitness(genomes: Sequence[Genome]) -> Evaluation:
    fit = [
        math.tanh(sum(e.weight for e in g.edges.values()) / 8) - 0.002 * len(g.edges)
        for g in genomes
    ]
    return Evaluation(fit)


def measure(size: int, generations: int, warmup: int) -> tuple[list[float], dict[str, float]]:
    config = AgentConfig(population_size=size, generations=warmup + generations)
    agent = Agent(cheap_fitness, config, seed=0, n_inputs=6, n_outputs=3)
    agent.step()  # the initial population and the first generation
    for _ in range(warmup - 1):
        agent.step()
    overheads = []
    phases: dict[str, list[float]] = {}
    for _ in range(generations):
        t0 = time.perf_counter()
        stats = agent.step()
        total = time.perf_counter() - t0
        overheads.append(total - stats["time/evaluation"])
        for k, v in stats.items():
            if k.startswith("time/") and k != "time/evaluation":
                phases.setdefault(k[5:], []).append(v)
    return overheads, {k: statistics.median(v) for k, v in phases.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[200, 2000, 10000])
    parser.add_argument("--generations", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=3)
    args = parser.parse_args()
    print(f"{'N':>6} {'median s/gen':>13} {'min':>9} {'target':>8} {'ratio':>6}  phases (median s)")
    for size in args.sizes:
        overheads, phases = measure(size, args.generations, args.warmup)
        med = statistics.median(overheads)
        target = TARGETS.get(size)
        ratio = f"{med / target:6.2f}" if target else "     -"
        tgt = f"{target:8.3f}" if target else "       -"
        detail = ", ".join(f"{k} {v:.4f}" for k, v in sorted(phases.items()))
        print(f"{size:>6} {med:13.4f} {min(overheads):9.4f} {tgt} {ratio}  {detail}")


if __name__ == "__main__":
    main()
