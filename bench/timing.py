"""Timing shared by the benchmarks that repeat one engine call (robust.py, sensitivity.py)."""

from __future__ import annotations

from collections.abc import Callable
import statistics
import time


def median_ms(run: Callable[[], object], reps: int) -> tuple[float, float, object]:
    """Median wall time and median CPU time of this process (ms), and the last result.

    On a shared machine the CPU time leaves out the waits for other processes."""
    wall, cpu = [], []
    result = None
    for _ in range(reps):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = run()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu), result
