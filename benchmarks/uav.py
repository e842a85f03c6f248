"""AGENT on UAV-UAV reciprocal collision avoidance (paper section V, Fig. 6), over seeds.

For each seed, AGENT (population 100, 30 generations, the library's other defaults) evolves
a maneuver-planning network on :class:`problems.uav.UAVProblem` (fitness ``-max R*`` over
the 12 training angles) and the script prints:

- the worst-case training R* of the best initial genome (generation 0) and of the champion
  after the middle generation (15) and the last (30), the improvement at 15 over
  generation 0, and whether the last is within 2 % of 5.144 m, the best worst case any
  maneuver reaches (a direction change at the head-on angle, UAV.md);
- for the seed with the best champion, R* on the 144 unseen test angles: max, mean and
  the largest lead time R* / V_c (the paper: under 1.7 s), next to its training worst case
  and to the same figures of two reference policies (the best direction change at every
  range, and the range-adaptive oracle that also tries a speed change).

The issue's targets ("Done when"), measured over the seeds: an improvement of at least 25 %
within 15 generations and a champion within 2 % of 5.144 m within 30. The script prints the
mean improvement and the count of seeds that reach 25 %, and for each seed the ceiling
``1 - 5.144 / R*_0``: no policy improves on the optimum, so a seed whose best initial
genome is already below 5.144 / 0.75 = 6.86 m cannot reach 25 % (UAV.md expects the best
of 100 random networks between 6 and 8 m); ``share`` is the part of the possible
improvement ``(R*_0 - R*_15) / (R*_0 - 5.144)`` that was made, and ``gen 25%`` the first
generation that reached 25 %.

It also draws the paper's Fig. 6b, R* and lead time over the test angles for that champion
beside the best random initial genome, to ``--png`` (matplotlib, Agg backend).

Run: ``python benchmarks/uav.py`` (``--quick`` for 2 seeds x 6 generations; ``--help``).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from problems import uav
from torchagent.config import AgentConfig
from torchagent.evolution import Agent
from torchagent.genome import Genome

OPTIMUM = 5.144
"""The best worst case over the angles, m: the head-on best direction change (UAV.md)."""


@dataclass
class SeedResult:
    """One seed's run: worst-case training R* of the best initial genome and of the
    champion after each generation (index g: after generation g), and the two genomes."""

    seed: int
    initial: Genome
    worst_case: list[float]
    champion: Genome
    seconds: float


def run_seed(seed: int, population: int, generations: int, memory: bool) -> SeedResult:
    """AGENT on the UAV problem from ``seed``; worst-case R* is minus the champion's fitness."""
    problem = uav.UAVProblem()
    agent = Agent(
        problem,
        AgentConfig(population_size=population, generations=generations, memory=memory),
        seed=seed,
    )
    t0 = time.perf_counter()
    agent.tell(agent.evaluate(agent.ask()))  # the initial population, generation 0
    initial = agent.state.champion
    assert initial is not None and initial.fitness is not None
    worst = [-initial.fitness]
    for _ in range(generations):
        agent.step()
        champion = agent.state.champion
        assert champion is not None and champion.fitness is not None
        worst.append(-champion.fitness)
    assert agent.state.champion is not None
    return SeedResult(seed, initial, worst, agent.state.champion, time.perf_counter() - t0)


def test_figures(r_star: np.ndarray) -> tuple[float, float, float]:
    """Max R*, mean R* and the largest lead time over the test angles."""
    lead = uav.lead_time(r_star, uav.TEST_ANGLES)
    return float(r_star.max()), float(r_star.mean()), float(lead.max())


