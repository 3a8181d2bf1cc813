"""Learn the hull's damping from a vibration record: ``identify`` (``beck_monitor.measure``).

::

    identify --params config/monitor.yaml --record flight.csv [--json] [--plot out.png]

The vehicle is the parameter file's (its damping values are only the starting point); the
record is a CSV file (``time_s,thrust_n,accel_<position_m>,...``) or a rosbag2 directory of
the ``thrust`` and ``accelerometer_<i>`` topics (what ``simulate --publish`` sends). It
prints the modes identified in each segment of constant thrust, the fitted internal damping
time and external damping with their intervals, the updated critical thrust and its worst
case over the intervals, the flutter (or divergence) thrust extrapolated from the
measurement alone with its 5-95 % band (``extrapolated_kind`` says which), and whether model
and measurement agree.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
from typing import Any, TextIO

from beck_monitor.core.params import load_params_file, model_settings_from, vehicle_from
from beck_monitor.core.strict_json import dumps
from beck_monitor.engine.quantities import significant
from beck_monitor.tools import cli

# numpy, scipy and the measure layer load after the arguments are checked.


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(
        prog='identify',
        description="The hull's damping, critical thrust and flutter margin from a "
        'vibration record.',
    )
    parser.add_argument(
        '--params', required=True, metavar='FILE', help="the node's YAML parameter file"
    )
    parser.add_argument(
        '--record',
        required=True,
        metavar='FILE',
        help='CSV record (time_s,thrust_n,accel_<position_m>,...) or rosbag2 directory',
    )
    parser.add_argument('--json', action='store_true', help='print one strict JSON object')
    parser.add_argument(
        '--plot', metavar='PNG', help='stabilisation diagram and flutter margin, as PNG'
    )
    parser.add_argument(
        '--no-worst-case', action='store_true', help='skip the worst case over the intervals'
    )
    parser.add_argument(
        '--fit-foundation',
        action='store_true',
        help="fit the foundation stiffness too, to the natural frequencies (else the file's)",
    )
    return parser


def _g(value: float | None, digits: int = 5) -> str:
    if value is None or not math.isfinite(value):
        return 'none'
    return significant(value, digits)


# Segments left out are listed one by one up to this many; beyond, they are counted.
LISTED_LEFT_OUT = 5


def print_text(answer: dict[str, Any], out: TextIO) -> None:
    segments = answer['segments']
    # Times from the record's first segment: a bag's stamps are seconds since the epoch.
    origin = segments[0]['start_s'] if segments else 0.0
    left_out = [s for s in segments if not s['modes']]
    listed = len(left_out) <= LISTED_LEFT_OUT
    for s in segments:
        if not s['modes'] and not listed:
            continue
        out.write(
            f'segment at {_g(s["thrust_n"], 6)} N, {_g(s["start_s"] - origin, 6)} s into the '
            f'record, for {_g(s["duration_s"], 4)} s'
        )
        if not s['modes']:
            out.write(f': left out ({s.get("modes_reason", "")})\n')
            continue
        out.write('\n')
        for k, m in enumerate(s['modes']):
            if m['frequency_hz'] is None:
                out.write(f'  mode {k + 1}: not found ({m["frequency_hz_reason"]})\n')
                continue
            out.write(
                f'  mode {k + 1}: {_g(m["frequency_hz"])} Hz '
                f'(model {_g(m["model_frequency_hz"])}),'
                f' damping ratio {_g(m["damping_ratio"], 3)} +/- {_g(m["damping_std"], 2)},'
                f' MAC {m["mac"]:.3f}\n'
            )
    if not listed:
        seconds = sum(s['duration_s'] for s in left_out)
        out.write(
            f'{len(left_out)} segments left out, {_g(seconds, 4)} s of '
            f'{_g(sum(s["duration_s"] for s in segments), 4)} s (the first: '
            f'{left_out[0].get("modes_reason", "")}; --json lists each)\n'
        )
    ident = answer['identified']
    if ident is None:
        out.write(f'damping: not identified ({answer["identified_reason"]})\n')
    else:
        for key, unit in (
            ('internal_damping_time', 's'),
            ('external_damping', 'N s/m^2'),
            ('foundation_stiffness', 'N/m^2'),
        ):
            v = ident[key]
            if v is None:
                continue
            out.write(
                f'{key.replace("_", " ")}: {_g(v["value"], 4)} {unit} '
                f'({_g(v["low"], 3)} to {_g(v["high"], 3)})\n'
            )
    critical = answer['critical_thrust_n']
    out.write(
        'updated critical thrust: '
        + (
            f'{_g(critical, 6)} N ({answer["mode"]})'
            if critical is not None
            else f'none ({answer.get("critical_thrust_n_reason", "")})'
        )
        + '\n'
    )
    worst = answer['critical_thrust_worst_n']
    out.write(
        'worst case over the intervals: '
        + (
            f'{_g(worst, 6)} N'
            if worst is not None
            else f'none ({answer.get("critical_thrust_worst_n_reason", "")})'
        )
        + '\n'
    )
    extrapolated = answer['extrapolated_critical_thrust_n']
    if extrapolated is None:
        out.write(f'extrapolated critical thrust: none ({answer["extrapolated_reason"]})\n')
    else:
        out.write(
            f'extrapolated {answer["extrapolated_kind"]} thrust: {_g(extrapolated["value"], 5)} N'
            + (
                f' (5-95 % band {_g(extrapolated["low"], 4)} to {_g(extrapolated["high"], 4)} N)\n'
                if extrapolated['high'] is not None
                else f' (at least {_g(extrapolated["low"], 4)} N at 95 %: '
                f'{extrapolated["high_reason"]})\n'
            )
        )
    agreement = answer['model_agreement']
    error = agreement['worst_frequency_error']
    rule = (
        f'(tolerance {agreement["tolerance"]:.3g} relative and '
        f'{agreement["sigmas"]:g} standard deviations)'
    )
    if agreement['agrees'] is None:
        out.write(f'model and measurement cannot be compared: {agreement["agrees_reason"]}\n')
    elif agreement['agrees']:
        out.write(f'model and measurement agree: worst frequency error {error:.3%} {rule}\n')
    else:
        m = agreement['mismatch']
        out.write(
            f'model and measurement disagree: mode {m["mode"]} measured '
            f'{_g(m["measured_hz"], 4)} Hz +/- {_g(m["std_hz"], 2)}, model '
            f'{_g(m["model_hz"], 4)} Hz at {_g(m["thrust_n"], 6)} N {rule}\n'
        )


def plot(result: Any, path: Path) -> None:
    """Stabilisation diagram, flutter margin against thrust, and the critical thrusts."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 5))
    used = [s for s in result.segments if s.identified is not None]
    if used:
        top = max(used, key=lambda s: s.duration_s)
        poles = top.identified.poles
        left.scatter(
            poles.frequency_hz[~poles.stable],
            poles.order[~poles.stable],
            s=6,
            c='0.7',
            label='pole',
        )
        left.scatter(
            poles.frequency_hz[poles.stable],
            poles.order[poles.stable],
            s=8,
            c='C0',
            label='stable pole',
        )
        for m in top.identified.modes:
            if m.found:
                left.axvline(m.frequency_hz, color='C3', lw=0.8)
        left.set_title(f'stabilisation diagram at {top.thrust_n:.4g} N')
    left.set_xlabel('frequency (Hz)')
    left.set_ylabel('model order')
    left.legend(loc='lower right')
    e = result.extrapolation
    if len(e.thrusts):
        right.errorbar(e.thrusts, e.indicator, yerr=e.indicator_std, fmt='o', label='measured')
        if len(e.coefficients):
            span = max(
                [float(np.max(e.thrusts))]
                + [
                    v
                    for v in (e.value, e.high, result.critical_thrust_n)
                    if v and math.isfinite(v)
                ]
            )
            p = np.linspace(0.0, 1.1 * span, 200)
            right.plot(p, np.polyval(e.coefficients, p), label='fit')
        if e.value is not None:
            # A band open upwards runs to the plot's edge, and its label says it has no end.
            opened = e.high is None
            high = 1.1 * span if opened else e.high
            band = 'extrapolated band, open upwards' if opened else 'extrapolated band'
            right.axvspan(e.low, high, color='C1', alpha=0.2, label=band)
            right.axvline(e.value, color='C1', label='extrapolated')
            right.set_xlim(right=1.1 * span)
    if math.isfinite(result.critical_thrust_n):
        right.axvline(result.critical_thrust_n, color='C2', ls='--', label='updated model')
    if math.isfinite(result.worst_thrust_n):
        right.axvline(result.worst_thrust_n, color='C3', ls=':', label='worst case')
    right.axhline(0.0, color='k', lw=0.5)
    right.set_xlabel('thrust (N)')
    right.set_ylabel(
        'flutter margin ((rad/s)^4)' if e.kind == 'flutter' else 'frequency squared (Hz^2)'
    )
    right.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


