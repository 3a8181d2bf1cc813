"""Stability of a structural model along the load axis: states, critical load, windows.

At a load p the motion is exp(lambda tau) with lambda an eigenvalue of the model. Undamped, the
eigenvalues Omega^2 of K - p L decide: all real and positive is stable, a complex pair (two
frequencies merged) is flutter, a negative one is divergence. Damped, the column is stable while
every lambda has a negative real part; the most unstable complex lambda means flutter, a real
one divergence. When both kinds are present the state is flutter, the dynamic instability.

Window search
-------------
One sampler, one set of rules, one locator, whatever is asked:

- *Sampler* (``_Sampler``): at each load the eigenvalues (``_eigenvalues``, the one LAPACK
  entry point), the state, and smooth "slot" functions that cross zero at every flutter
  boundary. Undamped, for Omega^2 sorted by real part, the discriminants of neighbours
  g_k = Re((w_{k+1} - w_k)^2), positive for two real frequencies, negative for a complex
  pair, zero at a coalescence and analytic through it, where the frequencies themselves are
  not. Damped: the largest real parts of lambda, which
  cross zero at every flutter boundary, and ``_collisions``, which crosses zero where an
  unstable pair meets on the real axis and splits with no growth rate crossing zero.
- *Grid*: equal steps of at most ``step`` (``_grid``), plus the loads where K - p L is
  singular, the only loads where divergence can start or end, computed exactly (one small
  eigenproblem) and put in as a pair of samples either side.
- *Rules* (``_suspicious``): one slot changing sign between two different states is one
  boundary. Anything else sends the interval back to be sampled ``_REFINE`` times finer, down
  to ``resolution``: a slot that dips towards zero and turns back (a parabola through
  neighbouring samples shows it: a window narrower than the step), a sign change that the
  three samples on one side foresee (their parabola crosses zero) and the sample on the other
  side does not show, two slots changing sign in one interval, or a sign change between equal
  states (a window that opens and closes between two samples).
- *Locator* (``_locate``): the root of the slot that changes sign, from the polynomial
  through the bracket and the samples before it that share its state (``_root``), refined by
  evaluations until a step falls below ``tolerance``; several slots changing sign at once are
  settled on the states either side, bisection on the state otherwise.

The first instability alone (``critical_load``) changes only the order of work: the grid is
sampled one load at a time from p = 0 and the scan stops at the first unstable sample; the
rules then run on the samples taken, refine where they doubt, and the locator finds the first
boundary. Below the first instability every Omega^2 is positive (damped: every lambda has a
negative real part), so no singular load lies there; a divergence first is a singular load,
whose samples either side the grid holds. The exact singular loads are needed only if the
scan gets close to the pencil's floor (``model.singular_floor``, a bound below every singular
load from a few small products): below it no load is singular, and the samples the exact
loads would add, a relative 0.25 ``tolerance`` either side of each, all lie beyond the point
where the scan stops short of it.

Invariants and trade-offs: a window wider than ``resolution`` that leaves a trace on the
samples around it (a sign change, a dip, a foreseen crossing) is found; the rules are
heuristics on smooth functions, not a proof, and a window narrower than the grid step that
leaves no trace could pass. A coarser step costs fewer evaluations and leans more on the
rules; doc/engine.md and doc/benchmarks.md give the cases they were checked on.

Richer models
-------------
A reduced model's boundaries are located again on a richer one (more modes, or the full
model) near where the reduced search put them: ``refine_windows`` brackets each with the
same states either side and runs the locator on the richer model's whole spectrum;
``refine_windows_from``, given the model the windows were found on, takes Newton steps on
the eigenvalues that cross there alone (``_Crossing``: a factorisation shifted next to
them, their right and left invariant subspaces, the oblique restriction of the operator to
them), two factorisations per boundary, and the locator where a step does not settle it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from functools import lru_cache
import math
from typing import Any, cast

import numpy as np
from scipy.linalg.blas import dtrmm
from scipy.linalg.lapack import dgeev, get_lapack_funcs

from beck_monitor.engine.model import (
    BAND,
    BandedForms,
    ModelDerivative,
    singular_floor,
    singular_loads,
    StructuralModel,
)
from beck_monitor.engine.settings import DEFAULT_P_MAX

# The coarse grid's step. The rules, not the grid, find a window narrower than a step (a
# dip, a foreseen crossing, two sign changes): from this step they see the windows a grid
# twice as fine sees; a coarser grid leans on them more, and one twice as coarse hides a
# window of the regression cases (doc/benchmarks.md gives the comparison on random columns,
# test/test_fast_paths.py repeats it).
DEFAULT_STEP = 4.0
# The first instability alone: the same grid, scanned from p = 0 up to its first unstable
# sample; tests compare it with a fine grid.
FIRST_STEP = DEFAULT_STEP
DEFAULT_RESOLUTION = 1e-3
DEFAULT_TOLERANCE = 1e-6
# A flagged interval is sampled this many times finer.
_REFINE = 4
# Samples behind the locator's polynomial: its error falls with each one while the slot is
# analytic across them, and a sample past a kink only costs the safeguarded iteration a step.
_FIT = 6
# A parabola whose bottom comes closer to zero than this fraction of its smaller end value is a
# dip: two roots may lie between the samples.
_DIP = 0.5
# Damped: the exponents with the largest real parts watched for meetings on the real axis.
_COLLIDING = 6
# Damped: the largest real parts of lambda used as slots, relative to the largest |lambda|,
# times a fixed weight. The weight only orders the slots where several change sign in one
# interval; the states either side confirm the locator's root whichever it takes.
_GROWTH_SLOTS = 4
_GROWTH_WEIGHT = 1e3
# An Omega^2 below -_NEGATIVE times the largest |Omega^2| is negative (divergence): the relative
# round-off of a symmetric-like spectrum, far below any physical stiffness margin.
_NEGATIVE = 1e-12
# Undamped: near a coalescence the imaginary parts carry round-off of order sqrt(eps |A| c),
# eps |A| the backward error of the eigenvalues (|A| their largest magnitude) and c the
# coupling of the two that meet, which in mass-normalised coordinates is of the order of
# their own value (``_coupling``); a pair is complex beyond this multiple of it.
_PAIR = 10.0 * math.sqrt(np.finfo(float).eps)
# Inverse form: a value this small against the largest one lies a few decades from the
# absolute round-off, eps |A|, which is then its imaginary part's size; the coupling is taken
# at least this, which keeps the bound 1000 times above it.
_PAIR_FLOOR = 1e4 * np.finfo(float).eps
# Damped: absolute round-off is eps |A|; heavily damped high modes make |A| large, so the
# tolerance has a part relative to each eigenvalue too.
_GROWTH_ABSOLUTE = 100.0 * np.finfo(float).eps
_GROWTH_RELATIVE = 1e-12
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
class Samples:
    """A search's samples below its first boundary, on the model searched.

    Attributes
    ----------
    loads : tuple of float
        Ascending, from p = 0.
    slots : tuple of ndarray
        The slot functions at each load (``_Sampler``).
    lowest : tuple of float
        Undamped, the real part of the lowest Omega^2 at each load; empty damped.
    """

    loads: tuple[float, ...]
    slots: tuple[np.ndarray, ...]
    lowest: tuple[float, ...]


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
    meetings : tuple of (float or None)
        Undamped, at each boundary located on the slot of a pair of Omega^2, the Omega^2
        where the two meet there (on the model searched); None elsewhere, and empty where
        the boundaries are not the search's own.
    samples : Samples or None
        The search's samples below the first boundary, or below p_max where there is none
        (on the model searched); None where the first boundary is not the search's own.
    """

    critical_load: float | None
    mode: State | None
    frequency: float | None
    windows: tuple[Window, ...]
    p_max: float
    resolution: float
    tolerance: float
    evaluations: int = field(default=0, compare=False)
    meetings: tuple[float | None, ...] = field(default=(), compare=False, repr=False)
    samples: Samples | None = field(default=None, compare=False, repr=False)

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


def _eigenvalues(matrices: np.ndarray) -> np.ndarray:
    """Eigenvalues of each matrix of a stack (k, n, n), shape (k, n), or of one matrix
    (n, n), shape (n,); real (float) when all are, as numpy's ``eigvals`` gives them,
    complex otherwise.

    The one eigenvalue routine of the search. A single small matrix goes straight to LAPACK,
    whose call costs less than numpy's wrapper; the transpose has the same eigenvalues and is
    already in LAPACK's column order. ``matrices`` may be overwritten.
    """
    single = matrices.ndim == 2
    if not single and matrices.shape[0] != 1:
        return np.linalg.eigvals(matrices).astype(complex)
    wr, wi, _, _, info = dgeev(
        matrices.T if single else matrices[0].T, compute_vl=0, compute_vr=0, overwrite_a=1
    )
    if info != 0:
        raise np.linalg.LinAlgError('eigenvalues did not converge')
    values = wr + 1j * wi if np.count_nonzero(wi) else wr
    return values if single else values[None]


def _exponents(omega_squared: np.ndarray) -> np.ndarray:
    """Undamped: the exponents lambda = +-i Omega of each row of Omega^2, shape (k, 2n)."""
    root = 1j * np.sqrt(omega_squared.astype(complex))
    return np.concatenate([root, -root], axis=1)


def _negative(low: float | np.ndarray, top: float | np.ndarray) -> bool | np.ndarray:
    """Is the lowest Omega^2 ``low`` negative (divergence), against the largest magnitude
    ``top`` of its spectrum?"""
    return low < -_NEGATIVE * top


