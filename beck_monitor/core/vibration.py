"""The accelerometers' samples the monitor identifies the hull from, without ROS.

``VibrationWindow`` keeps, per accelerometer, the samples of the last minutes by their stamps
(the sensor's own time, so that a record replayed faster than real time, or from a bag, fills
the window as one played in real time does), each with the thrust received last before it:
thrust messages carry no stamp, so a sample is paired with the thrust by arrival order.
Taking a sample is a few array stores (it runs on the thread that answers thrust at up to a
few kHz); sorting, aligning the sensors and cutting the window into pieces of constant thrust
happen in ``window_pieces``, on the engine worker.

Samples that arrive late (a stamp older than the sensor's newest) are kept and sorted in;
duplicates (the newest stamp again) are dropped; gaps (more than 1.5 intervals) are counted
and cut the window; a stamp further back than the whole window is a restarted clock (a bag
played again, a simulation reset): the window starts again.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from beck_monitor.engine.quantities import significant
from beck_monitor.measure.identification import MIN_SEGMENT_S
from beck_monitor.measure.records import (
    check_channels,
    level_starts,
    MIN_SAMPLES,
    RecordError,
    Segment,
    THRUST_SMOOTHING_S,
)

# m/s^2: no accelerometer on a hull reads beyond this (1000 g); a larger value is a fault.
MAX_ACCELERATION = 1e4
# Samples held per sensor before the first compaction; doubled as needed.
INITIAL_CAPACITY = 4096
# An interval longer than this many sampling intervals is a gap.
GAP_INTERVALS = 1.5
# Two sensors' samples are one instant when their stamps differ by at most this many
# sampling intervals (synchronously sampled sensors share their stamps).
ALIGN_INTERVALS = 0.25
COUNTS = ('samples', 'late', 'duplicated', 'gaps', 'restarts')
# A sample is late when it comes after a newer one of its sensor, by at most what a queue
# holds (the node's subscription keeps 500); one further back is from a restarted clock.
LATE_LIMIT_S = 2.0
LATE_LIMIT_INTERVALS = 1000


class _Channel:
    """One accelerometer's samples in arrival order: stamp (s), acceleration, thrust (N)."""

    def __init__(self) -> None:
        self.data = np.empty((INITIAL_CAPACITY, 3))
        self.size = 0
        self.newest = -math.inf
        self.oldest = math.inf  # of the samples held
        self.interval: float | None = None

    def clear(self) -> None:
        self.size = 0
        self.newest = -math.inf
        self.oldest = math.inf
        self.interval = None

    def append(self, stamp: float, value: float, thrust: float, keep_after: float) -> None:
        if self.size == len(self.data):
            self.compact(keep_after)
            # Grown only when the window itself fills most of it: a buffer twice the window
            # would take several windows to be written through, and the RSS with it.
            if self.size > 3 * len(self.data) // 4:
                grown = np.empty((2 * len(self.data), 3))
                grown[: self.size] = self.data[: self.size]
                self.data = grown
        self.data[self.size] = (stamp, value, thrust)
        self.size += 1
        self.oldest = min(self.oldest, stamp)

    def compact(self, keep_after: float) -> None:
        """Drop the samples that arrived before the first one stamped after
        ``keep_after``: one move of the rest, on the thread that answers thrust (a late
        sample among them is dropped by its stamp in ``window_pieces``)."""
        newer = self.data[: self.size, 0] > keep_after
        first = int(np.argmax(newer)) if newer.any() else self.size
        rest = self.size - first
        self.data[:rest] = self.data[first : self.size]
        self.size = rest
        self.oldest = float(self.data[:rest, 0].min()) if rest else math.inf


@dataclass(frozen=True)
class WindowData:
    """A copy of the window's samples for the worker: per sensor (stamp, acceleration,
    thrust) rows in arrival order, and the stamps (s) the identification covers."""

    channels: tuple[np.ndarray, ...]
    positions_m: tuple[float, ...]
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Pieces:
    """The window cut into gap-free pieces at constant thrust, and what was left out."""

    segments: tuple[Segment, ...]
    used_s: float
    window_s: float
    rate_hz: float
    note: str


