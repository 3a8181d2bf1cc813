"""Lateral vibration of a hull under broadband random load, as accelerometers record it.

Model (``measure.hull``): the finite-element column of the vehicle with its true damping,

    M q'' + C q' + (K - p L) q = f(t),

where f is the nodal load of a distributed random load f(x, t) (N/m), white in time and in
space with intensity S: E[f(x, t) f(y, s)] = S delta(x - y) delta(t - s) (S in N^2 s / m).
Its nodal vector then has the covariance intensity S~ Mb, Mb the distributed mass matrix
(the shape functions' Gram matrix), with S~ = S L^5 / (EI^2 T) in dimensionless time.

Discretisation, exact for a load held over each step (zero-order hold): the state matrix is
diagonalised, and each complex mode advances as xi[k+1] = exp(lambda h) xi[k] +
(exp(lambda h) - 1) / lambda b u[k]; the held load varies at ``OVERSAMPLING`` times the
output rate, so it is white far beyond the band the record keeps. The accelerations at the
sensors, (L / T^2) n (M^-1 (f - C q' - (K - p L) q)), are then low-pass filtered and
decimated to the output rate as an oversampling converter's digital filter does (``_anti_alias``:
flat to ``PASSBAND`` of the rate, ``STOPBAND_DB`` down from 1 - ``PASSBAND`` of it, so nothing
folds into the band identification looks in), and sensor noise is added: white, with a
standard deviation of ``noise`` times each channel's RMS.

Aliasing is the simulator's own risk, not only the hull's: accelerations weight a mode by
its frequency squared, and without internal damping the high modes ring, so a mode far above
the band can outweigh the lowest one in the record. Two folds matter. At the output rate, a
mode between 0.55 and 1 times the rate folds into the band: the digital filter takes it out
(scipy's default decimation filter, 53 dB, left a hull's mode near 190 Hz at 200 Hz beside its
first mode at 9 Hz). At the fine rate, a mode near a multiple of it folds before any filter:
the fine rate is ``OVERSAMPLING`` times the output rate, as far above the band as that fold
needs (doc/identification.md).

The thrust follows a staircase of constant levels; the state runs on across a step (the new
level's modes take it from the old ones), after a warm-up at the first level that lets the
response settle before the record starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import cholesky, eig
from scipy.signal import decimate, dlti, firwin, kaiserord, lfilter

from beck_monitor.engine.vehicle import Vehicle
from beck_monitor.measure.hull import hull_matrices
from beck_monitor.measure.records import Record

# The held load changes, and the accelerations are sampled, this many times per output
# sample. At 4 a stiff hull without internal damping lost its first mode at three of five
# thrust levels to what folds at the fine rate; at 8 and 16 it was found at every level,
# within 0.2 % (doc/identification.md). The held load's spectrum is flat over the band to
# within sinc(1 / (2 OVERSAMPLING)) ~ 0.1 dB.
OVERSAMPLING = 8
# The decimating filter: flat up to PASSBAND of the output rate (identification.BAND, where
# identify looks), at least STOPBAND_DB down from 1 - PASSBAND of it, whose content would
# otherwise fold below PASSBAND. 120 dB: a ringing mode's acceleration can exceed the first
# mode's by 80 dB and more.
PASSBAND = 0.45
STOPBAND_DB = 120.0
# The response settles over this many decay times of its slowest mode before the record
# starts, but at most WARM_UP_MAX seconds (an undamped hull never settles).
WARM_UP_DECAYS = 5.0
WARM_UP_MAX = 120.0
# Finite elements of the simulated hull: its lowest modes to well below 0.01 %.
SIMULATION_ELEMENTS = 24
# Steps of held load drawn at once (bounds the memory of a long level).
_CHUNK = 1 << 15


@dataclass(frozen=True)
class Level:
    """One step of a thrust staircase: ``thrust_n`` (N) held for ``duration_s`` (s)."""

    thrust_n: float
    duration_s: float

    def __post_init__(self) -> None:
        for name in ('thrust_n', 'duration_s'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f'{name} must be a finite number, got {value!r}')
        if self.duration_s <= 0.0:
            raise ValueError(f'duration_s must be > 0, got {self.duration_s!r}')


def _anti_alias(factor: int) -> np.ndarray:
    """Taps of the linear-phase FIR low-pass that decimates by ``factor``: Kaiser window,
    cut at the output Nyquist frequency, its transition from ``PASSBAND`` to 1 - ``PASSBAND``
    of the output rate (in units of the fine Nyquist frequency, the rate is 2 / factor)."""
    taps, beta = kaiserord(STOPBAND_DB, (1.0 - 2.0 * PASSBAND) * 2.0 / factor)
    return firwin(taps | 1, 1.0 / factor, window=('kaiser', beta))


def _check(rate_hz: float, noise: float, intensity: float) -> None:
    if not math.isfinite(rate_hz) or rate_hz <= 0.0:
        raise ValueError(f'rate_hz must be > 0, got {rate_hz!r}')
    if not math.isfinite(noise) or noise < 0.0:
        raise ValueError(f'noise must be >= 0, got {noise!r}')
    if not math.isfinite(intensity) or intensity <= 0.0:
        raise ValueError(f'intensity must be > 0, got {intensity!r}')


def natural_frequencies(
    vehicle: Vehicle,
    levels: Sequence[Level],
    positions_m: Sequence[float],
    elements: int = SIMULATION_ELEMENTS,
) -> list[np.ndarray]:
    """The natural frequencies of the hull ``simulate`` would simulate, at each level.

    Parameters
    ----------
    vehicle, levels, positions_m, elements
        As for ``simulate``.

    Returns
    -------
    list of ndarray
        One array per level, Hz, lowest first (``HullModes.natural_hz``).
    """
    hull = hull_matrices(vehicle, tuple(positions_m), elements)
    return [
        hull.modes(level.thrust_n, vehicle.retardation_time, vehicle.external_damping).natural_hz
        for level in levels
    ]


def simulate(
    vehicle: Vehicle,
    levels: Sequence[Level],
    positions_m: Sequence[float],
    *,
    rate_hz: float = 200.0,
    noise: float = 0.05,
    intensity: float = 1.0,
    seed: int | None = 0,
    elements: int = SIMULATION_ELEMENTS,
) -> Record:
    """A record of lateral accelerations at ``positions_m`` under a thrust staircase.

    Parameters
    ----------
    vehicle : Vehicle
        The true hull, damping included (``retardation_time``, ``external_damping``).
    levels : sequence of Level
        The thrust staircase, in order.
    positions_m : sequence of float
        Accelerometer positions, m from the clamped end.
    rate_hz : float
        Output sampling rate, Hz.
    noise : float
        Sensor noise standard deviation per channel, as a fraction of its RMS.
    intensity : float
        S of the distributed random load, N^2 s / m.
    seed : int or None
        Seed of the random load and the noise.
    elements : int
        Finite elements of the simulated hull.

    Returns
    -------
    Record
        Time from 0 s, thrust and accelerations (m/s^2) at ``rate_hz``.

    Raises
    ------
    ValueError
        A bad argument, or a level at which the hull is unstable (the response would grow
        without bound).
    """
    levels = tuple(levels)
    if not levels or not all(isinstance(level, Level) for level in levels):
        raise ValueError(f'levels must be a non-empty sequence of Level, got {levels!r}')
    _check(rate_hz, noise, intensity)
    hull = hull_matrices(vehicle, tuple(positions_m), elements)
    rng = np.random.default_rng(seed)
    scales = vehicle.scales
    step = 1.0 / (rate_hz * OVERSAMPLING)
    h = step / scales.time
    n = hull.size
    damping = hull.damping(vehicle.retardation_time, vehicle.external_damping)
    inverse_mass = np.linalg.inv(hull.mass)
    # The nodal load's factor: covariance S~ Mb per unit dimensionless time, held over h.
    density = intensity * vehicle.length**5 / (vehicle.bending_stiffness**2 * scales.time)
    load_factor = cholesky(hull.beam_mass, lower=True) * math.sqrt(density / h)
    acceleration_unit = vehicle.length / scales.time**2
    state = np.zeros(2 * n, dtype=complex)
    taps = _anti_alias(OVERSAMPLING)
    # Fine samples the filter reaches either side of an output sample, whole output steps:
    # the warm-up runs at least this long and the last level this much longer, so that the
    # record's first and last samples are filtered from the response, not from zeros.
    edge = -(-(taps.size // 2) // OVERSAMPLING) * OVERSAMPLING
    pieces, thrusts = [], []
    for index, level in enumerate(levels):
        p = vehicle.thrust_to_load(level.thrust_n)
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -inverse_mass @ (hull.stiffness - p * hull.load)
        a[n:, n:] = -inverse_mass @ damping
        lam, vectors = eig(a)
        if np.max(lam.real) >= 0.0:
            if not vehicle.column().damped:
                raise ValueError(
                    'the hull has no damping (internal damping time and external damping '
                    'both 0): its vibration never settles, so there is nothing stationary to '
                    'record; give it the damping of a real hull (simulate '
                    '--internal-damping-time, --external-damping)'
                )
            raise ValueError(
                f'the hull is unstable at {level.thrust_n:g} N (level {index + 1}): its '
                'vibration grows without bound, so there is nothing stationary to record'
            )
        inverse = np.linalg.inv(vectors)
        # Outputs: acceleration (in units of L / T^2) = rows of a's lower half, plus the
        # load's direct path n M^-1 f.
        out_state = hull.sensors @ a[n:] @ vectors
        out_direct = hull.sensors @ inverse_mass
        input_modal = inverse[:, n:] @ inverse_mass
        growth = np.exp(lam * h)
        gain = (growth - 1.0) / lam
        modal = inverse @ state
        count = int(round(level.duration_s * rate_hz)) * OVERSAMPLING
        if index == 0:
            slowest = -np.max(lam.real) / scales.time
            skip = int(round(min(WARM_UP_DECAYS / slowest, WARM_UP_MAX) * rate_hz)) * OVERSAMPLING
            skip = max(skip, edge)
            count += skip
        if index == len(levels) - 1:
            count += edge
        accel = np.empty((len(hull.positions_m), count))
        for start in range(0, count, _CHUNK):
            loads = load_factor @ rng.standard_normal((n, min(_CHUNK, count - start)))
            chunk = out_direct @ loads
            drive = (input_modal @ loads) * gain[:, None]
            for j in range(2 * n):
                # xi[k+1] = g xi[k] + drive[k]; the output at step k sees the state before
                # the step and the load held over it.
                after, _ = lfilter([1.0], [1.0, -growth[j]], drive[j], zi=[growth[j] * modal[j]])
                before = np.concatenate([[modal[j]], after[:-1]])
                chunk += np.outer(out_state[:, j], before).real
                modal[j] = after[-1]
            accel[:, start : start + loads.shape[1]] = chunk
        state = (vectors @ modal).real.astype(complex)
        pieces.append(accel * acceleration_unit)
        thrusts.append(np.full(count, level.thrust_n))
    fine = np.concatenate(pieces, axis=1)
    filtered = decimate(fine, OVERSAMPLING, ftype=dlti(taps, 1.0), axis=1, zero_phase=True)
    coarse = filtered[:, skip // OVERSAMPLING : (fine.shape[1] - edge) // OVERSAMPLING]
    thrust = np.concatenate(thrusts)[skip::OVERSAMPLING][: coarse.shape[1]]
    rms = np.sqrt(np.mean(coarse**2, axis=1, keepdims=True))
    coarse = coarse + noise * rms * rng.standard_normal(coarse.shape)
    time = np.arange(coarse.shape[1]) / rate_hz
    return Record(time, thrust, hull.positions_m, coarse.T.copy())
