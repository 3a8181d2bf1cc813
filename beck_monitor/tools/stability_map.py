"""Stability maps: the first critical load and the stability windows against a position.

``stability_map`` or ``python -m beck_monitor.tools.stability_map``. Three kinds of picture:

- ``curves``: the first critical load against the position of a support (or a point mass), one
  curve per support stiffness (or mass ratio), each point marked flutter or divergence. This is
  the source paper's result: a support moving towards the tip or stiffening turns the first
  instability from flutter into divergence.
- ``chart``: the (position, load) plane shaded by state for one stiffness (or mass ratio),
  rasterised from the stability windows up to p_max; it shows the windows and the loads where
  the column restabilises.
- ``paradox``: the first critical load of Beck's column against its internal (Kelvin-Voigt)
  damping on a log axis, one curve per external damping, with the undamped value marked: the
  destabilising paradox (20.05 undamped, 10.94 for any small internal damping).

Dimensionless by default (xi, p = P L^2 / EI, s = k_s L^3 / EI, mu = M / (m L)). With
``--params FILE`` (the node's parameter file) the axes are physical: payload position along
the hull in m, thrust in N, support stiffness in N/m, payload mass in kg; the support follows
the payload or stays put as the file says. Examples::

    stability_map curves --values 50,100,200,500,rigid --output doc/critical_load_curves.png
    stability_map chart --values 200 --count 100 --loads 100 --output doc/stability_chart.png
    stability_map curves --params config/monitor.yaml --sweep mass --values 30,60,120
    stability_map paradox --values 0,0.5,2,5 --output doc/paradox.png

Each picture is written as PNG with a CSV of the same data next to it. The computation lives in
``critical_load_curves``, ``stability_chart`` and ``paradox_curves`` (plain data, no
matplotlib).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
import sys
import time
from typing import TYPE_CHECKING

import numpy as np

from beck_monitor.core.params import load_params_file, model_settings_from, vehicle_from
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.tools import cli, cluster
from beck_monitor.tools.maps.csvfiles import write_chart_csv, write_curves_csv, write_paradox_csv
from beck_monitor.tools.maps.plots import plot_chart, plot_curves, plot_paradox
from beck_monitor.tools.maps.sweeps import (
    critical_load_curves,
    DEFAULT_CHART_VALUE,
    DEFAULT_VALUES,
    Family,
    KINDS,
    paradox_curves,
    stability_chart,
    SWEEPS,
)

if TYPE_CHECKING:
    pass


DEFAULT_OUTPUT = {
    'curves': 'critical_load_curves.png',
    'chart': 'stability_chart.png',
    'paradox': 'paradox.png',
}
DEFAULT_EXTERNAL_DAMPING = (0.0, 0.5, 2.0, 5.0)
DEFAULT_GAMMA_RANGE = (1e-6, 0.1)
# Internal damping of the paradox picture: a log axis over at most these decades.
GAMMA_LIMITS = (1e-8, 10.0)


def _values(text: str) -> list[float]:
    parts = text.split(',')
    if len(parts) > cli.MAX_VALUES:
        raise ValueError(f'--values takes at most {cli.MAX_VALUES} values, got {len(parts)}')
    out = []
    for part in parts:
        if part.strip().lower() in ('rigid', 'inf'):
            out.append(math.inf)
            continue
        value = cli.literal(part)
        if isinstance(value, str):
            raise ValueError(
                "--values takes numbers separated by commas ('rigid' for a rigid "
                f'support), got {cli.shown(part)}'
            )
        out.append(cli.number(value, '--values', 0.0))
    return out


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().split('x')
    if len(parts) != 2 or not all(part.strip().isdigit() for part in parts):
        raise ValueError(f'--size takes WIDTHxHEIGHT in pixels, got {cli.shown(text)}')
    width, height = (int(part) for part in parts)
    (w_low, h_low), (w_high, h_high) = cli.MIN_PIXELS, cli.MAX_PIXELS
    if not (w_low <= width <= w_high and h_low <= height <= h_high):
        raise ValueError(
            f'--size must be from {w_low}x{h_low} to {w_high}x{h_high}, got {cli.shown(text)}'
        )
    return width, height


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(
        prog='stability_map',
        description=(
            "Critical-load curves and stability charts of Beck's column against the position of a "
            'support or a point mass (or, with --params, of the payload along the hull), and the '
            'destabilising paradox: the first critical load against internal damping.'
        ),
    )
    parser.add_argument(
        'kind',
        nargs='?',
        choices=KINDS,
        default='curves',
        help='curves: first critical load per value; chart: states in the '
        '(position, load) plane for one value; paradox: first critical load '
        'against internal damping, one curve per external damping '
        '(default curves)',
    )
    parser.add_argument(
        '--sweep',
        choices=SWEEPS,
        default='support',
        help='vary a support (values: stiffnesses) or a mass (values: mass '
        'ratios, or payload masses in kg with --params); default support',
    )
    parser.add_argument(
        '--values',
        type=cli.argument(lambda text: _values(str(text))),
        default=None,
        metavar='V1,V2,...',
        help="stiffnesses s = k_s L^3/EI ('rigid' allowed) or mass ratios "
        'mu = M/(mL); N/m or kg with --params. Chart: one value. Paradox: '
        'external damping values c (default 0,0.5,2,5). Default support '
        '50,100,200,500,rigid (chart 200), mass 0.25,0.5,1,2 (chart 1); with '
        f"--params the file's value (curves: x0.5, x1, x2); at most "
        f'{cli.MAX_VALUES}',
    )
    parser.add_argument(
        '--range',
        type=float,
        nargs=2,
        default=None,
        metavar=('FROM', 'TO'),
        help='position range: xi, or m with --params (default the whole '
        'column); paradox: internal damping range (default 1e-6 0.1)',
    )
    parser.add_argument(
        '--count',
        type=cli.argument(lambda value: cli.integer(value, '--count', 2, cli.MAX_POSITIONS)),
        default=None,
        help='number of positions (default 61 for curves, 100 for a chart) or of damping '
        f'values (paradox, default 41); at most {cli.MAX_POSITIONS}',
    )
    parser.add_argument(
        '--loads',
        type=cli.argument(lambda value: cli.integer(value, '--loads', 2, cli.MAX_LOADS)),
        default=200,
        help=f'load rows of a chart (default 200, at most {cli.MAX_LOADS})',
    )
    parser.add_argument(
        '--p-max',
        type=cli.argument(
            lambda value: cli.number(value, '--p-max', 0.0, cli.MAX_P_MAX, low_open=True)
        ),
        default=None,
        help='largest dimensionless load P L^2/EI searched (default 150, or '
        f"the file's model.p_max; at most {cli.MAX_P_MAX:g})",
    )
    parser.add_argument(
        '--kappa',
        type=cli.argument(lambda value: cli.number(value, '--kappa', 0.0, cli.MAX_COEFFICIENT)),
        default=0.0,
        help='foundation stiffness k L^4/EI, dimensionless case (default 0)',
    )
    parser.add_argument(
        '--elements',
        type=cli.argument(lambda value: cli.integer(value, '--elements', 2, cli.MAX_ELEMENTS)),
        default=None,
        help=f'finite elements (default 40, at most {cli.MAX_ELEMENTS})',
    )
    # '' stands for the default (the file's model.modes, else 16); None is the full model.
    parser.add_argument(
        '--modes',
        type=cli.argument(lambda value: '' if value == '' else cli.modes(value, '--modes')),
        default='',
        metavar='R|full',
        help="modes of the reduced model; 0 or 'full': the full model (default 16)",
    )
    parser.add_argument(
        '--params', metavar='FILE', help="the node's YAML parameter file: physical axes (m, N)"
    )
    parser.add_argument(
        '--output',
        '-o',
        default=None,
        metavar='PNG',
        help='picture to write, with a .csv of the same data next to it '
        '(default critical_load_curves.png, stability_chart.png or '
        'paradox.png)',
    )
    parser.add_argument(
        '--size',
        type=cli.argument(lambda text: _size(str(text))),
        default=(900, 560),
        metavar='WxH',
        help='picture size in pixels (default 900x560)',
    )
    cluster.add_arguments(parser)
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser


def _check_values(family: Family, values: Sequence[float]) -> None:
    """Refuse values whose dimensionless stiffness or mass ratio is beyond the limits."""
    for value in values:
        if family.sweep == 'mass':
            if math.isinf(value):
                raise ValueError('--values: a mass cannot be rigid')
            ratio = (
                value
                if family.vehicle is None
                else value / (family.vehicle.mass_per_length * family.vehicle.length)
            )
            if ratio > cli.MAX_COEFFICIENT:
                raise ValueError(
                    f'--values {value:g}: mass ratio {ratio:g} is beyond {cli.MAX_COEFFICIENT:g}'
                )
        elif not math.isinf(value):
            v = family.vehicle
            stiffness = value if v is None else value * v.length**3 / v.bending_stiffness
            if stiffness > cli.MAX_SUPPORT_STIFFNESS:
                raise ValueError(
                    f'--values {value:g}: support stiffness s = {stiffness:g} is '
                    f"beyond {cli.MAX_SUPPORT_STIFFNESS:g}; use 'rigid'"
                )


def _family_from(args: argparse.Namespace) -> tuple[Family, list[float], tuple[float, float]]:
    """The family, values and position range asked for on the command line."""
    if args.params is not None:
        values = load_params_file(args.params)
        vehicle = vehicle_from(values)
        settings = cli.settings(args.elements, args.modes, args.p_max, model_settings_from(values))
        family = Family(args.sweep, vehicle=vehicle, settings=settings)
        cli.check_column(vehicle.column(), f'the vehicle of {args.params}')
        own = vehicle.support_stiffness if args.sweep == 'support' else vehicle.payload_mass
        if args.values is not None:
            chosen = args.values
        elif args.kind == 'chart' or own == 0.0 or math.isinf(own):
            chosen = [own]
        else:
            chosen = [0.5 * own, own, 2.0 * own]
        span = (0.0, vehicle.length)
    else:
        settings = cli.settings(args.elements, args.modes, args.p_max)
        family = Family(args.sweep, kappa=args.kappa, settings=settings)
        if args.values is not None:
            chosen = args.values
        elif args.kind == 'chart':
            chosen = [DEFAULT_CHART_VALUE[args.sweep]]
        else:
            chosen = list(DEFAULT_VALUES[args.sweep])
        span = (0.0, 1.0)
    _check_values(family, chosen)
    if args.kind == 'chart' and len(chosen) != 1:
        raise ValueError(f'a chart takes one value, got --values {len(chosen)} values')
    if args.range is not None:
        low, high = args.range
        if not (span[0] <= low < high <= span[1]):
            raise ValueError(
                f'--range must satisfy {span[0]:g} <= FROM < TO <= {span[1]:g}, '
                f'got {low:g} {high:g}'
            )
        span = (low, high)
    count = args.count or (61 if args.kind == 'curves' else 100)
    if args.kind == 'curves' and count * len(chosen) > cli.MAX_MAP_POINTS:
        raise ValueError(
            f'--count x values = {count * len(chosen)} engine runs, at most {cli.MAX_MAP_POINTS}'
        )
    damped = family.vehicle is not None and family.vehicle.column().damped
    # At most a mass and a support (a payload with its support) at once.
    cli.check_work(settings, 2, damped, count * len(chosen), first_only=args.kind == 'curves')
    return family, chosen, span


def _paradox_from(args: argparse.Namespace) -> tuple[np.ndarray, list[float], ModelSettings]:
    """Internal damping axis, external damping values and settings of a paradox picture."""
    if args.params is not None:
        raise ValueError('paradox is dimensionless: --params does not apply')
    if args.sweep != 'support':
        raise ValueError('paradox moves nothing along the column: --sweep does not apply')
    external = list(DEFAULT_EXTERNAL_DAMPING if args.values is None else args.values)
    for c in external:
        if c > cli.MAX_COEFFICIENT:
            raise ValueError(
                f'--values: external damping must be <= {cli.MAX_COEFFICIENT:g}, got {c:g}'
            )
    low, high = DEFAULT_GAMMA_RANGE if args.range is None else args.range
    if not (GAMMA_LIMITS[0] <= low < high <= GAMMA_LIMITS[1]):
        raise ValueError(
            f'--range (internal damping) must satisfy {GAMMA_LIMITS[0]:g} <= FROM '
            f'< TO <= {GAMMA_LIMITS[1]:g}, got {low:g} {high:g}'
        )
    count = args.count or 41
    if count > cli.MAX_GAMMA_COUNT:
        raise ValueError(f'--count must be <= {cli.MAX_GAMMA_COUNT} for paradox, got {count}')
    if (count + 1) * len(external) > cli.MAX_MAP_POINTS:
        raise ValueError(
            f'(--count + 1) x values = {(count + 1) * len(external)} engine runs, '
            f'at most {cli.MAX_MAP_POINTS}'
        )
    settings = cli.settings(args.elements, args.modes, args.p_max)
    cli.check_work(settings, 0, True, (count + 1) * len(external), first_only=True)
    return np.geomspace(low, high, count), external, settings


@cli.quiet_on_broken_pipe
def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        output = cli.check_output(
            DEFAULT_OUTPUT[args.kind] if args.output is None else args.output, '.png'
        )
        if args.kind == 'paradox':
            gammas, external, settings = _paradox_from(args)
        else:
            family, values, span = _family_from(args)
    except ValueError as error:
        parser.error(str(error))
    progress = None if args.quiet else sys.stderr
    start = time.perf_counter()
    csv_path = output.with_suffix('.csv')
    try:
        if args.kind == 'paradox':
            paradox = paradox_curves(
                gammas,
                external,
                kappa=args.kappa,
                settings=settings,
                workers=args.workers,
                progress=progress,
                scheduler=args.scheduler,
            )
            write_paradox_csv(paradox, csv_path)
            plot_paradox(paradox, output, args.size)
        elif args.kind == 'curves':
            positions = np.linspace(span[0], span[1], args.count or 61)
            curves = critical_load_curves(
                family,
                positions,
                values,
                workers=args.workers,
                progress=progress,
                scheduler=args.scheduler,
            )
            write_curves_csv(curves, csv_path)
            plot_curves(curves, output, args.size)
        else:
            positions = np.linspace(span[0], span[1], args.count or 100)
            chart = stability_chart(
                family,
                positions,
                values[0],
                args.loads,
                workers=args.workers,
                progress=progress,
                scheduler=args.scheduler,
            )
            write_chart_csv(chart, csv_path)
            plot_chart(chart, output, args.size)
    except OSError as error:
        parser.error(f'cannot write {error.filename}: {error.strerror}')
    except cluster.ClusterError as error:
        parser.error(str(error))
    except cli.ENGINE_ERRORS as error:
        parser.error(cli.engine_failure(error))
    sys.stdout.write(f'wrote {output} and {csv_path} in {time.perf_counter() - start:.1f} s\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
