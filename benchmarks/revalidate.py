"""The recorded runs' champions on a second validation set: how a choice between settings
is checked without the test starts.

A default chosen by comparing settings must be chosen on starts no run was scored on and
that are not the test starts. A run's own validation score is no such measure (it picked
the champion, so it is biased upwards), and the test starts must not be looked at to
choose. This script plays each recorded champion (``benchmarks/results/<folder>/*.json``,
:mod:`_runs`) on ``STARTS`` starts of the validation range that no run validates on
(``VALIDATION_BASE + OFFSET + i``; runs validate on ``VALIDATION_BASE + i`` for ``i`` below
their ``validation_starts``, at most a few hundred) and prints, per group of records (the
settings they change), the mean return per seed, the mean over seeds and the starts at
the task's best return where one is given.

Run: ``python benchmarks/revalidate.py FOLDER PATTERN [PATTERN ...] [--best R]``, for
example ``python benchmarks/revalidate.py generalisation 'acrobot-*'``. Results are
printed and appended to ``benchmarks/results/revalidation.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _runs import RESULTS  # noqa: E402

from torchagent import registry  # noqa: E402
from torchagent.evaluation import EpisodicProblem  # noqa: E402
from torchagent.evaluation.seeds import VALIDATION_BASE  # noqa: E402
from torchagent.genome import Genome  # noqa: E402

OFFSET = 10_000
"""Where the second validation set starts in the validation range."""
STARTS = 500
"""Its size."""


def starts() -> list[int]:
    """The second validation set's seeds."""
    return [VALIDATION_BASE + OFFSET + i for i in range(STARTS)]


def score(record: dict[str, Any]) -> np.ndarray:
    """The record's run champion's returns on :func:`starts`, with the run's settings."""
    problem = registry.get(record["problem"]).build(record["settings"])
    assert isinstance(problem, EpisodicProblem)
    if problem.validation_starts > OFFSET:
        raise ValueError(f"{record['problem']}: the run validated on the second validation set")
    genome = Genome.from_dict(record["champion"])
    return problem.episode_returns(genome, starts())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", help="a results folder under benchmarks/results")
    parser.add_argument("patterns", nargs="+", help="file patterns in it, e.g. 'acrobot-*'")
    parser.add_argument("--best", type=float, default=None, help="the task's best return")
    args = parser.parse_args()
    folder = RESULTS / args.folder
    files = sorted({f for p in args.patterns for f in folder.glob(p + ".json")})
    if not files:
        raise SystemExit(f"no record matches {args.patterns} in {folder}")
    groups: dict[str, list[tuple[int, np.ndarray]]] = defaultdict(list)
    for f in files:
        record = json.loads(f.read_text())
        tag = ", ".join(f"{k}={v}" for k, v in sorted(record["changes"].items())) or "defaults"
        groups[f"{record['problem']}: {tag}"].append((int(record["seed"]), score(record)))
    lines = [
        f"## {args.folder}: {' '.join(args.patterns)}",
        "",
        f"Run champions on {STARTS} starts of the validation range no run validates on "
        f"(VALIDATION_BASE + {OFFSET} ..); mean return per seed"
        + (f" (starts at {args.best:g} in brackets)" if args.best is not None else ""),
        "",
        "| settings | mean over seeds | per seed |",
        "|---|---|---|",
    ]
    for name, rows in groups.items():
        rows.sort()
        cells = []
        for seed, returns in rows:
            cell = f"{seed}: {returns.mean():.1f}"
            if args.best is not None:
                cell += f" ({int((returns >= args.best).sum())})"
            cells.append(cell)
        mean = np.mean([r.mean() for _, r in rows])
        lines.append(f"| {name} | {mean:.1f} | {', '.join(cells)} |")
    text = "\n".join(lines) + "\n"
    print(text)
    out = RESULTS / "revalidation.md"
    head = "" if out.exists() else "# Recorded champions on a second validation set\n\n"
    with out.open("a") as fh:
        fh.write(head + text + "\n")


if __name__ == "__main__":
    main()
