"""How fast the first critical load moves with the payload and the support.

Derivatives are central differences of the engine's first critical load as it is answered
(``assessment.first_instability``, the first boundary of the window search). The first
critical load is only piecewise smooth: it has a kink where the first instability switches
between flutter and divergence (the source paper's conclusion) and a jump where a narrow stable
window opens or closes. There a derivative means nothing, so it is reported as None with the
reason rather than as a huge number.

Step. Each critical load carries a relative error e; a central difference of step h has a
truncation error O(h^2) and a noise error O(e / h), balanced at h ~ e^(1/3). With the engine's
default tolerance (1e-6) that is h ~ 1e-2 of the variable's scale, too coarse to tell a kink
1 % away from the point. The loads here are therefore computed with the tolerance tightened to
1e-9 (the boundary's location converges superlinearly on the smooth slot functions, so this
costs one or two more eigenvalue evaluations), and h = 1e-3 of the scale balances the two
errors at about 1e-6 relative. A payload position between element nodes enters through
Hermite shape functions, so the critical load is C1 but not C2 across a node: there the
truncation error is O(h) times the jump in curvature, still about 1e-3 relative.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
import math
from typing import Any, NamedTuple

from beck_monitor.engine.assessment import first_instability
from beck_monitor.engine.column import Column
from beck_monitor.engine.quantities import with_prefix
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import State
from beck_monitor.engine.vehicle import Vehicle

RELATIVE_STEP = 1e-3
LOAD_TOLERANCE = 1e-9
# One-sided slopes of a smooth curve differ by |f''| h. A kink or a jump makes them differ by
# the order of the slopes themselves; both tests must fire, so that a smooth extremum (slopes of
# opposite sign but tiny) is not mistaken for a kink.
DISAGREEMENT = 0.5
CURVATURE_FLOOR = 0.05
HINT_CHANGE = 0.02


class Evaluation(NamedTuple):
    """The first instability at one value of the variable."""

    load: float | None
    mode: State | None
    frequency: float | None = None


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
    """

    value: float | None
    reason: str | None = None
    step: float = 0.0

    @property
    def differentiable(self) -> bool:
        return self.value is not None

    def scaled(self, factor: float) -> Derivative:
        """The same derivative multiplied by ``factor`` (a change of units)."""
        return replace(self, value=None if self.value is None else self.value * factor)


def _undefined(reason: str) -> Derivative:
    return Derivative(None, reason)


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
    if upper - lower < 2.0 * h:
        return _undefined(f'{name} range is narrower than the step')
    if x - h < lower:
        points = (x, x + h, x + 2.0 * h)
    elif x + h > upper:
        points = (x - 2.0 * h, x - h, x)
    else:
        points = (x - h, x, x + h)
    values = [center if point == x and center is not None else function(point) for point in points]
    found = [value.load for value in values]
    modes = [value.mode for value in values]
    where = f'between {name} = {points[0]:.6g} and {points[-1]:.6g}{unit}'
    loads = [load for load in found if load is not None]
    if not loads:
        return _undefined(f'no instability up to p_max {where}')
    if len(loads) < len(found):
        return _undefined(f'the first instability leaves the searched load range {where}')
    if len(set(modes)) > 1:
        first, last = modes[0], next(m for m in modes if m is not modes[0])
        return _undefined(f'the first instability switches from {first} to {last} {where}')
    left, right = _one_sided(loads, h)
    if _disagree(left, right, loads[1], h):
        return _undefined(
            f'the first critical load has a kink or a jump {where} (one-sided slopes '
            f'{left:.4g} and {right:.4g})'
        )
    frequencies = [value.frequency for value in values if value.frequency is not None]
    if len(frequencies) == len(values) and _disagree(
        *_one_sided(frequencies, h), frequencies[1], h
    ):
        # The load may climb steeply into the jump, hiding it; the flutter frequency jumps
        # when another pair of modes takes over, so it tells the two branches apart.
        return _undefined(
            f'another pair of modes takes over the flutter {where} (frequency '
            f'{frequencies[0]:.4g} to {frequencies[-1]:.4g})'
        )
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


