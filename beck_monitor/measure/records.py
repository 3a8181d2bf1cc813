"""Vibration records: lateral accelerations at hull positions with the thrust beside them.

Two file forms hold a record:

- **CSV**: a header line ``time_s,thrust_n,accel_<position_m>,...`` (``accel_1.5`` is an
  accelerometer 1.5 m from the clamped end), lateral acceleration in m/s^2, one line per
  sample; lines starting with ``#`` are comments.
- **rosbag2** (a directory, read and written with ``rosbags``, no ROS needed): the topics
  ``simulate --publish`` sends, so that a ``ros2 bag record`` of them is a record:
  ``thrust`` (``std_msgs/msg/Float64``, N, held until the next message) and one topic
  ``accelerometer_<i>`` (i = 0, 1, ...) per accelerometer (``sensor_msgs/msg/Imu``, one
  message per sample, the lateral acceleration in ``linear_acceleration.y``, the header stamp
  the sample's time, ``header.frame_id`` naming its position as ``accel_<position_m>``).
  Each sample takes the thrust last received before it (in the bag's receive order, so a
  record published faster than real time keeps its thrust steps at the right samples).

``check_record`` refuses what an identification cannot use (RecordError, one line naming
what is wrong), and ``segments`` cuts a record into pieces of constant thrust.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re
from typing import Any

import numpy as np

THRUST_TOPIC = 'thrust'
# One topic per accelerometer: accelerometer_0, accelerometer_1, ...
ACCELEROMETER_TOPIC = 'accelerometer_{}'
_TOPIC = re.compile(r'accelerometer_([0-9]+)$')
_COLUMN = re.compile(r'accel_([0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?)$')
# Sampling intervals may wander by this fraction of the median interval (clock jitter);
# a longer interval is a gap.
GAP_TOLERANCE = 0.5
# A segment of constant thrust ends where the thrust (its running median, below) leaves a
# band of this fraction of the prior's critical thrust around its value at the segment's
# first sample (the node's default ``identification.thrust_band``): a slow ramp is cut.
THRUST_BAND = 0.01
# The band is applied to the thrust's running median over this time (s): a thrust
# controller's jitter and a single wrong reading would otherwise leave the band around a
# first sample that happened to lie at the jitter's edge, and cut a level into thousands
# of pieces; a step stays where it is.
THRUST_SMOOTHING_S = 1.0
# Samples of a piece ``level_starts`` looks at one by one before it looks at stretches.
_SCALAR = 16
# Fewer samples than this in a record cannot hold a mode.
MIN_SAMPLES = 64
# A channel whose largest magnitude is reached by more than this fraction of its samples is
# clipped (a saturated sensor's flat tops).
CLIPPED_FRACTION = 0.01


class RecordError(ValueError):
    """A record that cannot be used, with the reason in one line."""


@dataclass(frozen=True)
class Record:
    """Accelerations (m/s^2) at hull positions, sampled at common times, with the thrust.

    Attributes
    ----------
    time_s : ndarray
        Sample times, s, increasing.
    thrust_n : ndarray
        Thrust at each sample, N.
    positions_m : tuple of float
        Accelerometer positions, m from the clamped end, one per column of ``accel``.
    accel : ndarray
        Lateral accelerations, shape (samples, sensors), m/s^2.
    """

    time_s: np.ndarray
    thrust_n: np.ndarray
    positions_m: tuple[float, ...]
    accel: np.ndarray

    @property
    def rate_hz(self) -> float:
        """Sampling rate from the median interval, Hz."""
        return 1.0 / float(np.median(np.diff(self.time_s)))

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0]) + 1.0 / self.rate_hz

    def columns(self) -> list[str]:
        return ['time_s', 'thrust_n'] + [column_name(x) for x in self.positions_m]


def column_name(position_m: float) -> str:
    """The CSV column of an accelerometer at ``position_m`` m: ``accel_1.5``."""
    return f'accel_{position_m:g}'


def position_of(name: str) -> float | None:
    """The position (m) in a column name ``accel_<position_m>``; None for another name."""
    match = _COLUMN.match(name.strip())
    return float(match.group(1)) if match else None


def check_record(record: Record) -> Record:
    """``record`` if an identification can use it; RecordError saying why not."""
    time, thrust, accel = record.time_s, record.thrust_n, record.accel
    if accel.ndim != 2 or accel.shape[1] == 0:
        raise RecordError('the record has no accelerometer column (accel_<position_m>)')
    if len(time) < MIN_SAMPLES:
        raise RecordError(f'the record is too short: {len(time)} samples, at least {MIN_SAMPLES}')
    for name, values in (('time_s', time), ('thrust_n', thrust)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise RecordError(f'{name} is not a finite number at sample {bad[0] + 1}')
    bad = np.argwhere(~np.isfinite(accel))
    if bad.size:
        row, col = bad[0]
        raise RecordError(
            f'{column_name(record.positions_m[col])} is not a finite number at sample {row + 1}'
        )
    steps = np.diff(time)
    back = np.flatnonzero(steps <= 0.0)
    if back.size:
        raise RecordError(
            f'time goes backwards or stands still at sample {back[0] + 2} '
            f'({time[back[0]]:g} s then {time[back[0] + 1]:g} s)'
        )
    interval = float(np.median(steps))
    gaps = np.flatnonzero(np.abs(steps - interval) > GAP_TOLERANCE * interval)
    if gaps.size:
        k = gaps[0]
        raise RecordError(
            f'the sampling is uneven at {time[k]:g} s: {steps[k]:g} s between samples where '
            f'the record samples every {interval:g} s (a gap, or a changed rate)'
        )
    check_channels(accel, record.positions_m)
    return record


def check_channels(accel: np.ndarray, positions_m: tuple[float, ...]) -> None:
    """RecordError naming the first channel of ``accel`` (samples x sensors at
    ``positions_m``) that is constant or clipped."""
    for col, x in enumerate(positions_m):
        channel = accel[:, col]
        name = column_name(x)
        if np.ptp(channel) == 0.0:
            raise RecordError(f'{name} is constant: no vibration to identify')
        top = np.max(np.abs(channel))
        at_top = np.abs(channel) >= top * (1.0 - 1e-9)
        # A short piece has one sample at its top that is more than 1 % of it: clipping is
        # a flat top, several samples at one magnitude.
        if np.count_nonzero(at_top) > max(CLIPPED_FRACTION * len(channel), 2):
            raise RecordError(
                f'{name} is clipped: {np.mean(np.abs(channel) >= top):.1%} of its samples sit '
                f'at its largest magnitude {top:g} m/s^2 (a saturated sensor)'
            )


@dataclass(frozen=True)
class Segment:
    """A piece of a record at constant thrust."""

    thrust_n: float
    start_s: float
    accel: np.ndarray
    rate_hz: float

    @property
    def duration_s(self) -> float:
        return self.accel.shape[0] / self.rate_hz


def level_starts(
    thrust: np.ndarray, band_n: float, smoothing: int = 1, breaks: np.ndarray | None = None
) -> list[int]:
    """The first index of each piece of constant thrust: a piece ends where the running
    median of ``smoothing`` samples of the thrust leaves the band of ``band_n`` (N) around
    its value at the piece's first sample, or where ``breaks`` (bool, one per sample) marks
    a sample that must start a piece (a gap before it; the median does not reach across)."""
    from scipy.ndimage import median_filter

    thrust = np.asarray(thrust, dtype=float)
    n = len(thrust)
    if n == 0:
        return [0]
    cuts = [0] + ([] if breaks is None else (np.flatnonzero(breaks[1:]) + 1).tolist())
    level = thrust.copy()
    size = max(1, int(smoothing)) | 1  # odd: centred
    if size > 1:
        for a, b in zip(cuts, cuts[1:] + [n]):
            level[a:b] = median_filter(thrust[a:b], size=size, mode='mirror')
    # The first samples of a piece one by one (a narrow band cuts short pieces), then
    # stretches of doubling length: the work is that of one pass over the samples, however
    # long or short the pieces.
    values = level.tolist()
    cut = None if breaks is None else np.asarray(breaks, dtype=bool).tolist()
    starts = [0]
    start = 0
    while True:
        found = None
        centre = values[start]
        lo = min(n, start + 1 + _SCALAR)
        for k in range(start + 1, lo):
            if abs(values[k] - centre) > band_n or (cut is not None and cut[k]):
                found = k
                break
        width = 64
        while lo < n and found is None:
            hi = min(n, lo + width)
            out = np.abs(level[lo:hi] - centre) > band_n
            if breaks is not None:
                out |= breaks[lo:hi]
            hit = np.flatnonzero(out)
            if hit.size:
                found = lo + int(hit[0])
            lo, width = hi, 2 * width
        if found is None:
            return starts
        starts.append(found)
        start = found


def segments(record: Record, band_n: float) -> list[Segment]:
    """The pieces of ``record`` at constant thrust, in order (``level_starts`` over
    ``THRUST_SMOOTHING_S``; the node's band is ``THRUST_BAND`` of the prior's critical
    thrust), each at its median thrust."""
    thrust = record.thrust_n
    starts = level_starts(thrust, band_n, round(THRUST_SMOOTHING_S * record.rate_hz))
    ends = starts[1:] + [len(thrust)]
    rate = record.rate_hz
    return [
        Segment(float(np.median(thrust[a:b])), float(record.time_s[a]), record.accel[a:b], rate)
        for a, b in zip(starts, ends)
    ]


# -- CSV -------------------------------------------------------------------------------------


def write_csv(record: Record, path: str | Path, comment: str = '') -> None:
    """Write ``record`` as CSV (the header line, then one line per sample)."""
    table = np.column_stack([record.time_s, record.thrust_n, record.accel])
    # Times in full: nine digits of a stamp from the epoch (1.7e9 s) are whole seconds.
    formats = ['%.17g'] + ['%.9g'] * (table.shape[1] - 1)
    with open(path, 'w', encoding='utf-8') as handle:
        for line in comment.splitlines():
            handle.write(f'# {line}\n')
        handle.write(','.join(record.columns()) + '\n')
        np.savetxt(handle, table, delimiter=',', fmt=formats)


def read_csv(path: str | Path) -> Record:
    """Read a CSV record; RecordError for a file that is not one."""
    try:
        with open(path, encoding='utf-8') as handle:
            lines = [line for line in handle if line.strip() and not line.startswith('#')]
    except OSError as error:
        raise RecordError(f'cannot read {path}: {error.strerror}') from None
    except UnicodeDecodeError:
        raise RecordError(f'{path} is not UTF-8 text') from None
    if not lines:
        raise RecordError(f'{path} holds no header line (time_s,thrust_n,accel_<position_m>,...)')
    header = [name.strip() for name in lines[0].split(',')]
    positions = _positions(header, str(path))
    try:
        table = np.loadtxt(lines[1:], delimiter=',', ndmin=2)
    except ValueError as error:
        # numpy's advice (``usecols``) is for its own callers, not for a record's.
        text = str(error).splitlines()[0].split('; use `usecols`')[0]
        raise RecordError(f'{path}: {text[:160]}') from None
    if table.shape[0] == 0:
        raise RecordError(f'{path} holds no samples')
    if table.shape[1] != len(header):
        raise RecordError(
            f'{path}: the data have {table.shape[1]} fields, the header {len(header)}'
        )
    order = [header.index('time_s'), header.index('thrust_n')]
    accel_cols = [i for i, name in enumerate(header) if name.startswith('accel_')]
    return Record(table[:, order[0]], table[:, order[1]], positions, table[:, accel_cols])


def _positions(header: list[str], where: str) -> tuple[float, ...]:
    for needed in ('time_s', 'thrust_n'):
        if header.count(needed) != 1:
            raise RecordError(
                f'{where}: the header needs one {needed} column, has {header.count(needed)} '
                '(time_s,thrust_n,accel_<position_m>,...)'
            )
    positions = []
    for name in header:
        if name in ('time_s', 'thrust_n'):
            continue
        x = position_of(name)
        if x is None:
            raise RecordError(
                f'{where}: unknown column {name[:40]!r} (known: time_s, thrust_n, '
                'accel_<position_m>)'
            )
        positions.append(x)
    if not positions:
        raise RecordError(f'{where}: no accelerometer column (accel_<position_m>)')
    if len(set(positions)) != len(positions):
        raise RecordError(f'{where}: two accelerometer columns at one position')
    return tuple(positions)


# -- rosbag2 ---------------------------------------------------------------------------------


def _typestore():
    from rosbags.typesys import get_typestore, Stores

    return get_typestore(Stores.ROS2_JAZZY)


def imu_fields(position_m: float, value: float) -> dict:
    """The fields of the ``sensor_msgs/msg/Imu`` of one sample (all but the stamp): the
    lateral acceleration in ``linear_acceleration.y``, the position in ``header.frame_id``,
    orientation and angular velocity marked as not measured (REP 145: -1 in the first
    element of their covariance)."""
    unknown = [0.0] * 9
    unknown[0] = -1.0
    return {
        'frame_id': column_name(position_m),
        'orientation': (0.0, 0.0, 0.0, 1.0),
        'orientation_covariance': unknown,
        'angular_velocity_covariance': unknown,
        'linear_acceleration': (0.0, float(value), 0.0),
    }


def thrust_messages(record: Record, rate_hz: float = 20.0) -> np.ndarray:
    """The samples at which a held ``thrust`` stream publishes: every ``1 / rate_hz`` s (a
    stream the node keeps fresh) and at every change."""
    t = record.time_s - record.time_s[0]
    tick = np.floor(t * rate_hz + 1e-9)
    new_tick = np.concatenate([[True], np.diff(tick) > 0])
    change = np.concatenate([[True], np.diff(record.thrust_n) != 0.0])
    return np.flatnonzero(new_tick | change)


def write_bag(
    record: Record, path: str | Path, thrust_rate_hz: float = 20.0, origin_s: float = 1.0
) -> None:
    """Write ``record`` as a rosbag2 directory of the topics ``simulate --publish`` sends
    (``thrust`` held at ``thrust_rate_hz`` and at every change; one ``accelerometer_<i>``
    topic per sensor), each message stamped and received at its sample's time plus
    ``origin_s`` (s): a stamp of zero is an unset stamp, which the monitor refuses."""
    from rosbags.rosbag2 import Writer

    store = _typestore()
    types = store.types
    header_t, stamp_t = types['std_msgs/msg/Header'], types['builtin_interfaces/msg/Time']
    vector_t, quat_t = types['geometry_msgs/msg/Vector3'], types['geometry_msgs/msg/Quaternion']
    imu_t, float_t = types['sensor_msgs/msg/Imu'], types['std_msgs/msg/Float64']
    fields = [imu_fields(x, 0.0) for x in record.positions_m]
    thrust_at = set(thrust_messages(record, thrust_rate_hz).tolist())
    with Writer(path, version=9) as writer:
        thrust_c = writer.add_connection(f'/{THRUST_TOPIC}', float_t.__msgtype__, typestore=store)
        accel_c = [
            writer.add_connection(
                f'/{ACCELEROMETER_TOPIC.format(i)}', imu_t.__msgtype__, typestore=store
            )
            for i in range(len(record.positions_m))
        ]
        for k, t in enumerate(record.time_s):
            ns = int(round((float(t) + origin_s) * 1e9))
            if k in thrust_at:
                message = float_t(float(record.thrust_n[k]))
                writer.write(thrust_c, ns, store.serialize_cdr(message, float_t.__msgtype__))
            stamp = stamp_t(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            for connection, f, value in zip(accel_c, fields, record.accel[k]):
                unknown = np.array(f['orientation_covariance'])
                message = imu_t(
                    header=header_t(stamp=stamp, frame_id=f['frame_id']),
                    orientation=quat_t(*f['orientation']),
                    orientation_covariance=unknown,
                    angular_velocity=vector_t(0.0, 0.0, 0.0),
                    angular_velocity_covariance=unknown,
                    linear_acceleration=vector_t(0.0, float(value), 0.0),
                    linear_acceleration_covariance=np.zeros(9),
                )
                writer.write(connection, ns, store.serialize_cdr(message, imu_t.__msgtype__))


def open_bag(path: str | Path) -> Any:
    """A rosbags ``Reader`` of the rosbag2 directory ``path``, open; RecordError naming what
    is wrong with one that cannot be read."""
    from rosbags.rosbag2 import Reader

    where = Path(path)
    if where.is_dir() and not (where / 'metadata.yaml').is_file():
        raise RecordError(
            f'cannot read the bag {path}: no metadata.yaml in it (a rosbag2 directory, as '
            f'ros2 bag record writes it, holds one)'
        )
    try:
        reader = Reader(path)
        reader.open()
    except Exception as error:  # noqa: B902 - rosbags raises its own types for a bad bag
        raise RecordError(
            f'cannot read the bag {path}: {str(error).splitlines()[0][:200]}'
        ) from None
    return reader


def read_bag(path: str | Path) -> Record:
    """Read a rosbag2 directory of the ``thrust`` and ``accelerometer_<i>`` topics;
    RecordError for one that is not such a bag."""
    store = _typestore()
    reader = open_bag(path)
    try:
        thrust_c, accel_c = [], []
        for connection in reader.connections:
            base = connection.topic.rsplit('/', 1)[-1]
            if base == THRUST_TOPIC and connection.msgtype == 'std_msgs/msg/Float64':
                thrust_c.append(connection)
            elif _TOPIC.match(base) and connection.msgtype == 'sensor_msgs/msg/Imu':
                accel_c.append(connection)
        if not thrust_c:
            raise RecordError(f'the bag {path} has no thrust topic of type std_msgs/msg/Float64')
        if not accel_c:
            raise RecordError(
                f'the bag {path} has no accelerometer_<i> topic of type sensor_msgs/msg/Imu'
            )
        thrust_t, thrust_v, samples = [], [], {}
        for connection, timestamp, raw in reader.messages(connections=thrust_c + accel_c):
            message = store.deserialize_cdr(raw, connection.msgtype)
            if connection.msgtype == 'std_msgs/msg/Float64':
                thrust_t.append(timestamp)
                thrust_v.append(float(message.data))
            else:
                stamp = message.header.stamp
                t = stamp.sec * 1_000_000_000 + stamp.nanosec
                samples.setdefault(message.header.frame_id, {})[t] = (
                    float(message.linear_acceleration.y),
                    timestamp,
                )
    except RecordError:
        raise
    except Exception as error:  # noqa: B902 - a damaged bag fails inside rosbags
        raise RecordError(
            f'cannot read the bag {path}: {str(error).splitlines()[0][:200]}'
        ) from None
    finally:
        reader.close()
    return _record_of(str(path), thrust_t, thrust_v, samples)


def _record_of(
    where: str, thrust_t: list[int], thrust_v: list[float], samples: dict[str, dict]
) -> Record:
    """The record of a bag's messages: ``samples[frame_id][stamp_ns] = (value, received_ns)``
    and the thrusts with their receive times (ns)."""
    names = sorted(samples, key=lambda name: position_of(name) or 0.0)
    for name in names:
        if position_of(name) is None:
            raise RecordError(
                f'{where}: unknown accelerometer frame_id {name[:40]!r} (accel_<position_m>)'
            )
    if not names:
        raise RecordError(f'{where}: no acceleration message')
    if not thrust_t:
        raise RecordError(f'{where}: no thrust message')
    times = sorted(set().union(*(set(samples[name]) for name in names)))
    for name in names:
        if len(samples[name]) != len(times):
            raise RecordError(
                f'{where}: {name} has {len(samples[name])} samples where the record has '
                f'{len(times)} sample times (missing samples)'
            )
    accel = np.column_stack([[samples[name][t][0] for t in times] for name in names])
    # A sample holds the thrust received last before the first of its messages.
    received = np.min([[samples[name][t][1] for t in times] for name in names], axis=0)
    order = np.argsort(thrust_t, kind='stable')
    tt, tv = np.asarray(thrust_t)[order], np.asarray(thrust_v)[order]
    index = np.searchsorted(tt, received, side='right') - 1
    # A recorder started with the stream may hold samples from before the first thrust: they
    # have no thrust to pair with and are left out, so long as they are the record's start.
    paired = index >= 0
    first = int(np.argmax(paired)) if paired.any() else len(index)
    if first == len(index):
        raise RecordError(f'{where}: every acceleration came before the first thrust message')
    if not paired[first:].all():
        raise RecordError(f'{where}: accelerations before the first thrust message')
    positions = tuple(position_of(name) for name in names)
    stamps = np.array(times[first:], dtype=float) * 1e-9
    return Record(stamps, tv[index[first:]], positions, accel[first:])


def read_record(path: str | Path) -> Record:
    """A record from a CSV file or a rosbag2 directory (or its .mcap/.db3 file)."""
    path = Path(path)
    if path.is_dir() or path.suffix in ('.db3', '.mcap'):
        return read_bag(path.parent if path.suffix in ('.db3', '.mcap') else path)
    if not path.exists():
        raise RecordError(f'cannot read {path}: no such file')
    return read_csv(path)
