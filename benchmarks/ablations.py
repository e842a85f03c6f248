"""The paper's ablations (section IV), with the training fitness and the test score.

- Table II, Acrobot-v1: the diversity controller (K_D, Eq. 9) and the mutation-rate
  controller (K_I, Eq. 11) each on (0.1) or off (0), 4 settings x 10 seeds. The paper:
  both on -83.7 +- 24.4, both off -127.0 +- 49.5.
- Table III: memory nodes (Eq. 2) on and off on LunarLander-v3, Acrobot-v1 and
  MountainCarContinuous-v0, 10 seeds. The paper (on / off): 55.5 / 57.3, -83.7 / -111.4,
  99.0 / 99.1.

Every run uses the defaults of ``torchagent run PROBLEM`` but the setting it ablates, and
reports the training champion's fitness and the run champion's mean over 100 test starts
(:mod:`_runs`; mean +- std over seeds). Runs are JSON files under
``benchmarks/results/records/``, reused when present and made with today's defaults (the
runs at every default are ``benchmarks/controllers.py``'s too). The tables go to
``benchmarks/results/ablations.md`` and a picture to ``benchmarks/results/ablations.png``.
The committed Table II was measured before the test starts had their own seed range: its
"unseen" starts were 100 training-range seeds the runs never trained on.

Run: ``python benchmarks/ablations.py [--seeds 0 1 ...] [--tables 2 3]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _runs import RESULTS, mean_std, run  # noqa: E402

TABLE2 = {
    "K_D on, K_I on": {},
    "K_D off, K_I on": {"k_d": 0.0},
    "K_D on, K_I off": {"k_i": 0.0},
    "K_D off, K_I off": {"k_d": 0.0, "k_i": 0.0},
}
PAPER2 = {
    "K_D on, K_I on": "-83.7 +- 24.4",
    "K_D off, K_I off": "-127.0 +- 49.5",
}
TABLE3 = ("lunar_lander", "acrobot", "mountain_car")
PAPER3 = {
    "lunar_lander": ("55.5", "57.3"),
    "acrobot": ("-83.7", "-111.4"),
    "mountain_car": ("99.0", "99.1"),
}


def table2(seeds: list[int]) -> tuple[list[str], dict[str, list[dict[str, Any]]]]:
    runs = {name: [run("records", "acrobot", s, ch) for s in seeds] for name, ch in TABLE2.items()}
    lines = [
        "| Acrobot-v1 | training fitness | 100 test starts | the paper |",
        "|---|---|---|---|",
    ]
    for name, records in runs.items():
        lines.append(
            f"| {name} | {mean_std([r['train_fitness'] for r in records])} | "
            f"{mean_std([r['test_mean'] for r in records])} | {PAPER2.get(name, '-')} |"
        )
    return lines, runs


def table3(seeds: list[int]) -> tuple[list[str], dict[str, list[dict[str, Any]]]]:
    lines = [
        "| problem | memory on: training | on: test | memory off: training | off: test "
        "| the paper (on / off) |",
        "|---|---|---|---|---|---|",
    ]
    runs: dict[str, list[dict[str, Any]]] = {}
    for problem in TABLE3:
        on = [run("records", problem, s) for s in seeds]
        off = [run("records", problem, s, {"memory": False}) for s in seeds]
        runs[f"{problem} on"], runs[f"{problem} off"] = on, off
        cells = [
            mean_std([r[k] for r in rs]) for rs in (on, off) for k in ("train_fitness", "test_mean")
        ]
        paper = " / ".join(PAPER3[problem])
        lines.append(f"| {problem} | {' | '.join(cells)} | {paper} |")
    return lines, runs


def draw(groups: dict[str, list[dict[str, Any]]], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    problems = sorted({rs[0]["problem"] for rs in groups.values()})
    fig, axes = plt.subplots(1, len(problems), figsize=(5 * len(problems), 4.5), squeeze=False)
    for ax, problem in zip(axes[0], problems, strict=True):
        names = [n for n, rs in groups.items() if rs[0]["problem"] == problem]
        for i, name in enumerate(names):
            for k, (key, marker) in enumerate((("train_fitness", "o"), ("test_mean", "x"))):
                ys = [r[key] for r in groups[name]]
                xs = np.full(len(ys), i + (k - 0.5) * 0.25)
                ax.scatter(xs, ys, marker=marker, color=f"C{k}", label=key if i == 0 else None)
        ax.set_xticks(range(len(names)), [n.removeprefix(problem).strip() for n in names])
        ax.tick_params(axis="x", labelrotation=20)
        ax.set(title=problem, ylabel="return per episode")
        ax.legend(["training fitness", "mean over 100 test starts"])
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=list(range(10)))
    parser.add_argument("--tables", nargs="+", type=int, default=[2, 3])
    args = parser.parse_args(argv)
    out = ["# The paper's ablations, reproduced", ""]
    groups: dict[str, list[dict[str, Any]]] = {}
    if 2 in args.tables:
        lines, runs = table2(args.seeds)
        out += [f"## Table II: the controllers (seeds {args.seeds})", "", *lines, ""]
        groups.update({f"acrobot {k}": v for k, v in runs.items()})
    if 3 in args.tables:
        lines, runs = table3(args.seeds)
        out += [f"## Table III: memory nodes (seeds {args.seeds})", "", *lines, ""]
        groups.update(runs)
    text = "\n".join(out)
    print(text)
    (RESULTS / "ablations.md").write_text(text)
    draw(groups, RESULTS / "ablations.png")
    print(f"wrote {RESULTS / 'ablations.md'} and {RESULTS / 'ablations.png'}")


if __name__ == "__main__":
    main()
