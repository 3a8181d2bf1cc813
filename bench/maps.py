"""Time a 100 x 100 stability chart with one worker and with every core, and the paradox sweep.

Run: ``.venv/bin/python bench/maps.py``. The chart is the README's: a support of stiffness
s = 200 moved along the column, 40 elements, 16 modes, windows searched up to p = 150. The
paradox sweep is the README's picture: 4 external damping values x (41 + 1) internal damping
values, first critical load of the damped reduced model. Each time is the best of ``REPEATS``
runs, and the load average is printed: on a shared machine the other processes decide what a
parallel run can gain.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from beck_monitor.engine.settings import ModelSettings
from beck_monitor.tools.maps.sweeps import Family, paradox_curves, stability_chart
from beck_monitor.tools.stability_map import DEFAULT_EXTERNAL_DAMPING, DEFAULT_GAMMA_RANGE

POSITIONS = 100
LOADS = 100
REPEATS = 3


def time_chart(workers: int) -> tuple[float, np.ndarray]:
    """Best wall time of ``REPEATS`` charts, s, and the chart's states."""
    family = Family('support', settings=ModelSettings(elements=40, modes=16, p_max=150.0))
    positions = np.linspace(0.0, 1.0, POSITIONS)
    best = float('inf')
    for _ in range(REPEATS):
        start = time.perf_counter()
        chart = stability_chart(family, positions, 200.0, LOADS, workers=workers)
        best = min(best, time.perf_counter() - start)
    return best, chart.states


def time_paradox() -> tuple[float, int]:
    """Best wall time of ``REPEATS`` paradox sweeps with one worker, s, and its engine runs."""
    gammas = np.geomspace(*DEFAULT_GAMMA_RANGE, 41)
    best = float('inf')
    for _ in range(REPEATS):
        start = time.perf_counter()
        curves = paradox_curves(gammas, DEFAULT_EXTERNAL_DAMPING)
        best = min(best, time.perf_counter() - start)
    return best, curves.loads.size + curves.undamped_loads.size


def main() -> int:
    cores = os.cpu_count() or 1
    print(
        f'stability chart {POSITIONS} positions x {LOADS} loads (s = 200, 16 modes, '
        f'p_max = 150), best of {REPEATS}; load average {os.getloadavg()[0]:.1f} on '
        f'{cores} cores'
    )
    serial, states = time_chart(1)
    print(f'  1 worker : {serial:6.2f} s  ({1e3 * serial / POSITIONS:.1f} ms per position)')
    parallel, same = time_chart(cores)
    print(f'  {cores} workers: {parallel:6.2f} s  (speed-up {serial / parallel:.2f}x)')
    if not np.array_equal(states, same):
        print('  the two charts differ', file=sys.stderr)
        return 1
    paradox, runs = time_paradox()
    print(
        f'paradox sweep, {runs} first critical loads (damped, 16 modes), 1 worker: '
        f'{paradox:6.2f} s  ({1e3 * paradox / runs:.1f} ms each)'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
