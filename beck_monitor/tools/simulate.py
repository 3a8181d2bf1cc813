"""Simulated vibration records of a vehicle: ``simulate`` (``beck_monitor.measure.simulate``).

::

    simulate --params config/monitor.yaml --levels 0:300,2e5:300,3.5e5:300 \\
        --sensors 1.5,4,6 --output flight.csv

The vehicle is the parameter file's, with its damping values as the truth (or those given by
``--internal-damping-time`` and ``--external-damping``); the thrust follows the staircase of
``--levels`` (THRUST_N:DURATION_S, in order). The output is CSV (``.csv``) or, for any other
name, a rosbag2 directory of the node's ``thrust`` and ``acceleration`` topics.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import sys

from beck_monitor.core.params import load_params_file, vehicle_from
from beck_monitor.tools import cli

# Longest record simulated, s: a day of flight testing at most, and bounded memory.
MAX_DURATION = 86400.0
MAX_SENSORS = 16
MAX_RATE = 10000.0


def _levels(text: str) -> list[tuple[float, float]]:
    levels = []
    for part in text.split(','):
        pieces = part.split(':')
        if len(pieces) != 2:
            raise ValueError(f'--levels takes THRUST_N:DURATION_S,..., got {cli.shown(part)}')
        thrust = cli.number(
            cli.literal(pieces[0]), '--levels thrust', -cli.MAX_THRUST, cli.MAX_THRUST
        )
        duration = cli.number(
            cli.literal(pieces[1]), '--levels duration', 0.0, MAX_DURATION, low_open=True
        )
        levels.append((thrust, duration))
    if sum(d for _, d in levels) > MAX_DURATION:
        raise ValueError(f'--levels: at most {MAX_DURATION:g} s in all')
    return levels


def _sensors(text: str) -> tuple[float, ...]:
    parts = text.split(',')
    if len(parts) > MAX_SENSORS:
        raise ValueError(f'--sensors: at most {MAX_SENSORS} positions')
    return tuple(
        cli.number(cli.literal(p), '--sensors position', 0.0, low_open=True) for p in parts
    )


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(prog='simulate', description='Simulated accelerometer records of a hull.')
    parser.add_argument(
        '--params', required=True, metavar='FILE', help="the node's YAML parameter file"
    )
    parser.add_argument('--levels', required=True, metavar='P:T,...', help='thrust staircase, N:s')
    parser.add_argument(
        '--sensors', required=True, metavar='X,...', help='accelerometer positions, m'
    )
    parser.add_argument('--output', required=True, metavar='FILE', help='.csv, or a bag directory')
    parser.add_argument('--rate', default='200', help='sampling rate, Hz (default 200)')
    parser.add_argument(
        '--noise', default='0.05', help='sensor noise, fraction of RMS (default 0.05)'
    )
    parser.add_argument('--seed', default='0', help='random seed (default 0)')
    parser.add_argument('--internal-damping-time', default=None, help='true retardation time, s')
    parser.add_argument('--external-damping', default=None, help='true flow damping, N s/m^2')
    return parser


@cli.quiet_on_broken_pipe
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        levels = _levels(args.levels)
        sensors = _sensors(args.sensors)
        rate = cli.number(cli.literal(args.rate), '--rate', 0.0, MAX_RATE, low_open=True)
        noise = cli.number(cli.literal(args.noise), '--noise', 0.0, 10.0)
        seed = cli.integer(cli.literal(args.seed), '--seed', 0, 2**32 - 1)
        output = Path(args.output)
        if output.suffix.lower() == '.csv':
            cli.check_output(args.output, '.csv')
        elif output.exists():
            raise ValueError(f'--output {args.output!r} exists (a bag is a new directory)')
        elif not output.parent.is_dir():
            raise ValueError(f'--output directory {str(output.parent)!r} does not exist')
        values = load_params_file(args.params)
        vehicle = vehicle_from(values)
        changes = {}
        if args.internal_damping_time is not None:
            changes['retardation_time'] = cli.number(
                cli.literal(args.internal_damping_time), '--internal-damping-time', 0.0, 1.0
            )
        if args.external_damping is not None:
            changes['external_damping'] = cli.number(
                cli.literal(args.external_damping), '--external-damping', 0.0, 1e6
            )
        vehicle = dataclasses.replace(vehicle, **changes)
        for x in sensors:
            if x > vehicle.length:
                raise ValueError(f'--sensors: {x:g} m is off the hull (0 to {vehicle.length:g} m)')
        samples = sum(d for _, d in levels) * rate * len(sensors)
        if samples > 2e8:
            raise ValueError(f'the record would hold {samples:.3g} values, at most 2e8')
    except cli.ENGINE_ERRORS as error:
        parser.error(cli.engine_failure(error))
    from threadpoolctl import threadpool_limits

    from beck_monitor.measure.records import write_bag, write_csv
    from beck_monitor.measure.simulate import Level, simulate

    with threadpool_limits(limits=1, user_api='blas'):
        try:
            record = simulate(
                vehicle,
                [Level(p, d) for p, d in levels],
                sensors,
                rate_hz=rate,
                noise=noise,
                seed=seed,
            )
        except cli.ENGINE_ERRORS as error:
            parser.error(cli.engine_failure(error))
    comment = (
        f'simulated by beck_monitor: retardation time {vehicle.retardation_time:g} s, '
        f'external damping {vehicle.external_damping:g} N s/m^2, noise {noise:g}, seed {seed}'
    )
    if output.suffix.lower() == '.csv':
        write_csv(record, output, comment)
    else:
        write_bag(record, output)
    return 0


if __name__ == '__main__':
    sys.exit(main())
