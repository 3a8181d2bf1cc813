"""Benchmark of the worst case over uncertain parameters (beck_monitor.engine.robust).

Prints figures (a markdown table, to paste into the README), it is not a test. The vehicle
is the default one (``params.DEFAULTS``: 6 m hull, 60 kg payload at mid-length on a
200 kN/m support following it), reduced model r = 16, N = 40. Each timed iteration is one
``vehicle_worst_case`` call from nothing (no cache between calls beyond the engine's cached
bare-beam modes), beside the nominal payload-path figure, rebuild + first critical load of
the same vehicle. Timings are medians over repetitions, with the count of full critical-load
searches and of eigenvalue problems solved (the latter do not depend on the machine).

Usage: ``python bench/robust.py [--quick]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import sys

from timing import median_ms  # bench/timing.py, beside this script

from beck_monitor.core import params
from beck_monitor.engine.model import build_model
from beck_monitor.engine.ranges import PhysicalRanges
from beck_monitor.engine.robust import vehicle_worst_case
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import critical_load

TARGET_MS = 50.0
SETTINGS = ModelSettings(elements=40, modes=16, p_max=150.0)
# Two-parameter boxes (SI) around the default vehicle, and the default box of the node.
BOXES = (
    (
        'internal damping time [0, 1 ms] x external damping [0, 500 N s/m^2]',
        PhysicalRanges(internal_damping_time=(0.0, 1e-3), external_damping=(0.0, 500.0)),
    ),
    (
        'internal damping time [0, 1 ms] x support stiffness [100, 300 kN/m]',
        PhysicalRanges(internal_damping_time=(0.0, 1e-3), support_stiffness=(1e5, 3e5)),
    ),
    (
        'internal damping time [0, 1 ms] x payload mass [30, 120 kg]',
        PhysicalRanges(internal_damping_time=(0.0, 1e-3), payload_mass=(30.0, 120.0)),
    ),
    (
        'internal damping time [0.1, 1 ms] x support stiffness [100, 300 kN/m]',
        PhysicalRanges(internal_damping_time=(1e-4, 1e-3), support_stiffness=(1e5, 3e5)),
    ),
    (
        "internal damping time [0, 1 ms] alone (the node's default box)",
        PhysicalRanges(internal_damping_time=(0.0, 1e-3)),
    ),
)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true', help='fewer repetitions')
    args, _ = parser.parse_known_args(argv)
    reps = 5 if args.quick else 30
    vehicle = params.vehicle_from(params.DEFAULTS)
    column = vehicle.column()
    # Warm the engine's caches (bare-beam modes) outside the timings.
    critical_load(build_model(column, SETTINGS.elements, SETTINGS.modes), SETTINGS.p_max)

    def nominal() -> object:
        return critical_load(
            build_model(column, SETTINGS.elements, SETTINGS.modes), SETTINGS.p_max
        )

    print(
        '## beck_monitor worst case over uncertain parameters'
        + (' (--quick)' if args.quick else '')
    )
    print()
    print(
        f'- Vehicle: params.DEFAULTS; reduced model r = {SETTINGS.modes}, '
        f'N = {SETTINGS.elements}, p_max = {SETTINGS.p_max:g}; {reps} repetitions each'
    )
    print(
        '- searches: full critical-load searches and small-damping limits; eigenvalue '
        'evaluations: every eigenvalue problem solved; CPU ms: this process only'
    )
    print()
    print(
        '| case | median ms | median CPU ms | searches | eigenvalue evaluations | worst kN | '
        'nominal kN | limit |'
    )
    print('|---|---:|---:|---:|---:|---:|---:|---|')
    median, cpu, result = median_ms(nominal, reps)
    print(
        f'| nominal: rebuild + first critical load | {median:.2f} | {cpu:.2f} | 1 | '
        f'{result.evaluations} | - | {vehicle.load_to_thrust(result.critical_load) / 1e3:.1f}'
        f' | - |'
    )
    status = 0
    two = []
    for name, ranges in BOXES:
        median, cpu, worst = median_ms(
            lambda ranges=ranges: vehicle_worst_case(vehicle, ranges, SETTINGS), reps
        )
        print(
            f'| {name} | {median:.1f} | {cpu:.1f} | {worst.result.searches} | '
            f'{worst.result.evaluations} | {worst.critical_thrust_n / 1e3:.1f} | '
            f'{worst.nominal_critical_thrust_n / 1e3:.1f} | {worst.result.limit or "-"} |'
        )
        if 'alone' not in name:
            two.append(median)
    print()
    met = max(two) <= TARGET_MS
    print(
        f'Two-parameter boxes: slowest median {max(two):.1f} ms (target {TARGET_MS:g} ms: '
        f'{"met" if met else "NOT met"}).'
    )
    return status


if __name__ == '__main__':
    sys.exit(main())
