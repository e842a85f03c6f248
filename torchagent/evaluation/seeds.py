"""Where the starts of an episodic run come from: training, validation and test seeds are
three disjoint ranges of reset seeds, by construction.

* **training** seeds (the scenarios of Eq. 13) are drawn from the run's generator in
  ``[0, 2**31 - 1)``, once per run (the paper's fixed scenarios) or once per generation
  (``schedule = "fresh"``);
* **validation** seeds are the fixed set ``VALIDATION_BASE + i``, ``i = 0 .. n - 1``: the
  few best genomes of every generation are scored on them and the best of those scores
  picks the run's champion;
* **test** seeds lie in ``[TEST_BASE, 2**32)``, never seen by a run in any way:
  ``torchagent eval`` and the benchmarks report them (:func:`held_out_seeds`).

A seed is any non-negative int to Gymnasium (``reset(seed=...)`` seeds a ``SeedSequence``),
so the ranges above ``2**31`` start episodes as well as the ones below.
"""

from __future__ import annotations

import numpy as np

TRAINING_END = 2**31 - 1
"""Training seeds are drawn in ``[0, TRAINING_END)``."""
VALIDATION_BASE = 2**31
"""The first validation seed."""
TEST_BASE = 2**31 + 2**30
"""The first test seed; test seeds are drawn in ``[TEST_BASE, 2**32)``."""
_TEST_END = 2**32


def training_seeds(rng: np.random.Generator, n: int) -> list[int]:
    """``n`` training scenario seeds drawn from the run's generator."""
    return [int(s) for s in rng.integers(0, TRAINING_END, n)]


def validation_seeds(n: int) -> list[int]:
    """The ``n`` validation seeds (the same for every run)."""
    if n < 0:
        raise ValueError(f"the number of validation starts must be >= 0, got {n}")
    return [VALIDATION_BASE + i for i in range(n)]


def held_out_seeds(n: int, seed: int = 0) -> list[int]:
    """``n`` distinct test seeds drawn from ``numpy.random.default_rng(seed)``: starts no
    run trains or validates on.

    Raises:
        ValueError: ``n < 1``.
    """
    if n < 1:
        raise ValueError(f"the number of test starts must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    out: list[int] = []
    taken: set[int] = set()
    while len(out) < n:
        s = int(rng.integers(TEST_BASE, _TEST_END))
        if s not in taken:
            taken.add(s)
            out.append(s)
    return out


def kind_of(seed: int) -> str:
    """``"training"``, ``"validation"`` or ``"test"``: the range a seed lies in (seeds
    between the validation set and TEST_BASE count as validation)."""
    if seed < VALIDATION_BASE:
        return "training"
    return "validation" if seed < TEST_BASE else "test"