def plot_fig6b(
    champion: np.ndarray, initial: np.ndarray, reference: np.ndarray, path: Path
) -> None:
    """R* and lead time over the test angles, champion beside the best initial genome;
    R_pen values are drawn at the top edge as crosses."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    angles = uav.TEST_ANGLES
    curves = (
        (champion, "AGENT champion", "-"),
        (initial, "best initial genome", "-"),
        (reference, "best direction change (reference)", "--"),
    )
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, lead in zip(axes, (False, True), strict=True):

        def y(r: np.ndarray, lead: bool = lead) -> np.ndarray:
            return np.asarray(uav.lead_time(r, angles) if lead else r, dtype=np.float64)

        finite = [y(r)[r < uav.UAV.r_penalty] for r, _, _ in curves]
        cap = 1.1 * max((float(v.max()) for v in finite if v.size), default=1.0)
        for r, label, style in curves:
            pen = r >= uav.UAV.r_penalty
            shown = np.where(pen, np.nan, y(r))
            (line,) = ax.plot(angles, shown, style, label=label, lw=1.6 if style == "-" else 1.0)
            if pen.any():
                ax.plot(angles[pen], np.full(pen.sum(), cap), "x", color=line.get_color(), ms=4)
        ax.set_xlabel("encounter angle theta (deg)")
        ax.set_ylabel("lead time R*/V_c (s)" if lead else "required detection range R* (m)")
        ax.set_xlim(angles[0] - 2, angles[-1] + 2)
        ax.set_ylim(0.0, cap * 1.04)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle("UAV-UAV collision avoidance on 144 unseen angles (x: R* = R_pen, failed)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds x 6 generations")
    parser.add_argument("--seeds", type=int, default=None, help="number of seeds (default 5)")
    parser.add_argument("--generations", type=int, default=None, help="default 30")
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument(
        "--memory",
        action="store_true",
        help="allow memory nodes (off by default: every evaluation is a first step, where "
        "a memory node only outputs a constant)",
    )
    parser.add_argument("--png", type=Path, default=Path("runs/uav/fig6b.png"))
    args = parser.parse_args()
    n_seeds = args.seeds if args.seeds is not None else 2 if args.quick else 5
    generations = args.generations if args.generations is not None else 6 if args.quick else 30
    middle = generations // 2

    print(
        f"AGENT on UAV collision avoidance: population {args.population}, "
        f"{generations} generations, seeds 0..{n_seeds - 1}"
    )
    print(
        f"{'seed':>4} {'R* gen 0':>9} {f'R* gen {middle}':>10} {f'impr {middle}':>8} "
        f"{'ceiling':>8} {'share':>6} {f'R* gen {generations}':>10} {'within 2%':>9} "
        f"{'gen 25%':>7} {'time s':>7}"
    )
    results = []
    improvements = []
    for seed in range(n_seeds):
        res = run_seed(seed, args.population, generations, args.memory)
        results.append(res)
        w = res.worst_case
        improvement = 100.0 * (w[0] - w[middle]) / w[0]
        improvements.append(improvement)
        ceiling = 100.0 * (w[0] - OPTIMUM) / w[0]
        share = 100.0 * (w[0] - w[middle]) / (w[0] - OPTIMUM) if w[0] > OPTIMUM else 100.0
        within = w[-1] <= OPTIMUM * 1.02
        first = next((g for g, x in enumerate(w) if x <= 0.75 * w[0]), None)
        print(
            f"{seed:>4} {w[0]:>9.3f} {w[middle]:>10.3f} {improvement:>7.1f}% "
            f"{ceiling:>7.1f}% {share:>5.0f}% {w[-1]:>10.3f} {'yes' if within else 'no':>9} "
            f"{'-' if first is None else first:>7} {res.seconds:>7.1f}",
            flush=True,
        )
    hits_15 = sum(i >= 25.0 for i in improvements)
    reachable = sum(100.0 * (r.worst_case[0] - OPTIMUM) / r.worst_case[0] >= 25.0 for r in results)
    hits_30 = sum(r.worst_case[-1] <= OPTIMUM * 1.02 for r in results)
    print(
        f"targets: mean improvement by generation {middle} {np.mean(improvements):.1f} % "
        f"(>= 25 % on {hits_15}/{n_seeds} seeds; {reachable} could reach it); "
        f"within 2 % of {OPTIMUM} m by generation {generations} on {hits_30}/{n_seeds}"
    )

    best = min(results, key=lambda r: (r.worst_case[-1], r.seed))
    problem = uav.UAVProblem()
    champ_test = problem.ranges([best.champion], uav.TEST_ANGLES)[0]
    init_test = problem.ranges([best.initial], uav.TEST_ANGLES)[0]

    def dc(x: np.ndarray) -> np.ndarray:
        return uav.oracle_policy(x, direction_change_only=True)

    dc_test = uav.required_detection_range(dc, uav.TEST_ANGLES)
    oracle_test = uav.required_detection_range(uav.oracle_policy, uav.TEST_ANGLES)
    print(f"\ntest angles (144 unseen), champion of seed {best.seed}:")
    print(f"{'policy':<34} {'train max':>9} {'test max':>9} {'test mean':>9} {'max lead s':>10}")
    train_dc = float(uav.required_detection_range(dc, uav.TRAINING_ANGLES).max())
    train_or = float(uav.required_detection_range(uav.oracle_policy, uav.TRAINING_ANGLES).max())
    for name, train, r in (
        ("AGENT champion", best.worst_case[-1], champ_test),
        ("best initial genome", best.worst_case[0], init_test),
        ("reference: best direction change", train_dc, dc_test),
        ("reference: range-adaptive oracle", train_or, oracle_test),
    ):
        mx, mean, lead = test_figures(r)
        print(f"{name:<34} {train:>9.3f} {mx:>9.3f} {mean:>9.3f} {lead:>10.3f}")
    print(f"champion: {len(best.champion.nodes)} nodes, {len(best.champion.edges)} edges")
    plot_fig6b(champ_test, init_test, dc_test, args.png)
    print(f"Fig. 6b written to {args.png}")


if __name__ == "__main__":
    main()
