"""The benchmarks' shared helpers: one timer (the median wall time of repeated calls) and one table printer."""

from __future__ import annotations

import statistics
import time

import torch


def device_label(device: str, threads: int) -> str:
    """The card's name for a CUDA device, else the CPU with its torch threads (for the printed headers)."""
    return torch.cuda.get_device_name(device) if torch.device(device).type == "cuda" else f"cpu, {threads} thread(s)"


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


def print_table(columns: list[str], rows: list[list]) -> None:
    """A markdown table of ``rows`` under ``columns`` (cells already formatted)."""
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for row in rows:
        print("| " + " | ".join(str(cell) for cell in row) + " |")
