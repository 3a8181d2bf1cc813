"""Boxes of uncertain parameters: dimensionless (as ``Column``) and physical (SI, as ``Vehicle``).

The worst case (``robust``) searches such a box. This module holds the boxes, their
validation and the engine's default box of the node's worst case (``UNCERTAIN``), and imports
neither numpy nor scipy, so that the tools and the parameter table check a range before the
engine loads.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from typing import Any

from beck_monitor.engine.column import RANGE_LIMITS
from beck_monitor.engine.vehicle import Vehicle

__all__ = [
    'NAMES',
    'interval',
    'ParameterRanges',
    'parse_interval',
    'ranges_from',
    'PHYSICAL',
    'UNCERTAIN',
    'PhysicalRanges',
    'RangeError',
    'check_physical_ranges',
    'dimensionless_ranges',
]

# The uncertain parameters, by their names in batch lines and JSON (dimensionless, as Column).
NAMES = ('internal_damping', 'external_damping', 'kappa', 'support_stiffness', 'mass_ratio')

# Physical ranges of a Vehicle, SI: attribute of PhysicalRanges, its unit, the Vehicle field
# it bounds (its scale in ``Vehicle.scales``) and its dimensionless name in NAMES.
PHYSICAL = (
    ('internal_damping_time', 's', 'retardation_time', 'internal_damping'),
    ('external_damping', 'N s/m^2', 'external_damping', 'external_damping'),
    ('foundation_stiffness', 'N/m^2', 'foundation_stiffness', 'kappa'),
    ('support_stiffness', 'N/m', 'support_stiffness', 'support_stiffness'),
    ('payload_mass', 'kg', 'payload_mass', 'mass_ratio'),
)

# The engine's default box of a vehicle, by PhysicalRanges attribute: what it bounds, the
# largest value allowed and the default maximum (every minimum defaults to 0). By default
# only the internal damping is uncertain: a vehicle's nominal value is zero (set it from
# measurement), and any small real damping lowers the flutter thrust to about half (the
# destabilising paradox). A retardation time tau gives a loss factor omega tau, so 1 ms
# covers loss factors omega x 1 ms at a hull's paradox flutter frequency, beyond structural
# metals; the worst case sits at the vanishing end whatever the upper one. The others default
# to min = max = 0: not uncertain, the nominal values hold.
UNCERTAIN = (
    ('internal_damping_time', 'Kelvin-Voigt retardation time', 1e3, 1e-3),
    ('external_damping', 'viscous damping of the flow', 1e12, 0.0),
    ('foundation_stiffness', 'Winkler stiffness of the flow', 1e15, 0.0),
    ('support_stiffness', 'intermediate support stiffness', 1e15, 0.0),
    ('payload_mass', 'payload mass', 1e9, 0.0),
)


def interval(name: str, value: Any) -> tuple[float, float]:
    """``value`` as a validated interval (lo, hi) of finite numbers 0 <= lo <= hi.

    Raises ValueError naming ``name`` otherwise.
    """
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        raise ValueError(f'{name} must be a pair [lo, hi], got {value!r}')
    out = []
    for end in value:
        if isinstance(end, bool) or not isinstance(end, (int, float)):
            raise ValueError(f'{name} bounds must be numbers, got {value!r}')
        end = float(end)
        if not math.isfinite(end):
            raise ValueError(f'{name} bounds must be finite, got {value!r}')
        if end < 0.0:
            raise ValueError(f'{name} bounds must be >= 0, got {value!r}')
        out.append(end)
    if out[0] > out[1]:
        raise ValueError(f'{name} must have lo <= hi, got {value!r}')
    return out[0], out[1]


@dataclass(frozen=True)
class ParameterRanges:
    """Intervals of uncertain column parameters (dimensionless, as ``Column``); None: nominal.

    Attributes
    ----------
    internal_damping : (float, float) or None
        Kelvin-Voigt coefficient gamma.
    external_damping : (float, float) or None
        Viscous coefficient c L^2 / sqrt(m EI).
    kappa : (float, float) or None
        Winkler foundation k L^4 / EI.
    support_stiffness : (float, float) or None
        Stiffness s = k_s L^3 / EI of the first elastic support; every elastic support is
        scaled by the same factor (all set to it when the first is 0), rigid ones stay.
    mass_ratio : (float, float) or None
        Ratio mu = M / (m L) of the first point mass.
    """

    internal_damping: tuple[float, float] | None = None
    external_damping: tuple[float, float] | None = None
    kappa: tuple[float, float] | None = None
    support_stiffness: tuple[float, float] | None = None
    mass_ratio: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in NAMES:
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, interval(name, value))

    def items(self) -> list[tuple[str, tuple[float, float]]]:
        """The given intervals, in the order of ``NAMES``."""
        return [(name, getattr(self, name)) for name in NAMES if getattr(self, name) is not None]

    def to_dict(self) -> dict[str, list[float]]:
        return {name: list(value) for name, value in self.items()}


def parse_interval(name: str, text: str) -> tuple[float, float]:
    """``LO:HI`` (a command-line range) as a validated interval of parameter ``name``.

    Raises ValueError naming the parameter when the text is not two numbers 0 <= LO <= HI.
    """
    parts = text.split(':') if isinstance(text, str) else []
    if len(parts) != 2:
        raise ValueError(f'{name} range must be LO:HI, got {text!r}')
    try:
        pair = [float(part) for part in parts]
    except ValueError:
        raise ValueError(f'{name} range must be LO:HI with numbers, got {text!r}') from None
    return interval(name, pair)


def ranges_from(mapping: Mapping[str, Any]) -> ParameterRanges:
    """Validated ranges from a mapping such as a batch line's ``"ranges"``.

    Keys are ``NAMES``, each value ``[lo, hi]`` with 0 <= lo <= hi, finite numbers (booleans
    are not). Raises ValueError naming the bad key or value.
    """
    if not isinstance(mapping, Mapping):
        raise ValueError(
            f'ranges must be a mapping of parameter names to [lo, hi], got {mapping!r}'
        )
    for key in mapping:
        if key not in NAMES:
            raise ValueError(f'unknown uncertain parameter {key!r}; known: {", ".join(NAMES)}')
    return ParameterRanges(**{key: interval(key, value) for key, value in mapping.items()})


@dataclass(frozen=True)
class PhysicalRanges:
    """Intervals of uncertain vehicle parameters in SI units; None: the vehicle's own value.

    Attributes
    ----------
    internal_damping_time : (float, float) or None
        Kelvin-Voigt retardation time E*/E of the hull, s.
    external_damping : (float, float) or None
        Viscous damping of the flow per unit length, N s/m^2.
    foundation_stiffness : (float, float) or None
        Winkler stiffness of the flow per unit length, N/m^2.
    support_stiffness : (float, float) or None
        Stiffness of the intermediate support, N/m.
    payload_mass : (float, float) or None
        Payload mass, kg.
    """

    internal_damping_time: tuple[float, float] | None = None
    external_damping: tuple[float, float] | None = None
    foundation_stiffness: tuple[float, float] | None = None
    support_stiffness: tuple[float, float] | None = None
    payload_mass: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name, unit, _, _ in PHYSICAL:
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, interval(f'{name} ({unit})', value))

    @property
    def empty(self) -> bool:
        return all(getattr(self, name) is None for name, _, _, _ in PHYSICAL)


class RangeError(ValueError):
    """A physical range the engine refuses; ``field`` is the PhysicalRanges attribute and
    ``detail`` says what is wrong in words that follow the range's name, so that a caller can
    name the range as its user knows it (``uncertainty.payload_mass_max``)."""

    def __init__(self, field: str, detail: str) -> None:
        super().__init__(f'{field} range maximum {detail}')
        self.field, self.detail = field, detail


def dimensionless_ranges(vehicle: Vehicle, ranges: PhysicalRanges) -> ParameterRanges:
    """``ranges`` made dimensionless with the scales of ``vehicle`` (``Vehicle.scales``)."""
    scales = vehicle.scales
    out = {}
    for name, _, field, key in PHYSICAL:
        value = getattr(ranges, name)
        if value is not None:
            factor = getattr(scales, field)
            out[key] = (value[0] * factor, value[1] * factor)
    return ParameterRanges(**out)


def check_physical_ranges(vehicle: Vehicle, ranges: PhysicalRanges) -> None:
    """Refuse ranges that reach beyond the engine's checked range once made dimensionless
    (RangeError naming the range): the worst case would search columns the engine is not
    checked on. A support-stiffness range beside a rigid support is ignored, as the worst
    case ignores it."""
    scales = vehicle.scales
    for name, unit, field, key in PHYSICAL:
        value = getattr(ranges, name)
        if value is None or (
            name == 'support_stiffness' and math.isinf(vehicle.support_stiffness)
        ):
            continue
        top = value[1] * getattr(scales, field)
        if top > RANGE_LIMITS[key]:
            raise RangeError(
                name,
                f'= {value[1]:g} {unit} makes the dimensionless '
                f'{key.replace("_", " ")} {top:.4g}, beyond {RANGE_LIMITS[key]:g}',
            )
