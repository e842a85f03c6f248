"""The two controllers over whole runs: are the tournament ratio and the mutation rates in
their working range, and do the networks stay their size?

For each problem (Acrobot-v1, MountainCarContinuous-v0, LunarLander-v3 at the settings of
``torchagent run PROBLEM --preset P``, the defaults unless ``--preset`` names another) and
seeds 0-4, one run; the script draws one figure per problem with the
median and the range over seeds of: best and mean fitness, the tournament ratio N_W / N_T
(Eq. 9), every controlled rate relative to its start (Eq. 11), D_t against D_d,t (Eq. 6-7,
as the controller sees them), and the mean nodes and edges per genome; and prints, per run,
the figures the controllers are judged by: the largest final rate over its start, mean
nodes at the last generation over the first, the share of generations the ratio sat at a
bound, the champion's training fitness and its mean over 100 test starts.

Each run is a JSON file under ``benchmarks/results/records/`` (made once, reused; shared with
``benchmarks/ablations.py``).

Run: ``python benchmarks/controllers.py [--problems acrobot ...] [--seeds 0 1 ...]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _runs import RESULTS, run  # noqa: E402

PROBLEMS = ("acrobot", "mountain_car", "lunar_lander")
RATES = ("weight", "add_edge", "add_node", "activation", "memory")


def judge(record: dict[str, Any]) -> dict[str, float]:
    """The controllers' figures of one run."""
    c = record["curves"]
    start = record["initial_rates"]
    ratio = np.asarray(c["selection/ratio"])
    lo, hi = record["ratio_bounds"]
    at_bound = np.isclose(ratio, lo) | np.isclose(ratio, hi)
    nodes = c["size/nodes_mean"]
    return {
        "max_rate_growth": max(c[f"rates/{r}"][-1] / start[r] for r in RATES),
        "nodes_growth": nodes[-1] / nodes[0],
        "ratio_at_bound": float(at_bound.mean()),
        "train": record["train_fitness"],
        "test": record.get("test_mean", float("nan")),
    }


def band(ax: Any, gens: np.ndarray, runs: list[list[float]], label: str, color: str) -> None:
    a = np.asarray(runs, dtype=np.float64)
    ax.fill_between(gens, np.nanmin(a, 0), np.nanmax(a, 0), color=color, alpha=0.2, lw=0)
    ax.plot(gens, np.nanmedian(a, 0), color=color, label=label)


def draw(problem: str, records: list[dict[str, Any]], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [r["curves"] for r in records]
    gens = np.arange(1, len(curves[0]["fitness/best"]) + 1)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8), constrained_layout=True)
    ax = axes[0, 0]
    band(ax, gens, [c["fitness/best"] for c in curves], "best", "C0")
    band(ax, gens, [c["fitness/mean"] for c in curves], "mean", "C1")
    ax.set(title="fitness (training)", xlabel="generation", ylabel="return per scenario")
    ax.legend()
    ax = axes[0, 1]
    band(ax, gens, [c["selection/ratio"] for c in curves], "N_W / N_T", "C2")
    lo, hi = records[0]["ratio_bounds"]
    ax.axhline(lo, color="grey", ls=":", lw=1)
    ax.axhline(hi, color="grey", ls=":", lw=1, label="bounds")
    ax.set(title="tournament ratio (Eq. 9)", xlabel="generation", ylabel="N_W / N_T")
    ax.legend()
    ax = axes[0, 2]
    for i, name in enumerate(RATES):
        start = [r["initial_rates"][name] for r in records]
        pairs = zip(records, start, strict=True)
        runs = [[v / s0 for v in r["curves"][f"rates/{name}"]] for r, s0 in pairs]
        band(ax, gens, runs, name, f"C{i}")
    ax.set(title="mutation rates (Eq. 11)", xlabel="generation", ylabel="rate / initial rate")
    ax.legend()
    ax = axes[1, 0]
    band(ax, gens, [c["diversity/controlled"] for c in curves], "D_t", "C3")
    band(ax, gens, [c["diversity/desired"] for c in curves], "D_d,t", "C4")
    ax.set(title="diversity (Eq. 6-7, as Eq. 9 sees it)", xlabel="generation", ylabel="MST length")
    ax.legend()
    ax = axes[1, 1]
    band(ax, gens, [c["size/nodes_mean"] for c in curves], "nodes", "C5")
    band(ax, gens, [c["size/edges_mean"] for c in curves], "edges", "C6")
    ax.set(title="network size", xlabel="generation", ylabel="mean per genome")
    ax.legend()
    ax = axes[1, 2]
    rows = [judge(r) for r in records]
    text = [f"{'seed':>4} {'rate x':>7} {'nodes x':>8} {'at bound':>9} {'train':>8} {'test':>8}"]
    for r, j in zip(records, rows, strict=True):
        text.append(
            f"{r['seed']:>4} {j['max_rate_growth']:>7.2f} {j['nodes_growth']:>8.2f} "
            f"{j['ratio_at_bound']:>9.0%} {j['train']:>8.1f} {j['test']:>8.1f}"
        )
    ax.axis("off")
    ax.text(0, 1, "\n".join(text), family="monospace", va="top", fontsize=10)
    ax.set_title("per seed: largest final rate / start, nodes last / first, ...")
    fig.suptitle(f"{problem}: median and range over seeds {[r['seed'] for r in records]}")
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(5)))
    parser.add_argument("--preset", default="default", help="default or paper")
    args = parser.parse_args(argv)
    for problem in args.problems:
        records = [run("records", problem, seed, preset=args.preset) for seed in args.seeds]
        print(f"\n{problem}:")
        head = ("seed", "max rate x", "nodes x", "at bound", "train", "test", "s")
        print(" ".join(f"{h:>{w}}" for h, w in zip(head, (4, 10, 8, 9, 9, 9, 6), strict=True)))
        for r in records:
            j = judge(r)
            print(
                f"{r['seed']:>4} {j['max_rate_growth']:>10.2f} {j['nodes_growth']:>8.2f} "
                f"{j['ratio_at_bound']:>9.0%} {j['train']:>9.2f} {j['test']:>9.2f} "
                f"{r['seconds']:>6.0f}"
            )
        png = RESULTS / f"controllers-{problem}-{args.preset}.png"
        draw(problem, records, png)
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
