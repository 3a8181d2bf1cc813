"""Worst case of the first critical load over a box of uncertain parameters.

Some parameters of a column are never known well: the hull's internal (Kelvin-Voigt) damping,
the flow's damping and stiffness, the support stiffness and the payload mass. The worst case
is the smallest first critical load over an interval of each (any subset of them):

    p_worst = inf { p_cr(theta) : theta in the box }.

It is a global minimum over continuous parameters, and it need not be attained. The critical
load of a follower-loaded column is discontinuous where the whole damping vanishes (the
destabilising paradox): Beck's column flutters at 20.05 undamped but at about 10.94 for any
vanishing internal damping. The corners of the box are therefore not enough, and the search
works in three steps:

1. **Small-damping limit.** For a damping matrix eps D with eps -> 0+ and the undamped
   exponents i Omega_k simple (every load below the undamped first instability), first-order
   perturbation gives lambda_k = i Omega_k - eps (v_k^T D u_k) / (2 v_k^T u_k) + O(eps^2),
   with u_k, v_k the right and left eigenvectors of K - p L for Omega_k^2 (real, as the
   matrices are). So the column is stable for all small enough eps exactly while every ratio
   r_k(p) = v_k^T D u_k / v_k^T u_k is positive, and the limit of the critical load is the
   first load where one of them changes sign (or the undamped critical load, if that comes
   first). Near a coalescence v^T u -> 0, so unless v^T D u vanishes there too (D proportional
   to the mass, for one) a ratio of the merging pair runs to -infinity and the limit lies
   strictly below the undamped flutter load. The damping of the box is gamma D_i + c D_e;
   the ratio is linear in (gamma, c), and a linear form is smallest over the quarter plane
   of damping directions on one of its two axes, so the limit over every way the damping
   can vanish is the smaller of the internal-only and external-only limits. Evaluated from
   the undamped eigenvectors alone.
2. **Scan.** The engine's full search (``critical_load``) on a coarse grid of the box, damping
   on a logarithmic axis; a damping range starting at zero is scanned from its upper end
   down to ``DAMPING_DECADES`` decades below it, and the limit of step 1 takes the place of
   that floor; beside a damping that stays (no limit), zero itself is searched as a point.
3. **Local refinement.** From the best scan point, and the best of another mode, bounded
   quasi-Newton steps (``scipy.optimize.minimize``, L-BFGS-B) on the same coordinates, each
   evaluation following the onset found nearest: the growth rate's root (flutter), the
   divergence load, or, for the limit over the other parameters, the root of the same ratio
   r_k. The point it ends at is searched (or its limit computed) again in full, and only
   values of full searches and full limits are reported.

Only the first critical load is minimised: the result says nothing about windows beyond it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
import math
from typing import Any

import numpy as np
from scipy.linalg import eig
from scipy.optimize import brentq, minimize

from beck_monitor.engine.assessment import first_instability, stability_margin
from beck_monitor.engine.column import Column, DAMPING_FLOOR
from beck_monitor.engine.model import StructuralModel, trusted_model
from beck_monitor.engine.ranges import (
    dimensionless_ranges,
    NAMES,
    ParameterRanges,
    PHYSICAL,
    PhysicalRanges,
    ranges_from,
)
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import critical_load, State
from beck_monitor.engine.vehicle import Vehicle

# The boxes it searches (ParameterRanges, PhysicalRanges) are in beck_monitor.engine.ranges.
__all__ = [
    'WorstCase',
    'worst_case',
    'DampingLimit',
    'vanishing_damping_limit',
    'VehicleWorstCase',
    'vehicle_worst_case',
]

_DAMPING = ('internal_damping', 'external_damping')
# A damping range is scanned on a logarithmic axis down to this many decades below its upper
# end; below that the small-damping limit takes over where the range starts at zero.
DAMPING_DECADES = 4.0
# Load step of the limit's scan of the ratios r_k; it also approaches the undamped critical
# load geometrically, where the ratio of the merging pair varies fastest.
_LIMIT_STEP = 2.0
_LIMIT_APPROACH = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
# Relative accuracy of located loads, as the engine's boundaries.
_TOLERANCE = 1e-6
# Relative bracket around the reference load in which a local evaluation looks for the onset.
_LOCAL_BRACKET = 0.25
# Scan points per parameter: one parameter is scanned more finely than a box of several,
# which also starts from the centre.
_POINTS_ONE = 5
_POINTS_MANY = 2


@dataclass(frozen=True)
class WorstCase:
    """The smallest first critical load over a box of parameters.

    Attributes
    ----------
    critical_load : float or None
        Worst (smallest) first critical load p = P L^2 / EI; None when every column of the
        box is stable up to p_max.
    mode : State or None
        FLUTTER or DIVERGENCE there.
    at : dict
        Values of the uncertain parameters (``NAMES``, dimensionless) where it occurs, or,
        for a limit, the point it is approached at (the vanishing damping at 0).
    limit : str or None
        None when the value is attained at ``at``; otherwise which limit it is, e.g.
        ``internal_damping -> 0+``: the critical load of the damped columns near ``at`` tends
        to it as their damping vanishes, and the undamped one at ``at`` has its own (higher)
        value.
    nominal_critical_load : float or None
        First critical load of the column as given (None: stable up to p_max).
    nominal_mode : State or None
        Its mode.
    searches : int
        Full critical-load searches and small-damping limits computed.
    evaluations : int
        Eigenvalue problems solved in all (a measure of the cost).
    """

    critical_load: float | None
    mode: State | None
    at: dict[str, float]
    limit: str | None
    nominal_critical_load: float | None
    nominal_mode: State | None = None
    searches: int = field(default=0, compare=False)
    evaluations: int = field(default=0, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """``critical_load``, ``mode``, ``at``, ``limit``, ``nominal_critical_load``."""
        return {
            'critical_load': self.critical_load,
            'mode': None if self.mode is None else str(self.mode),
            'at': dict(self.at),
            'limit': self.limit,
            'nominal_critical_load': self.nominal_critical_load,
        }


@dataclass(frozen=True)
class DampingLimit:
    """First critical load of a column in the limit of a vanishing damping.

    Attributes
    ----------
    critical_load : float or None
        The limit of the damped first critical load as the damping tends to zero in the
        worst of the allowed directions; None when stable up to p_max.
    mode : State or None
        FLUTTER or DIVERGENCE.
    direction : str or None
        The damping (``internal_damping`` or ``external_damping``) whose vanishing gives it;
        None when it is the undamped critical load (no damping lowers it).
    undamped_critical_load : float or None
        First critical load of the undamped column, for comparison.
    evaluations : int
        Eigenvalue problems solved.
    """

    critical_load: float | None
    mode: State | None
    direction: str | None
    undamped_critical_load: float | None
    evaluations: int = field(default=0, compare=False)

    @property
    def paradox(self) -> bool:
        """Whether the vanishing damping lowers the critical load (the limit is not attained)."""
        return self.direction is not None


def _direction_matrices(
    column: Column, settings: ModelSettings, directions: Sequence[str]
) -> tuple[StructuralModel, list[np.ndarray]]:
    """The undamped model and each direction's unit damping matrix in its coordinates.

    The model's basis does not depend on the damping, which the engine only projects onto it;
    so a model built with a unit damping carries that direction's matrix.
    """
    undamped = replace(column, internal_damping=0.0, external_damping=0.0)
    model = trusted_model(undamped, settings)
    matrices = [
        trusted_model(replace(undamped, **{name: 1.0}), settings).damping  # type: ignore[arg-type]
        for name in directions
    ]
    return model, matrices


class _Ratios:
    """r_k(p) = v_k^T D u_k / v_k^T u_k of the undamped modes sorted by Omega^2."""

    def __init__(self, model: StructuralModel, matrices: list[np.ndarray]) -> None:
        self.model = model
        self.matrices = matrices
        self.count = 0

    def __call__(self, load: float) -> tuple[np.ndarray, np.ndarray]:
        """Omega^2 (sorted) and the ratios, shape (directions, modes); NaN off the real axis."""
        self.count += 1
        w, left, right = eig(self.model.stiffness - load * self.model.load, left=True, right=True)
        order = np.argsort(w.real)
        w, left, right = w[order], left[:, order], right[:, order]
        scale = np.max(np.abs(w))
        if np.any(np.abs(w.imag) > 1e-8 * scale):
            return w.real, np.full((len(self.matrices), w.size), np.nan)
        left, right = left.real, right.real
        norm = np.einsum('ik,ik->k', left, right)
        ratios = np.array([np.einsum('ik,ij,jk->k', left, d, right) / norm for d in self.matrices])
        return w.real, ratios


def vanishing_damping_limit(
    column: Column, settings: ModelSettings = ModelSettings(), directions: Sequence[str] = _DAMPING
) -> DampingLimit:
    """The first critical load of ``column`` as its damping tends to zero.

    The column's own damping is ignored: the limit is of eps D with eps -> 0+, D a
    combination with non-negative weights of the ``directions`` (unit internal damping,
    gamma K_bending, and unit external damping, c M), the worst such combination (module
    docstring, step 1). With a single direction, the limit of that damping alone.

    Parameters
    ----------
    column : Column
        The configuration (its damping is not used).
    settings : ModelSettings
        Model and search range.
    directions : sequence of str
        Damping directions that may vanish: ``internal_damping`` and/or ``external_damping``.

    Returns
    -------
    DampingLimit
    """
    _check_inputs(column, settings)
    directions = tuple(directions) if not isinstance(directions, str) else (directions,)
    if not directions or any(name not in _DAMPING for name in directions):
        raise ValueError(
            f'directions must be a non-empty subset of {_DAMPING}, got {directions!r}'
        )
    return _limit(column, settings, directions)[0]


def _limit(
    column: Column, settings: ModelSettings, directions: tuple[str, ...]
) -> tuple[DampingLimit, tuple[int, int] | None]:
    """``vanishing_damping_limit`` and, for a paradox, the direction and mode that give it."""
    model, matrices = _direction_matrices(column, settings, directions)
    undamped = critical_load(model, settings.p_max)
    count = undamped.evaluations
    end = settings.p_max if undamped.critical_load is None else undamped.critical_load
    ratios = _Ratios(model, matrices)
    steps = max(1, int(math.ceil(end / _LIMIT_STEP)))
    loads = [end * k / steps for k in range(steps)]
    if undamped.critical_load is not None:
        loads += [end * (1.0 - a) for a in _LIMIT_APPROACH if end * (1.0 - a) > loads[-1]]
    found = None
    previous = None
    for load in loads:
        _, values = ratios(load)
        if previous is not None:
            changed = np.argwhere((previous[1] > 0.0) & (values < 0.0))
            if changed.size:
                found = (previous[0], load, changed)
                break
        previous = (load, values)
    if found is None:
        return DampingLimit(
            undamped.critical_load,
            undamped.mode,
            None,
            undamped.critical_load,
            count + ratios.count,
        ), None
    a, b, changed = found
    best: tuple[float, int, int] | None = None
    for direction, mode in changed:
        root = brentq(
            lambda p: ratios(p)[1][direction, mode], a, b, xtol=_TOLERANCE * max(1.0, b) * 1e-2
        )
        if best is None or root < best[0]:
            best = (root, int(direction), int(mode))
    assert best is not None  # ``changed`` holds at least one sign change
    return DampingLimit(
        best[0], State.FLUTTER, directions[best[1]], undamped.critical_load, count + ratios.count
    ), best[1:]


def _local_limit(
    column: Column, settings: ModelSettings, direction: str, mode: int, reference: float
) -> tuple[float | None, int]:
    """The load near ``reference`` where ratio r_mode of ``direction`` turns negative (the
    secant method), with the eigenvalue problems solved; None if it strays or rises."""
    model, matrices = _direction_matrices(column, settings, (direction,))
    ratios = _Ratios(model, matrices)

    def ratio(load: float) -> float:
        return float(ratios(load)[1][0, mode])

    a, b = reference, reference * (1.0 - 1e-5)
    fa, fb = ratio(a), ratio(b)
    for _ in range(12):
        if not (math.isfinite(fa) and math.isfinite(fb)) or fa == fb:
            break
        c = b - fb * (b - a) / (fb - fa)
        if abs(c - reference) > _LOCAL_BRACKET * reference:
            break
        if abs(c - b) <= 1e-9 * reference:
            return (c if (fb - fa) / (b - a) < 0.0 else None), ratios.count
        a, fa = b, fb
        b, fb = c, ratio(c)
    return None, ratios.count


@dataclass(frozen=True)
class _Axis:
    """One free parameter of the box and its coordinate t in [0, 1]."""

    name: str
    low: float
    high: float
    logarithmic: bool
    from_zero: bool = False

    def value(self, t: float) -> float:
        t = min(max(float(t), 0.0), 1.0)
        if self.logarithmic:
            return self.low * (self.high / self.low) ** t
        return self.low + t * (self.high - self.low)


def _apply(column: Column, values: Mapping[str, float]) -> Column:
    """``column`` with the uncertain parameters set (``ParameterRanges`` semantics)."""
    changes: dict[str, Any] = {
        name: values[name]
        for name in ('internal_damping', 'external_damping', 'kappa')
        if name in values
    }
    if 'mass_ratio' in values:
        first = column.masses[0]
        changes['masses'] = (replace(first, ratio=values['mass_ratio']),) + column.masses[1:]
    if 'support_stiffness' in values:
        elastic = [s.stiffness for s in column.supports if not s.rigid]
        value = values['support_stiffness']
        factor = None if elastic[0] == 0.0 else value / elastic[0]
        changes['supports'] = tuple(
            s
            if s.rigid
            else replace(s, stiffness=value if factor is None else s.stiffness * factor)
            for s in column.supports
        )
    return replace(column, **changes)


def _values_of(column: Column, ranges: ParameterRanges) -> dict[str, float] | None:
    """The column's own values of the box's parameters (``_apply``'s inverse); None where it
    lacks the point mass or the elastic support a range is about."""
    values: dict[str, float] = {}
    for name, _ in ranges.items():
        if name in ('internal_damping', 'external_damping', 'kappa'):
            values[name] = getattr(column, name)
        elif name == 'mass_ratio':
            if not column.masses:
                return None
            values[name] = column.masses[0].ratio
        elif name == 'support_stiffness':
            elastic = [s.stiffness for s in column.supports if not s.rigid]
            if not elastic:
                return None
            values[name] = elastic[0]
    return values


def _check_inputs(column: Column, settings: ModelSettings) -> None:
    if not isinstance(column, Column):
        raise ValueError(f'column must be a Column, got {column!r}')
    if not isinstance(settings, ModelSettings):
        raise ValueError(f'settings must be ModelSettings, got {settings!r}')


def _check_applicable(column: Column, ranges: ParameterRanges) -> None:
    if ranges.mass_ratio is not None and not column.masses:
        raise ValueError('a mass_ratio range needs a point mass on the column')
    if ranges.support_stiffness is not None and all(s.rigid for s in column.supports):
        raise ValueError('a support_stiffness range needs an elastic support on the column')


def _inf(load: float | None) -> float:
    return math.inf if load is None else load


class _Search:
    """The box, its evaluations and their counts."""

    def __init__(self, column: Column, ranges: ParameterRanges, settings: ModelSettings) -> None:
        self.settings = settings
        fixed = {name: low for name, (low, high) in ranges.items() if low == high}
        self.base = _apply(column, fixed)
        self.fixed = fixed
        self.axes: list[_Axis] = []
        self.vanishing: list[str] = []
        for name, (low, high) in ranges.items():
            if low == high:
                continue
            if name in _DAMPING:
                from_zero = low == 0.0
                if from_zero:
                    self.vanishing.append(name)
                    low = high * 10.0**-DAMPING_DECADES
                floor = max(low, min(high, DAMPING_FLOOR))
                self.axes.append(_Axis(name, floor, high, floor < high, from_zero))
            else:
                self.axes.append(_Axis(name, low, high, False))
        # The whole damping can vanish only if every damping the box does not vary is zero.
        others = [name for name in _DAMPING if name not in self.vanishing]
        if any(
            getattr(self.base, name) > 0.0 and not any(a.name == name for a in self.axes)
            for name in others
        ) or any(a.name in others for a in self.axes):
            self.vanishing = []
        self.searches = 0
        self.evaluations = 0
        # Slope of the growth rate in p at the last onset found by a local evaluation.
        self._slope = 0.0

    def values(self, t: Sequence[float] | np.ndarray) -> dict[str, float]:
        return {axis.name: axis.value(x) for axis, x in zip(self.axes, t)}

    def model(self, values: Mapping[str, float]) -> StructuralModel:
        column = _apply(self.base, values)
        return trusted_model(column, self.settings)

    def full(self, values: Mapping[str, float]) -> tuple[float, State | None]:
        # The trusted model, not the answering path's: that path answers an undamped column
        # on the trusted model and a damped one on the richer model of its check, so a box
        # around an undamped column (every damping range from zero) holds answers of two
        # discretisations, and a minimum over them ranks their truncation (doc/worst_case.md
        # measures it). Every candidate (these searches, the local onsets and the
        # small-damping limit from the undamped eigenvectors) is ranked on this one model
        # instead, and the answering path answers the winning column (_answered_minimum).
        result = critical_load(self.model(values), self.settings.p_max)
        self.searches += 1
        self.evaluations += result.evaluations
        return _inf(result.critical_load), result.mode

    def local(self, values: Mapping[str, float], reference: float, mode: State | None) -> float:
        """The onset near ``reference`` (the same kind of instability), or a full search."""
        model = self.model(values)
        if mode is State.DIVERGENCE:
            loads = model.divergence_loads()
            self.evaluations += 1
            near = [p for p in loads if abs(p - reference) <= _LOCAL_BRACKET * reference]
            if near:
                return float(min(near, key=lambda p: abs(p - reference)))
        elif mode is State.FLUTTER and model.damped:
            root = self._growth_root(model, reference)
            if root is not None:
                return root
        result = critical_load(model, self.settings.p_max)
        self.searches += 1
        self.evaluations += result.evaluations
        return _inf(result.critical_load)

    def _growth_root(self, model: StructuralModel, reference: float) -> float | None:
        """The load near ``reference`` where the largest growth rate crosses zero upwards:
        the secant method from ``reference`` and a Newton step with the slope of the last
        root (the refinement's points are close together); None if it strays or does not
        rise."""

        def growth(load: float) -> float:
            self.evaluations += 1
            return float(model.exponents(np.array([load]))[0].real.max())

        a = reference
        ga = growth(a)
        step = -ga / self._slope if self._slope else 0.0
        if not 1e-7 * reference <= abs(step) <= 1e-3 * reference:
            step = math.copysign(1e-5 * reference, step if step else 1.0)
        b = a + step
        gb = growth(b)
        for _ in range(12):
            if gb == ga:
                return None
            c = b - gb * (b - a) / (gb - ga)
            if abs(c - reference) > _LOCAL_BRACKET * reference:
                return None
            slope = (gb - ga) / (b - a)
            if abs(c - b) <= 1e-9 * reference:
                if not slope > 0.0:
                    return None
                self._slope = slope
                return c
            a, ga = b, gb
            b, gb = c, growth(c)
        return None


def _scan_points(count: int, points: int | None, limited: Sequence[bool]) -> np.ndarray:
    """Scan coordinates in [0, 1]^count; the floor (0) of an axis whose damping may vanish
    is left out, since the small-damping limit stands in for it there."""
    if count == 0:
        return np.zeros((1, 0))
    per_axis = points if points is not None else (_POINTS_ONE if count == 1 else _POINTS_MANY)
    if isinstance(per_axis, bool) or not isinstance(per_axis, (int, np.integer)) or per_axis < 2:
        raise ValueError(f'points must be an integer >= 2, got {points!r}')
    axis = np.linspace(0.0, 1.0, per_axis)
    grids = [axis[1:] if skip else axis for skip in limited]
    grid = np.stack(np.meshgrid(*grids, indexing='ij'), axis=-1).reshape(-1, count)
    if points is None and count > 1:
        grid = np.vstack([grid, np.full((1, count), 0.5)])
    return grid


def _bounded(load: float, settings: ModelSettings) -> float:
    """A load for the optimiser: stable up to p_max counts as twice p_max, not infinity."""
    return min(load, 2.0 * settings.p_max)


def _refine(objective: Callable[[np.ndarray], float], start: np.ndarray) -> np.ndarray:
    """Bounded local minimum of ``objective`` on [0, 1]^d from ``start``."""
    result = minimize(
        objective,
        start,
        method='L-BFGS-B',
        bounds=[(0.0, 1.0)] * start.size,
        options={'eps': 1e-4, 'maxiter': 30, 'ftol': 1e-7, 'gtol': 1e-7},
    )
    return np.clip(result.x, 0.0, 1.0)


def _limit_text(direction: str, vanishing: Sequence[str]) -> str:
    others = [name for name in vanishing if name != direction]
    if not others:
        return f'{direction} -> 0+'
    return f'{direction} -> 0+ with {others[0]} / {direction} -> 0'


def worst_case(
    column: Column,
    ranges: ParameterRanges | Mapping[str, Any],
    settings: ModelSettings = ModelSettings(),
    *,
    points: int | None = None,
) -> WorstCase:
    """The smallest first critical load of ``column`` over a box of parameters.

    Parameters
    ----------
    column : Column
        The nominal configuration; the box replaces the parameters it names.
    ranges : ParameterRanges or mapping
        The box (a mapping is read by ``ranges_from``). An interval with lo == hi fixes the
        parameter at that value.
    settings : ModelSettings
        Model and search range (p_max).
    points : int, optional
        Scan points per parameter (>= 2); by default 5 for one parameter, 2 per parameter
        and the centre for several.

    Returns
    -------
    WorstCase
    """
    if not isinstance(ranges, ParameterRanges):
        ranges = ranges_from(ranges)
    _check_inputs(column, settings)
    _check_applicable(column, ranges)
    return _worst_case(column, ranges, settings, column, points)


def _worst_case(
    column: Column,
    ranges: ParameterRanges,
    settings: ModelSettings,
    nominal_column: Column,
    points: int | None,
) -> WorstCase:
    search = _Search(column, ranges, settings)
    # Not a candidate: the published answer for the column as given, from the answering path.
    nominal = first_instability(nominal_column, settings)[1]
    search.searches += 1
    search.evaluations += nominal.evaluations
    axes = search.axes
    # Candidates: (load, mode, t or None, limit text or None).
    candidates: list[tuple[float, State | None, dict[str, float], str | None]] = []
    scanned: list[tuple[float, State | None, np.ndarray]] = []
    limited = [axis.name in search.vanishing for axis in axes]
    for t in _scan_points(len(axes), points, limited):
        load, mode = search.full(search.values(t))
        scanned.append((load, mode, t))
        candidates.append((load, mode, search.values(t), None))

    def with_fixed(values: dict[str, float]) -> dict[str, float]:
        return {**search.fixed, **values}

    if search.vanishing:
        rest = [i for i, axis in enumerate(axes) if axis.name not in _DAMPING]
        candidates.extend(_limit_candidates(search, scanned, rest))
    else:
        # A damping range from zero beside a damping that stays: zero itself is a column
        # of the box like any other (no limit), which the log axis does not reach.
        for i, axis in enumerate(axes):
            if axis.from_zero:
                for t in {tuple(t) for _, _, t in scanned if t[i] == 0.0}:
                    values = {**search.values(t), axis.name: 0.0}
                    load, mode = search.full(values)
                    candidates.append((load, mode, values, None))
    scanned.sort(key=lambda item: item[0])
    starts = [scanned[0]]
    other = next((s for s in scanned[1:] if s[1] is not scanned[0][1]), None)
    if other is not None and math.isfinite(other[0]):
        starts.append(other)
    limits = {
        tuple(sorted((k, v) for k, v in c[2].items() if k not in _DAMPING)): c[0]
        for c in candidates
        if c[3] is not None
    }
    if axes:
        for load, mode, t in starts:
            if not math.isfinite(load):
                continue
            # Not below the limit at the same other values (to the search's tolerance):
            # the critical load near the start falls towards that limit as the damping
            # vanishes, and the limit's own refinement follows it across the others.
            rest_key = tuple(
                sorted((k, v) for k, v in search.values(t).items() if k not in _DAMPING)
            )
            if limits.get(rest_key, math.inf) <= load * (1.0 + 10.0 * _TOLERANCE):
                continue
            cache: dict[tuple[float, ...], float] = {tuple(t): load}

            def objective(
                x: np.ndarray,
                mode: State | None = mode,
                cache: dict[tuple[float, ...], float] = cache,
            ) -> float:
                key = tuple(np.round(x, 12))
                if key not in cache:
                    # The onset found nearest (in the box's coordinates) predicts this one.
                    near = min(cache, key=lambda k: sum((a - b) ** 2 for a, b in zip(k, key)))
                    cache[key] = search.local(search.values(x), cache[near], mode)
                return _bounded(cache[key], search.settings)

            best = _refine(objective, np.array(t, dtype=float))
            if np.allclose(best, t):
                continue
            value, found = search.full(search.values(best))
            candidates.append((value, found, search.values(best), None))
    load, mode, at, limit = _answered_minimum(search, candidates)
    # The column as given is one case of a box that holds it: the worst case is never above
    # its answer (which the answering path may give on a richer model than the candidates').
    own = _values_of(nominal_column, ranges)
    if (
        own is not None
        and nominal.critical_load is not None
        and nominal.critical_load < load
        and all(low <= own[name] <= high for name, (low, high) in ranges.items())
    ):
        load, mode, at, limit = nominal.critical_load, nominal.mode, own, None
    at = with_fixed(at)
    at = {name: float(at[name]) for name in NAMES if name in at}
    return WorstCase(
        None if math.isinf(load) else float(load),
        mode if math.isfinite(load) else None,
        at,
        limit,
        nominal.critical_load,
        nominal.mode,
        search.searches,
        search.evaluations,
    )


def _answered_minimum(
    search: _Search, candidates: list[tuple[float, State | None, dict[str, float], str | None]]
) -> tuple[float, State | None, dict[str, float], str | None]:
    """The least candidate, its column answered as the answering path answers it.

    The candidates are ranked on one model (``_Search.full``). The answering path decides
    which model answers the winning column: where it does not trust the reduced model's
    damped answer there (its check on more modes moved it) it answers with the full model,
    whose load replaces the candidate's, and the candidates are ranked again. So the worst
    case is never an unchecked damped answer, which may lie above the column's own.
    """
    loads = [c[0] for c in candidates]
    answered: set[int] = set()
    while True:
        i = min(range(len(candidates)), key=lambda k: (loads[k], candidates[k][3] is None))
        _, mode, values, limit = candidates[i]
        if limit is not None or i in answered or not math.isfinite(loads[i]):
            return loads[i], mode, values, limit
        answered.add(i)
        column = _apply(search.base, values)
        if not column.damped or search.model(values).modes is None:
            continue  # the answering path answers on this same model
        model, result = first_instability(column, search.settings)
        search.searches += 1
        search.evaluations += result.evaluations
        if model.modes is None:
            loads[i] = _inf(result.critical_load)
            candidates[i] = (loads[i], result.mode, values, None)


def _limit_candidates(
    search: _Search, scanned: list[tuple[float, State | None, np.ndarray]], rest: list[int]
) -> list[tuple[float, State | None, dict[str, float], str | None]]:
    """The small-damping limit at the scanned values of the other parameters, refined."""
    settings = search.settings
    rest_axes = [search.axes[i] for i in rest]
    directions = tuple(search.vanishing)

    def column_at(x: Sequence[float]) -> Column:
        return _apply(search.base, {axis.name: axis.value(v) for axis, v in zip(rest_axes, x)})

    def limit_at(x: Sequence[float]) -> tuple[DampingLimit, tuple[int, int] | None]:
        result = _limit(column_at(x), settings, directions)
        search.searches += 1
        search.evaluations += result[0].evaluations
        return result

    seen: dict[tuple[float, ...], tuple[DampingLimit, tuple[int, int] | None]] = {}
    for _, _, t in scanned:
        key = tuple(float(t[i]) for i in rest)
        if key not in seen:
            seen[key] = limit_at(key)
    if rest:
        key, (best, detail) = min(seen.items(), key=lambda item: _inf(item[1][0].critical_load))
        if best.critical_load is not None:
            cache = {key: best.critical_load}

            def objective(x: np.ndarray) -> float:
                k = tuple(np.round(x, 12))
                if k not in cache:
                    near = min(cache, key=lambda c: sum((a - b) ** 2 for a, b in zip(c, k)))
                    if detail is None:
                        # No damping lowers it here: the undamped critical load, whose point
                        # the full limit at the end examines again.
                        values = {axis.name: axis.value(v) for axis, v in zip(rest_axes, k)}
                        values.update({name: 0.0 for name in directions})
                        value = search.full(values)[0]
                    else:
                        local, count = _local_limit(
                            column_at(k), settings, directions[detail[0]], detail[1], cache[near]
                        )
                        search.evaluations += count
                        if local is None:
                            value = _inf(limit_at(k)[0].critical_load)
                        else:
                            value = local
                    cache[k] = value
                return _bounded(cache[k], settings)

            refined = tuple(float(v) for v in _refine(objective, np.array(key)))
            if refined not in seen:
                seen[refined] = limit_at(refined)
    out = []
    for key, (result, _) in seen.items():
        values = {axis.name: axis.value(v) for axis, v in zip(rest_axes, key)}
        values.update({name: 0.0 for name in directions})
        text = (
            _limit_text(result.direction, directions)
            if result.paradox and result.direction is not None
            else None
        )
        out.append((_inf(result.critical_load), result.mode, values, text))
    return out


@dataclass(frozen=True)
class VehicleWorstCase:
    """The worst case of a vehicle over physical ranges, in newtons beside the dimensionless.

    Attributes
    ----------
    vehicle : Vehicle
        The nominal vehicle.
    result : WorstCase
        The dimensionless worst case (loads p = P L^2 / EI).
    p_max : float
        End of the searched load range.
    at_si : dict
        The worst point in SI: ``internal_damping_time`` (s), ``external_damping``
        (N s/m^2), ``foundation_stiffness`` (N/m^2), ``support_stiffness`` (N/m),
        ``payload_mass`` (kg), for the ranges given.
    """

    vehicle: Vehicle
    result: WorstCase
    p_max: float
    at_si: dict[str, float]

    @property
    def critical_thrust_n(self) -> float:
        """Worst-case first critical thrust, N; ``math.inf`` when stable up to p_max."""
        if self.result.critical_load is None:
            return math.inf
        return self.vehicle.load_to_thrust(self.result.critical_load)

    @property
    def nominal_critical_thrust_n(self) -> float:
        """Nominal first critical thrust, N; ``math.inf`` when stable up to p_max."""
        if self.result.nominal_critical_load is None:
            return math.inf
        return self.vehicle.load_to_thrust(self.result.nominal_critical_load)

    @property
    def searched_thrust_n(self) -> float:
        """Thrust of p_max, N: the end of the searched range."""
        return self.vehicle.load_to_thrust(self.p_max)

    def margin(self, thrust: float) -> float:
        """``stability_margin`` of ``thrust`` (N) against the worst-case critical thrust."""
        return stability_margin(float(thrust), self.critical_thrust_n, self.searched_thrust_n)

    def to_dict(self, thrust: float | None = None) -> dict[str, Any]:
        """``WorstCase.to_dict`` plus ``critical_thrust_n``, ``at_si`` and ``margin`` (None
        without a thrust)."""
        out = self.result.to_dict()
        out['critical_thrust_n'] = self.critical_thrust_n
        out['at_si'] = dict(self.at_si)
        out['margin'] = None if thrust is None else self.margin(thrust)
        return out


def with_reasons(
    robust: dict[str, Any], p_max: float, no_thrust: str = 'no thrust given'
) -> dict[str, Any]:
    """A worst case's JSON answer (``to_dict``) with the reason beside each null
    (``<key>_reason``); ``no_thrust`` says why the margin is null."""
    stable = f'every column of the box is stable up to p_max = {p_max:g}'
    if robust['critical_load'] is None:
        robust.update(critical_load_reason=stable, mode_reason=stable)
        if 'critical_thrust_n' in robust:
            robust['critical_thrust_n_reason'] = stable
    if robust['nominal_critical_load'] is None:
        robust['nominal_critical_load_reason'] = f'stable up to p_max = {p_max:g}'
    if robust['limit'] is None:
        robust['limit_reason'] = 'attained at the point "at"'
    if robust.get('margin', 0.0) is None:
        robust['margin_reason'] = no_thrust
    return robust


def vehicle_worst_case(
    vehicle: Vehicle,
    ranges: PhysicalRanges,
    settings: ModelSettings = ModelSettings(),
    *,
    points: int | None = None,
) -> VehicleWorstCase:
    """The worst case of ``vehicle`` over ``ranges`` (SI), see ``worst_case``.

    A payload-mass range on a vehicle without payload puts the mass at ``payload_position``,
    a support-stiffness range on one without support puts it where the vehicle would
    (``support_follows_payload``); a rigid support has no stiffness to vary (ValueError).
    The nominal critical load is the vehicle's own.
    """
    if not isinstance(vehicle, Vehicle):
        raise ValueError(f'vehicle must be a Vehicle, got {vehicle!r}')
    if not isinstance(ranges, PhysicalRanges):
        raise ValueError(f'ranges must be PhysicalRanges, got {ranges!r}')
    if not isinstance(settings, ModelSettings):
        raise ValueError(f'settings must be ModelSettings, got {settings!r}')
    if ranges.support_stiffness is not None and math.isinf(vehicle.support_stiffness):
        raise ValueError("support_stiffness range: the vehicle's support is rigid")
    template = vehicle
    # Vehicle.column() leaves out a zero payload or support; a range needs it in place.
    if ranges.payload_mass is not None and vehicle.payload_mass == 0.0:
        template = replace(template, payload_mass=1.0)
    if ranges.support_stiffness is not None and vehicle.support_stiffness == 0.0:
        template = replace(template, support_stiffness=1.0)
    result = _worst_case(
        template.column(),
        dimensionless_ranges(vehicle, ranges),
        settings,
        vehicle.column(),
        points,
    )
    scales = vehicle.scales
    at_si = {
        name: result.at[key] / getattr(scales, field)
        for name, _, field, key in PHYSICAL
        if key in result.at
    }
    return VehicleWorstCase(vehicle, result, float(settings.p_max), at_si)
