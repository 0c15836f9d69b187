"""The one timing helper of the benchmarks.

``timed(fn, *args, reps=5)`` calls ``fn(*args)`` ``warmup`` times (the first call holds
any compilation, reported as ``first_s``), then ``reps`` times, each blocked until its
outputs are ready (``jax.block_until_ready``), and returns a :class:`Timing`.
With ``block_each=False`` the ``reps`` calls are dispatched back to back and blocked
once at the end (throughput of a pipelined device); ``times`` is then one mean.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import numpy as np

__all__ = ["Timing", "timed"]


@dataclasses.dataclass(frozen=True)
class Timing:
    """Wall seconds: ``first_s`` of the first warm-up call (compile + run), ``times`` of the
    timed calls (one mean per call batch when not blocked each)."""

    first_s: float
    times: np.ndarray

    @property
    def median(self) -> float:
        return float(np.median(self.times))

    @property
    def min(self) -> float:
        return float(np.min(self.times))

    def percentile(self, q: float) -> float:
        return float(np.percentile(self.times, q))


def timed(fn: Callable, *args, reps: int = 5, warmup: int = 1, block_each: bool = True) -> Timing:
    """Times ``fn(*args)`` (see the module docstring); ``reps`` >= 1, ``warmup`` >= 1."""
    first = None
    for _ in range(max(1, warmup)):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        first = time.perf_counter() - t0 if first is None else first
    if not block_each:
        t0 = time.perf_counter()
        out = None
        for _ in range(reps):
            out = fn(*args)
        jax.block_until_ready(out)
        return Timing(first, np.asarray([(time.perf_counter() - t0) / reps]))
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return Timing(first, np.asarray(ts))
