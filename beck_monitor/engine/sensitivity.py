"""How fast the first critical load moves with the payload and the support.

Derivatives are those of the engine's first critical load as it is answered
(``assessment.first_instability``, the first boundary of the window search). On a reduced
model the first boundary is located again by Newton's method on the eigenvalues crossing
there, and the derivatives with respect to the mass ratio and the support stiffness are
eigenvalue derivatives of that crossing (``stability.boundary_slopes``, on the derivatives of
the model's matrices from its Ritz modes); the model moved a step either way along them must
be stable just below the load they predict there and where the column came close to another
instability (``stability.near_misses``), and unstable in the same mode just above it. The
position derivative is one too, on the matrices' derivative with the Ritz basis moving with
the payload (``model.position_derivative``), checked on the models of the moved basis a step
either way. Where it is not written out (rigid supports, a rotary inertia), it is a central
difference of the boundary followed by Newton's method onto the models rebuilt either side
(``stability.follow_boundary``), with the same checks and the tests below. Where a check
fails (another instability comes first: a flutter/divergence switch, another pair, a window
closing) and on the full model without a followed boundary, central differences of whole
first-instability searches answer, with their reasons.

The first critical load is only piecewise smooth: it has a kink where the first instability
switches between flutter and divergence (the source paper's conclusion) and a jump where a
narrow stable window opens or closes. There a derivative means nothing, so it is reported as
None with the reason rather than as a huge number.

The derivatives are taken once, on the dimensionless column (``column_sensitivities``); a
vehicle's derivatives in SI (``sensitivities``) are a view of those through its ``Scales``,
the reasons' numbers converted with them (``Units``, ``Refusal``).

Step of the differences of whole searches (and of the followed boundary). Each critical
load carries a relative error e; a central difference of step h has a truncation error
O(h^2) and a noise error O(e / h), balanced at h ~ e^(1/3). With the engine's default
tolerance (1e-6) that is h ~ 1e-2 of the variable's scale, too coarse to tell a kink 1 % away
from the point. The loads here are therefore computed with the tolerance tightened to 1e-9
(the boundary's location converges superlinearly on the smooth slot functions, so this costs
one or two more eigenvalue evaluations), and h = 1e-3 of the scale balances the two errors at
about 1e-6 relative. A payload position between element nodes enters through Hermite shape
functions, so the critical load is C1 but not C2 across a node: there the truncation error
is O(h) times the jump in curvature, still about 1e-3 relative.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
import math
from typing import Any, NamedTuple

from beck_monitor.engine.assessment import first_instability
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import (
    build_model,
    ModelDerivative,
    perturbed,
    position_derivative,
    StructuralModel,
)
from beck_monitor.engine.quantities import with_prefix
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import (
    Boundary,
    boundary_slopes,
    follow_boundary,
    near_misses,
    Samples,
    StabilityResult,
    State,
    states,
    states_of,
)
from beck_monitor.engine.vehicle import Vehicle

RELATIVE_STEP = 1e-3
LOAD_TOLERANCE = 1e-9
# One-sided slopes of a smooth curve differ by |f''| h. A kink or a jump makes them differ by
# the order of the slopes themselves; both tests must fire, so that a smooth extremum (slopes of
# opposite sign but tiny) is not mistaken for a kink.
DISAGREEMENT = 0.5
CURVATURE_FLOOR = 0.05
HINT_CHANGE = 0.02
# The states either side of a boundary followed onto a nearby model are checked this far
# (relative to max(1, p)) from it: far beyond the located load's error, close enough that
# another boundary nearer than this is one the difference could not tell apart either.
_SIDE = 1e-6
# A load predicted by the eigenvalue derivative a step away is off by the curvature's term,
# h^2 p'' / 2, about 1e-6 of p for a step of 1e-3 of the variable's scale; the states are
# checked this far (relative to max(1, p)) either side of it. A curvature beyond that sends
# the derivative to whole searches.
_PREDICTED = 2e-5


class Evaluation(NamedTuple):
    """The first instability at one value of the variable."""

    load: float | None
    mode: State | None
    frequency: float | None = None


@dataclass(frozen=True)
class Units:
    """How a derivative of the column's critical load p reads to its reader.

    Attributes
    ----------
    name : str
        The variable's name ('xi', 'payload position').
    unit : str
        Its unit as printed after a number (' m'; '' for a dimensionless one).
    variable : float
        Units of the variable per unit of the column's variable (metres per xi, ...).
    load : float
        Units of the differentiated quantity per unit of p (newtons per p, ...).
    slope_unit : str
        The derivative's unit as printed after a number (' N/m'; '').
    frequency : float
        Units of frequency per unit of the column's Omega (Hz per Omega, ...).
    frequency_unit : str
        Its unit as printed after a number (' Hz'; '').
    """

    name: str
    unit: str = ''
    variable: float = 1.0
    load: float = 1.0
    slope_unit: str = ''
    frequency: float = 1.0
    frequency_unit: str = ''


@dataclass(frozen=True)
class Refusal:
    """Why a difference has no slope, with the numbers it quotes in the column's units, so
    that a reader in other units (``Derivative.in_units``) is told them in its own.

    Attributes
    ----------
    cause : str
        What happens ('the first instability switches from flutter to divergence').
    interval : tuple of float or None
        The first and last value of the variable the difference looked at; None when it
        looked at none (the cause then follows the variable's name).
    slopes : tuple of float or None
        The one-sided slopes, dp per unit of the variable, where they disagree.
    frequencies : tuple of float or None
        The flutter frequencies Omega at the ends of the interval, where another pair of
        modes takes over.
    """

    cause: str
    interval: tuple[float, float] | None = None
    slopes: tuple[float, float] | None = None
    frequencies: tuple[float, float] | None = None

    def text(self, units: Units) -> str:
        """The reason in ``units``."""
        if self.interval is None:
            return f'{units.name} {self.cause}'
        low, high = (x * units.variable for x in self.interval)
        text = f'{self.cause} between {units.name} = {low:.6g} and {high:.6g}{units.unit}'
        if self.slopes is not None:
            left, right = (s * units.load / units.variable for s in self.slopes)
            text += f' (one-sided slopes {left:.4g} and {right:.4g}{units.slope_unit})'
        if self.frequencies is not None:
            first, last = (f * units.frequency for f in self.frequencies)
            text += f' (frequency {first:.4g} to {last:.4g}{units.frequency_unit})'
        return text


@dataclass(frozen=True)
class Derivative:
    """One derivative, or None with the reason it does not exist here.

    Attributes
    ----------
    value : float or None
        The derivative, in the unit of the quantity over the unit of the variable.
    reason : str or None
        Why ``value`` is None (a flutter/divergence switch, a jump, no instability, ...).
    step : float
        Finite-difference step, in the variable's unit (0 when not evaluated).
    refusal : Refusal or None
        The parts of a finite difference's ``reason``, in the column's units.
    """

    value: float | None
    reason: str | None = None
    step: float = 0.0
    refusal: Refusal | None = field(default=None, repr=False, compare=False)

    @property
    def differentiable(self) -> bool:
        return self.value is not None

    def in_units(self, units: Units) -> Derivative:
        """This derivative of the column's p with respect to a column variable, read in
        ``units``: the chain rule through their factors, and the reason in their words."""
        return Derivative(
            None if self.value is None else self.value * units.load / units.variable,
            self.reason if self.refusal is None else self.refusal.text(units),
            self.step * units.variable,
            self.refusal,
        )


def _undefined(reason: str) -> Derivative:
    return Derivative(None, reason)


def _refused(refusal: Refusal, units: Units) -> Derivative:
    return Derivative(None, refusal.text(units), 0.0, refusal)


def difference(
    function: Callable[[float], Evaluation],
    x: float,
    h: float,
    *,
    lower: float = -math.inf,
    upper: float = math.inf,
    name: str = 'x',
    unit: str = '',
    center: Evaluation | None = None,
) -> Derivative:
    """Central difference of a piecewise smooth critical load, or None where it has no slope.

    Parameters
    ----------
    function : callable
        ``function(x) -> Evaluation``: the critical load (None if none), its mode and, for
        flutter, its frequency (None to skip the frequency check).
    x : float
        Point of evaluation.
    h : float
        Step (> 0), in the unit of ``x``.
    lower, upper : float
        Range of ``x``; within ``2 h`` of an end the second-order one-sided formula is used.
    name, unit : str
        The variable's name and unit, for the reason text.
    center : Evaluation, optional
        ``function(x)`` when already known.

    Returns
    -------
    Derivative
    """
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f'step h must be a finite number > 0, got {h!r}')
    units = Units(name, unit)
    if upper - lower < 2.0 * h:
        return _refused(Refusal('range is narrower than the step'), units)
    if x - h < lower:
        points = (x, x + h, x + 2.0 * h)
    elif x + h > upper:
        points = (x - 2.0 * h, x - h, x)
    else:
        points = (x - h, x, x + h)
    values = [center if point == x and center is not None else function(point) for point in points]
    found = [value.load for value in values]
    modes = [value.mode for value in values]
    interval = (points[0], points[-1])
    loads = [load for load in found if load is not None]
    if not loads:
        return _refused(Refusal('no instability up to p_max', interval), units)
    if len(loads) < len(found):
        cause = 'the first instability leaves the searched load range'
        return _refused(Refusal(cause, interval), units)
    if len(set(modes)) > 1:
        first, last = modes[0], next(m for m in modes if m is not modes[0])
        cause = f'the first instability switches from {first} to {last}'
        return _refused(Refusal(cause, interval), units)
    left, right = _one_sided(loads, h)
    if _disagree(left, right, loads[1], h):
        cause = 'the first critical load has a kink or a jump'
        return _refused(Refusal(cause, interval, slopes=(left, right)), units)
    frequencies = [value.frequency for value in values if value.frequency is not None]
    if len(frequencies) == len(values) and _disagree(
        *_one_sided(frequencies, h), frequencies[1], h
    ):
        # The load may climb steeply into the jump, hiding it; the flutter frequency jumps
        # when another pair of modes takes over, so it tells the two branches apart.
        cause = 'another pair of modes takes over the flutter'
        ends = (frequencies[0], frequencies[-1])
        return _refused(Refusal(cause, interval, frequencies=ends), units)
    if points[1] == x:
        value = 0.5 * (left + right)
    elif points[0] == x:
        value = (-3.0 * loads[0] + 4.0 * loads[1] - loads[2]) / (2.0 * h)
    else:
        value = (loads[0] - 4.0 * loads[1] + 3.0 * loads[2]) / (2.0 * h)
    return Derivative(value, None, h)


def _one_sided(values: list[float], h: float) -> tuple[float, float]:
    return (values[1] - values[0]) / h, (values[2] - values[1]) / h


def _disagree(left: float, right: float, middle: float, h: float) -> bool:
    gap = abs(right - left)
    floor = CURVATURE_FLOOR * max(abs(middle), 1.0) / (h / RELATIVE_STEP)
    return gap > DISAGREEMENT * max(abs(left), abs(right)) and gap > floor


def _evaluation(column: Column, settings: ModelSettings) -> Evaluation:
    # The answering path the published critical load comes from, so the derivative is its
    # own (a damped column's answer checked on more modes, as the node's).
    _, result = first_instability(column, settings, tolerance=LOAD_TOLERANCE)
    frequency = result.frequency if result.mode is State.FLUTTER else None
    return Evaluation(result.critical_load, result.mode, frequency)


def _evaluator(
    build: Callable[[float], Column], settings: ModelSettings
) -> Callable[[float], Evaluation]:
    return lambda x: _evaluation(build(x), settings)


def _nice(value: float) -> float:
    """A 1-2-5 round number close to ``value`` (> 0)."""
    exponent = math.floor(math.log10(value))
    base = value / 10.0**exponent
    digit = 1.0 if base < 1.5 else 2.0 if base < 3.5 else 5.0 if base < 7.5 else 10.0
    return digit * 10.0**exponent


def _derivatives(owner: Any, keys: tuple[str, ...]) -> dict[str, Any]:
    """Values (None where not differentiable) of ``owner``'s derivatives, and the reasons."""
    answer: dict[str, Any] = {key: getattr(owner, key).value for key in keys}
    answer['reasons'] = {
        key: getattr(owner, key).reason for key in keys if getattr(owner, key).reason is not None
    }
    return answer


def _force(value: float) -> str:
    # The direction is in the sentence's verb, so the size alone.
    return with_prefix(abs(value), 'N')


@dataclass(frozen=True)
class ColumnSensitivity:
    """Derivatives of a column's first critical load p (dimensionless).

    Attributes
    ----------
    column : Column
        The configuration.
    critical_load : float or None
        First critical load; None when stable up to p_max.
    mode : State or None
        First instability.
    d_critical_load_d_mass_ratio : Derivative
        With respect to the ratio mu of the first point mass; exactly 0 at a divergence,
        where it exists (the same divergence first either side).
    d_critical_load_d_position : Derivative
        With respect to the position xi of the first point mass (of the first support when
        there is no mass); supports at the same position move with it unless told not to
        (``column_sensitivities``). Exactly 0 where everything that moves is zero (a mass
        and rotary inertia of 0, supports of stiffness 0): nothing physical moves then, even
        though the reduced basis follows the attachment's position; and at a divergence
        where what moves carries no stiffness (a static instability sees no inertia).
    d_critical_load_d_support_stiffness : Derivative
        With respect to the stiffness s of the first support; None for a rigid one.
    """

    column: Column
    critical_load: float | None
    mode: State | None
    d_critical_load_d_mass_ratio: Derivative
    d_critical_load_d_position: Derivative
    d_critical_load_d_support_stiffness: Derivative

    _KEYS = (
        'd_critical_load_d_mass_ratio',
        'd_critical_load_d_position',
        'd_critical_load_d_support_stiffness',
    )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: values (None where not differentiable) and reasons."""
        return {'critical_load': self.critical_load, **_derivatives(self, self._KEYS)}


# The vehicle's derivatives: the column derivative each is a view of, and the vehicle field
# (a ``Scales`` factor) whose variable it is differentiated with respect to.
_VIEWS = {
    'd_critical_thrust_d_payload_mass': ('d_critical_load_d_mass_ratio', 'payload_mass'),
    'd_critical_thrust_d_payload_position': ('d_critical_load_d_position', 'length'),
    'd_critical_thrust_d_support_stiffness': (
        'd_critical_load_d_support_stiffness',
        'support_stiffness',
    ),
}
# How the variables read to the vehicle's user: name, unit and the derivative's unit.
_SI_WORDS = {
    'payload_mass': ('payload mass', ' kg', ' N/kg'),
    'length': ('payload position', ' m', ' N/m'),
    'support_stiffness': ('support stiffness', ' N/m', ' N per N/m'),
}


def si_units(vehicle: Vehicle, variable: str) -> Units:
    """``Units`` of the vehicle variable ``variable`` ('payload_mass', 'length' for the payload
    position, 'support_stiffness'), from ``vehicle.scales``: thrust in N per p, the variable
    in its SI unit per column unit, frequencies in Hz."""
    scales = vehicle.scales
    factor = getattr(scales, variable)
    # Scales holds dimensionless per SI for the attachments, metres per xi for the length.
    per_column = factor if variable == 'length' else 1.0 / factor
    name, unit, slope_unit = _SI_WORDS[variable]
    return Units(
        name,
        unit,
        per_column,
        scales.load,
        slope_unit,
        1.0 / (2.0 * math.pi * scales.time),
        ' Hz',
    )


@dataclass(frozen=True)
class Sensitivity:
    """Derivatives of a vehicle's first critical thrust (SI units): a view of the column's
    (``dimensionless``) through the vehicle's ``Scales``.

    Attributes
    ----------
    vehicle : Vehicle
        The configuration.
    critical_thrust : float or None
        First critical thrust, N, as the answering path gives it for the vehicle; None when
        stable up to p_max.
    mode : State or None
        First instability.
    dimensionless : ColumnSensitivity
        The derivatives on the vehicle's column, with a payload of zero mass and a support
        of zero stiffness in place where the vehicle has none (``attached_column``).
    d_critical_thrust_d_payload_mass : Derivative
        N/kg.
    d_critical_thrust_d_payload_position : Derivative
        N/m, positive when moving the payload aft (towards the thrust end) raises it. The
        support moves with the payload when ``vehicle.support_follows_payload``.
    d_critical_thrust_d_support_stiffness : Derivative
        N per N/m; None for a rigid support.
    """

    vehicle: Vehicle
    critical_thrust: float | None
    mode: State | None
    dimensionless: ColumnSensitivity = field(repr=False)

    _KEYS = tuple(_VIEWS)

    def _view(self, key: str) -> Derivative:
        if self.critical_thrust is None:
            return _undefined('no instability up to p_max')
        source, variable = _VIEWS[key]
        derivative: Derivative = getattr(self.dimensionless, source)
        return derivative.in_units(si_units(self.vehicle, variable))

    @property
    def d_critical_thrust_d_payload_mass(self) -> Derivative:
        return self._view('d_critical_thrust_d_payload_mass')

    @property
    def d_critical_thrust_d_payload_position(self) -> Derivative:
        return self._view('d_critical_thrust_d_payload_position')

    @property
    def d_critical_thrust_d_support_stiffness(self) -> Derivative:
        return self._view('d_critical_thrust_d_support_stiffness')

    def hint(self) -> str:
        """One plain-language sentence on what moving or changing the payload does."""
        if self.critical_thrust is None:
            return 'no instability up to p_max: the payload can be moved freely within this range'
        parts = []
        position = self.d_critical_thrust_d_payload_position
        # Steps small enough that the linear change stays within about 2 % of the critical
        # thrust, where the first-order estimate can be trusted.
        limit = HINT_CHANGE * self.critical_thrust
        slope = max(abs(position.value or 0.0), 1e-300)
        step = _nice(min(self.vehicle.length / 60.0, limit / slope))
        if position.value is None:
            parts.append(
                f'the critical thrust has no slope in payload position here ({position.reason})'
            )
        elif position.value == 0.0:
            parts.append('moving the payload does not change the critical thrust to first order')
        else:
            change = position.value * step
            toward = 'aft' if change >= 0.0 else 'forward'
            parts.append(
                f'moving the payload {step:g} m {toward} raises the critical thrust by '
                f'{_force(change)}'
            )
        mass = self.d_critical_thrust_d_payload_mass
        if mass.value is None:
            parts.append(f'it has no slope in payload mass ({mass.reason})')
        elif mass.value == 0.0:
            parts.append('adding payload mass does not change it to first order')
        else:
            typical = (
                max(
                    self.vehicle.payload_mass,
                    0.1 * self.vehicle.length * self.vehicle.mass_per_length,
                )
                / 10.0
            )
            kilograms = _nice(min(typical, limit / max(abs(mass.value), 1e-300)))
            verb = 'raises' if mass.value >= 0.0 else 'lowers'
            parts.append(
                f'adding {kilograms:g} kg of payload {verb} it by {_force(mass.value * kilograms)}'
            )
        return '; '.join(parts) + '.'

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: values (None where not differentiable), reasons and the hint."""
        answer = {'critical_thrust_n': self.critical_thrust, **_derivatives(self, self._KEYS)}
        if self.critical_thrust is None:
            answer['critical_thrust_n_reason'] = 'no instability up to the searched thrust'
        answer['hint'] = self.hint()
        return answer


def attached_column(vehicle: Vehicle) -> Column:
    """The vehicle's column with every attachment a derivative varies in place: a point mass
    of ratio 0 at the payload position where the vehicle has no payload, a support of
    stiffness 0 where the vehicle would put its support (``support_follows_payload``) where
    it has none.

    A zero attachment changes no matrix entry, but the reduced basis holds a static shape at
    every attachment position and the full model a node there: differentiated from zero,
    every point of the difference is then computed on the same basis, the one its nonzero
    neighbours have (the vehicle's own column would give the point at zero a basis without
    that shape).
    """
    column = vehicle.column()
    to_xi = vehicle.scales.length
    masses = column.masses or (PointMass(vehicle.payload_position / to_xi, 0.0),)
    if column.supports:
        supports = column.supports
    else:
        x = (
            vehicle.payload_position
            if vehicle.support_follows_payload
            else vehicle.support_position
        )
        supports = (Support(x / to_xi, 0.0),)
    if masses is column.masses and supports is column.supports:
        return column
    return replace(column, masses=masses, supports=supports)


def sensitivities(vehicle: Vehicle, settings: ModelSettings = ModelSettings()) -> Sensitivity:
    """Derivatives of the first critical thrust of ``vehicle`` (N/kg, N/m, N per N/m).

    The derivatives of the column's critical load (``column_sensitivities`` on
    ``attached_column``), read through ``vehicle.scales`` by the chain rule: with
    Tc = p EI / L^2, mu = M / (m L), xi = x / L and s = k_s L^3 / EI, dTc/dM =
    (EI / L^2) dp/dmu / (m L), dTc/dx = (EI / L^2) dp/dxi / L and dTc/dk_s = dp/ds L. Their
    steps in the column's variables are the same fractions (``RELATIVE_STEP``) of the same
    scales as in SI (the larger of the payload and the hull's mass, the hull's length, the
    larger of the support and 10 EI / L^3).

    Parameters
    ----------
    vehicle : Vehicle
        The configuration; the payload position moves the support too when
        ``support_follows_payload``.
    settings : ModelSettings
        Elements, modes and p_max of the model.

    Returns
    -------
    Sensitivity
    """
    column = attached_column(vehicle)
    dimensionless = column_sensitivities(
        column, settings, supports_follow=vehicle.support_follows_payload
    )
    if column is vehicle.column():
        load, mode = dimensionless.critical_load, dimensionless.mode
    else:
        # The published answer is the vehicle's own column's, which lacks the zero
        # attachments (their static shapes) that the derivatives' basis holds.
        load, mode = _evaluation(vehicle.column(), settings)[:2]
    thrust = None if load is None else vehicle.load_to_thrust(load)
    return Sensitivity(vehicle, thrust, mode if load is not None else None, dimensionless)


def _zero(mass: PointMass | None, supports: tuple[Support, ...]) -> bool:
    """Whether the attachments are all of zero value (nothing physical there)."""
    if mass is not None and (mass.ratio > 0.0 or mass.rotary > 0.0):
        return False
    return all(s.stiffness == 0.0 for s in supports)


class _Unfollowed(Exception):
    """The first boundary could not be followed onto a nearby model with the same states
    either side: the difference of whole searches must tell why."""


class _Follower:
    """The first critical load of a column and of columns a little changed, from its
    boundary followed by Newton's method (``stability.follow_boundary``) instead of a
    search, and the states just either side checked."""

    def __init__(
        self,
        model: StructuralModel,
        boundary: Boundary,
        mode: State,
        directions: dict[str, _Direction],
        samples: Samples | None = None,
    ) -> None:
        self.model, self.boundary, self.mode = model, boundary, mode
        # Each variable's boundary slope, with the models a step away along it.
        self.directions = {
            key: (slope, nearby)
            for (key, (_, nearby)), slope in zip(directions.items(), boundary.slopes)
        }
        self.watched = near_misses(model, boundary.load, samples=samples)
        self.here = Evaluation(boundary.load, mode, self._frequency(boundary.frequency))

    def _frequency(self, frequency: float | None) -> float | None:
        return frequency if self.mode is State.FLUTTER else None

    def checked(self, steps: dict[str, tuple[float, float, float]]) -> dict[str, float]:
        """The eigenvalue derivatives of the variables ``steps`` names (its value x, step h
        and upper end, each), those whose models a step either way are stable just below
        the load the derivative predicts there and where the column came close to another
        instability, and unstable in the same mode just above it; every state from one
        stacked eigenvalue call."""
        checks, owners = [], []
        for key, (x, h, upper) in steps.items():
            if key not in self.directions:
                continue
            slope, nearby = self.directions[key]
            if x - h < 0.0:
                moves = (h, 2.0 * h)
            elif x + h > upper:
                moves = (-2.0 * h, -h)
            else:
                moves = (-h, h)
            for step in moves:
                load = self.boundary.load + step * slope
                side = _PREDICTED * max(1.0, load)
                checks.append((nearby(step), (load - side,) + self.watched + (load + side,)))
                owners.append(key)
        held = dict.fromkeys(owners, True)
        for key, found in zip(owners, states_of(checks)):
            below, above = found[:-1], found[-1]
            held[key] &= above is self.mode and all(state is State.STABLE for state in below)
        return {key: self.directions[key][0] for key, ok in held.items() if ok}

    def at(self, model: StructuralModel) -> Evaluation:
        """The boundary followed onto ``model``, which must be stable just below it and
        where the column came close to another instability: otherwise another instability
        comes first."""
        found = follow_boundary(model, self.boundary, LOAD_TOLERANCE)
        if found is None:
            raise _Unfollowed
        load, frequency = found
        # The crossing's direction (checked by the follower) makes it unstable just above;
        # a window opening below it would open where the column came close to one.
        watched = (load - _SIDE * max(1.0, load),) + self.watched
        if any(state is not State.STABLE for state in states(model, watched)):
            raise _Unfollowed
        return Evaluation(load, self.mode, self._frequency(frequency))


def _follower(
    column: Column,
    settings: ModelSettings,
    answered: tuple[StructuralModel, StabilityResult] | None,
    position: float | None = None,
) -> tuple[_Follower | None, Evaluation]:
    """The first instability of ``column`` on the answering path, and the follower of its
    boundary (None where Newton's method does not settle it: whole searches answer);
    ``position`` is where the attachments that the position derivative moves sit, when
    they are all that is attached there."""
    model, result = answered or first_instability(column, settings, tolerance=LOAD_TOLERANCE)
    if result.critical_load is None or result.mode is None:
        return None, Evaluation(None, None)
    directions = _directions(model, position)
    boundary = boundary_slopes(
        model,
        result.critical_load,
        State.STABLE,
        result.mode,
        tuple(change for change, _ in directions.values()),
        LOAD_TOLERANCE,
        result.meetings[0] if result.meetings else None,
    )
    if boundary is None:
        if answered is not None:
            return None, _evaluation(column, settings)
        frequency = result.frequency if result.mode is State.FLUTTER else None
        return None, Evaluation(result.critical_load, result.mode, frequency)
    follower = _Follower(model, boundary, result.mode, directions, result.samples)
    return follower, follower.here


# A derivative of the model's matrices, and the model a step away along it.
_Direction = tuple[ModelDerivative, Callable[[float], StructuralModel]]


def _directions(model: StructuralModel, position: float | None) -> dict[str, _Direction]:
    """The derivatives of ``model``'s matrices with respect to the first mass ratio, the
    position of the attachments at ``position`` (None: not asked for) and the first
    support's stiffness, those it has (a reduced model's Ritz modes give them), each with
    the models a step away: ``model`` moved to first order along a mass or a stiffness
    (the change of a point mass or spring in the Ritz forms is that), the model on the
    moved basis along the position (whose first-order change grows with the stiffness of
    the basis' shapes)."""
    column, ritz = model.column, model.ritz
    if ritz is None:
        return {}
    out: dict[str, _Direction] = {}

    def linear(change: ModelDerivative) -> _Direction:
        return change, lambda step: perturbed(model, change, step)

    if column.masses:
        out[_RATIO] = linear(ritz.derivative(column.masses[0].xi, True))
    if position is not None:
        moved = position_derivative(model, position)
        if moved is not None:
            out[_POSITION] = (moved.derivative, moved.model_at)
    if column.supports and not column.supports[0].rigid:
        out[_STIFFNESS] = linear(ritz.derivative(column.supports[0].xi, False))
    return out


_RATIO, _POSITION, _STIFFNESS = 'mass ratio', 'xi', 'support stiffness'


def column_sensitivities(
    column: Column,
    settings: ModelSettings = ModelSettings(),
    *,
    supports_follow: bool = True,
    answered: tuple[StructuralModel, StabilityResult] | None = None,
) -> ColumnSensitivity:
    """Derivatives of the first critical load of ``column`` (dimensionless).

    On a reduced model, the derivatives are eigenvalue derivatives at the first boundary
    (``stability.boundary_slopes`` on the derivatives of the model's matrices,
    ``model.RitzModes.derivative`` and, where everything at the anchor moves and no rigid
    support or rotary inertia is involved, ``model.position_derivative``), the states
    checked on the models a step either way. Otherwise the position derivative is a
    difference of the boundary followed onto the rebuilt models either side
    (``stability.follow_boundary``), the states just either side of it checked, and those
    loads go through ``difference``'s tests of a kink or a jump as before. Where
    it cannot be followed with the same states either side (another instability comes
    first: a flutter/divergence switch, another pair, a window closing), where the two
    estimates disagree, and on the full model, the difference of whole first-instability
    searches answers, with its reasons.

    Trade-off: the followed boundary's check looks at the states next to it, so a window
    that opens far below it within the step is seen by the whole search only.

    Parameters
    ----------
    column : Column
        The configuration; see ``ColumnSensitivity`` for which attachment each derivative moves.
    settings : ModelSettings
        Elements, modes and p_max of the model.
    supports_follow : bool
        Whether supports at the first point mass' position move with it (a vehicle's
        ``support_follows_payload``); without a point mass the first support moves anyway.
    answered : (StructuralModel, StabilityResult), optional
        ``first_instability(column, settings)`` (or the answering model's windows), when
        known already; its first boundary is located again to ``LOAD_TOLERANCE``.

    Returns
    -------
    ColumnSensitivity
    """
    masses, supports = column.masses, column.supports
    if masses:
        anchor: float | None = masses[0].xi
        carried = supports_follow
    else:
        anchor = supports[0].xi if supports else None
        carried = True
    moving = tuple(s for s in supports if carried and s.xi == anchor)
    # The position's eigenvalue derivative moves everything attached at the anchor.
    together = (
        anchor is not None
        and all(m.xi != anchor for m in masses[1:])
        and all(s in moving for s in supports if s.xi == anchor)
    )
    follower, here = _follower(column, settings, answered, anchor if together else None)
    load, mode = here.load, here.mode
    if load is None:
        none = _undefined('no instability up to p_max')
        return ColumnSensitivity(column, None, None, none, none, none)

    # Each variable: how a column is built at a value of it, its value, the scale its step
    # is RELATIVE_STEP of (each is >= 0), and its upper end.
    variables: dict[str, tuple[Callable[[float], Column], float, float, float]] = {}
    if masses:
        mass = masses[0]

        def with_ratio(mu: float) -> Column:
            return replace(column, masses=(replace(mass, ratio=mu),) + masses[1:])

        variables[_RATIO] = (with_ratio, mass.ratio, max(mass.ratio, 1.0), math.inf)
    moves = anchor is not None and not _zero(masses[0] if masses else None, moving)
    if anchor is not None and moves:

        def moved(xi: float) -> Column:
            new_masses = ((replace(masses[0], xi=xi),) + masses[1:]) if masses else ()
            new_supports = tuple(replace(s, xi=xi) if s in moving else s for s in supports)
            return replace(column, masses=new_masses, supports=new_supports)

        variables[_POSITION] = (moved, anchor, 1.0, 1.0)
    if supports and not supports[0].rigid:
        support = supports[0]

        def stiffened(s: float) -> Column:
            return replace(column, supports=(replace(support, stiffness=s),) + supports[1:])

        scale = max(support.stiffness, 10.0)
        variables[_STIFFNESS] = (stiffened, support.stiffness, scale, math.inf)
    steps = {
        key: (x, RELATIVE_STEP * scale, upper) for key, (_, x, scale, upper) in variables.items()
    }
    slopes = follower.checked(steps) if follower is not None else {}

    def along(name: str) -> Derivative:
        build, x, _, upper = variables[name]
        h = steps[name][1]
        if name in slopes:
            return Derivative(slopes[name], None, h)
        if follower is not None:
            fast = _followed(follower, build, x, h, upper, name)
            if fast is not None:
                return fast
        evaluate = _evaluator(build, settings)
        return difference(evaluate, x, h, lower=0.0, upper=upper, name=name, center=here)

    d_ratio = along(_RATIO) if masses else _undefined('the column has no point mass')
    if anchor is None:
        d_position = _undefined('the column has no point mass or support')
    elif not moves:
        d_position = Derivative(0.0, None, 0.0)
    else:
        d_position = along(_POSITION)
    if mode is State.DIVERGENCE:
        # A static instability sees no inertia: det(K - p L) = 0 holds no mass, so while
        # divergence comes first either side its load does not move with a point mass, nor
        # with the position of attachments that carry no stiffness. The reduced model's
        # Ritz basis is built on the mass matrix and moves with them: its slope there is
        # the truncation's, not the column's.
        d_ratio = _static(d_ratio)
        if all(s.stiffness == 0.0 for s in moving):
            d_position = _static(d_position)
    if not supports:
        d_stiffness = _undefined('the column has no support')
    elif supports[0].rigid:
        d_stiffness = _undefined('the support is rigid')
    else:
        d_stiffness = along(_STIFFNESS)
    return ColumnSensitivity(column, load, mode, d_ratio, d_position, d_stiffness)


def _static(derivative: Derivative) -> Derivative:
    """``derivative`` of a divergence load with respect to inertia alone: 0 where it exists
    (the first instability the same either side), its reason where it does not."""
    return derivative if derivative.value is None else replace(derivative, value=0.0)


def _followed(
    follower: _Follower,
    build: Callable[[float], Column],
    x: float,
    h: float,
    upper: float,
    name: str,
) -> Derivative | None:
    """The derivative at ``x`` from the boundary followed onto the rebuilt models either
    side, whose loads ``difference`` takes; None where whole searches must answer (the
    boundary not followed with the same states, or ``difference`` refuses)."""
    model = follower.model

    def evaluate(point: float) -> Evaluation:
        return follower.at(build_model(build(point), model.elements, model.modes))

    try:
        fast = difference(evaluate, x, h, lower=0.0, upper=upper, name=name, center=follower.here)
    except _Unfollowed:
        return None
    return fast if fast.value is not None else None
