"""Benchmark of the sensitivities of the first critical thrust (beck_monitor.engine.sensitivity).

Prints figures (a markdown table, to paste into doc/benchmarks.md), it is not a test. Each
timed iteration is one ``sensitivities`` call on a fresh copy of the vehicle (no cache beyond
the engine's cached bare-beam modes): the differences on its column and their view in SI.
Cases: the default vehicle (``params.DEFAULTS``), the same without payload and support (a
zero payload and support then stand in, and the published critical thrust is searched once
more) and the same with a retardation time of 0.1 ms (every answer checked on more modes).
Timings are medians over repetitions, with the count of first-instability answers.

Usage: ``python bench/sensitivity.py [--quick]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import dataclasses
import sys

from timing import median_ms  # bench/timing.py, beside this script

from beck_monitor.core import params
from beck_monitor.engine import sensitivity
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.vehicle import Vehicle

SETTINGS = ModelSettings(elements=40, modes=16, p_max=150.0)


def _counted(run: Callable[[], object]) -> int:
    """How many first-instability answers ``run`` asks for."""
    count = 0
    original = sensitivity.first_instability

    def counting(*args: object, **kwargs: object) -> object:
        nonlocal count
        count += 1
        return original(*args, **kwargs)  # type: ignore[arg-type]

    sensitivity.first_instability = counting  # type: ignore[assignment]
    try:
        run()
    finally:
        sensitivity.first_instability = original
    return count


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true', help='fewer repetitions')
    args, _ = parser.parse_known_args(argv)
    reps = 5 if args.quick else 30
    vehicle = params.vehicle_from(params.DEFAULTS)
    cases = (
        ('default vehicle', vehicle),
        (
            'no payload, no support',
            dataclasses.replace(vehicle, payload_mass=0.0, support_stiffness=0.0),
        ),
        ('retardation time 0.1 ms', dataclasses.replace(vehicle, retardation_time=1e-4)),
    )
    # Warm the engine's caches (bare-beam modes) outside the timings.
    sensitivity.sensitivities(vehicle, SETTINGS)
    print('## beck_monitor sensitivities' + (' (--quick)' if args.quick else ''))
    print()
    print(
        f'- reduced model r = {SETTINGS.modes}, N = {SETTINGS.elements}, '
        f'p_max = {SETTINGS.p_max:g}; {reps} repetitions each; CPU ms: this process only'
    )
    print()
    print('| case | median ms | median CPU ms | answers | dTc/dM N/kg | dTc/dx N/m |')
    print('|---|---:|---:|---:|---:|---:|')
    for name, case in cases:

        def run(case: Vehicle = case) -> object:
            return sensitivity.sensitivities(dataclasses.replace(case), SETTINGS)

        median, cpu, _ = median_ms(run, reps)
        result = sensitivity.sensitivities(case, SETTINGS)
        mass = result.d_critical_thrust_d_payload_mass.value
        position = result.d_critical_thrust_d_payload_position.value
        print(
            f'| {name} | {median:.1f} | {cpu:.1f} | {_counted(run)} | '
            f'{"-" if mass is None else f"{mass:.5g}"} | '
            f'{"-" if position is None else f"{position:.5g}"} |'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
