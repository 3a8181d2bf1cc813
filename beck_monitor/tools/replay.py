"""Run the monitor over a rosbag2 file of its inputs, without DDS: ``replay``.

::

    replay --params config/monitor.yaml --bag flight_bag [--out timeline.csv]
        [--plot timeline.png] [--every 0.1] [--namespace /] [--json]

The bag is what ``ros2 bag record`` keeps of the node's inputs (read with ``rosbags``, no ROS
needed): ``thrust`` (std_msgs/msg/Float64, N), ``payload`` (geometry_msgs/msg/Inertia),
``payload_mass`` and ``payload_position`` (std_msgs/msg/Float64) and the accelerometer topics
of ``vibration.topics`` (sensor_msgs/msg/Imu), each the relative name under ``--namespace``.
The messages go to ``MonitorCore`` in the bag's order as the node hands them over, each at
its receive time (the bag's timestamp stands in for the node's steady clock), and the engine
work the core asks for (rebuilds, the window search, the worst cases, the identification of
the vibration window) runs at once, to completion, after each message and at each tick of the
node's check timer.

The engine is taken as instant. The work runs for real seconds while the bag's time stands
still, so each result appears at the bag time its inputs were complete: the timeline shows
the monitor as if its engine took no time, which the node, with its workers, is not (its
results come later by the time they take, and messages that arrive meanwhile are answered
with the older results).

Output: a timeline row every ``--every`` seconds of bag time and at every change of the state,
the situation or the identification row (``--out`` CSV, columns ``COLUMNS``; not-a-number as
``nan``), a picture of the critical thrusts against time with the changes of state (labelled
at the top) and of the identification row (at the bottom) marked (``--plot``), and a summary on
stdout (``--json``: one strict JSON object): messages per topic, those the monitor rejected
and why, topics ignored, identifications, the last outputs, the first time an identification
was in use.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass, field
import math
from pathlib import Path
import sys
from typing import Any, TextIO

from beck_monitor.core.params import load_params_file, RELATIVE_NAME
from beck_monitor.core.strict_json import dumps, strict
from beck_monitor.engine.quantities import significant
from beck_monitor.tools import cli

# numpy, rosbags, matplotlib and the monitor core load after the arguments are checked.

# Each input topic (relative name) and the message type the node subscribes it with.
INPUT_TYPES = {
    'thrust': 'std_msgs/msg/Float64',
    'payload': 'geometry_msgs/msg/Inertia',
    'payload_mass': 'std_msgs/msg/Float64',
    'payload_position': 'std_msgs/msg/Float64',
}
IMU_TYPE = 'sensor_msgs/msg/Imu'
COLUMNS = (
    'time_s',
    'thrust_n',
    'margin',
    'state',
    'critical_thrust_n',
    'critical_thrust_worst_n',
    'margin_worst',
    'critical_thrust_identified_n',
    'margin_identified',
    'situation',
    'identification',
    'level',
)
# s of bag time: the longest timeline step, far beyond any recording.
MAX_EVERY = 3600.0
# Rows of one timeline, at most: a day of bag at 10 rows per second, under a GiB in memory.
MAX_ROWS = 1_000_000
# Rejection reasons kept per topic (the count goes on).
KEPT_REASONS = 3


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(
        prog='replay',
        description="The monitor's margin, state and critical-thrust timeline over a "
        'rosbag2 file of its inputs, without DDS (the engine taken as instant).',
    )
    parser.add_argument(
        '--params', required=True, metavar='FILE', help="the node's YAML parameter file"
    )
    parser.add_argument(
        '--bag', required=True, metavar='DIR', help='rosbag2 directory (or its .mcap/.db3 file)'
    )
    parser.add_argument('--out', metavar='CSV', help='the timeline, as CSV')
    parser.add_argument('--plot', metavar='PNG', help='the critical thrusts against time, as PNG')
    parser.add_argument(
        '--every',
        type=cli.argument(lambda v: cli.number(v, '--every', 0.0, MAX_EVERY, low_open=True)),
        default=0.1,
        metavar='S',
        help='seconds of bag time between two timeline rows (besides a row at every change; '
        'default 0.1)',
    )
    parser.add_argument(
        '--namespace',
        default='/',
        metavar='NS',
        help="the node's namespace the bag's topics are under (default /: /thrust, ...)",
    )
    parser.add_argument('--json', action='store_true', help='print the summary as strict JSON')
    return parser


def _namespace(text: str) -> str:
    """``text`` as an absolute namespace without its trailing slash ('' for the root)."""
    name = text.strip()
    if not name.startswith('/'):
        name = '/' + name
    name = name.rstrip('/')
    if name and not RELATIVE_NAME.fullmatch(name[1:]):
        raise ValueError(f'--namespace must be a ROS namespace such as /v1, got {text!r}')
    return name


@dataclass(frozen=True)
class Row:
    """One timeline row: the outputs at ``time_s`` (s from the bag's start)."""

    time_s: float
    thrust_n: float
    margin: float
    state: str
    critical_thrust_n: float
    critical_thrust_worst_n: float
    margin_worst: float
    critical_thrust_identified_n: float
    margin_identified: float
    situation: str
    identification: str
    level: str

    def cells(self) -> list[str]:
        return [_cell(getattr(self, name)) for name in COLUMNS]

    @property
    def key(self) -> tuple[str, str, str]:
        """What a change row is written for."""
        return self.state, self.situation, self.identification


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else repr(value)
    return str(value)


@dataclass(frozen=True)
class Replay:
    """What a replay gives.

    Attributes
    ----------
    rows : tuple of Row
        The timeline, in time order.
    messages : dict
        Messages read per input topic (its relative name).
    ignored : dict
        Messages per bag topic the monitor does not take (another name, or an input's name
        with another type), with the type: ``{topic: {'type': ..., 'messages': n}}``.
    rejected : dict
        Messages the monitor rejected, per input topic: ``{'count': n, 'reasons': [...]}``
        (the first ``KEPT_REASONS`` reasons).
    vibration : dict
        The vibration window's counts (samples, late, duplicated, gaps, restarts).
    identifications : int
        Identifications the monitor made (failed ones too).
    first_identified_s : float
        Bag time (s from its start) an identification was first in use; NaN if never.
    duration_s : float
        Bag time from its start to its last message taken, s.
    last : Row or None
        The outputs after the last message.
    last_message : str
        The diagnostics summary after the last message.
    engine_errors : int
        Engine failures the monitor counted.
    """

    rows: tuple[Row, ...]
    messages: dict[str, int]
    ignored: dict[str, dict[str, Any]]
    rejected: dict[str, dict[str, Any]]
    vibration: dict[str, int]
    identifications: int
    first_identified_s: float
    duration_s: float
    last: Row | None
    last_message: str
    engine_errors: int

    def to_dict(self) -> dict[str, Any]:
        """The summary (all but the rows), JSON-ready but for non-finite floats."""
        return {
            'messages': dict(self.messages),
            'ignored_topics': dict(self.ignored),
            'rejected': dict(self.rejected),
            'vibration': dict(self.vibration),
            'identifications': self.identifications,
            'first_identified_s': self.first_identified_s,
            **(
                {'first_identified_s_reason': 'no identification was in use'}
                if math.isnan(self.first_identified_s)
                else {}
            ),
            'duration_s': self.duration_s,
            'rows': len(self.rows),
            'engine_errors': self.engine_errors,
            'last': None
            if self.last is None
            else strict({name: getattr(self.last, name) for name in COLUMNS}),
            'last_message': self.last_message,
        }


class BagError(ValueError):
    """A bag that cannot be replayed, in one line."""


@dataclass
class _Inputs:
    """The bag's connections the monitor takes, by kind."""

    handlers: dict[int, tuple[str, str]] = field(default_factory=dict)  # id -> (kind, name)
    ignored: dict[str, dict[str, Any]] = field(default_factory=dict)


def _inputs(connections: list[Any], namespace: str, vibration: tuple[str, ...]) -> _Inputs:
    wanted = {f'{namespace}/{name}': (name, kind) for name, kind in INPUT_TYPES.items()}
    for name in vibration:
        wanted[f'{namespace}/{name}'] = (name, IMU_TYPE)
    found = _Inputs()
    for connection in connections:
        topic, msgtype = connection.topic, connection.msgtype
        match = wanted.get(topic)
        if match is not None and match[1] == msgtype:
            found.handlers[connection.id] = (match[0], msgtype)
            continue
        entry = found.ignored.setdefault(topic, {'type': msgtype, 'messages': 0})
        entry['messages'] += int(getattr(connection, 'msgcount', 0) or 0)
    return found


def replay(
    values: dict[str, Any],
    bag: Path,
    every: float = 0.1,
    namespace: str = '',
) -> Replay:
    """Run ``MonitorCore`` over the bag's input messages; the engine taken as instant.

    Parameters
    ----------
    values : dict
        The node's parameters (``params.load_params_file``).
    bag : Path
        A rosbag2 directory.
    every : float
        Bag time between two timeline rows, s (a row is also written at every change of the
        state, the situation or the identification row).
    namespace : str
        The absolute namespace of the bag's input topics, '' for the root.

    Returns
    -------
    Replay

    Raises
    ------
    BagError
        A bag that cannot be read, or holds none of the monitor's inputs.
    """
    from rosbags.typesys import get_typestore, Stores

    from beck_monitor.core.monitor import Escalation, MonitorCore
    from beck_monitor.measure.records import open_bag, RecordError

    store = get_typestore(Stores.ROS2_JAZZY)
    vibration = tuple(values['vibration.topics'])
    try:
        reader = open_bag(bag)
    except RecordError as error:
        raise BagError(str(error)) from None
    try:
        inputs = _inputs(list(reader.connections), namespace, vibration)
        if not inputs.handlers:
            names = ', '.join(sorted(inputs.ignored)[:6]) or 'none'
            under = namespace or '/'
            raise BagError(
                f"the bag {bag} holds none of the monitor's inputs under the namespace "
                f'{under} (thrust, payload, payload_mass, payload_position'
                f'{", " + ", ".join(vibration) if vibration else ""} with their types); its '
                f'topics: {names}'
            )
        span = reader.duration / 1e9
        if span / every > MAX_ROWS:
            raise BagError(
                f'the timeline of {bag} ({significant(span, 4)} s at --every {every:g} s) would '
                f'pass {MAX_ROWS} rows: give a larger --every'
            )
        # The core's clock counts from the bag's start: bag times as seconds since the epoch
        # would keep only a fraction of a microsecond.
        start_ns = reader.start_time
        core = MonitorCore(values, now=0.0)
        hold = values['monitor.diagnostics_period']
        timeout = values['monitor.stale_timeout']
        # The node's stale check timer, whose ticks dispatch work and refresh the outputs.
        check = 0.1 if timeout == 0.0 else min(0.1, max(0.01, timeout / 4.0))
        sensors = {name: k for k, name in enumerate(vibration)}
        counts = dict.fromkeys((*INPUT_TYPES, *vibration), 0)
        rejected: dict[str, dict[str, Any]] = {}
        rows: list[Row] = []
        first_identified = math.nan

        def run_jobs(now: float) -> None:
            job = core.rebuild_job(now)
            while job is not None:
                result = job.run()
                core.commit(job, result, now)
                job = core.rebuild_job(now) if isinstance(result, Escalation) else None
            while (job := core.deferred_job(now, hold)) is not None:
                core.commit(job, job.run(), now)

        def row(now: float) -> Row:
            out = core.outputs(now)
            thrust = math.nan if core.thrust is None else core.thrust
            return Row(
                now,
                thrust,
                out.margin,
                out.state,
                out.critical_thrust,
                out.critical_thrust_worst,
                out.margin_worst,
                out.critical_thrust_identified,
                out.margin_identified,
                out.situation,
                out.identification,
                out.level.name,
            )

        def emit(now: float, tick: bool) -> None:
            nonlocal first_identified
            current = row(now)
            if math.isnan(first_identified) and not math.isnan(
                current.critical_thrust_identified_n
            ):
                first_identified = current.time_s
            if tick or not rows or current.key != rows[-1].key:
                if len(rows) >= MAX_ROWS:
                    raise BagError(
                        f'the timeline of {bag} passes {MAX_ROWS} rows: give a larger --every'
                    )
                rows.append(current)

        def take(name: str, kind: str, message: Any, now: float) -> str | None:
            if kind == IMU_TYPE:
                stamp = message.header.stamp
                return core.on_vibration(
                    sensors[name],
                    stamp.sec + 1e-9 * stamp.nanosec,
                    float(message.linear_acceleration.y),
                    now,
                )
            if name == 'thrust':
                return core.on_thrust(float(message.data), now)
            if name == 'payload':
                return core.on_payload(
                    now,
                    mass=float(message.m),
                    position=float(message.com.x),
                    rotary_inertia=float(message.iyy),
                )
            field_name = 'mass' if name == 'payload_mass' else 'position'
            return core.on_payload(now, **{field_name: float(message.data)})

        run_jobs(0.0)
        # Ticks are counted from the bag's start, so that no sum of steps drifts.
        next_row, next_check = 0, 1
        now = 0.0
        connections = [c for c in reader.connections if c.id in inputs.handlers]
        for connection, timestamp, raw in reader.messages(connections=connections):
            now = (timestamp - start_ns) / 1e9
            # The timer ticks before this message, each with what was known then.
            while True:
                row_at = round(next_row * every, 9)
                check_at = round(next_check * check, 9)
                at = min(row_at, check_at)
                if at > now:
                    break
                if check_at <= row_at:
                    run_jobs(check_at)
                    emit(check_at, tick=False)
                    next_check += 1
                else:
                    emit(row_at, tick=True)
                    next_row += 1
            name, kind = inputs.handlers[connection.id]
            counts[name] += 1
            try:
                message = store.deserialize_cdr(raw, kind)
                reason = take(name, kind, message, now)
            except Exception as error:  # noqa: B902 - a damaged message is one rejection
                reason = f'cannot decode the message: {_first_line(error)}'
            if reason is not None:
                entry = rejected.setdefault(name, {'count': 0, 'reasons': []})
                entry['count'] += 1
                if len(entry['reasons']) < KEPT_REASONS:
                    entry['reasons'].append(reason)
            run_jobs(now)
            emit(now, tick=False)
    except BagError:
        raise
    except Exception as error:  # noqa: B902 - a damaged bag fails inside rosbags
        raise BagError(f'cannot read the bag {bag}: {_first_line(error)}') from None
    finally:
        reader.close()
    last = row(now) if any(counts.values()) else None
    window = core.window
    return Replay(
        tuple(rows),
        counts,
        inputs.ignored,
        rejected,
        {} if window is None else {**window.counts, 'rejected': window.rejected},
        core.identifications,
        first_identified,
        now,
        last,
        core.outputs(now).message,
        core.engine_errors,
    )


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return (text.splitlines()[0] if text else type(error).__name__)[:200]


def write_csv(result: Replay, path: Path) -> None:
    """The timeline as CSV: a header of ``COLUMNS``, one line per row."""
    with open(path, 'w', encoding='utf-8', newline='') as handle:
        writer = csv.writer(handle, lineterminator='\n')
        writer.writerow(COLUMNS)
        for r in result.rows:
            writer.writerow(r.cells())


# Each kind of change: its colour, and where its labels sit (height in axes fraction, vertical
# alignment). State labels hang from the top and identification labels stand on the bottom,
# so two changes at the same time (a bag's first messages) do not write over each other.
_CHANGE_LABELS = {'state': ('C1', 1.0, 'top'), 'identification': ('C4', 0.0, 'bottom')}


def plot(result: Replay, path: Path) -> None:
    """Thrust and the critical thrusts against bag time, with the changes of state and of
    the identification row marked."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rows = result.rows
    t = [r.time_s for r in rows]
    figure, axes = plt.subplots(figsize=(11, 5))
    for name, label, style in (
        ('thrust_n', 'thrust', dict(color='k', lw=1.0)),
        ('critical_thrust_n', 'critical thrust', dict(color='C0')),
        ('critical_thrust_worst_n', 'worst case', dict(color='C3', ls=':')),
        ('critical_thrust_identified_n', 'identified', dict(color='C2', ls='--')),
    ):
        # inf (stable up to the searched load) has no place on the axis: left out as NaN.
        values = [getattr(r, name) if math.isfinite(getattr(r, name)) else math.nan for r in rows]
        axes.plot(t, [v / 1e3 for v in values], label=label, **style)
    marked: set[str] = set()
    for before, after in zip(rows, rows[1:]):
        for what, (colour, height, align) in _CHANGE_LABELS.items():
            if getattr(before, what) != getattr(after, what):
                axes.axvline(
                    after.time_s,
                    color=colour,
                    lw=0.7,
                    alpha=0.6,
                    label=None if what in marked else f'{what} changes',
                )
                marked.add(what)
                axes.annotate(
                    getattr(after, what),
                    (after.time_s, height),
                    xycoords=('data', 'axes fraction'),
                    xytext=(1.5, -2.0 if align == 'top' else 2.0),
                    textcoords='offset points',
                    rotation=90,
                    va=align,
                    fontsize=7,
                    color=colour,
                )
    axes.set_xlabel('bag time (s)')
    axes.set_ylabel('thrust (kN)')
    axes.set_title('replay (engine taken as instant)')
    # Beside the axes: inside, it would cover the labels at the top or the bottom.
    axes.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def _g(value: float, unit: str = '') -> str:
    if math.isnan(value):
        return 'none'
    if math.isinf(value):
        return 'beyond the searched range'
    return f'{significant(value, 5)}{unit}'


def print_text(result: Replay, out: TextIO) -> None:
    taken = ', '.join(f'{name} {n}' for name, n in result.messages.items() if n)
    out.write(f'replayed {_g(result.duration_s, " s")} of bag: {taken or "no message"}\n')
    for name, entry in result.rejected.items():
        out.write(f'rejected {entry["count"]} {name} message(s), first: {entry["reasons"][0]}\n')
    for topic, entry in result.ignored.items():
        out.write(f'ignored {topic} ({entry["type"]}, {entry["messages"]} messages)\n')
    if result.vibration:
        counts = ', '.join(f'{k} {v}' for k, v in result.vibration.items())
        out.write(f'vibration: {counts}\n')
        first = result.first_identified_s
        out.write(
            f'identifications: {result.identifications}; first in use at '
            f'{_g(first, " s") if math.isfinite(first) else "none"}\n'
        )
    last = result.last
    if last is not None:
        out.write(
            f'last: state {last.state}, margin {_g(last.margin)}, critical thrust '
            f'{_g(last.critical_thrust_n, " N")}, worst case '
            f'{_g(last.critical_thrust_worst_n, " N")}, identified '
            f'{_g(last.critical_thrust_identified_n, " N")}\n'
        )
        out.write(f'{last.level}: {result.last_message}\n')


@cli.quiet_on_broken_pipe
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    bag = Path(args.bag)
    if bag.suffix in ('.db3', '.mcap') and bag.is_file():
        bag = bag.parent
    if not bag.is_dir():
        parser.error(f'cannot read --bag {args.bag}: not a rosbag2 directory')
    try:
        namespace = _namespace(args.namespace)
        out_path = None if args.out is None else cli.check_output(args.out, '.csv', '--out')
        plot_path = None if args.plot is None else cli.check_output(args.plot, '.png', '--plot')
        values = load_params_file(args.params)
    except ValueError as error:
        parser.error(str(error))
    from threadpoolctl import threadpool_limits

    # One BLAS thread: the engine's many small decompositions gain nothing from more, and
    # the answers then do not depend on how the work was split.
    with threadpool_limits(limits=1, user_api='blas'):
        try:
            result = replay(values, bag, args.every, namespace)
        except cli.ENGINE_ERRORS as error:
            parser.error(cli.engine_failure(error))
    if not any(result.messages.values()):
        parser.error(f"the bag {args.bag} holds no message on the monitor's input topics")
    if out_path is not None:
        write_csv(result, out_path)
    if plot_path is not None:
        plot(result, plot_path)
    if args.json:
        sys.stdout.write(dumps(result.to_dict()) + '\n')
    else:
        print_text(result, sys.stdout)
    return 0


if __name__ == '__main__':
    sys.exit(main())