def _coupling(magnitude: np.ndarray, top: np.ndarray | float, inverse: bool) -> np.ndarray:
    """The coupling scale c of the pair test for eigenvalues of magnitudes ``magnitude``
    (largest ``top`` per row) of K - p L, or of its inverse (``inverse``).

    Two Omega^2 meet when p L has moved them by their gap, so the coupling of a merging pair
    is of the order of its own value, in either form. Where a pair meets near Omega^2 = 0
    (divergence-type, the lowest of K - p L) the coupling stays of the order of the column's
    own Omega^2, 1 in these units, while the value vanishes: the direct form keeps that
    floor. The inverse form has those pairs at its top, and its smallest values are the
    stiffest modes, whose coupling is their own size down to the round-off floor
    ``_PAIR_FLOOR``: a floor of 1 there (an Omega^2 of 1) lies above every value but the
    slowest modes' and would give every pair the slowest mode's bound.
    """
    if inverse:
        return np.maximum(magnitude, _PAIR_FLOOR * top)
    return np.maximum(magnitude, 1.0)


def _pairs(
    w: np.ndarray, magnitude: np.ndarray, top: np.ndarray | float, inverse: bool = False
) -> np.ndarray:
    """Which values of ``w`` (Omega^2, or their inverses; magnitudes ``magnitude``, largest
    ``top`` per row) belong to a complex pair, beyond the round-off of a coalescence."""
    return np.abs(w.imag) > _PAIR * np.sqrt(top * _coupling(magnitude, top, inverse))


def _undamped_states(w: np.ndarray, inverse: bool = False) -> np.ndarray:
    """State codes of rows of Omega^2 (or of their inverses, ``inverse``, which have the same
    signs and complex pairs), each row sorted by real part."""
    if not np.iscomplexobj(w):
        low = w[:, 0]
        negative = _negative(low, np.maximum(-low, w[:, -1]))
        return np.where(negative, _DIVERGENCE, _STABLE)
    magnitude = np.abs(w)
    top = magnitude.max(axis=1)
    negative = _negative(w.real.min(axis=1), top)
    complex_pair = _pairs(w, magnitude, top[:, None], inverse).any(axis=1)
    return np.where(complex_pair, _FLUTTER, np.where(negative, _DIVERGENCE, _STABLE))


def _undamped_state(w: np.ndarray) -> int:
    """``_undamped_states`` of one row of Omega^2 (the direct form), in plain floats where
    they cost less than arrays."""
    if w.dtype.kind == 'c':
        magnitude = np.abs(w)
        top = float(magnitude.max())
        # The pair test's bound lies between _PAIR sqrt(top) and _PAIR sqrt(top max(top, 1)):
        # the largest imaginary part alone settles it unless it falls between the two.
        widest = float(np.abs(w.imag).max())
        if widest > _PAIR * math.sqrt(top * max(top, 1.0)):
            return _FLUTTER
        if widest > _PAIR * math.sqrt(top) and _pairs(w, magnitude, top).any():
            return _FLUTTER
        return _DIVERGENCE if _negative(float(w.real.min()), top) else _STABLE
    # Real and sorted: the largest magnitude is at one end.
    low = float(w[0])
    return _DIVERGENCE if _negative(low, max(-low, float(w[-1]))) else _STABLE


def _damped_states(lam: np.ndarray) -> np.ndarray:
    """State codes of rows of exponents lambda (or of their inverses)."""
    magnitude = np.abs(lam)
    top = np.max(magnitude, axis=1, keepdims=True)
    tol = _GROWTH_ABSOLUTE * top + _GROWTH_RELATIVE * magnitude
    unstable = lam.real > tol
    oscillating = np.abs(lam.imag) > tol
    states = np.zeros(lam.shape[0], dtype=int)
    states[np.any(unstable, axis=1)] = _DIVERGENCE
    states[np.any(unstable & oscillating, axis=1)] = _FLUTTER
    return states


