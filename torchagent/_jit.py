"""The one place that compiles a plain-Python loop with numba, for the small kernels outside
:mod:`torchagent.nn._population_kernels` (the rollout's bookkeeping, the classic-control
steps, the UAV segment distances).

Each function is written once, in the subset of Python numba compiles, and compiled on
first use with ``fastmath`` off (so the arithmetic is IEEE, in the written order) and no
on-disk cache (it would be written next to the source). Without numba, :func:`jit` answers
None and the caller runs the function itself or a numpy equivalent.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


@functools.cache
def jit(fn: Callable[..., Any]) -> Callable[..., Any] | None:
    """``fn`` compiled by ``numba.njit`` (once per function), or None without numba."""
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a dependency of torchagent
        return None
    return numba.njit(fastmath=False, cache=False, nogil=True)(fn)