class VibrationWindow:
    """The samples of ``len(positions_m)`` accelerometers, by stamp.

    Parameters
    ----------
    positions_m : tuple of float
        Hull positions of the sensors, m from the clamped end (``vibration.positions``).
    """

    def __init__(self, positions_m: tuple[float, ...]) -> None:
        self.positions_m = tuple(positions_m)
        self._channels = [_Channel() for _ in self.positions_m]
        self.counts = dict.fromkeys(COUNTS, 0)
        self.rejected = 0
        self.first_stamp: float | None = None  # of the window since it (re)started
        self.arrived_at: float | None = None  # steady time of the newest sample taken

    def clear(self) -> None:
        """Start the window again (a new configuration, a restarted clock); counts stay."""
        for channel in self._channels:
            channel.clear()
        self.first_stamp = None

    @property
    def newest(self) -> float:
        """The stamp up to which every sensor has delivered (-inf before all have)."""
        return min(channel.newest for channel in self._channels)

    def sample_counts(self) -> list[int]:
        """Samples held per sensor."""
        return [channel.size for channel in self._channels]

    @property
    def oldest(self) -> float:
        """The stamp from which every sensor holds its samples (inf before all have)."""
        return max(channel.oldest for channel in self._channels)

    def span(self) -> float:
        """Stamp time (s) every sensor holds; 0 before."""
        if self.first_stamp is None or not math.isfinite(self.newest):
            return 0.0
        return max(0.0, self.newest - self.oldest)

    def add(
        self, sensor: int, stamp: float, value: float, thrust: float, now: float, keep: float
    ) -> str | None:
        """Take one sample: sensor index, stamp (s), lateral acceleration (m/s^2), the thrust
        it pairs with (N; NaN when none is fresh), steady time ``now``; ``keep`` (s) is how
        far back the window reaches. Returns why it was refused, or None."""
        if not math.isfinite(value):
            self.rejected += 1
            return f'acceleration {value!r} m/s^2 is not finite'
        if abs(value) > MAX_ACCELERATION:
            self.rejected += 1
            return (
                f'acceleration {significant(value)} m/s^2 is beyond any accelerometer '
                f'({significant(MAX_ACCELERATION)} m/s^2 in magnitude)'
            )
        if not math.isfinite(stamp) or stamp <= 0.0:
            self.rejected += 1
            return f'sample stamp {stamp!r} s is not a time (header.stamp unset?)'
        channel = self._channels[sensor]
        newest = channel.newest
        if stamp == newest:
            self.counts['duplicated'] += 1
            return None
        late_limit = max(LATE_LIMIT_S, LATE_LIMIT_INTERVALS * (channel.interval or 0.0))
        if stamp < newest - min(keep, late_limit):
            # Further back than any queue holds a sample: the sender's clock started again
            # (a bag played again, a simulation reset); its samples are another run.
            self.counts['restarts'] += 1
            self.clear()
            newest = -math.inf
        if stamp < newest:
            self.counts['late'] += 1
        elif math.isfinite(newest):
            step = stamp - newest
            interval = channel.interval
            if interval is None or step < interval / GAP_INTERVALS:
                channel.interval = step
            elif step > GAP_INTERVALS * interval:
                self.counts['gaps'] += 1
            else:
                channel.interval = 0.9 * interval + 0.1 * step
        if stamp > newest:
            channel.newest = stamp
        if self.first_stamp is None or stamp < self.first_stamp:
            self.first_stamp = stamp
        channel.append(stamp, value, thrust, channel.newest - keep)
        self.counts['samples'] += 1
        self.arrived_at = now
        return None

    def data(self, start_s: float, end_s: float) -> WindowData:
        """A copy of the samples held, for the worker, which takes those stamped in
        (``start_s``, ``end_s``]: a plain copy here, on the thread that answers thrust."""
        copies = tuple(channel.data[: channel.size].copy() for channel in self._channels)
        return WindowData(copies, self.positions_m, start_s, end_s)


