"""Checks shared by the batched environments (classic control and gymnasium.vector):
which copies a masked reset touches, the one-seed-per-copy rule, and which copies a
``keep`` retains."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
Bools = npt.NDArray[np.bool_]
Ints = npt.NDArray[np.int64]


def mask_rows(mask: Any, num_envs: int) -> npt.NDArray[np.intp]:
    """Indices of the copies a reset with ``mask`` touches (all when None).

    Raises:
        ValueError: ``mask`` is not a boolean array (or tensor) of shape ``(num_envs,)``.
    """
    if mask is None:
        return np.arange(num_envs)
    if hasattr(mask, "detach"):  # a torch tensor, possibly on a GPU
        mask = mask.detach().cpu().numpy()
    m = np.asarray(mask)
    if m.dtype != np.bool_ or m.shape != (num_envs,):
        raise ValueError(
            f"mask must be a boolean array of shape ({num_envs},), "
            f"got dtype {m.dtype} and shape {m.shape}"
        )
    return np.flatnonzero(m)


def check_seeds(
    seed: Sequence[int] | npt.ArrayLike, rows: npt.NDArray[np.intp], num_envs: int
) -> list[int]:
    """The seeds of the copies in ``rows``: ``seed`` holds one per copy or one per row.

    Raises:
        ValueError: a single int, a nested or wrongly sized sequence, or a seed that is not
            a non-negative int.
    """
    if isinstance(seed, int | np.integer):
        raise ValueError(f"seed must hold one int per env ({num_envs}), got the single int {seed}")
    arr = np.asarray(seed, dtype=object)
    if arr.ndim != 1:
        raise ValueError(f"seed must be a flat sequence of ints, got {seed!r}")
    values = list(arr)
    if len(values) == num_envs:
        values = [values[i] for i in rows]
    elif len(values) != len(rows):
        expected = str(num_envs)
        if len(rows) != num_envs:
            expected += f" (or {len(rows)}, one per masked env)"
        raise ValueError(f"got {len(values)} seeds, expected {expected}")
    out = []
    for s in values:
        if isinstance(s, bool | np.bool_) or not isinstance(s, int | np.integer) or s < 0:
            raise ValueError(f"each seed must be a non-negative int, got {s!r}")
        out.append(int(s))
    return out


def keep_rows(rows: Any, num_envs: int) -> npt.NDArray[np.intp]:
    """The copies a ``keep(rows)`` retains, checked: a non-empty, strictly increasing 1-D
    sequence of copy indices.

    Raises:
        ValueError: anything else, naming what is wrong.
    """
    if hasattr(rows, "detach"):
        rows = rows.detach().cpu().numpy()
    r = np.asarray(rows)
    if r.ndim != 1 or r.size == 0 or r.dtype.kind not in "iu":
        raise ValueError(
            f"keep needs a non-empty 1-D array of copy indices, got shape {r.shape} of {r.dtype}"
        )
    r = r.astype(np.intp)
    if r[0] < 0 or r[-1] >= num_envs or np.any(np.diff(r) <= 0):
        raise ValueError(
            f"keep needs strictly increasing copy indices in 0..{num_envs - 1}, "
            f"got {r[:10].tolist()}{' ...' if r.size > 10 else ''}"
        )
    return r
