"""The progressive multi-scenario fitness (paper section IV.A.1, Eq. 13)."""

from __future__ import annotations

import numpy as np


def progressive_fitness(rewards: np.ndarray, played: np.ndarray, n_scenarios: int) -> np.ndarray:
    """Eq. 13 with a floor that keeps early stopping from paying.

    ``F = (sum of the played scenarios' rewards + (N_s - N_p) min(0, worst played)) / N_s``:
    a skipped scenario counts 0 (Eq. 13 as written) unless the genome's worst played reward
    is negative, when it counts that. Eq. 13 taken literally would let a genome with
    negative rewards score better by being stopped earlier; with the floor, stopping never
    scores above playing every skipped scenario at the genome's worst played score.

    Args:
        rewards: ``(G, N_s)`` rewards, read where ``played``.
        played: ``(G, N_s)`` which scenarios each genome played (at least the first).
        n_scenarios: N_s.

    Returns:
        ``(G,)`` fitness.
    """
    r = np.where(played, rewards, 0.0)
    worst = np.where(played, rewards, np.inf).min(axis=1)
    skipped = n_scenarios - played.sum(axis=1)
    with np.errstate(invalid="ignore"):  # 0 skipped x -inf worst is masked out below
        floor = np.where(skipped > 0, skipped * np.minimum(0.0, worst), 0.0)
    return (r.sum(axis=1) + floor) / n_scenarios


def passes(
    rewards: np.ndarray, best: float, ratio: float = 0.8, negative: float = 1.25
) -> np.ndarray:
    """Whether each reward earns the next scenario (section IV.A.1): at least ``ratio F*``
    when ``F* >= 0`` and at least ``negative F*`` when ``F* < 0`` (the paper: 0.8 F* and
    1.2 F*; the default 1.25 = 1 / 0.8). ``F* = -inf`` (no reference) lets every reward
    pass."""
    threshold = ratio * best if best >= 0 else negative * best
    return np.asarray(rewards) >= threshold