def _eigen_states(model: StructuralModel, loads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (Omega^2 undamped, lambda damped) at each load, and the state codes.

    The full model's matrices reach |A| ~ N^4 through their highest modes, which would set
    the round-off tolerance far above the low eigenvalues that decide stability; there the
    eigenvalues of A^-1 are classified instead: the slowest modes become the largest, and
    signs and complex pairs are the same.

    Undamped, the values classified are sorted by real part (then imaginary part), as
    ``_undamped_states`` expects; a reduced model's Omega^2 come back in that order.
    """
    return _matrix_states(_matrices(model, loads), model.damped, model.modes is None)


def _matrices(model: StructuralModel, loads: np.ndarray) -> np.ndarray:
    """The matrices whose eigenvalues decide the state at each load: K - p L undamped, the
    first-order matrices damped."""
    return model.state_matrices(loads) if model.damped else model.dynamic_matrices(loads)


def _matrix_states(
    matrices: np.ndarray, damped: bool, full: bool
) -> tuple[np.ndarray, np.ndarray]:
    """``_eigen_states`` of a stack of ``_matrices`` of a damped or undamped, full or
    reduced model."""
    undamped = not damped
    classify = _undamped_states if undamped else _damped_states
    if not full:
        values = _eigenvalues(matrices)
        if undamped:
            values.sort(axis=1)
        return values, classify(values)
    inverse = _eigenvalues(np.linalg.inv(matrices))
    if not undamped:
        return 1.0 / inverse, _damped_states(inverse)
    inverse.sort(axis=1)
    return 1.0 / inverse, _undamped_states(inverse, inverse=True)


def _squared_gaps(w: np.ndarray) -> np.ndarray:
    """Re((w_{k+1} - w_k)^2) of neighbours in each row (or in one row), sorted by real part:
    negative for a conjugate pair, positive for two real values, zero where they meet.

    Unscaled: the discriminant of two eigenvalues is analytic through their meeting (a
    quadratic in p for two modes alone), so the locator's polynomial through samples either
    side of a root lands close to it, and the parabolas of the rules follow it; any scale
    that varies with p would bend it. The rules compare each slot with itself only.
    """
    gap = w[..., 1:] - w[..., :-1]
    return (gap * gap).real


def _collisions(lam: np.ndarray, count: int = _COLLIDING) -> np.ndarray:
    """Damped: where an unstable pair meets on the real axis and splits (flutter turning into
    divergence, or back), no growth rate crosses zero. The exponents with the largest real
    parts, sorted by real part (a conjugate pair side by side), give the squared gaps of
    neighbours, smooth through such a meeting like the undamped slots. NaN unless both grow:
    only two growing exponents can meet and change the state (a stable one must cross zero, a
    divergence load, before it meets a growing one).
    """
    order = np.lexsort((lam.imag, -lam.real))[:, :count]
    top = np.take_along_axis(lam, order, axis=1)
    out = _squared_gaps(top)
    out[(top[:, 1:].real <= 0.0) | (top[:, :-1].real <= 0.0)] = np.nan
    return out


def _damped_slots(lam: np.ndarray) -> np.ndarray:
    """The largest growth rates (once per conjugate pair), scaled, then ``_collisions``."""
    real = np.where(lam.imag >= 0.0, lam.real, -np.inf)
    growth = -np.sort(-real, axis=1)[:, :_GROWTH_SLOTS]
    scale = np.max(np.abs(lam), axis=1, keepdims=True)
    return np.hstack([growth / np.maximum(scale, 1.0) * _GROWTH_WEIGHT, _collisions(lam)])


class _Sampler:
    """States and slot functions at any loads; counts eigenvalue evaluations.

    ``pair`` holds (load, Omega^2 midway between the two) of the pair whose slot was
    evaluated last (undamped): at a coalescence that is where they meet, and its root the
    flutter frequency.
    """

    def __init__(self, model: StructuralModel) -> None:
        self.model = model
        self.count = 0
        self.pair: tuple[float, float] | None = None
        self.damped = model.damped
        self.diagonal = model.modes is not None
        # An undamped reduced model takes one load at a time without stacking (``one``).
        self.direct = self.diagonal and not self.damped
        # Unloaded, a reduced model on its own modes is diagonal: p = 0 needs no eigenvalue
        # problem. A model moved off its modes (``model.perturbed``) is not, and solves it.
        self.unloaded: np.ndarray | None = None
        if self.direct:
            self.stiffness, self.load = model.stiffness, model.load
            diagonal = model.stiffness.diagonal()
            if np.array_equal(model.stiffness, np.diag(diagonal)):
                self.unloaded = np.sort(diagonal)
                self.unloaded_gaps = _squared_gaps(self.unloaded)

    def __call__(self, loads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State codes (k,) and slots (k, m) at ``loads``."""
        states, slots, _ = self.sample(loads)
        return states, slots

    def sample(self, loads: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """State codes, slots and the eigenvalues behind them (Omega^2 sorted, or lambda)."""
        loads = np.asarray(loads, dtype=float).reshape(-1)
        if self.damped:
            self.count += loads.size
            lam, states = _eigen_states(self.model, loads)
            return states, _damped_slots(lam), lam
        if self.direct and loads.size == 1:
            state, slots, w = self.one(float(loads[0]))
            return np.array([state]), slots[None], w[None]
        if self.unloaded is not None and loads[0] == 0.0:
            # A grid from p = 0: unloaded, the reduced model is diagonal (as in ``one``).
            states, slots, w = self.sample(loads[1:])
            w = np.vstack((self.unloaded, w))
            return np.concatenate(([_STABLE], states)), np.vstack((self.unloaded_gaps, slots)), w
        self.count += loads.size
        w, states = _eigen_states(self.model, loads)
        if not self.diagonal:
            # The full model's Omega^2 come from sorted inverses.
            w = np.sort(w, axis=1)
        return states, _squared_gaps(w), w

    def one(self, load: float) -> tuple[int, np.ndarray, np.ndarray]:
        """State code, slots (m,) and eigenvalues at one load: ``sample`` of one load.

        The scan and the locator take one load at a time; an undamped reduced model then
        skips the stacking of ``_eigen_states``: the same matrix K - p L, the same LAPACK
        call, the same sort and the same state rule, on one row.
        """
        if not self.direct:
            states, slots, w = self.sample(np.array([load]))
            return int(states[0]), slots[0], w[0]
        if load == 0.0 and self.unloaded is not None:
            return _STABLE, self.unloaded_gaps, self.unloaded
        self.count += 1
        w = _eigenvalues(self.stiffness - load * self.load)
        w.sort()
        return _undamped_state(w), _squared_gaps(w), w

    def slot(self, load: float, j: int) -> float:
        """Slot ``j`` at one load: the locator's evaluation."""
        _, slots, w = self.one(load)
        if not self.damped:
            self.pair = (load, 0.5 * float((w[j] + w[j + 1]).real))
        return float(slots[j])


def _parabolas(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The parabola through each three neighbouring samples k, k+1, k+2 in Newton's form,
    y[k] + d (t - x[k]) + c (t - x[k]) (t - x[k+1]): (d, c), each (n - 2, slots)."""
    h = (x[1:] - x[:-1])[:, None]
    slope = (y[1:] - y[:-1]) / h
    d = slope[:-1]
    return d, (slope[1:] - d) / (h[:-1] + h[1:])


def _dips(
    x: np.ndarray, y: np.ndarray, sign: np.ndarray, d01: np.ndarray, a: np.ndarray
) -> np.ndarray:
    """Per interval (x[i], x[i+1]): does a parabola through three neighbouring samples dip
    towards zero inside it by more than ``_DIP`` of the smaller end value (two close
    roots)?"""
    flag = np.zeros(x.size - 1, dtype=bool)
    middle = sign[1:-1]
    # Only a parabola curving back towards the samples' own side can dip towards zero
    # (NaN compares false, so missing slots drop out here, and so does a zero slot).
    curving = (a * middle > 0.0) & (sign[:-2] == middle) & (sign[2:] == middle)
    # Its vertex; only a vertex between the three samples can be a dip between them, and
    # the test of its depth then runs on those alone. All on whole arrays: there are few
    # samples, and every indexing step would cost more than the arithmetic it saves.
    vertex = (0.5 * (x[:-2] + x[1:-1]))[:, None] - np.divide(
        d01, 2.0 * a, out=np.zeros_like(a), where=curving
    )
    near = curving & (vertex >= x[:-2, None]) & (vertex <= x[2:, None])
    if not near.any():
        return flag
    x0, x1 = x[:-2, None], x[1:-1, None]
    bottom = y[1:-1] + (vertex - x1) * (d01 + a * (vertex - x0))
    deep = near & (
        (np.abs(bottom) < _DIP * np.minimum(np.abs(y[:-2]), np.abs(y[2:])))
        | (np.sign(bottom) != middle)
    )
    if not deep.any():
        return flag
    left = deep & (vertex <= x1)
    flag[:-1] |= left.any(axis=1)
    flag[1:] |= (deep & ~left).any(axis=1)
    return flag


def _foreseen(
    x: np.ndarray, y: np.ndarray, states: np.ndarray, sign: np.ndarray, a: np.ndarray
) -> np.ndarray:
    """Per interval (x[i], x[i+1]): do the three samples on one side foresee a sign change
    of a slot across it that the sample on the other side does not show?

    A window that opens and closes inside one step shows no sign change at its ends, and
    its dip may be too sharp for the samples around it to form a parabola with a minimum
    there; but the slot's approach to zero is smooth, and the parabola through the samples
    before the window carries it across zero (or the samples after it, backwards). The
    three samples must share a state: across a boundary the slots have kinks.

    The parabola through three of four neighbouring samples misses the fourth by the
    cubic's term: with ``a`` the second divided differences, through j..j+2 it foresees
    y[j+3] - (a[j+1] - a[j]) (x[j+3] - x[j+1]) (x[j+3] - x[j+2]) at x[j+3], and through
    j+1..j+3 it foresees y[j] + (a[j+1] - a[j]) (x[j+1] - x[j]) (x[j+2] - x[j]) at x[j].
    """
    flag = np.zeros(x.size - 1, dtype=bool)
    if x.size < 4:
        return flag
    third = a[1:] - a[:-1]
    # From the left: samples i-2, i-1, i foresee the value at i+1 (i = 2 .. n-2).
    ahead = y[3:] - third * ((x[3:] - x[1:-2]) * (x[3:] - x[2:-1]))[:, None]
    missed = (np.sign(ahead) == -sign[2:-1]) & (sign[3:] == sign[2:-1])
    if missed.any():
        same = (states[:-3] == states[2:-1]) & (states[1:-2] == states[2:-1])
        flag[2:] |= missed.any(axis=1) & same
    # From the right: samples i+1, i+2, i+3 foresee the value at i (i = 0 .. n-4).
    behind = y[:-3] + third * ((x[1:-2] - x[:-3]) * (x[2:-1] - x[:-3]))[:, None]
    missed = (np.sign(behind) == -sign[1:-2]) & (sign[:-3] == sign[1:-2])
    if missed.any():
        same = (states[2:-1] == states[1:-2]) & (states[3:] == states[1:-2])
        flag[:-2] |= missed.any(axis=1) & same
    return flag


def _suspicious(loads: np.ndarray, slots: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Intervals that may hold more boundaries than their end states show.

    One slot changing sign between two different states is one boundary, located later.
    Anything else needs a finer look: a slot that dips towards zero and turns back (a narrow
    window, revealed by a parabola through neighbouring samples), a sign change that the
    samples on one side foresee and the other side does not show, two slots changing sign in
    one interval (two boundaries, or a window inside another), or a sign change between
    equal states (a window that opens and closes between the samples).
    """
    sign = np.sign(slots)
    # Any step of the sign is a change, to or from zero too; a missing (NaN) slot changes
    # nothing (its step is NaN, which compares false).
    changes = np.add.reduce(np.abs(sign[1:] - sign[:-1]) > 0.0, axis=1)
    flag = (changes >= 2) | ((changes == 1) & (states[1:] == states[:-1]))
    if loads.size >= 3:
        d01, a = _parabolas(loads, slots)
        flag |= _dips(loads, slots, sign, d01, a)
        flag |= _foreseen(loads, slots, states, sign, a)
    return flag


def _polynomial_root(x: list[float], f: list[float], a: float, b: float) -> float:
    """The root in (a, b) of the polynomial through the points (x, f), where f(a) and f(b)
    (two of the points) differ in sign; NaN if the polynomial does not change sign there.

    A pair's discriminant is a quadratic in p for two modes alone and an analytic function
    close to one for more, so the polynomial through the last few samples lands far closer
    than a line. Newton's divided differences, then Newton's iteration on the polynomial,
    kept inside the bracket.
    """
    n = len(x)
    c = list(f)
    for k in range(1, n):
        for i in range(n - 1, k - 1, -1):
            c[i] = (c[i] - c[i - 1]) / (x[i] - x[i - k])
    # Horner's scheme from the highest coefficient down, in plain floats.
    nodes = list(zip(x[n - 2 :: -1], c[n - 2 :: -1]))
    top = c[-1]

    def value_and_slope(t: float) -> tuple[float, float]:
        value, slope = top, 0.0
        for node, coefficient in nodes:
            offset = t - node
            slope = slope * offset + value
            value = value * offset + coefficient
        return value, slope

    # The samples' own values where the ends are samples: the polynomial through them can
    # miss a zero sample by a rounding of the other sign.
    low = f[x.index(a)] if a in x else value_and_slope(a)[0]
    high = f[x.index(b)] if b in x else value_and_slope(b)[0]
    if not low * high < 0.0:
        return math.nan
    # Newton from a secant guess; far below any tolerance asked of a boundary, 1e-12
    # relative, the polynomial's own root is good enough.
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
        # Converged before the bracket's safeguard: a step this small may land on or just
        # past a bracket end by rounding, and halving the bracket from there would only creep.
        if abs(following - t) <= 1e-12 * max(1.0, abs(t)):
            return min(max(following, a), b)
        if not a < following < b:
            following = 0.5 * (a + b)
        t = following
    return t


def _root(
    f: Callable[[float], float],
    loads: list[float],
    values: list[float],
    xtol: float,
    smooth: bool = True,
) -> float:
    """The root of ``f`` bracketed by the last two of ``loads`` (ascending, samples of f).

    The root of the polynomial through the latest ``_FIT`` samples, kept inside the bracket,
    regula falsi when it strays and bisection when the bracket stalls for three steps. For a
    ``smooth`` f it stops when the next step would be below ``xtol``: the convergence is
    superlinear, so the error is then well below that step. A growth rate is not smooth where
    a pair meets (it bends like a square root, and with a vanishing damping it is flat on the
    stable side), so steps can stall far from the root: otherwise it stops only when the
    bracket itself is narrower than ``xtol``, probing just across the step that stalled.
    """
    loads, values = list(loads), list(values)
    a, b = loads[-2], loads[-1]
    fa, fb = values[-2], values[-1]
    count = 0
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
        # A bracket within ``xtol`` holds its root closely enough, from the start too (two
        # samples a hair apart): a step kept a quarter ``xtol`` inside it would leave it.
        if b - a <= xtol:
            return x
        if count and abs(x - loads[-1]) < xtol:
            if smooth:
                return x
            # Probe one xtol across the stalled step: the bracket either closes there or
            # loses that much, and the bisection above keeps halving it.
            x = loads[-1] + (xtol if loads[-1] == a else -xtol)
        x = min(max(x, a + 0.25 * xtol), b - 0.25 * xtol)
        fx = f(x)
        count += 1
        if fx == 0.0 or count >= 100:
            return x
        if math.copysign(1.0, fx) == math.copysign(1.0, fa):
            a, fa = x, fx
        else:
            b, fb = x, fx
        loads.append(x)
        values.append(fx)


def _bisect(sampler: _Sampler, a: float, b: float, state_a: int, tolerance: float) -> float:
    while b - a > tolerance * max(1.0, abs(b)):
        mid = 0.5 * (a + b)
        if sampler.one(mid)[0] == state_a:
            a = mid
        else:
            b = mid
    return 0.5 * (a + b)


_Sample = tuple[int, np.ndarray]


def _locate(
    sampler: _Sampler, points: list[float], cache: dict[float, _Sample], i: int, tolerance: float
) -> float:
    """The boundary between the states sampled at ``points[i]`` and ``points[i + 1]``.

    The root of the slot that changes sign (``_root``), from the bracket and up to
    ``_FIT - 2`` samples before it in the same state (the slot is smooth within a state);
    when several slots change sign the states just either side confirm the root; bisection
    on the state otherwise.
    """
    a, b = points[i], points[i + 1]
    (state_a, slots_a), (state_b, slots_b) = cache[a], cache[b]
    change = (
        np.isfinite(slots_a) & np.isfinite(slots_b) & (np.sign(slots_a) != np.sign(slots_b))
    ).nonzero()[0]
    xtol = tolerance * max(1.0, abs(b))
    if change.size:
        if change.size == 1:
            j = int(change[0])
        else:
            j = int(change[np.argmax(np.abs(slots_a[change] - slots_b[change]))])
        loads, values = [a, b], [float(slots_a[j]), float(slots_b[j])]
        for k in range(i - 1, max(i - _FIT + 1, 0) - 1, -1):
            state, slots = cache[points[k]]
            value = float(slots[j])
            if state != state_a or not math.isfinite(value):
                break
            loads.insert(0, points[k])
            values.insert(0, value)
        root = _root(lambda p: sampler.slot(p, j), loads, values, xtol, not sampler.damped)
        if change.size == 1:
            return root
        left, right = max(a, root - 0.5 * xtol), min(b, root + 0.5 * xtol)
        states = sampler(np.array([left, right]))[0]
        if states[0] == state_a and states[1] == state_b:
            return root
        if states[0] == state_a:
            a = left
        if states[1] == state_b:
            b = right
    return _bisect(sampler, a, b, state_a, tolerance)


def _onset_frequency(model: StructuralModel, load: float, state: State | None) -> float:
    if state is State.DIVERGENCE:
        return 0.0
    values = _eigen_states(model, np.array([load]))[0]
    lam = values[0] if model.damped else _exponents(values)[0]
    unstable = lam[np.abs(lam.imag) > 0.0]
    return float(abs(unstable[np.argmax(unstable.real)].imag))


def states(model: StructuralModel, loads: tuple[float, ...]) -> tuple[State, ...]:
    """The state at each of ``loads`` (finite), from one stacked eigenvalue call."""
    return states_of([(model, loads)])[0]


def states_of(
    checks: Sequence[tuple[StructuralModel, tuple[float, ...]]],
) -> list[tuple[State, ...]]:
    """``states`` of several models, each at its loads, from one stacked eigenvalue call
    per kind of model (its size, damped or not, full or reduced)."""
    kinds: dict[tuple[int, bool, bool], list[int]] = {}
    for i, (model, _) in enumerate(checks):
        kinds.setdefault((model.size, model.damped, model.modes is None), []).append(i)
    out: list[tuple[State, ...]] = [()] * len(checks)
    for (_, damped, full), members in kinds.items():
        stacks = [_matrices(checks[i][0], np.array(checks[i][1], dtype=float)) for i in members]
        codes = _matrix_states(np.concatenate(stacks), damped, full)[1].tolist()
        start = 0
        for i, stack in zip(members, stacks):
            out[i] = tuple(_STATES[code] for code in codes[start : start + stack.shape[0]])
            start += stack.shape[0]
    return out


def spectrum(model: StructuralModel, load: float) -> Spectrum:
    """Eigenvalues lambda (motion exp(lambda tau)) and the state at one load."""
    load = float(load)
    if not math.isfinite(load):
        raise ValueError(f'load must be finite, got {load!r}')
    values, codes = _eigen_states(model, np.array([load]))
    lam = values[0] if model.damped else _exponents(values)[0]
    order = np.lexsort((lam.imag, -lam.real))
    return Spectrum(load, lam[order], _STATES[codes[0]])


def _check_options(p_max: float, step: float, resolution: float, tolerance: float) -> None:
    for name, value in (
        ('p_max', p_max),
        ('step', step),
        ('resolution', resolution),
        ('tolerance', tolerance),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
    if resolution > step:
        raise ValueError(f'resolution {resolution!r} must not exceed step {step!r}')


@lru_cache(maxsize=32)
def _grid(p_max: float, step: float) -> tuple[float, ...]:
    """The coarse grid of the window search, equal steps of at most ``step`` (without the
    divergence loads)."""
    intervals = max(1, int(math.ceil(p_max / step)))
    return tuple(p_max * k / intervals for k in range(intervals + 1))


def _search(
    model: StructuralModel,
    p_max: float,
    step: float,
    resolution: float,
    tolerance: float,
    first_only: bool,
) -> StabilityResult:
    """The window search (see the module's description); ``first_only`` stops it at the
    first boundary, sampling the grid one load at a time from p = 0."""
    sampler = _Sampler(model)
    cache: dict[float, _Sample] = {}
    # Samples this close either side of a singular load bracket the divergence boundary.
    eps = 0.25 * tolerance
    grid = list(_grid(p_max, step))
    pencil = model.singular_pencil()
    # Undamped, the real part of the lowest Omega^2 at each sample (``Samples``).
    lowest: dict[float, float] = {}

    def first_unstable(points: list[float], below: float = math.inf) -> int | None:
        """The count of samples up to the first unstable one, taken one load at a time from
        p = 0; None at the first load not ``below``."""
        for k, load in enumerate(points):
            if load >= below:
                return None
            if load not in cache:
                state, slots, w = sampler.one(load)
                cache[load] = (state, slots)
                lowest[load] = float(w[0].real)
            if cache[load][0] != _STABLE:
                return k + 1
        return len(points)

    divergence: list[float] | None = None
    if first_only:
        # No load below the pencil's floor is singular: the grid alone is scanned up to
        # 2 eps short of it, and only a scan that gets there needs the exact singular loads.
        # Their samples (eps short of each) all lie beyond that point: where the floor comes
        # close to a singular load, its eigenvalue is well conditioned and its round-off far
        # below eps. So the scan goes on with the samples it has.
        taken = first_unstable(grid, singular_floor(pencil) * (1.0 - 2.0 * eps))
        if taken is not None:
            divergence = []
    if divergence is None:
        # The singular loads come first (for the whole search, or a first instability past
        # the floor): a divergence window can open and close between two stable samples and
        # leave no trace on them (no slot changes sign), so no sample can ask for them
        # later; only the samples either side of the exact loads show such a window.
        divergence = [p for p in singular_loads(pencil) if 0.0 < p < p_max]
        if divergence:
            around = {
                min(max(p * factor, 0.0), p_max)
                for p in divergence
                for factor in (1.0 - eps, 1.0 + eps)
            }
            grid = sorted(around.union(grid))
        if first_only:
            taken = first_unstable(grid)
    loads = np.array(grid)

    def evaluate(local: np.ndarray) -> list[float]:
        keys = local.tolist()
        fresh = [p for p in keys if p not in cache]
        if fresh:
            states, slots, values = sampler.sample(np.array(fresh))
            cache.update(zip(fresh, zip(states.tolist(), slots)))
            if not sampler.damped:
                lowest.update(zip(fresh, values[:, 0].real.tolist()))
        return keys

    def scan(local: np.ndarray) -> None:
        pending = [local]
        while pending:
            local = pending.pop()
            samples = [cache[p] for p in evaluate(local)]
            states = np.array([state for state, _ in samples])
            slots = np.array([slot for _, slot in samples])
            for i in _suspicious(local, slots, states).nonzero()[0]:
                width = local[i + 1] - local[i]
                if width <= resolution * (1.0 + 1e-9):
                    continue
                count = min(_REFINE, int(math.ceil(width / resolution)))
                pending.append(np.linspace(local[i], local[i + 1], count + 1))

    # The first instability alone changes the order of work only: the rules run on the
    # samples taken one at a time.
    scan(loads[:taken] if first_only else loads)
    points = sorted(cache)

    boundaries: list[float] = []
    frequencies: list[float | None] = []
    meetings: list[float | None] = []
    windows_states = [_STATES[cache[points[0]][0]]]
    for i, (a, b) in enumerate(zip(points, points[1:])):
        if cache[a][0] == cache[b][0]:
            continue
        inside = [p for p in divergence if a < p < b]
        if inside and b - a <= 2.0 * eps * max(1.0, b) * 1.01:
            edge = inside[0]
        else:
            sampler.pair = None
            edge = _locate(sampler, points, cache, i, tolerance)
        pair = sampler.pair
        met = pair[1] if pair and abs(pair[0] - edge) <= tolerance * max(1.0, edge) else None
        meetings.append(met)
        frequencies.append(None if met is None else math.sqrt(max(met, 0.0)))
        sampler.pair = None
        boundaries.append(float(edge))
        windows_states.append(_STATES[cache[b][0]])
        if first_only:
            break

    edges = [0.0] + boundaries
    last = p_max if not first_only else float(points[-1])
    windows = tuple(
        Window(edges[i], edges[i + 1] if i + 1 < len(edges) else last, windows_states[i])
        for i in range(len(edges))
    )
    critical = next(((w.start, w.state) for w in windows if w.state is not State.STABLE), None)
    load: float | None = None
    mode: State | None = None
    frequency: float | None = None
    if critical is not None:
        load, mode = critical
        frequency = frequencies[boundaries.index(load)] if load in boundaries else None
        if frequency is None or mode is not State.FLUTTER or model.damped:
            probe = load * (1.0 + 2.0 * tolerance) + 2.0 * tolerance
            frequency = _onset_frequency(model, probe, mode)
    return StabilityResult(
        load,
        mode,
        frequency,
        windows,
        p_max,
        resolution,
        tolerance,
        sampler.count,
        tuple(meetings),
        # Below the first boundary, or every sample where there is none.
        _samples(points, cache, lowest, p_max if load is None else load, sampler.damped),
    )


def _samples(
    points: list[float],
    cache: dict[float, _Sample],
    lowest: dict[float, float],
    below: float,
    damped: bool,
) -> Samples:
    """The search's samples below ``below`` (its first boundary, or p_max)."""
    kept = [p for p in points if p < below]
    return Samples(
        tuple(kept),
        tuple(cache[p][1] for p in kept),
        tuple(lowest[p] for p in kept) if not damped else (),
    )


def stability_windows(
    model: StructuralModel,
    p_max: float = DEFAULT_P_MAX,
    *,
    step: float = DEFAULT_STEP,
    resolution: float = DEFAULT_RESOLUTION,
    tolerance: float = DEFAULT_TOLERANCE,
    stop_at_first: bool = False,
) -> StabilityResult:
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
        ends at the last load sampled, past the critical load, or at p_max.

    Returns
    -------
    StabilityResult
    """
    _check_options(p_max, step, resolution, tolerance)
    return _search(model, float(p_max), step, resolution, tolerance, stop_at_first)


def critical_load(
    model: StructuralModel,
    p_max: float = DEFAULT_P_MAX,
    *,
    step: float = FIRST_STEP,
    resolution: float = DEFAULT_RESOLUTION,
    tolerance: float = DEFAULT_TOLERANCE,
) -> StabilityResult:
    """The first instability only: ``stability_windows`` stopped at the first boundary, on
    the same grid by default.

    The last window of the result ends at the last load sampled, past the critical load.
    """
    return stability_windows(
        model, p_max, step=step, resolution=resolution, tolerance=tolerance, stop_at_first=True
    )


# A boundary re-located on a richer model is looked for this far (relative to max(1, p)) from
# where the first model put it, then four and sixteen times as far: reduced and richer models
# differ by far less where the reduced model is trusted.
_REFINED_BRACKET = 2e-3
_WIDENINGS = (1.0, 4.0, 16.0)


def _relocate(
    sampler: _Sampler,
    edge: float,
    low: float,
    high: float,
    before: int,
    after: int,
    tolerance: float,
) -> float | None:
    """The boundary of ``sampler``'s model between the states ``before`` and ``after`` near
    ``edge``, bracketed between ``low`` and ``high`` (the neighbouring boundaries) by
    ``_WIDENINGS`` of ``_REFINED_BRACKET`` and located by the search's locator; None when no
    bracket shows those states."""
    for widen in _WIDENINGS:
        reach = widen * _REFINED_BRACKET * max(1.0, edge)
        a = max(edge - reach, 0.5 * (low + edge))
        b = min(edge + reach, 0.5 * (edge + high))
        codes, slots = sampler(np.array([a, b]))
        if codes[0] == before and codes[1] == after:
            cache = {a: (before, slots[0]), b: (after, slots[1])}
            return _locate(sampler, [a, b], cache, 0, tolerance)
    return None


def _carried(
    result: StabilityResult,
    model: StructuralModel,
    located: list[float],
    keep: int,
    evaluations: int,
) -> StabilityResult:
    """``result``'s windows with the boundaries ``located`` on ``model``; the onset frequency
    from ``model`` unless the first boundary is kept, and the meetings of the kept ones and
    the samples below the first (on the model searched)."""
    p_max, tolerance = result.p_max, result.tolerance
    bounds = [0.0] + located + [result.windows[-1].end]
    windows = tuple(
        Window(bounds[i], bounds[i + 1], w.state) for i, w in enumerate(result.windows)
    )
    if result.critical_load is None or keep:
        kept = result.meetings[:keep] if len(result.meetings) == len(located) else ()
        return StabilityResult(
            result.critical_load,
            result.mode,
            result.frequency,
            windows,
            p_max,
            result.resolution,
            tolerance,
            evaluations,
            kept + (None,) * (len(located) - len(kept)) if kept else (),
            result.samples if keep else None,
        )
    load = located[0]
    probe = load * (1.0 + 2.0 * tolerance) + 2.0 * tolerance
    frequency = _onset_frequency(model, probe, result.mode)
    return StabilityResult(
        load, result.mode, frequency, windows, p_max, result.resolution, tolerance, evaluations + 1
    )


def _searched_again(
    result: StabilityResult, model: StructuralModel, evaluations: int
) -> StabilityResult:
    """The whole search on ``model``: a richer model whose windows differ from ``result``'s."""
    full = stability_windows(
        model, result.p_max, resolution=result.resolution, tolerance=result.tolerance
    )
    return StabilityResult(
        full.critical_load,
        full.mode,
        full.frequency,
        full.windows,
        result.p_max,
        full.resolution,
        result.tolerance,
        evaluations + full.evaluations,
    )


def refine_windows(
    result: StabilityResult, model: StructuralModel, *, keep: int = 0, search: bool = True
) -> StabilityResult | None:
    """``result`` with its boundaries located again on ``model``, a richer model of the same
    column (more modes, or the full one).

    Each boundary is bracketed on ``model`` close to where ``result`` has it, with the same
    states either side, and located there by the search's locator; the windows of ``result``
    then carry over. When a bracket does not show those states (the richer model's windows
    differ), the whole search runs on ``model`` instead. The first ``keep`` boundaries (and
    the onset frequency, if the first is kept) stay as they are: a first critical load
    already published keeps its value. With ``search=False`` a bracket that does not show
    the states gives None instead of the whole search (a check that the two models agree).
    ``refine_windows_from`` does the same in a few factorisations per boundary when the
    model ``result`` was found on is at hand.
    """
    sampler = _Sampler(model)
    edges = [w.start for w in result.windows[1:]]
    codes = [_STATES.index(w.state) for w in result.windows]
    located: list[float] = []
    for k, edge in enumerate(edges):
        if k < keep:
            located.append(edge)
            continue
        low = located[-1] if located else 0.0
        high = edges[k + 1] if k + 1 < len(edges) else result.p_max
        found = _relocate(sampler, edge, low, high, codes[k], codes[k + 1], result.tolerance)
        if found is None:
            if not search:
                return None
            return _searched_again(result, model, result.evaluations + sampler.count)
        located.append(found)
    return _carried(result, model, located, keep, result.evaluations + sampler.count)


# Local solves of the richer model near one boundary (``_Crossing``): inverse-iteration steps
# from the fixed start, then from the previous load's subspaces; Newton steps before giving up.
_FIRST_STEPS = 2
_NEXT_STEPS = 1
_NEWTON_STEPS = 6
# Boundary kinds: an Omega^2 of K - p L through zero (a singular load, damped or not), two
# Omega^2 meeting (undamped flutter), a damped pair crossing the imaginary axis, and two
# growing damped exponents meeting on the real axis.
_SINGULAR, _COALESCENCE, _HOPF, _COLLISION = range(4)


@lru_cache(maxsize=8)
def _start(size: int, count: int) -> np.ndarray:
    """A fixed start block for the inverse iteration: the same answer on every run."""
    block = np.random.default_rng(20).standard_normal((size, count))
    block.setflags(write=False)
    return block


def _crossing_kind(
    guide: _Sampler,
    edge: float,
    before: int,
    after: int,
    tolerance: float,
    meeting: float | None = None,
) -> tuple[int, complex] | None:
    """What crosses at ``edge``, a boundary of ``guide``'s model between the states
    ``before`` and ``after``: (kind, eigenvalue at the crossing: Omega^2 for the static
    kinds, lambda for the damped ones); None where ``guide`` does not flutter just on the
    flutter side of ``edge`` (beyond the locator's error), or no eigenvalue explains the
    change.

    Between stable and divergence an Omega^2 of K - p L goes through zero, damped or not (a
    pair through the imaginary axis would flutter): no eigenvalue is needed. Every other
    change begins or ends a flutter, and the spectrum on the flutter side shows the pair:
    undamped, the complex Omega^2 nearest the real axis (the two that meet); damped, the
    growing pair nearest the imaginary axis, or nearest the real axis where two growing
    exponents meet there (flutter to divergence either way). Undamped, where the search
    located ``edge`` on the slot of the pair that meets there, ``meeting`` (the search's
    ``StabilityResult.meetings``) is where they meet, and no eigenvalue is needed either.
    """
    states = {before, after}
    if states == {_STABLE, _DIVERGENCE}:
        return _SINGULAR, 0.0
    if meeting is not None and not guide.damped:
        return _COALESCENCE, complex(meeting, 0.0)
    delta = 4.0 * tolerance * max(1.0, edge)
    code, _, side = guide.one(edge - delta if before == _FLUTTER else edge + delta)
    if code != _FLUTTER:
        return None
    if not guide.damped:
        pairs = side[side.imag > 0.0]
        if not pairs.size:
            return None
        w = pairs[np.argmin(np.abs(pairs.imag) / np.maximum(np.abs(pairs), 1.0))]
        return _COALESCENCE, complex(w.real, 0.0)
    growing = side[(side.real > 0.0) & (side.imag > 0.0)]
    if not growing.size:
        return None
    size = np.maximum(np.abs(growing), 1.0)
    hopf = int(np.argmin(growing.real / size))
    collision = int(np.argmin(growing.imag / size))
    if _DIVERGENCE not in states or (
        growing[hopf].real / size[hopf] <= growing[collision].imag / size[collision]
    ):
        return _HOPF, complex(0.0, growing[hopf].imag)
    return _COLLISION, complex(growing[collision].real, 0.0)


@lru_cache(maxsize=4)
def _band_routines(kind: str) -> tuple[Any, Any]:
    """LAPACK's gbtrf and gbtrs for arrays of type ``kind``, looked up once."""
    return cast(tuple[Any, Any], get_lapack_funcs(('gbtrf', 'gbtrs'), dtype=np.dtype(kind)))


@lru_cache(maxsize=4)
def _lu_routines(kind: str) -> tuple[Any, Any]:
    """LAPACK's getrf and getrs for arrays of type ``kind``, looked up once."""
    # A tuple of names gives a tuple of routines (the stubs know only the single form).
    return cast(tuple[Any, Any], get_lapack_funcs(('getrf', 'getrs'), dtype=np.dtype(kind)))


@lru_cache(maxsize=4)
def _qr_routines(kind: str) -> tuple[Any, Any]:
    """LAPACK's geqrf and orgqr (ungqr for complex) for arrays of type ``kind``, looked up
    once."""
    orthogonal = 'ungqr' if np.dtype(kind).kind == 'c' else 'orgqr'
    return cast(tuple[Any, Any], get_lapack_funcs(('geqrf', orthogonal), dtype=np.dtype(kind)))


def _lower_times(factor: np.ndarray, v: np.ndarray, trans: int) -> np.ndarray:
    """F v, or F^T v (``trans``), for a lower triangular F: BLAS's triangular product for
    real v (half the work of a full one, on F's own storage), the full product otherwise."""
    if v.dtype.kind == 'f':
        return cast(np.ndarray, dtrmm(1.0, factor, v, lower=1, trans_a=trans))
    return factor.T @ v if trans else factor @ v


def _orthonormal(block: np.ndarray) -> np.ndarray:
    """Orthonormal columns spanning one or two columns: Householder QR, which keeps the
    second orthogonal to the first however close inverse iteration has turned the two
    towards the dominant direction."""
    geqrf, orgqr = _qr_routines(block.dtype.char)
    qr, tau, _, info = geqrf(block, overwrite_a=1)
    if info == 0:
        q, _, info = orgqr(qr, tau, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError('QR factorisation failed')
    return cast(np.ndarray, q)


# A restriction B of ``_Crossing`` as rows of plain numbers: the Newton steps' arithmetic on
# 1 x 1 and 2 x 2 matrices costs less in floats than in arrays.
_Small = list[list[Any]]


def _restricted(
    left: np.ndarray, right: np.ndarray, t0: np.ndarray, t1: np.ndarray
) -> tuple[_Small, _Small]:
    """The oblique restrictions (Y^T X)^-1 Y^T T0 X and (Y^T X)^-1 Y^T T1 X of one or two
    columns, from one product, the 2 x 2 inverse written out (LinAlgError where Y^T X is
    singular)."""
    rows = (left.T @ np.concatenate((right, t0, t1), axis=1)).tolist()
    if len(rows) == 1:
        g, a, b = rows[0]
        if g == 0.0:
            raise np.linalg.LinAlgError('the subspaces are orthogonal')
        return [[a / g]], [[b / g]]
    (g00, g01, a00, a01, b00, b01), (g10, g11, a10, a11, b10, b11) = rows
    det = g00 * g11 - g01 * g10
    if det == 0.0:
        raise np.linalg.LinAlgError('the subspaces are orthogonal')
    i00, i01, i10, i11 = g11 / det, -g01 / det, -g10 / det, g00 / det
    return (
        [
            [i00 * a00 + i01 * a10, i00 * a01 + i01 * a11],
            [i10 * a00 + i11 * a10, i10 * a01 + i11 * a11],
        ],
        [
            [i00 * b00 + i01 * b10, i00 * b01 + i01 * b11],
            [i10 * b00 + i11 * b10, i10 * b01 + i11 * b11],
        ],
    )


def _along(b0: _Small, b1: _Small, q: float) -> _Small:
    """B0 + q B1."""
    return [[x + q * y for x, y in zip(r0, r1)] for r0, r1 in zip(b0, b1)]


def _first_order_solve(
    static: Callable[[np.ndarray, int], np.ndarray],
    damping: np.ndarray,
    sigma: complex,
    n: int,
) -> Callable[[np.ndarray, int], np.ndarray]:
    """Solves of the shifted first-order (state-space) operator from ``static``, the solves of
    its n x n quadratic K - p L + sigma C + sigma^2 M (trans 0 and 1)."""

    def solve(v: np.ndarray, trans: int) -> np.ndarray:
        u, w = v[:n], v[n:]
        if trans == 0:
            a = -static(w + damping @ u + sigma * u, 0)
            return np.concatenate([a, u + sigma * a])
        b = -static(u + sigma * w, 1)
        return np.concatenate([w + damping.T @ b + sigma * b, b])

    return solve


class _Crossing:
    """One boundary of the richer ``model`` by Newton's method on the eigenvalues crossing
    there, each step from one factorisation near them instead of the whole spectrum.

    The operator is T(p) = T0 + p T1: K - p L (eigenvalues Omega^2) for the static kinds, the
    first-order matrix [[0, I], [-(K - p L), -C]] (eigenvalues lambda) for the damped ones.
    At a load p and a shift sigma next to the crossing eigenvalues, a few inverse-iteration
    steps of (T(p) - sigma)^-1 and of its transpose give their right and left invariant
    subspaces X and Y (one eigenvalue, or the two that meet), and the oblique restriction
    B(q) = (Y^T X)^-1 Y^T T(q) X is exact at q = p with an exact first derivative (first-order
    perturbation of an invariant subspace): the load where B crosses is a Newton step. The
    crossing function f of B: its eigenvalue (singular load), its discriminant (two that
    meet) or its eigenvalue's real part (a pair through the imaginary axis). A full model
    without rigid supports is factorised in its banded finite-element form
    (``model.BandedForms``), the products taken on its mass-normalised matrices.
    """

    def __init__(self, model: StructuralModel, kind: int) -> None:
        self.model = model
        self.kind = kind
        self.state = kind in (_HOPF, _COLLISION)
        self.count = 1 if kind in (_SINGULAR, _HOPF) else 2
        n = model.size
        self.size = 2 * n if self.state else n
        self.evaluations = 0
        # X, Y and the restrictions B0, B1 behind the last located crossing.
        self.subspaces: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def _factor(self, p: float, sigma: complex) -> Callable[[np.ndarray, int], np.ndarray]:
        """Solves of (T(p) - sigma) x = v (trans 0) and (T(p) - sigma)^T y = v (trans 1), from
        one factorisation of the shifted n x n matrix (K - p L - sigma, or the quadratic
        sigma^2 + sigma C + K - p L behind the first-order one, whose solves follow from it)."""
        model = self.model
        n = model.size
        if model.banded is not None:
            return self._banded_factor(p, sigma)
        shifted = model.stiffness - p * model.load
        if not self.state:
            shifted.flat[:: n + 1] -= sigma.real
        else:
            damping = model.damping
            if sigma.imag == 0.0:
                sigma = sigma.real
            shifted = shifted + sigma * damping
            shifted.flat[:: n + 1] += sigma * sigma
        getrf, getrs = _lu_routines(shifted.dtype.char)
        lu, pivots, info = getrf(shifted, overwrite_a=1)
        if info != 0:
            raise np.linalg.LinAlgError('singular shifted matrix')
        self.evaluations += 1

        def static(v: np.ndarray, trans: int) -> np.ndarray:
            # One right-hand side per call: OpenBLAS spreads several over all its threads
            # whatever the size, and on a busy machine waiting for them costs milliseconds.
            out = np.empty(v.shape, dtype=np.result_type(v, lu))
            for k in range(v.shape[1]):
                out[:, k] = getrs(lu, pivots, v[:, k], trans=trans)[0]
            return out

        if not self.state:
            return static
        return _first_order_solve(static, damping, sigma, n)

    def _banded_factor(self, p: float, sigma: complex) -> Callable[[np.ndarray, int], np.ndarray]:
        """``_factor`` from the banded finite-element matrices: (K - p L - sigma M), or
        K - p L + sigma C + sigma^2 M, factorised in band storage, its solves carried to the
        mass-normalised form through F (F^T A^-1 F, and F^T A^-T F for the transpose)."""
        model = self.model
        banded = cast(BandedForms, model.banded)
        n = model.size
        band = banded.stiffness - p * banded.load
        if not self.state:
            band = band - sigma.real * banded.mass
        else:
            if sigma.imag == 0.0:
                sigma = sigma.real
            band = band + sigma * banded.damping + sigma * sigma * banded.mass
        gbtrf, gbtrs = _band_routines(band.dtype.char)
        lu, pivots, info = gbtrf(band, BAND, BAND, overwrite_ab=1)
        if info != 0:
            raise np.linalg.LinAlgError('singular shifted matrix')
        self.evaluations += 1
        factor = banded.factor

        def static(v: np.ndarray, trans: int) -> np.ndarray:
            solved, info = gbtrs(lu, BAND, BAND, _lower_times(factor, v, 0), pivots, trans=trans)
            if info != 0:
                raise np.linalg.LinAlgError('band solve failed')
            return _lower_times(factor, solved, 1)

        if not self.state:
            return static
        return _first_order_solve(static, model.damping, sigma, n)

    def _products(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T0 X and T1 X."""
        model = self.model
        if not self.state:
            return model.stiffness @ x, -(model.load @ x)
        n = model.size
        top, bottom = x[:n], x[n:]
        zero = np.zeros_like(top)
        return (
            np.concatenate([bottom, -(model.stiffness @ top) - model.damping @ bottom]),
            np.concatenate([zero, model.load @ top]),
        )

    def _crossing(self, b0: _Small, b1: _Small, p: float) -> tuple[float, float]:
        """The root of f nearest ``p`` and f' there (NaN where f has no real root)."""
        if self.kind in (_SINGULAR, _HOPF):
            c0, c1 = float(b0[0][0].real), float(b1[0][0].real)
            return (-c0 / c1 if c1 else math.nan), c1
        (p00, p01), (p10, p11) = b0
        (q00, q01), (q10, q11) = b1
        # disc(B0 + q B1) = (t0 + q t1)^2 - 4 (d0 + q d1 + q^2 d2), real for real X and Y.
        t0, t1 = float((p00 + p11).real), float((q00 + q11).real)
        d0 = float((p00 * p11 - p01 * p10).real)
        d2 = float((q00 * q11 - q01 * q10).real)
        d1 = float((p00 * q11 + q00 * p11 - p01 * q10 - q01 * p10).real)
        a, b, c = t1 * t1 - 4.0 * d2, 2.0 * t0 * t1 - 4.0 * d1, t0 * t0 - 4.0 * d0
        square = b * b - 4.0 * a * c
        if not (square >= 0.0 and (a or b)):
            return math.nan, math.nan
        # The root without cancellation, the other from the product of the roots.
        q = -0.5 * (b + math.copysign(math.sqrt(square), b))
        roots = [c / q] if q else []
        if a:
            roots.append(q / a)
        root = min(roots, key=lambda r: abs(r - p), default=math.nan)
        return root, 2.0 * a * root + b

    def _shift(self, b: _Small | np.ndarray) -> complex:
        """The next shift from the restriction B at the new load."""
        if self.kind == _SINGULAR:
            return 0.0
        if self.kind == _HOPF:
            return complex(0.0, b[0][0].imag)
        return complex(0.5 * (b[0][0] + b[1][1]).real, 0.0)

    def locate(
        self,
        p: float,
        sigma: complex,
        low: float,
        high: float,
        xtol: float,
        start: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[float, float] | None:
        """The crossing load from ``p`` and the shift ``sigma``, within (``low``, ``high``),
        with f' there; None if Newton's steps leave the interval or do not settle. ``start``
        holds right and left subspaces near the crossing's (those of a nearby model's), from
        which one inverse-iteration step per factorisation is enough."""
        right = left = _start(self.size, self.count)
        steps = _FIRST_STEPS
        if start is not None:
            right, left = start
            steps = _NEXT_STEPS
        for _ in range(_NEWTON_STEPS):
            try:
                solve = self._factor(p, sigma)
            except np.linalg.LinAlgError:
                return None
            for _ in range(steps):
                right = _orthonormal(solve(right, 0))
                left = _orthonormal(solve(left, 1))
            steps = _NEXT_STEPS
            t0, t1 = self._products(right)
            try:
                b0, b1 = _restricted(left, right, t0, t1)
            except np.linalg.LinAlgError:
                return None
            root, slope = self._crossing(b0, b1, p)
            if not low < root < high:
                return None
            if abs(root - p) <= xtol:
                self.subspaces = (right, left, np.array(b0), np.array(b1))
                return root, slope
            p = root
            sigma = self._shift(_along(b0, b1, root))
        return None


def _newton_boundary(
    guide: _Sampler,
    model: StructuralModel,
    edge: float,
    low: float,
    high: float,
    before: int,
    after: int,
    tolerance: float,
    meeting: float | None = None,
) -> tuple[float | None, int]:
    """The boundary of ``model`` near ``edge``, a boundary of ``guide`` between the states
    ``before`` and ``after`` (``meeting`` as ``_crossing_kind``'s), by ``_Crossing``, with
    the factorisations of ``model`` it took;
    None where ``guide`` does not tell what crosses, Newton's steps leave the bracket of
    ``_relocate``'s widest reach, or the crossing goes the other way (f' of the wrong sign
    for the states either side)."""
    crossing = _crossing_kind(guide, edge, before, after, tolerance, meeting)
    if crossing is None:
        return None, 0
    kind, sigma = crossing
    reach = _WIDENINGS[-1] * _REFINED_BRACKET * max(1.0, edge)
    a = max(edge - reach, 0.5 * (low + edge))
    b = min(edge + reach, 0.5 * (edge + high))
    newton = _Crossing(model, kind)
    found = newton.locate(edge, sigma, a, b, tolerance * max(1.0, edge))
    evaluations = newton.evaluations
    if found is None:
        return None, evaluations
    root, slope = found
    # Which side f is negative on: divergence (an Omega^2 below zero), flutter (a complex
    # pair's negative discriminant); a pair's real part is positive where it flutters.
    if kind == _SINGULAR:
        rising = before == _DIVERGENCE
    elif kind == _HOPF:
        rising = after == _FLUTTER
    else:
        rising = before == _FLUTTER
    if not (slope > 0.0 if rising else slope < 0.0):
        return None, evaluations
    return root, evaluations


def refine_windows_from(
    result: StabilityResult,
    searched: StructuralModel,
    model: StructuralModel,
    *,
    keep: int = 0,
) -> StabilityResult:
    """``refine_windows`` (searching ``model`` where its windows differ) for a ``result``
    found on ``searched``, each boundary in a few factorisations of ``model``.

    ``searched`` tells, just on the flutter side of each boundary, which eigenvalues cross
    there and where (``_crossing_kind``; undamped, the search's ``result.meetings`` tell it
    without an eigenvalue problem); Newton's method on those alone (``_Crossing``)
    then locates the boundary on ``model`` within the search's tolerance, inside the widest
    bracket ``refine_windows`` would search. Where ``searched`` does not flutter there, a
    step leaves the bracket or the crossing goes the wrong way for the states either side,
    ``refine_windows``' locator settles that boundary.

    Trade-off: ``refine_windows`` checks the states of ``model`` (its whole spectrum) either
    side of each boundary; here the states are ``searched``'s, and ``model`` moves the
    boundary of the eigenvalues that cross there.

    Parameters
    ----------
    result : StabilityResult
        Windows found on ``searched`` (dimensionless loads).
    searched : StructuralModel
        The model ``result`` was found on, a reduced one.
    model : StructuralModel
        A richer model of the same column (the full one).
    keep : int
        The first ``keep`` boundaries (and the onset frequency, if the first is kept) stay
        as they are.

    Returns
    -------
    StabilityResult
        ``result``'s windows with the boundaries on ``model``, or ``model``'s own search
        where a boundary is not found near ``result``'s.
    """
    sampler, guide = _Sampler(model), _Sampler(searched)
    edges = [w.start for w in result.windows[1:]]
    codes = [_STATES.index(w.state) for w in result.windows]
    located: list[float] = []
    evaluations = result.evaluations
    meetings = result.meetings if len(result.meetings) == len(edges) else (None,) * len(edges)
    for k, edge in enumerate(edges):
        if k < keep:
            located.append(edge)
            continue
        low = located[-1] if located else 0.0
        high = edges[k + 1] if k + 1 < len(edges) else result.p_max
        before, after = codes[k], codes[k + 1]
        found, spent = _newton_boundary(
            guide, model, edge, low, high, before, after, result.tolerance, meetings[k]
        )
        evaluations += spent
        if found is None:
            found = _relocate(sampler, edge, low, high, before, after, result.tolerance)
        if found is None:
            return _searched_again(result, model, evaluations + guide.count + sampler.count)
        located.append(found)
    return _carried(result, model, located, keep, evaluations + guide.count + sampler.count)


# Boundary slopes ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Boundary:
    """A boundary located by Newton's method on the eigenvalues crossing there
    (``boundary_slopes``), and what it takes to follow it on a nearby model
    (``follow_boundary``).

    Attributes
    ----------
    load : float
        Where the eigenvalues cross (dimensionless).
    frequency : float or None
        Omega of the pair at a flutter onset; None for a singular load.
    slopes : tuple of float
        dp / d theta for each direction asked for, in its order.
    kind : int
        What crosses (``_SINGULAR``, ``_COALESCENCE``, ``_HOPF``, ``_COLLISION``).
    shift : complex
        The crossing eigenvalue (Omega^2 or lambda) at ``load``, the shift of the
        factorisations.
    rising : bool
        Whether the crossing function f rises through the boundary.
    subspaces : (ndarray, ndarray)
        The right and left invariant subspaces of the crossing eigenvalues there.
    """

    load: float
    frequency: float | None
    slopes: tuple[float, ...]
    kind: int = field(repr=False)
    shift: complex = field(repr=False)
    rising: bool = field(repr=False)
    subspaces: tuple[np.ndarray, np.ndarray] = field(repr=False, compare=False)


def _directions(
    kind: int,
    model: StructuralModel,
    derivatives: tuple[ModelDerivative, ...],
    p: float,
    x: np.ndarray,
) -> np.ndarray:
    """dT / d theta X for the operator T of ``_Crossing`` along each of ``derivatives``,
    side by side: K - p L with the mass the identity (d(M^-1 (K - p L)) = dK - p dL -
    dM (K - p L)), or its first-order form."""
    if kind in (_SINGULAR, _COALESCENCE):
        dynamic = model.stiffness @ x - p * (model.load @ x)
        return np.concatenate(
            [d.stiffness @ x - p * (d.load @ x) - d.mass @ dynamic for d in derivatives], axis=1
        )
    n = model.size
    top, bottom = x[:n], x[n:]
    dynamic = model.stiffness @ top - p * (model.load @ top)
    damped = model.damping @ bottom
    lower = [
        -(d.stiffness @ top - p * (d.load @ top))
        + d.mass @ dynamic
        - d.damping @ bottom
        + d.mass @ damped
        for d in derivatives
    ]
    zero = np.zeros_like(top)
    return np.concatenate([np.concatenate([zero, block]) for block in lower], axis=1)


def _crossing_slope(kind: int, b: np.ndarray, db: np.ndarray) -> float:
    """The change of the crossing function f (``_Crossing``) of the restriction ``b`` along
    ``db``: its real part (one eigenvalue) or its discriminant's (two that meet)."""
    if kind in (_SINGULAR, _HOPF):
        return float(db[0, 0].real)
    mixed = b[0, 0] * db[1, 1] + db[0, 0] * b[1, 1] - b[0, 1] * db[1, 0] - db[0, 1] * b[1, 0]
    return float((2.0 * np.trace(b) * np.trace(db) - 4.0 * mixed).real)


def _frequency(kind: int, b: np.ndarray) -> float | None:
    if kind == _COALESCENCE:
        return math.sqrt(max(0.5 * float(np.trace(b).real), 0.0))
    if kind == _HOPF:
        return abs(float(b[0, 0].imag))
    return None


def boundary_slopes(
    model: StructuralModel,
    load: float,
    before: State,
    after: State,
    directions: tuple[ModelDerivative, ...],
    tolerance: float,
    meeting: float | None = None,
) -> Boundary | None:
    """The boundary of ``model`` near ``load`` between the states ``before`` and ``after``,
    located within ``tolerance`` (relative to max(1, p)) by Newton's method on the
    eigenvalues crossing there, and its derivative along each of ``directions``.

    At the crossing the restriction B of the operator to the crossing eigenvalues' right and
    left invariant subspaces X, Y (``_Crossing``) has a first derivative that is that of the
    operator projected, (Y^T X)^-1 Y^T dT X, whichever parameter moves it (first-order
    perturbation of an invariant subspace): the crossing function f of B (an eigenvalue's
    real part, or the discriminant of the two that meet) then gives
    dp / d theta = -(df / d theta) / (df / dp). ``meeting``: where the pair meets at
    ``load``, undamped, as the search that found ``load`` on ``model`` tells it
    (``StabilityResult.meetings``), or None.

    Returns
    -------
    Boundary or None
        None where the eigenvalues that cross are not told (``_crossing_kind``), Newton's
        steps do not settle near ``load`` or the crossing goes the wrong way for the states.
    """
    guide = _Sampler(model)
    codes = _STATES.index(before), _STATES.index(after)
    # What crosses is seen a search's tolerance past the boundary: closer, a damped pair's
    # growth rate is still within the round-off of the state rule.
    crossing = _crossing_kind(guide, load, *codes, max(tolerance, DEFAULT_TOLERANCE), meeting)
    if crossing is None:
        return None
    kind, shift = crossing
    newton = _Crossing(model, kind)
    found = _follow(newton, load, shift, tolerance)
    if found is None or newton.subspaces is None:
        return None
    root, slope = found
    rising = _rising(kind, *codes)
    if not (slope > 0.0 if rising else slope < 0.0):
        return None
    right, left, b0, b1 = newton.subspaces
    b = b0 + root * b1
    moved: list[np.ndarray] = []
    if directions:
        # Every direction's projection from one product and one solve.
        block = left.T @ _directions(kind, model, directions, root, right)
        try:
            solved = np.linalg.solve(left.T @ right, block)
        except np.linalg.LinAlgError:
            return None
        moved = np.hsplit(solved, len(directions))
    rate = _crossing_slope(kind, b, b1)
    if not (rate and math.isfinite(rate)):
        return None
    slopes = tuple(-_crossing_slope(kind, b, db) / rate for db in moved)
    return Boundary(
        root, _frequency(kind, b), slopes, kind, newton._shift(b), rising, (right, left)
    )


def _rising(kind: int, before: int, after: int) -> bool:
    """Whether the crossing function f of ``kind`` rises from the state ``before`` to
    ``after``: f is negative on the divergence side of a singular load (an Omega^2 below
    zero) and on the flutter side of two that meet (a complex pair's discriminant); a
    pair's real part is positive where it flutters."""
    if kind == _SINGULAR:
        return before == _DIVERGENCE
    if kind == _HOPF:
        return after == _FLUTTER
    return before == _FLUTTER


def _follow(
    newton: _Crossing,
    load: float,
    shift: complex,
    tolerance: float,
    start: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[float, float] | None:
    if start is not None and start[0].shape[0] != newton.size:
        # A full model rebuilt with an attachment elsewhere has its nodes elsewhere.
        start = None
    reach = _WIDENINGS[-1] * _REFINED_BRACKET * max(1.0, load)
    low, high = max(load - reach, 0.0), load + reach
    return newton.locate(load, shift, low, high, tolerance * max(1.0, load), start)


def follow_boundary(
    model: StructuralModel, boundary: Boundary, tolerance: float
) -> tuple[float, float | None] | None:
    """The boundary ``boundary`` of another model followed onto ``model`` (the same column
    a little changed): the load where the same crossing happens nearest it, by Newton's
    method from it, and the onset frequency; None where the steps do not settle or the
    crossing goes the other way. Nothing here says that it is still ``model``'s first
    boundary: the caller checks the states below it."""
    newton = _Crossing(model, boundary.kind)
    found = _follow(newton, boundary.load, boundary.shift, tolerance, boundary.subspaces)
    if found is None or newton.subspaces is None:
        return None
    root, slope = found
    if not (slope > 0.0 if boundary.rising else slope < 0.0):
        return None
    _, _, b0, b1 = newton.subspaces
    return root, _frequency(boundary.kind, b0 + root * b1)


# A stretch's near miss: a slot whose dip between samples comes within this fraction of its
# largest magnitude there; the closest few are watched.
_NEAR_MISS = 0.1
_NEAR_MISSES = 4


def near_misses(
    model: StructuralModel,
    load: float,
    step: float = FIRST_STEP,
    samples: Samples | None = None,
) -> tuple[float, ...]:
    """Loads below ``load`` where ``model`` (stable up to ``load``) comes closest to an
    instability it does not reach: where a slot, or undamped the lowest Omega^2, dips
    towards zero on the first instability's grid (the vertex of the parabola through three
    neighbouring samples of one sign, when it lies between them and comes within
    ``_NEAR_MISS`` of the slot's largest magnitude, or crosses).

    The grid is equal steps of at most ``step`` up to just below ``load``, or the samples of
    the search that found ``load`` on ``model`` (``StabilityResult.samples``, steps of at
    most the search's) where, with the step from the last of them to ``load``, they take
    as many steps: the search has solved those eigenvalue problems already. Either ends at
    the same sample just below ``load``: the slots grow towards the boundary, and the
    largest magnitude that scales the dips must not depend on where the last sample before
    it fell (up to a step short of it, a scale several times smaller).

    A column a little changed whose first instability jumps below ``load`` opens its new
    window at such a dip; its state there tells (``sensitivity``)."""
    count = max(4, int(math.ceil(load / step)))
    end = load * (1.0 - 1e-4)
    loads = np.array([])
    if samples is not None:
        # A sample a hair short of the end would make the last parabola's steps unequal
        # enough to bend it into a dip: the samples kept (the first ``n``, as they ascend)
        # stop a quarter of a step short of the end.
        n = sum(1 for p in samples.loads if p < end - 0.25 * load / count)
        if n >= count:
            _, last, values = _Sampler(model).sample(np.array([end]))
            loads = np.array(list(samples.loads[:n]) + [end])
            slots = np.vstack([np.array(samples.slots[:n]), last])
            if not model.damped:
                lowest = list(samples.lowest[:n]) + values[:, 0].real.tolist()
                slots = np.hstack([slots, np.array(lowest)[:, None]])
    if not loads.size:
        loads = np.linspace(0.0, load, count + 1)
        loads[-1] = end
        _, slots, values = _Sampler(model).sample(loads)
        if not model.damped:
            slots = np.hstack([slots, values[:, :1].real])
    return _dip_loads(loads, slots)


def sampled_near_misses(samples: Samples) -> tuple[float, ...]:
    """``near_misses`` on a search's samples as they are (``StabilityResult.samples``), its
    refinements included, with no sample of its own: the dips the search itself came
    through, for the price of their parabolas."""
    if len(samples.loads) < 3:
        return ()
    loads = np.array(samples.loads)
    slots = np.array(samples.slots)
    if samples.lowest:
        slots = np.hstack([slots, np.array(samples.lowest)[:, None]])
    return _dip_loads(loads, slots)


def _dip_loads(loads: np.ndarray, slots: np.ndarray) -> tuple[float, ...]:
    """The loads of ``near_misses``' dips in the slots (rows at ``loads``), closest first."""
    sign = np.sign(slots)
    d, c = _parabolas(loads, slots)
    x0, x1, x2 = loads[:-2, None], loads[1:-1, None], loads[2:, None]
    same = (sign[:-2] == sign[1:-1]) & (sign[2:] == sign[1:-1]) & (sign[1:-1] != 0.0)
    curving = same & (c * sign[1:-1] > 0.0)
    vertex = 0.5 * (x0 + x1) - np.divide(d, 2.0 * c, out=np.zeros_like(c), where=curving)
    inside = curving & (vertex > x0) & (vertex < x2)
    bottom = slots[:-2] + d * (vertex - x0) + c * (vertex - x0) * (vertex - x1)
    scale = np.max(np.where(np.isfinite(slots), np.abs(slots), 0.0), axis=0)[None, :]
    depth = np.where(inside, bottom * sign[1:-1] / np.where(scale > 0.0, scale, 1.0), np.inf)
    near = (depth < _NEAR_MISS).nonzero()
    found = sorted(zip(depth[near].tolist(), vertex[near].tolist()))
    return tuple(p for _, p in found[:_NEAR_MISSES])