@cli.quiet_on_broken_pipe
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    record_path = Path(args.record)
    if not record_path.exists():
        parser.error(f'cannot read --record {args.record}: no such file or directory')
    try:
        plot_path = None if args.plot is None else cli.check_output(args.plot, '.png', '--plot')
        values = load_params_file(args.params)
        vehicle = vehicle_from(values)
        settings = model_settings_from(values)
        cli.check_column(vehicle.column(), f'the vehicle of {args.params}')
    except cli.ENGINE_ERRORS as error:
        parser.error(cli.engine_failure(error))
    from threadpoolctl import threadpool_limits

    from beck_monitor.measure.identification import identify_record
    from beck_monitor.measure.records import read_record

    # One BLAS thread: the many small decompositions gain nothing from more, and lose much
    # on a shared machine.
    with threadpool_limits(limits=1, user_api='blas'):
        try:
            record = read_record(record_path)
            result = identify_record(
                vehicle,
                record,
                settings,
                worst_case=not args.no_worst_case,
                fit_foundation=args.fit_foundation,
                # The node's band and modes from the same file: both cut the levels and
                # identify alike.
                thrust_band=values['identification.thrust_band'],
                modes=values['identification.modes'],
            )
        except cli.ENGINE_ERRORS as error:
            parser.error(cli.engine_failure(error))
        except (OSError, RuntimeError) as error:
            parser.error(f'cannot identify from {args.record}: {error}')
    # The node's tolerance from the same file: both judge the model's agreement alike.
    answer = result.to_dict(values['identification.frequency_tolerance'])
    if plot_path is not None:
        plot(result, plot_path)
    if args.json:
        sys.stdout.write(dumps(answer) + '\n')
    else:
        from beck_monitor.core.strict_json import strict

        print_text(strict(answer), sys.stdout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
