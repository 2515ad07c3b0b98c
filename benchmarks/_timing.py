"""Timing helper shared by the benchmarks (scripts in this folder import it directly)."""
from __future__ import annotations

import time

import numpy as np


def per_call(fn, batch_time=0.01, batches=15):
    """(min, median) over batches of the mean seconds per call, after one warm-up call.
    The machine may be shared: the minimum is the capability, the median shows the
    interference."""
    fn()
    t0 = time.perf_counter()
    fn()
    n = max(1, int(batch_time / max(time.perf_counter() - t0, 1e-7)))
    ts = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        ts.append((time.perf_counter() - t0) / n)
    return min(ts), float(np.median(ts))
