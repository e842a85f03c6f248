"""Adaptive tournament selection (paper section II.D).

A niche of ``m`` genomes that must produce ``n`` children fills a mating pool of ``2n``
parents from ``ceil(2n / N_W)`` tournaments: each tournament draws ``N_T`` distinct
entrants at random and sends its ``N_W`` fittest to the pool. The pool is shuffled and
read in consecutive pairs, one pair per child. N_W / N_T is the knob the diversity
controller (Eq. 9, :mod:`torchagent.adaptation`) turns: a higher ratio is a lower
selection pressure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _check_pair(n_t: int, n_w: int) -> None:
    if n_t < 1 or n_w < 1 or n_w > n_t:
        raise ValueError(f"need 1 <= N_W <= N_T, got N_T = {n_t}, N_W = {n_w}")


def _clean(fitness: np.ndarray | Sequence[float]) -> np.ndarray:
    f = np.asarray(fitness, dtype=np.float64)
    if f.ndim != 1:
        raise ValueError(f"fitness must be 1-D, got shape {f.shape}")
    # A failed evaluation (NaN) loses every comparison, like -inf.
    return np.where(np.isnan(f), -np.inf, f)


def _distinct_entrants(
    m: int, n_t: int, n_tournaments: int, rng: np.random.Generator
) -> np.ndarray:
    """``(n_tournaments, n_t)`` member indices, distinct within each row, every row uniform
    over the ``n_t``-subsets (in random order).

    Rows with a repeated index are drawn again (rejection); with ``m >= 2 n_t`` more than
    half the rows are accepted each round, and below that a per-row permutation is cheap.
    """
    if m < 2 * n_t:
        keys = rng.random((n_tournaments, m))
        return np.argsort(keys, axis=1, kind="stable")[:, :n_t]
    out = rng.integers(0, m, (n_tournaments, n_t))
    while True:
        s = np.sort(out, axis=1)
        bad = np.flatnonzero((s[:, 1:] == s[:, :-1]).any(axis=1))
        if bad.size == 0:
            return out
        out[bad] = rng.integers(0, m, (bad.size, n_t))


def tournament_select(
    fitness: np.ndarray | Sequence[float],
    n_t: int,
    n_w: int,
    n_offspring: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Parent pairs for ``n_offspring`` children by tournament selection (II.D).

    ``ceil(2 n_offspring / n_w)`` tournaments of ``min(n_t, m)`` distinct entrants each
    (``m = len(fitness)``; a niche smaller than N_T enters all its members); each sends its
    ``min(n_w, entrants)`` fittest to the mating pool (ties: the entrant drawn first, i.e.
    at random). The pool is cut to ``2 n_offspring``, shuffled and read in pairs. A pair
    may hold the same genome twice (then the child is a mutated copy).

    Args:
        fitness: ``(m,)`` fitness of the niche's genomes (higher is better; NaN loses).
        n_t: entrants per tournament, N_T >= 1.
        n_w: winners per tournament, 1 <= N_W <= N_T.
        n_offspring: children to make.
        rng: the run's generator.

    Returns:
        ``(n_offspring, 2)`` int64 indices into ``fitness``.

    Raises:
        ValueError: bad N_T / N_W, a negative ``n_offspring``, or children wanted from an
            empty niche.
    """
    _check_pair(n_t, n_w)
    f = _clean(fitness)
    m = len(f)
    if n_offspring < 0:
        raise ValueError(f"n_offspring must be >= 0, got {n_offspring}")
    if n_offspring == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if m == 0:
        raise ValueError("cannot select parents from an empty niche")
    entrants = min(n_t, m)
    winners = min(n_w, entrants)
    pool_size = 2 * n_offspring
    n_tournaments = math.ceil(pool_size / winners)
    idx = _distinct_entrants(m, entrants, n_tournaments, rng)
    # Stable sort on -fitness: among equals the earlier (random) draw wins.
    order = np.argsort(-f[idx], axis=1, kind="stable")[:, :winners]
    pool = np.take_along_axis(idx, order, axis=1).reshape(-1)[:pool_size]
    pool = pool[rng.permutation(pool_size)]
    return pool.reshape(n_offspring, 2).astype(np.int64)
