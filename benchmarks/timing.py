"""The benchmarks' one timer: the median wall time of repeated calls."""

from __future__ import annotations

import statistics
import time

import torch


def median_seconds(fn, repeats: int) -> float:
    """Median wall time in seconds of ``repeats`` calls of ``fn()`` (warm up before calling this), each
    call's queued GPU work included."""
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        times.append(time.perf_counter() - began)
    return statistics.median(times)