def _evaluator(
    build: Callable[[float], Column], settings: ModelSettings
) -> Callable[[float], Evaluation]:
    def evaluate(x: float) -> Evaluation:
        # The answering path the published critical load comes from, so the derivative is
        # its own (a damped column's answer checked on more modes, as the node's).
        _, result = first_instability(build(x), settings, tolerance=LOAD_TOLERANCE)
        frequency = result.frequency if result.mode is State.FLUTTER else None
        return Evaluation(result.critical_load, result.mode, frequency)

    return evaluate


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
class Sensitivity:
    """Derivatives of a vehicle's first critical thrust (SI units).

    Attributes
    ----------
    vehicle : Vehicle
        The configuration.
    critical_thrust : float or None
        First critical thrust, N; None when stable up to p_max.
    mode : State or None
        First instability.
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
    d_critical_thrust_d_payload_mass: Derivative
    d_critical_thrust_d_payload_position: Derivative
    d_critical_thrust_d_support_stiffness: Derivative

    _KEYS = (
        'd_critical_thrust_d_payload_mass',
        'd_critical_thrust_d_payload_position',
        'd_critical_thrust_d_support_stiffness',
    )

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
        With respect to the ratio mu of the first point mass.
    d_critical_load_d_position : Derivative
        With respect to the position xi of the first point mass (of the first support when
        there is no mass); supports at the same position move with it.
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


def sensitivities(vehicle: Vehicle, settings: ModelSettings = ModelSettings()) -> Sensitivity:
    """Derivatives of the first critical thrust of ``vehicle`` (N/kg, N/m, N per N/m).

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
    evaluate = _evaluator(lambda _: vehicle.column(), settings)
    here = evaluate(0.0)
    load, mode = here.load, here.mode
    scale = vehicle.load_scale
    L = vehicle.length
    if load is None:
        none = _undefined('no instability up to p_max')
        return Sensitivity(vehicle, None, None, none, none, none)

    def along(field: str) -> Callable[[float], Evaluation]:
        def moved(x: float) -> Column:
            return replace(vehicle, **{field: x}).column()  # type: ignore[arg-type]

        return _evaluator(moved, settings)

    mass_scale = max(vehicle.payload_mass, vehicle.mass_per_length * L)
    d_mass = difference(
        along('payload_mass'),
        vehicle.payload_mass,
        RELATIVE_STEP * mass_scale,
        lower=0.0,
        name='payload mass',
        unit=' kg',
        center=here,
    )
    if (
        vehicle.payload_mass == 0.0
        and vehicle.payload_rotary_inertia == 0.0
        and not (vehicle.support_follows_payload and vehicle.support_stiffness > 0.0)
    ):
        d_position = Derivative(0.0, None, 0.0)
    else:
        d_position = difference(
            along('payload_position'),
            vehicle.payload_position,
            RELATIVE_STEP * L,
            lower=0.0,
            upper=L,
            name='payload position',
            unit=' m',
            center=here,
        )
    if math.isinf(vehicle.support_stiffness):
        d_stiffness = _undefined('the support is rigid')
    else:
        natural = vehicle.bending_stiffness / L**3
        d_stiffness = difference(
            along('support_stiffness'),
            vehicle.support_stiffness,
            RELATIVE_STEP * max(vehicle.support_stiffness, 10.0 * natural),
            lower=0.0,
            name='support stiffness',
            unit=' N/m',
            center=here,
        )
    return Sensitivity(
        vehicle,
        load * scale,
        mode,
        d_mass.scaled(scale),
        d_position.scaled(scale),
        d_stiffness.scaled(scale),
    )


def column_sensitivities(
    column: Column, settings: ModelSettings = ModelSettings()
) -> ColumnSensitivity:
    """Derivatives of the first critical load of ``column`` (dimensionless).

    Parameters
    ----------
    column : Column
        The configuration; see ``ColumnSensitivity`` for which attachment each derivative moves.
    settings : ModelSettings
        Elements, modes and p_max of the model.

    Returns
    -------
    ColumnSensitivity
    """
    evaluate = _evaluator(lambda _: column, settings)
    here = evaluate(0.0)
    load, mode = here.load, here.mode
    if load is None:
        none = _undefined('no instability up to p_max')
        return ColumnSensitivity(column, None, None, none, none, none)
    masses, supports = column.masses, column.supports

    if masses:
        mass = masses[0]

        def with_ratio(mu: float) -> Column:
            return replace(column, masses=(replace(mass, ratio=mu),) + masses[1:])

        d_ratio = difference(
            _evaluator(with_ratio, settings),
            mass.ratio,
            RELATIVE_STEP * max(mass.ratio, 1.0),
            lower=0.0,
            name='mass ratio',
            center=here,
        )
        anchor: float | None = mass.xi
    else:
        d_ratio = _undefined('the column has no point mass')
        anchor = supports[0].xi if supports else None

    if anchor is None:
        d_position = _undefined('the column has no point mass or support')
    else:

        def moved(xi: float) -> Column:
            new_masses = ((replace(masses[0], xi=xi),) + masses[1:]) if masses else ()
            new_supports = tuple(replace(s, xi=xi) if s.xi == anchor else s for s in supports)
            return replace(column, masses=new_masses, supports=new_supports)

        d_position = difference(
            _evaluator(moved, settings),
            anchor,
            RELATIVE_STEP,
            lower=0.0,
            upper=1.0,
            name='xi',
            center=here,
        )

    if not supports:
        d_stiffness = _undefined('the column has no support')
    elif supports[0].rigid:
        d_stiffness = _undefined('the support is rigid')
    else:
        support = supports[0]

        def stiffened(s: float) -> Column:
            return replace(column, supports=(replace(support, stiffness=s),) + supports[1:])

        d_stiffness = difference(
            _evaluator(stiffened, settings),
            support.stiffness,
            RELATIVE_STEP * max(support.stiffness, 10.0),
            lower=0.0,
            name='support stiffness',
            center=here,
        )
    return ColumnSensitivity(column, load, mode, d_ratio, d_position, d_stiffness)
