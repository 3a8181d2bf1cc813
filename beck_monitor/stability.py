"""Stability of a structural model along the load axis: states, critical load, windows.

At a load p the motion is exp(lambda tau) with lambda an eigenvalue of the model. Undamped, the
eigenvalues Omega^2 of K - p L decide: all real and positive is stable, a complex pair (two
frequencies merged) is flutter, a negative one is divergence. Damped, the column is stable while
every lambda has a negative real part; the most unstable complex lambda means flutter, a real
one divergence. When both kinds are present the state is flutter, the dynamic instability.

Window search
-------------
Divergence can start or end only where K - p L is singular; those loads are computed exactly
(one small eigenproblem) and put into the sample grid. Flutter boundaries are found from smooth
"slot" functions sampled on a grid of step ``step``:

- undamped: for Omega^2 sorted by real part, g_k = Re((w_{k+1} - w_k)^2) / scale^2, positive
  for two real frequencies, negative for a complex pair, zero exactly at a coalescence. It is
  smooth through the coalescence, where the frequencies themselves are not;
- damped: the largest real parts of lambda, which cross zero at every flutter boundary, and
  for the exponents with the largest real parts, side by side in order of real part,
  Re((l_{k+1} - l_k)^2) / scale^2, which crosses zero where an unstable pair meets on the
  real axis and splits (flutter turning into divergence, or back) with no growth rate
  crossing zero.

One slot changing sign between two different states is one boundary. Anything else sends
the interval back to be sampled four times finer, down to ``resolution``: a slot that dips
towards zero and turns back (a parabola through neighbouring samples shows it: a window
narrower than the step), a sign change that the three samples on one side foresee (their
parabola crosses zero) and the sample on the other side does not show, two slots changing
sign in one interval, or a sign change between equal states (a window that opens and closes
between two samples). Windows down to ``resolution`` (1e-3 in p) are resolved once flagged
(a test finds one 0.002 wide). Boundaries are then located to ``tolerance`` by regula falsi
on the slot that changes sign.

The grid step is 2.0 for the whole window sequence and 4.0 when only the first instability
is wanted. Checked against the same search on a 0.25 grid on random configurations (masses
with rotary inertia, elastic and rigid supports, foundation, damping): the same windows and
first instabilities in 9000 (2400 of them damped, the rest mixed); without the foresight rule
and the real-axis slots, seven of them hid a window 0.2 to 1.8 wide between two samples
(test_fast_paths.py keeps them).

First instability of an undamped reduced model
----------------------------------------------
The monitor's payload path asks for this after every rebuild, so ``critical_load`` scans
the same grid one load at a time and stops at the first unstable sample, with the same tests
on the samples (plus one slot, the lowest Omega^2, whose sign change is divergence). When
they raise no doubt and the first unstable sample is flutter, the boundary is the root of
the coalescing pair's discriminant, found from the polynomial through the last samples. A
divergence first, and any doubt, hand the model to the general search (a quarter of random
undamped configurations, many diverging on rigid supports; 2 of the default vehicle's 50
benchmark payloads): a flutter window may open and close between the last stable sample and
the divergence load, which only samples either side of the exact load reveal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from functools import lru_cache
import math

import numpy as np
from scipy.linalg.lapack import dgeev

from beck_monitor.model import StructuralModel
from beck_monitor.settings import DEFAULT_P_MAX

DEFAULT_STEP = 2.0
# Exponents with the largest real parts watched for meetings on the real axis (damped).
_COLLIDING = 6
# The first instability alone: a coarser grid, since only the stable stretch before it is
# scanned, where the coalescence functions are smooth; tests compare it with the fine grid.
FIRST_STEP = 4.0
DEFAULT_RESOLUTION = 1e-3
DEFAULT_TOLERANCE = 1e-6
_REFINE = 4
_FIT = 6
_DIP = 0.5
_STABLE, _DIVERGENCE, _FLUTTER = 0, 1, 2


class State(str, Enum):
    """State of the column at a load."""

    STABLE = 'stable'
    FLUTTER = 'flutter'
    DIVERGENCE = 'divergence'

    def __str__(self) -> str:
        return self.value


_STATES = (State.STABLE, State.DIVERGENCE, State.FLUTTER)


@dataclass(frozen=True)
class Window:
    """Loads start <= p <= end share ``state``."""

    start: float
    end: float
    state: State


@dataclass(frozen=True)
class StabilityResult:
    """Outcome of a window search on [0, p_max].

    Attributes
    ----------
    critical_load : float or None
        Smallest p >= 0 at which the column is unstable; None if stable up to ``p_max``.
    mode : State or None
        FLUTTER or DIVERGENCE at ``critical_load``.
    frequency : float or None
        Dimensionless circular frequency Omega at the flutter onset (0 for divergence).
    windows : tuple of Window
        Consecutive windows covering [0, p_max].
    p_max : float
        Upper end of the search.
    resolution : float
        Windows wider than this are guaranteed to appear in ``windows``.
    tolerance : float
        Boundaries are located within this (relative to max(1, p)).
    evaluations : int
        Eigenvalue problems solved by the search (a measure of its cost).
    """

    critical_load: float | None
    mode: State | None
    frequency: float | None
    windows: tuple[Window, ...]
    p_max: float
    resolution: float
    tolerance: float
    evaluations: int = field(default=0, compare=False)

    def state_at(self, load: float) -> State:
        """State at ``load``; tension (p < 0) is stable, beyond p_max the last window holds."""
        if not load > 0.0:
            return State.STABLE
        for window in self.windows:
            if load <= window.end:
                return window.state
        return self.windows[-1].state


@dataclass(frozen=True)
class Spectrum:
    """Eigenvalues of the model at one load."""

    load: float
    exponents: np.ndarray
    state: State


_SQRT_EPS = math.sqrt(np.finfo(float).eps)


def _undamped_states(w: np.ndarray) -> np.ndarray:
    magnitude = np.abs(w)
    top = magnitude.max(axis=1, keepdims=True)
    # Near a coalescence the imaginary parts carry round-off of order sqrt(eps |A| |w|).
    tol = (10.0 * _SQRT_EPS) * np.sqrt(top * np.maximum(magnitude, 1.0))
    complex_pair = (np.abs(w.imag) > tol).any(axis=1)
    negative = (w.real < -1e-12 * top).any(axis=1)
    return np.where(complex_pair, _FLUTTER, np.where(negative, _DIVERGENCE, _STABLE))


def _damped_states(lam: np.ndarray) -> np.ndarray:
    magnitude = np.abs(lam)
    top = np.max(magnitude, axis=1, keepdims=True)
    # Absolute round-off is eps |A|; heavily damped high modes make |A| large, so the
    # tolerance must not be relative to the largest eigenvalue alone.
    tol = 100.0 * np.finfo(float).eps * top + 1e-12 * magnitude
    unstable = lam.real > tol
    oscillating = np.abs(lam.imag) > tol
    states = np.zeros(lam.shape[0], dtype=int)
    states[np.any(unstable, axis=1)] = _DIVERGENCE
    states[np.any(unstable & oscillating, axis=1)] = _FLUTTER
    return states


class _Sampler:
    """Evaluates states and slot functions; counts evaluations."""

    def __init__(self, model: StructuralModel) -> None:
        self.model = model
        self.count = 0
        self.pair: tuple[float, float] | None = None

    def slot(self, load: float, j: int) -> float:
        """One slot function at one load: the root finder's evaluation, no classification."""
        if self.model.damped:
            return float(self(np.array([load]))[1][0, j])
        self.count += 1
        w = np.sort(_eigenvalues(self.model.stiffness - load * self.model.load))
        # At a coalescence the pair's common frequency is the flutter frequency.
        self.pair = (load, math.sqrt(max(0.5 * (w[j] + w[j + 1]).real, 0.0)))
        gap = w[j + 1] - w[j]
        scale = abs(w[j + 1]) + abs(w[j]) + 1.0
        return float((gap * gap).real / (scale * scale))

    def __call__(self, loads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        loads = np.asarray(loads, dtype=float)
        self.count += loads.size
        if self.model.damped:
            lam, states = _eigen_states(self.model, loads)
            # Upper half plane once per pair; the largest real parts are the slots.
            real = np.where(lam.imag >= 0.0, lam.real, -np.inf)
            slots = -np.sort(-real, axis=1)[:, :4]
            scale = np.max(np.abs(lam), axis=1, keepdims=True)
            return states, np.hstack([slots / np.maximum(scale, 1.0) * 1e3,
                                      _collisions(lam)])
        if self.model.modes is not None and loads.size == 1 and loads[0] == 0.0:
            # The reduced model is diagonal when unloaded.
            self.count -= 1
            w = np.diag(self.model.stiffness)[None].astype(complex)
            states = np.zeros(1, dtype=int)
        else:
            w, states = _eigen_states(self.model, loads)
        # numpy sorts complex numbers by real part, then imaginary part.
        w = np.sort(w, axis=1)
        gap = w[:, 1:] - w[:, :-1]
        scale = np.abs(w[:, 1:]) + np.abs(w[:, :-1]) + 1.0
        return states, (gap * gap).real / (scale * scale)


def _collisions(lam: np.ndarray, count: int = _COLLIDING) -> np.ndarray:
    """Damped: where an unstable pair meets on the real axis and splits (flutter turning into
    divergence, or back), no growth rate crosses zero. The exponents with the largest real
    parts, sorted by real part (a conjugate pair side by side), give for each neighbouring
    two Re((l_{k+1} - l_k)^2) / scale^2: negative for a conjugate pair, positive for two
    real exponents, zero where they meet, and smooth through it, like the undamped slots.
    NaN unless both grow: only two growing exponents can meet and change the state (a stable
    one must cross zero, a divergence load, before it meets a growing one).
    """
    order = np.lexsort((lam.imag, -lam.real))[:, :count]
    top = np.take_along_axis(lam, order, axis=1)
    gap = top[:, 1:] - top[:, :-1]
    scale = np.abs(top[:, 1:]) + np.abs(top[:, :-1]) + 1.0
    out = (gap * gap).real / (scale * scale)
    out[(top[:, 1:].real <= 0.0) | (top[:, :-1].real <= 0.0)] = np.nan
    return out


def _eigen_states(model: StructuralModel, loads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (Omega^2 undamped, lambda damped) at each load, and the state codes.

    The full model's matrices reach |A| ~ N^4 through their highest modes, which would set
    the round-off tolerance far above the low eigenvalues that decide stability; there the
    eigenvalues of A^-1 are classified instead: the slowest modes become the largest, and
    signs and complex pairs are the same.
    """
    undamped = not model.damped
    matrices = model.dynamic_matrices(loads) if undamped else model.state_matrices(loads)
    classify = _undamped_states if undamped else _damped_states
    if model.modes is not None:
        values = np.linalg.eigvals(matrices).astype(complex)
        return values, classify(values)
    inverse = np.linalg.eigvals(np.linalg.inv(matrices)).astype(complex)
    return 1.0 / inverse, classify(inverse)


def spectrum(model: StructuralModel, load: float) -> Spectrum:
    """Eigenvalues lambda (motion exp(lambda tau)) and the state at one load."""
    load = float(load)
    if not math.isfinite(load):
        raise ValueError(f'load must be finite, got {load!r}')
    values, codes = _eigen_states(model, np.array([load]))
    if model.damped:
        lam = values
    else:
        root = 1j * np.sqrt(values)
        lam = np.concatenate([root, -root], axis=1)
    code = codes[0]
    order = np.lexsort((lam[0].imag, -lam[0].real))
    return Spectrum(load, lam[0][order], _STATES[code])


def _dips(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per interval (x[i], x[i+1]): does a parabola through three neighbouring samples dip
    towards zero inside it by more than half the smaller end value (two close roots)?"""
    n = x.size
    flag = np.zeros(max(n - 1, 0), dtype=bool)
    if n < 3:
        return flag
    y0, y1, y2 = y[:-2], y[1:-1], y[2:]
    h0 = (x[1:-1] - x[:-2])[:, None]
    h1 = (x[2:] - x[1:-1])[:, None]
    d01 = (y1 - y0) / h0
    a = ((y2 - y1) / h1 - d01) / (h0 + h1)
    sign = np.sign(y1)
    # Only a parabola curving back towards the samples' own side can dip towards zero
    # (NaN compares false, so missing slots drop out here).
    i, k = np.nonzero((np.sign(a) == sign) & (np.sign(y0) == sign) & (np.sign(y2) == sign))
    if i.size == 0:
        return flag
    x0, x1 = x[i], x[i + 1]
    a, d01, y1 = a[i, k], d01[i, k], y1[i, k]
    vertex = 0.5 * (x0 + x1) - d01 / (2.0 * a)
    bottom = y1 + (vertex - x1) * (d01 + a * (vertex - x0))
    deep = (np.abs(bottom) < _DIP * np.minimum(np.abs(y0[i, k]), np.abs(y2[i, k]))) | (
        np.sign(bottom) != sign[i, k])
    left = deep & (vertex >= x0) & (vertex <= x1)
    right = deep & (vertex > x1) & (vertex <= x[i + 2])
    flag[i[left]] = True
    flag[i[right] + 1] = True
    return flag


def _extrapolated(x: np.ndarray, y: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Each row's parabola through (x[:, k], y[:, k, :]) for k = 0, 1, 2, at ``target``."""
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    w0 = (target - x1) * (target - x2) / ((x0 - x1) * (x0 - x2))
    w1 = (target - x0) * (target - x2) / ((x1 - x0) * (x1 - x2))
    w2 = (target - x0) * (target - x1) / ((x2 - x0) * (x2 - x1))
    return w0[:, None] * y[:, 0] + w1[:, None] * y[:, 1] + w2[:, None] * y[:, 2]


def _foreseen(x: np.ndarray, y: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Per interval (x[i], x[i+1]): do the three samples on one side foresee a sign change
    of a slot across it that the sample on the other side does not show?

    A window that opens and closes inside one step shows no sign change at its ends, and
    its dip may be too sharp for the samples around it to form a parabola with a minimum
    there; but the slot's approach to zero is smooth, and the parabola through the samples
    before the window carries it across zero (or the samples after it, backwards). The
    three samples must share a state: across a boundary the slots have kinks.
    """
    n = x.size
    flag = np.zeros(max(n - 1, 0), dtype=bool)
    if n < 4:
        return flag
    sign = np.sign(y)
    with np.errstate(invalid='ignore'):
        # From the left: samples i-2, i-1, i foresee the value at i+1.
        rows = np.arange(2, n - 1)
        ahead = _extrapolated(x[rows[:, None] - np.arange(2, -1, -1)],
                              y[rows[:, None] - np.arange(2, -1, -1)], x[rows + 1])
        missed = (np.sign(ahead) == -sign[rows]) & (sign[rows + 1] == sign[rows])
        same = (states[rows - 2] == states[rows]) & (states[rows - 1] == states[rows])
        flag[rows] |= missed.any(axis=1) & same
        # From the right: samples i+3, i+2, i+1 foresee the value at i.
        rows = np.arange(0, n - 3)
        behind = _extrapolated(x[rows[:, None] + np.arange(3, 0, -1)],
                               y[rows[:, None] + np.arange(3, 0, -1)], x[rows])
        missed = (np.sign(behind) == -sign[rows + 1]) & (sign[rows] == sign[rows + 1])
        same = (states[rows + 2] == states[rows + 1]) & (states[rows + 3] == states[rows + 1])
        flag[rows] |= missed.any(axis=1) & same
    return flag


def _suspicious(loads: np.ndarray, slots: np.ndarray, states: np.ndarray,
                singular: np.ndarray | None = None) -> np.ndarray:
    """Intervals that may hold more boundaries than their end states show.

    One slot changing sign between two different states is one boundary, located later.
    Anything else needs a finer look: a slot that dips towards zero and turns back (a narrow
    window, revealed by a parabola through neighbouring samples), a sign change that the
    samples on one side foresee and the other side does not show, two slots changing sign in
    one interval (two boundaries, or a window inside another), or a sign change between
    equal states (a window that opens and closes between the samples).

    With ``singular``, the loads where K - p L is singular, also a stable sample next to a
    diverging one with no singular load between them: an eigenvalue can only leave the
    stable side through zero, at such a load, or through a complex pair, which is flutter
    (a heavy payload's slow pair does so within a fraction of a step).
    """
    flag = _dips(loads, slots) | _foreseen(loads, slots, states)
    finite = np.isfinite(slots[1:]) & np.isfinite(slots[:-1])
    changes = np.count_nonzero(finite & (np.sign(slots[1:]) != np.sign(slots[:-1])), axis=1)
    flag |= changes >= 2
    flag |= (changes == 1) & (states[1:] == states[:-1])
    if singular is not None:
        static = (np.minimum(states[1:], states[:-1]) == _STABLE) & (
            np.maximum(states[1:], states[:-1]) == _DIVERGENCE)
        if np.any(static):
            inside = np.searchsorted(singular, loads[1:]) - np.searchsorted(
                singular, loads[:-1], side='right')
            flag |= static & (inside == 0)
    return flag


def _bisect(sampler: _Sampler, a: float, b: float, state_a: int, tolerance: float) -> float:
    while b - a > tolerance * max(1.0, abs(b)):
        mid = 0.5 * (a + b)
        if sampler(np.array([mid]))[0][0] == state_a:
            a = mid
        else:
            b = mid
    return 0.5 * (a + b)


def _illinois(f, a: float, b: float, fa: float, fb: float, xtol: float) -> float:
    """A root of f bracketed by [a, b]: regula falsi with the Illinois modification.

    The slot functions are smooth and nearly linear near a boundary, so this takes a few
    evaluations where bisection would take twenty.
    """
    side = 0
    previous = math.inf
    for _ in range(100):
        if b - a <= xtol:
            break
        x = b - fb * (b - a) / (fb - fa)
        x = min(max(x, a + 0.5 * xtol), b - 0.5 * xtol)
        fx = f(x)
        # Superlinear convergence: once a step is this small, so is the remaining error.
        if fx == 0.0 or abs(x - previous) < 0.25 * xtol:
            return x
        previous = x
        if math.copysign(1.0, fx) == math.copysign(1.0, fb):
            b, fb = x, fx
            if side == 1:
                fa *= 0.5
            side = 1
        else:
            a, fa = x, fx
            if side == -1:
                fb *= 0.5
            side = -1
    return 0.5 * (a + b)


def _locate(sampler: _Sampler, a: float, b: float, sa: tuple[int, np.ndarray],
            sb: tuple[int, np.ndarray], tolerance: float) -> float:
    """The boundary between states ``sa`` at ``a`` and ``sb`` at ``b``.

    The root of the slot function that changes sign, found by regula falsi; when several
    slots change sign the states just either side confirm it; bisection on the state
    otherwise.
    """
    change = np.flatnonzero(np.isfinite(sa[1]) & np.isfinite(sb[1])
                            & (np.sign(sa[1]) != np.sign(sb[1])))
    xtol = tolerance * max(1.0, abs(b))
    if change.size:
        j = int(change[np.argmax(np.abs(sa[1][change] - sb[1][change]))])
        root = _illinois(lambda p: sampler.slot(p, j), a, b, float(sa[1][j]),
                         float(sb[1][j]), xtol)
        if change.size == 1:
            return root
        left, right = max(a, root - 0.5 * xtol), min(b, root + 0.5 * xtol)
        states = sampler(np.array([left, right]))[0]
        if states[0] == sa[0] and states[1] == sb[0]:
            return root
        if states[0] == sa[0]:
            a = left
        if states[1] == sb[0]:
            b = right
    return _bisect(sampler, a, b, sa[0], tolerance)


def _eigenvalues(matrix: np.ndarray) -> np.ndarray:
    """Eigenvalues of one small matrix straight from LAPACK (numpy's wrapper costs more)."""
    wr, wi, _, _, info = dgeev(matrix, compute_vl=0, compute_vr=0)
    if info != 0:
        raise np.linalg.LinAlgError('eigenvalues did not converge')
    return wr + 1j * wi


def _onset_frequency(model: StructuralModel, load: float, state: State) -> float:
    if state is State.DIVERGENCE:
        return 0.0
    if model.damped:
        lam = _eigen_states(model, np.array([load]))[0][0]
    else:
        root = 1j * np.sqrt(_eigen_states(model, np.array([load]))[0][0])
        lam = np.concatenate([root, -root])
    unstable = lam[np.abs(lam.imag) > 0.0]
    return float(abs(unstable[np.argmax(unstable.real)].imag))


def _check_options(p_max: float, step: float, resolution: float, tolerance: float) -> None:
    for name, value in (('p_max', p_max), ('step', step), ('resolution', resolution),
                        ('tolerance', tolerance)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
    if resolution > step:
        raise ValueError(f'resolution {resolution!r} must not exceed step {step!r}')


def stability_windows(model: StructuralModel, p_max: float = DEFAULT_P_MAX, *,
                      step: float = DEFAULT_STEP, resolution: float = DEFAULT_RESOLUTION,
                      tolerance: float = DEFAULT_TOLERANCE,
                      stop_at_first: bool = False) -> StabilityResult:
    """Every stability window of ``model`` on [0, p_max].

    Parameters
    ----------
    model : StructuralModel
        Full or reduced model.
    p_max : float
        Largest dimensionless load searched (> 0).
    step : float
        Coarse grid step in p.
    resolution : float
        Smallest grid step of the local refinement: windows wider than it are found.
    tolerance : float
        Relative accuracy of the window boundaries.
    stop_at_first : bool
        Stop after the first instability (the critical load only); the last window then
        ends at the first boundary past it, or p_max.

    Returns
    -------
    StabilityResult
    """
    _check_options(p_max, step, resolution, tolerance)
    p_max = float(p_max)
    sampler = _Sampler(model)
    divergence = [p for p in model.divergence_loads() if 0.0 < p < p_max]
    singular = np.array(divergence)
    eps = 0.25 * tolerance
    loads = np.array(_grid(p_max, step))
    if divergence:
        around = np.array(divergence)[:, None] * np.array([1.0 - eps, 1.0 + eps])
        loads = np.union1d(loads, np.clip(around.ravel(), 0.0, p_max))

    cache: dict[float, tuple[State, np.ndarray]] = {}

    def evaluate(local: np.ndarray) -> None:
        fresh = np.array([p for p in local if p not in cache])
        if fresh.size:
            states, slots = sampler(fresh)
            cache.update(zip(fresh.tolist(), zip(states, slots)))

    def scan(local: np.ndarray) -> None:
        pending = [local]
        while pending:
            local = pending.pop()
            evaluate(local)
            slots = np.array([cache[p][1] for p in local])
            states = np.array([cache[p][0] for p in local])
            flags = _suspicious(local, slots, states, singular)
            for i in np.flatnonzero(flags):
                width = local[i + 1] - local[i]
                if width <= resolution * (1.0 + 1e-9):
                    continue
                count = min(_REFINE, int(math.ceil(width / resolution)))
                pending.append(np.linspace(local[i], local[i + 1], count + 1))

    chunk = 3 if stop_at_first else loads.size
    for first in range(0, loads.size - 1, chunk):
        # Three samples of overlap, so that the tests also see the samples on both sides
        # of each chunk boundary.
        scan(loads[max(0, first - 3):first + chunk + 1])
        if stop_at_first and any(s != _STABLE for s, _ in cache.values()):
            break
    points = sorted(cache)

    boundaries: list[float] = []
    frequencies: list[float | None] = []
    windows_states = [_STATES[cache[points[0]][0]]]
    for a, b in zip(points, points[1:]):
        sa, sb = cache[a], cache[b]
        if sb[0] == sa[0]:
            continue
        inside = [p for p in divergence if a < p < b]
        if inside and b - a <= 2.0 * eps * max(1.0, b) * 1.01:
            edge = inside[0]
        else:
            sampler.pair = None
            edge = _locate(sampler, a, b, sa, sb, tolerance)
        pair = sampler.pair
        frequencies.append(pair[1] if pair and abs(pair[0] - edge) <= tolerance * max(
            1.0, edge) else None)
        sampler.pair = None
        boundaries.append(float(edge))
        windows_states.append(_STATES[sb[0]])
        if stop_at_first:
            break

    edges = [0.0] + boundaries
    last = p_max if not stop_at_first else float(points[-1])
    windows = tuple(Window(edges[i], edges[i + 1] if i + 1 < len(edges) else last,
                           windows_states[i]) for i in range(len(edges)))
    critical = next(((w.start, w.state) for w in windows if w.state is not State.STABLE),
                    None)
    if critical is None:
        return StabilityResult(None, None, None, windows, p_max, resolution, tolerance,
                               sampler.count)
    load, mode = critical
    frequency = frequencies[boundaries.index(load)] if load in boundaries else None
    if frequency is None or mode is not State.FLUTTER or model.damped:
        probe = load * (1.0 + 2.0 * tolerance) + 2.0 * tolerance
        frequency = _onset_frequency(model, probe, mode)
    return StabilityResult(load, mode, frequency, windows, p_max,
                           resolution, tolerance, sampler.count)


def critical_load(model: StructuralModel, p_max: float = DEFAULT_P_MAX, *,
                  step: float = FIRST_STEP, resolution: float = DEFAULT_RESOLUTION,
                  tolerance: float = DEFAULT_TOLERANCE) -> StabilityResult:
    """The first instability only: ``stability_windows`` stopped at the first boundary.

    The last window of the result ends at the last load sampled, past the critical load.
    An undamped reduced model (the monitor's payload path) takes a sequential scan of the
    same grid with the same tests, see ``_first_undamped``; every other model, and any
    sample pattern that scan would have to refine, goes through ``stability_windows``.
    """
    _check_options(p_max, step, resolution, tolerance)
    if not model.damped and model.modes is not None:
        result = _first_undamped(model, float(p_max), step, resolution, tolerance)
        if result is not None:
            return result
    return stability_windows(model, p_max, step=step, resolution=resolution,
                             tolerance=tolerance, stop_at_first=True)


# The imaginary parts of a spectrum with real eigenvalues only (read-only, any length).
_REAL = np.zeros(0)
_REAL.setflags(write=False)


def _undamped_sample(model: StructuralModel, load: float
                     ) -> tuple[int, np.ndarray, np.ndarray]:
    """State code and the sorted eigenvalues (real, imaginary parts) of K - p L at one
    load: ``_undamped_states`` for a single matrix. All real, the imaginary parts are
    ``_REAL``."""
    # The transpose has the same eigenvalues and is already in LAPACK's column order.
    wr, wi, _, _, info = dgeev((model.stiffness - load * model.load).T, compute_vl=0,
                               compute_vr=0, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError('eigenvalues did not converge')
    if not np.count_nonzero(wi):
        wr.sort()
        top = max(-wr[0], wr[-1])
        return (_DIVERGENCE if wr[0] < -1e-12 * top else _STABLE), wr, _REAL
    order = np.lexsort((wi, wr))
    wr, wi = wr[order], wi[order]
    magnitude = np.hypot(wr, wi)
    tol = (10.0 * _SQRT_EPS) * np.sqrt(magnitude.max() * np.maximum(magnitude, 1.0))
    if np.count_nonzero(np.abs(wi) > tol):
        return _FLUTTER, wr, wi
    return (_DIVERGENCE if wr[0] < -1e-12 * magnitude.max() else _STABLE), wr, wi


def _undamped_slots(spectra: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The lowest Omega^2, then ``_Sampler``'s slot functions, one row per sorted spectrum.

    Rows with real eigenvalues only (every stable sample, nearly always) take the short way.
    """
    real = np.array([w for w, _ in spectra])
    out = np.empty_like(real)
    out[:, 0] = real[:, 0]
    magnitude = np.abs(real)
    np.divide(real[:, 1:] - real[:, :-1], magnitude[:, 1:] + magnitude[:, :-1] + 1.0,
              out=out[:, 1:])
    np.square(out[:, 1:], out=out[:, 1:])
    for k, (wr, wi) in enumerate(spectra):
        if wi is not _REAL:
            dr, di = wr[1:] - wr[:-1], wi[1:] - wi[:-1]
            magnitude = np.hypot(wr, wi)
            scale = magnitude[1:] + magnitude[:-1] + 1.0
            out[k, 1:] = (dr * dr - di * di) / (scale * scale)
    return out


def _discriminant(wr: np.ndarray, wi: np.ndarray, j: int) -> float:
    """Re((w_{j+1} - w_j)^2): the pair's discriminant, smooth and nearly linear in p
    through their coalescence, positive for two real frequencies, negative for a pair."""
    dr = float(wr[j + 1] - wr[j])
    if wi is _REAL:
        return dr * dr
    di = float(wi[j + 1] - wi[j])
    return dr * dr - di * di


def _polynomial_root(x: list[float], f: list[float], a: float, b: float) -> float:
    """The root in (a, b) of the polynomial through the points (x, f), where f(a) and f(b)
    (two of the points) differ in sign.

    A pair's discriminant is a quadratic in p for two modes alone and an analytic function
    close to one for more, so the polynomial through the last few samples lands far closer
    than a line: the fourth degree through five grid samples at 4 apart puts a coalescence
    near p = 20 within about 1e-6. Newton's divided differences, then Newton's iteration on
    the polynomial, kept inside the bracket.
    """
    n = len(x)
    c = list(f)
    for k in range(1, n):
        for i in range(n - 1, k - 1, -1):
            c[i] = (c[i] - c[i - 1]) / (x[i] - x[i - k])

    def value_and_slope(t: float) -> tuple[float, float]:
        value, slope = c[-1], 0.0
        for i in range(n - 2, -1, -1):
            slope = slope * (t - x[i]) + value
            value = value * (t - x[i]) + c[i]
        return value, slope

    low = value_and_slope(a)[0]
    high = value_and_slope(b)[0]
    if not low * high < 0.0:
        return math.nan
    # Newton from the end nearer the root (a secant guess); far below any tolerance asked of
    # a boundary, 1e-12 relative, the polynomial's own root is good enough.
    t = a - low * (b - a) / (high - low)
    for _ in range(30):
        value, slope = value_and_slope(t)
        if value == 0.0:
            return t
        if (value < 0.0) == (low < 0.0):
            a = t
        else:
            b = t
        following = t - value / slope if slope else math.nan
        if not a < following < b:
            following = 0.5 * (a + b)
        if abs(following - t) <= 1e-12 * max(1.0, abs(t)):
            return following
        t = following
    return t


def _coalescence(model: StructuralModel, j: int, loads: list[float], values: list[float],
                 xtol: float) -> tuple[float, float, int]:
    """The load where pair ``j`` of an undamped model coalesces, its frequency, evaluations.

    ``loads`` and ``values`` are samples of the pair's discriminant, the last two
    bracketing its root. The root of the parabola through the three latest points, kept
    inside the bracket, regula falsi when it strays and bisection when the bracket stalls;
    it stops when the next step would be below ``xtol`` (the convergence is superlinear, so
    the error is well below that step), and the pair's mean frequency at the
    last evaluation is the flutter frequency at onset.
    """
    a, b = loads[-2], loads[-1]
    fa, fb = values[-2], values[-1]
    count = 0
    frequency = math.nan
    width = b - a
    while True:
        x = math.nan
        if len(loads) >= 3:
            x = _polynomial_root(loads[-_FIT:], values[-_FIT:], a, b)
        if not a < x < b:
            x = b - fb * (b - a) / (fb - fa)
        if count and count % 3 == 0:
            if b - a > 0.5 * width:
                x = 0.5 * (a + b)
            width = b - a
        if count and (abs(x - loads[-1]) < xtol or b - a <= xtol):
            return x, frequency, count
        x = min(max(x, a + 0.25 * xtol), b - 0.25 * xtol)
        _, wr, wi = _undamped_sample(model, x)
        count += 1
        fx = _discriminant(wr, wi, j)
        frequency = math.sqrt(max(0.5 * (wr[j] + wr[j + 1]), 0.0))
        if fx == 0.0 or count >= 100:
            return x, frequency, count
        if math.copysign(1.0, fx) == math.copysign(1.0, fa):
            a, fa = x, fx
        else:
            b, fb = x, fx
        loads.append(x)
        values.append(fx)


def _any_suspicious(y: np.ndarray, states: np.ndarray) -> bool:
    """``_suspicious(x, y, states).any()`` for finite slots on an equally spaced x, when
    every sample is stable but the last.

    Then a sign change is legitimate only in the last interval, alone, between different
    states. The dip test runs on |y| (the three samples of a slot share a sign): in units of
    the spacing, the parabola through y0, y1, y2 has curvature c = y0 - 2 y1 + y2 and slope
    d / 2 at the middle (d = y2 - y0), so its vertex lies within the three samples when
    |d| <= 2 c and its bottom y1 - d^2 / (8 c) is below half the smaller end value when
    d^2 > 4 c (2 y1 - min(y0, y2)).
    """
    sign = np.sign(y)
    change = sign[1:] != sign[:-1]
    last = np.count_nonzero(change[-1])
    if last > 1 or (last == 1 and states[-1] == states[-2]) or np.count_nonzero(change[:-1]):
        return True
    if y.shape[0] < 3:
        return False
    magnitude = np.abs(y)
    y0, y1, y2 = magnitude[:-2], magnitude[1:-1], magnitude[2:]
    curvature = y0 + y2 - 2.0 * y1
    rise = y2 - y0
    flagged = ((curvature > 0.0) & (np.abs(rise) <= 2.0 * curvature)
               & (rise * rise > 8.0 * curvature * (y1 - _DIP * np.minimum(y0, y2))))
    # Only the last interval may hold a sign change; a slot that changes sign there has no
    # dip to look for.
    flagged[-1] &= ~change[-1]
    if np.count_nonzero(flagged):
        return True
    if y.shape[0] < 4:
        return False
    # Foresight on the equal spacing, from the stable samples only (a slot has a kink where
    # the state changes): 3 y[i] - 3 y[i-1] + y[i-2] at i+1, from the left, and
    # 3 y[i+1] - 3 y[i+2] + y[i+3] at i, from the right.
    ahead = 3.0 * (y[2:-1] - y[1:-2]) + y[:-3]
    stable = y if states[-1] == _STABLE else y[:-1]
    behind = 3.0 * (stable[1:-2] - stable[2:-1]) + stable[3:]
    rows = behind.shape[0]
    return bool(np.count_nonzero((np.sign(ahead) == -sign[2:-1]) & ~change[2:])
                or np.count_nonzero((np.sign(behind) == -sign[1:rows + 1]) & ~change[:rows]))


@lru_cache(maxsize=32)
def _grid(p_max: float, step: float) -> tuple[float, ...]:
    """The coarse grid of the window search, equal steps of at most ``step`` (without the
    divergence loads)."""
    intervals = max(1, int(math.ceil(p_max / step)))
    return tuple(p_max * k / intervals for k in range(intervals + 1))


def _first_undamped(model: StructuralModel, p_max: float, step: float, resolution: float,
                    tolerance: float) -> StabilityResult | None:
    """The first instability of an undamped reduced model, one sample at a time.

    The grid of ``stability_windows`` is sampled from p = 0 upwards with one small LAPACK
    call each, and the scan stops at the first unstable sample. The samples then face the
    general search's tests (``_suspicious``) on its slot functions and on one more, the
    lowest Omega^2, which crosses zero where divergence starts: a dip, a foreseen sign
    change, two sign changes in one interval, a sign change between equal states, or a
    first unstable sample that is not one plain coalescence (divergence included) returns
    None, and the caller runs the general search, which refines. Otherwise the result is
    the one the general search gives.
    """
    loads = _grid(p_max, step)
    # Unloaded, the reduced model is diagonal.
    wr = np.sort(np.diag(model.stiffness))
    states = [_STABLE]
    spectra = [(wr, _REAL)]
    state = _STABLE
    for load in loads[1:]:
        state, wr, wi = _undamped_sample(model, load)
        states.append(state)
        spectra.append((wr, wi))
        if state != _STABLE:
            break
    count = len(states) - 1
    sampled = loads[:len(states)]
    slots = _undamped_slots(spectra)
    if _any_suspicious(slots, np.array(states)):
        return None
    if state == _STABLE:
        return StabilityResult(None, None, None, (Window(0.0, p_max, State.STABLE),), p_max,
                               resolution, tolerance, count)
    b = sampled[-1]
    change = np.flatnonzero(np.sign(slots[-1]) != np.sign(slots[-2]))
    # A divergence first goes to the general search: a flutter window can open and close
    # between the last stable sample and the divergence load without a trace on the samples,
    # and only samples either side of the exact load show it.
    if state != _FLUTTER or change.size != 1 or change[0] == 0:
        return None
    j = int(change[0]) - 1
    values = [_discriminant(wr, wi, j) for wr, wi in spectra[-_FIT:]]
    edge, frequency, extra = _coalescence(model, j, list(sampled[-len(values):]), values,
                                          tolerance * max(1.0, b))
    count += extra
    windows = (Window(0.0, edge, State.STABLE), Window(edge, b, _STATES[state]))
    return StabilityResult(edge, _STATES[state], frequency, windows, p_max, resolution,
                           tolerance, count)
