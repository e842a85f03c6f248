"""The one place that compiles a plain-Python loop with numba, for the small kernels outside
:mod:`torchagent.nn._numba_kernels` (the rollout's bookkeeping, the classic-control steps,
the UAV segment distances).

Each function is written once, in the subset of Python numba compiles, and compiled on
first use with ``fastmath`` off (so the arithmetic is IEEE, in the written order) and no
on-disk cache (it would be written next to the source). numba is imported on the first
call, so that importing torchagent does not pay for it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


@functools.cache
def jit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` compiled by ``numba.njit`` (once per function)."""
    import numba

    return numba.njit(fastmath=False, cache=False, nogil=True)(fn)