def _sorted(rows: np.ndarray) -> np.ndarray:
    """Rows by stamp, the first of equal stamps kept."""
    rows = rows[np.argsort(rows[:, 0], kind='stable')]
    if len(rows) > 1:
        rows = rows[np.concatenate(([True], np.diff(rows[:, 0]) > 0.0))]
    return rows


def window_pieces(data: WindowData, thrust_band_n: float) -> Pieces:
    """Sort, align and cut the window into pieces of constant thrust without gaps.

    The instants are the first sensor's stamps that every other sensor shares (within
    ``ALIGN_INTERVALS`` of an interval) and that have a thrust; a piece ends at a gap
    (``GAP_INTERVALS``) or where the thrust's running median leaves the band of
    ``thrust_band_n`` (N) around its value at the piece's first instant
    (``records.level_starts``, as ``identify`` cuts a record); each piece is at its median
    thrust. RecordError when no piece can be cut or a sensor is dead (constant or clipped).
    """
    window = data.end_s - data.start_s
    channels = [
        _sorted(rows[(rows[:, 0] > data.start_s) & (rows[:, 0] <= data.end_s)])
        for rows in data.channels
    ]
    reference = channels[0]
    if min(len(c) for c in channels) < MIN_SAMPLES:
        raise RecordError(
            f'too few samples in the window: {min(len(c) for c in channels)} of one '
            f'sensor, at least {MIN_SAMPLES}'
        )
    interval = float(np.median(np.diff(reference[:, 0])))
    stamps = reference[:, 0]
    accel = np.empty((len(stamps), len(channels)))
    accel[:, 0] = reference[:, 1]
    keep = np.isfinite(reference[:, 2])
    for k, other in enumerate(channels[1:], start=1):
        t = other[:, 0]
        right = np.clip(np.searchsorted(t, stamps), 0, len(t) - 1)
        left = np.clip(right - 1, 0, len(t) - 1)
        nearest = np.where(np.abs(t[left] - stamps) < np.abs(t[right] - stamps), left, right)
        keep &= np.abs(t[nearest] - stamps) <= ALIGN_INTERVALS * interval
        accel[:, k] = other[nearest, 1]
    if not keep.any():
        raise RecordError(
            'no instant of the window has a sample of every sensor and a thrust (sensors '
            'stamped apart, or no fresh thrust while they sampled)'
        )
    t, thrust, accel = stamps[keep], reference[keep, 2], accel[keep]
    gap = np.concatenate(([False], np.diff(t) > GAP_INTERVALS * interval))
    starts = level_starts(thrust, thrust_band_n, round(THRUST_SMOOTHING_S / interval), gap)
    ends = starts[1:] + [len(t)]
    # A piece shorter than an identification can use (identification.MIN_SEGMENT_S) is left
    # out here, with the count, rather than reported piece by piece.
    least = max(MIN_SAMPLES, math.ceil(MIN_SEGMENT_S / interval))
    runs = [(a, b) for a, b in zip(starts, ends) if b - a >= least]
    short = len(starts) - len(runs)
    # The rate from the mean interval of the gap-free runs: stamps near 1.7e9 s (a wall-clock
    # epoch) are rounded to 0.24 us, which moves a median interval by up to 5e-5.
    steps = sum(b - a - 1 for a, b in runs)
    rate = steps / sum(t[b - 1] - t[a] for a, b in runs) if steps else 1.0 / interval
    pieces = []
    for a, b in runs:
        check_channels(accel[a:b], data.positions_m)
        pieces.append(Segment(float(np.median(thrust[a:b])), float(t[a]), accel[a:b], rate))
    if not pieces:
        raise RecordError(
            f'the window falls apart into {len(starts)} pieces shorter than '
            f'{MIN_SEGMENT_S:g} s (gaps, or a thrust that keeps changing)'
        )
    used = sum(p.duration_s for p in pieces)
    note = f'{len(pieces)} piece(s) of constant thrust, {used:.0f} s of {window:.0f} s used'
    if short:
        note += f'; {short} piece(s) too short left out'
    return Pieces(tuple(pieces), used, window, rate, note)
