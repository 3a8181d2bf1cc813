"""Physical vehicle description in SI units and its dimensionless column.

The hull is a uniform Euler-Bernoulli beam of length L (m), bending stiffness EI (N m^2) and
mass per length m (kg/m), clamped at the drag point (x = 0, the nose) and pushed by the thrust
at the tail (x = L). Scales (source paper, Eq. 7): load EI / L^2 (N), time L^2 sqrt(m / EI) (s).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from beck_monitor.engine.column import Column, PointMass, Support


class FieldError(ValueError):
    """A refused value of the Vehicle's ``field``; ``detail`` says what is wrong, in words
    that follow the field's name (the message is both), so that a caller can name the field
    as its user knows it."""

    def __init__(self, field: str, detail: str) -> None:
        super().__init__(f'{field} {detail}')
        self.field, self.detail = field, detail


def _require(name: str, value: float, *, positive: bool = False, allow_inf: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise FieldError(name, f'must be a number, got {value!r}') from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise FieldError(name, f'must be finite, got {value!r}')
    if positive and not value > 0.0:
        raise FieldError(name, f'must be > 0, got {value!r}')
    if value < 0.0:
        raise FieldError(name, f'must be >= 0, got {value!r}')
    return value


def _on_hull(name: str, position: float, length: float) -> None:
    if position > length:
        raise FieldError(name, f'{position!r} m is off the hull (0 to {length!r} m)')


@dataclass(frozen=True)
class Scales:
    """Dimensionless value per SI unit of each quantity of a vehicle (source paper, Eq. 7).

    Every conversion between a Vehicle and its Column, and between their results, goes
    through one of these factors, named by the Vehicle field (or quantity) they scale.

    Attributes
    ----------
    load : float
        Newtons per unit of dimensionless load p (EI / L^2).
    time : float
        Seconds per unit of dimensionless time tau (L^2 sqrt(m / EI)).
    length : float
        Metres per unit of xi (L); positions are divided by it, so that the tip is exactly 1.
    retardation_time, external_damping, foundation_stiffness, support_stiffness,
    payload_mass, payload_rotary_inertia : float
        Dimensionless value per s, N s/m^2, N/m^2, N/m, kg and kg m^2.
    """

    load: float
    time: float
    length: float
    retardation_time: float
    external_damping: float
    foundation_stiffness: float
    support_stiffness: float
    payload_mass: float
    payload_rotary_inertia: float

    @classmethod
    def of(cls, length: float, bending_stiffness: float, mass_per_length: float) -> Scales:
        L, EI, m = length, bending_stiffness, mass_per_length
        time = L**2 * math.sqrt(m / EI)
        return cls(
            load=EI / L**2,
            time=time,
            length=L,
            retardation_time=1.0 / time,
            external_damping=L**2 / math.sqrt(m * EI),
            foundation_stiffness=L**4 / EI,
            support_stiffness=L**3 / EI,
            payload_mass=1.0 / (m * L),
            payload_rotary_inertia=1.0 / (m * L**3),
        )


@dataclass(frozen=True)
class Vehicle:
    """A slender hull under a follower thrust, with a payload and an optional support.

    Parameters
    ----------
    length : float
        Hull length L, m.
    bending_stiffness : float
        EI, N m^2.
    mass_per_length : float
        Distributed mass m, kg/m.
    foundation_stiffness : float
        Winkler stiffness of the flow k, N/m^2 (force per length per deflection).
    retardation_time : float
        Kelvin-Voigt retardation time E*/E of the hull material, s.
    external_damping : float
        Viscous damping of the surrounding flow c, N s/m^2.
    payload_mass : float
        Payload mass, kg (0 for none).
    payload_position : float
        Axial position of the payload, m from the clamped end, 0 <= x <= L.
    payload_rotary_inertia : float
        Payload rotary inertia about the transverse axis, kg m^2.
    support_stiffness : float
        Stiffness of the intermediate support, N/m; 0 for none, ``math.inf`` for rigid.
    support_position : float
        Axial position of the support, m, used (and checked against the hull) only when
        ``support_follows_payload`` is false.
    support_follows_payload : bool
        Place the support at the payload, as the source paper models the lumped mass.
    """

    length: float
    bending_stiffness: float
    mass_per_length: float
    foundation_stiffness: float = 0.0
    retardation_time: float = 0.0
    external_damping: float = 0.0
    payload_mass: float = 0.0
    payload_position: float = 0.0
    payload_rotary_inertia: float = 0.0
    support_stiffness: float = 0.0
    support_position: float = 0.0
    support_follows_payload: bool = False

    def __post_init__(self) -> None:
        length = _require('length', self.length, positive=True)
        for name, positive, allow_inf in (
            ('length', True, False),
            ('bending_stiffness', True, False),
            ('mass_per_length', True, False),
            ('foundation_stiffness', False, False),
            ('retardation_time', False, False),
            ('external_damping', False, False),
            ('payload_mass', False, False),
            ('payload_position', False, False),
            ('payload_rotary_inertia', False, False),
            ('support_stiffness', False, True),
            ('support_position', False, False),
        ):
            object.__setattr__(
                self,
                name,
                _require(name, getattr(self, name), positive=positive, allow_inf=allow_inf),
            )
        object.__setattr__(self, 'support_follows_payload', bool(self.support_follows_payload))
        _on_hull('payload_position', self.payload_position, length)
        # Ignored while the support follows the payload, so not held against the hull then.
        if not self.support_follows_payload:
            _on_hull('support_position', self.support_position, length)

    @property
    def scales(self) -> Scales:
        """The factors between this vehicle's SI quantities and its column's."""
        scales = self.__dict__.get('_scales')
        if scales is None:
            scales = Scales.of(self.length, self.bending_stiffness, self.mass_per_length)
            object.__setattr__(self, '_scales', scales)
        return scales

    @property
    def load_scale(self) -> float:
        """Newtons per unit of dimensionless load p (EI / L^2)."""
        return self.scales.load

    @property
    def time_scale(self) -> float:
        """Seconds per unit of dimensionless time tau (L^2 sqrt(m / EI))."""
        return self.scales.time

    def thrust_to_load(self, thrust: float) -> float:
        """Dimensionless load p of a thrust in newtons."""
        return thrust / self.load_scale

    def load_to_thrust(self, load: float) -> float:
        """Thrust in newtons of a dimensionless load p."""
        return load * self.load_scale

    def frequency_to_hz(self, omega: float) -> float:
        """Hertz of a dimensionless circular frequency Omega = omega L^2 sqrt(m / EI)."""
        return omega / (2.0 * math.pi * self.time_scale)

    def with_payload(
        self,
        mass: float | None = None,
        position: float | None = None,
        rotary_inertia: float | None = None,
    ) -> Vehicle:
        """A copy with the payload changed; raises ValueError on an invalid value.

        Only the payload is validated again (the monitor calls this on every payload
        message); the rest was when this vehicle was made.
        """
        changes = {}
        for name, value in (
            ('payload_mass', mass),
            ('payload_position', position),
            ('payload_rotary_inertia', rotary_inertia),
        ):
            if value is not None:
                changes[name] = _require(name, value)
        _on_hull('payload_position', changes.get('payload_position', 0.0), self.length)
        copy = object.__new__(Vehicle)
        copy.__dict__.update(self.__dict__)
        copy.__dict__.update(changes)
        copy.__dict__.pop('_column', None)
        return copy

    def column(self) -> Column:
        """The dimensionless column of this vehicle (shared/REFERENCE.md conventions).

        Made once per vehicle: a payload message checks it, and the rebuild and every
        question about the vehicle ask for it again.
        """
        column = self.__dict__.get('_column')
        if column is None:
            column = self._column_of()
            object.__setattr__(self, '_column', column)
        return column

    def _column_of(self) -> Column:
        s = self.scales
        masses: tuple[PointMass, ...] = ()
        if self.payload_mass > 0.0 or self.payload_rotary_inertia > 0.0:
            masses = (
                PointMass(
                    self.payload_position / s.length,
                    self.payload_mass * s.payload_mass,
                    self.payload_rotary_inertia * s.payload_rotary_inertia,
                ),
            )
        supports: tuple[Support, ...] = ()
        if self.support_stiffness > 0.0:
            xs = self.payload_position if self.support_follows_payload else self.support_position
            supports = (Support(xs / s.length, self.support_stiffness * s.support_stiffness),)
        return Column(
            kappa=self.foundation_stiffness * s.foundation_stiffness,
            internal_damping=self.retardation_time * s.retardation_time,
            external_damping=self.external_damping * s.external_damping,
            masses=masses,
            supports=supports,
        )
