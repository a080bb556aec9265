"""Timing helpers shared by the benchmark scripts (medians of repeated runs, one process)."""

from __future__ import annotations

import statistics
import time
from typing import Callable, Hashable, Mapping, TypeVar

K = TypeVar("K", bound=Hashable)


def median_rate(run: Callable[[], int], repeats: int = 5, min_time: float = 0.2) -> float:
    """Median of ``repeats`` measurements of items/second; ``run()`` does some work and returns its item count.

    Each measurement repeats ``run`` until at least ``min_time`` seconds have passed.
    """
    rates = []
    for _ in range(repeats):
        n = 0
        t0 = time.perf_counter()
        while True:
            n += run()
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        rates.append(n / dt)
    return statistics.median(rates)


def interleaved_median_rates(runs: Mapping[K, Callable[[], int]], repeats: int = 5,
                             min_time: float = 0.2) -> dict[K, float]:
    """Median items/second of every ``run`` in ``runs``, measured in ``repeats`` interleaved rounds (each round
    times every run once, for at least ``min_time`` s), so that a change of the machine's load during the
    benchmark moves all of them alike and their ratios stay comparable."""
    rates: dict[K, list[float]] = {k: [] for k in runs}
    for _ in range(repeats):
        for k, run in runs.items():
            rates[k].append(median_rate(run, 1, min_time))
    return {k: statistics.median(v) for k, v in rates.items()}


def fmt_rate(x: float) -> str:
    return f"{x:,.0f}"


def print_table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(header, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print("| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |")
