"""Dimensionless description of Beck's column with its attachments.

Conventions follow the source paper (Kong, Oh and Park, Eq. 7) and shared/REFERENCE.md:
xi = x / L measured from the clamped end, load p = P L^2 / EI, foundation kappa = k L^4 / EI,
point mass ratio mu = M / (m L), rotary inertia ratio j = J / (m L^3), support stiffness
s = k_s L^3 / EI, internal (Kelvin-Voigt) damping gamma and external viscous damping
c L^2 / sqrt(m EI).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math


def _finite(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return value


def _non_negative(name: str, value: float) -> float:
    value = _finite(name, value)
    if value < 0.0:
        raise ValueError(f'{name} must be >= 0, got {value!r}')
    return value


def _position(name: str, value: float) -> float:
    value = _finite(name, value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f'{name} must lie on the column, 0 <= xi <= 1, got {value!r}')
    return value


@dataclass(frozen=True)
class PointMass:
    """A concentrated mass at xi with mass ratio ``ratio`` and rotary inertia ratio ``rotary``."""

    xi: float
    ratio: float
    rotary: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'xi', _position('mass position xi', self.xi))
        object.__setattr__(self, 'ratio', _non_negative('mass ratio', self.ratio))
        object.__setattr__(self, 'rotary', _non_negative('rotary inertia ratio', self.rotary))


@dataclass(frozen=True)
class Support:
    """A transverse point support at xi; ``stiffness`` is ``math.inf`` for a rigid support."""

    xi: float
    stiffness: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, 'xi', _position('support position xi', self.xi))
        stiffness = self.stiffness
        if isinstance(stiffness, str):
            if stiffness.strip().lower() != 'rigid':
                raise ValueError(
                    f"support stiffness must be a number or 'rigid', got {stiffness!r}"
                )
            stiffness = math.inf
        try:
            stiffness = float(stiffness)
        except (TypeError, ValueError):
            raise ValueError(
                f"support stiffness must be a number or 'rigid', got {stiffness!r}"
            ) from None
        if math.isnan(stiffness) or stiffness < 0.0:
            raise ValueError(f'support stiffness must be >= 0 or rigid, got {stiffness!r}')
        object.__setattr__(self, 'stiffness', stiffness)

    @property
    def rigid(self) -> bool:
        return math.isinf(self.stiffness)


@dataclass(frozen=True)
class Column:
    """Beck's column: clamped at xi = 0, tangential follower force at xi = 1.

    Parameters
    ----------
    kappa : float
        Winkler foundation stiffness k L^4 / EI (>= 0).
    internal_damping : float
        Kelvin-Voigt coefficient gamma of Eq. 7; damping matrix gamma * K_bending.
    external_damping : float
        Viscous coefficient c L^2 / sqrt(m EI); damping matrix c * M of the distributed mass.
    masses : tuple of PointMass
        Concentrated masses, anywhere on [0, 1].
    supports : tuple of Support
        Elastic or rigid transverse supports, anywhere on [0, 1].
    """

    kappa: float = 0.0
    internal_damping: float = 0.0
    external_damping: float = 0.0
    masses: tuple[PointMass, ...] = field(default_factory=tuple)
    supports: tuple[Support, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'kappa', _non_negative('kappa', self.kappa))
        object.__setattr__(
            self, 'internal_damping', _non_negative('internal_damping', self.internal_damping)
        )
        object.__setattr__(
            self, 'external_damping', _non_negative('external_damping', self.external_damping)
        )
        masses = tuple(self.masses)
        supports = tuple(self.supports)
        for m in masses:
            if not isinstance(m, PointMass):
                raise ValueError(f'masses must be PointMass objects, got {m!r}')
        for s in supports:
            if not isinstance(s, Support):
                raise ValueError(f'supports must be Support objects, got {s!r}')
        object.__setattr__(self, 'masses', masses)
        object.__setattr__(self, 'supports', supports)

    @property
    def damped(self) -> bool:
        return self.internal_damping > 0.0 or self.external_damping > 0.0


# The range the engine is checked on (README, "Limits of the tools"; test/test_extremes.py):
# every tool and the node refuse a column beyond it rather than answer from it.
# Largest dimensionless coefficient (kappa, damping, mass and inertia ratios): far beyond any
# hull, and small enough that the matrices stay well conditioned in double precision.
MAX_COEFFICIENT = 1e6
# Largest internal damping gamma: not far beyond it the damped spectrum spans so many decades
# that the window search no longer settles (README, "Limits of the tools"); real hulls have
# gamma well below 1.
MAX_INTERNAL_DAMPING = 1e3
# Largest finite support stiffness s = k_s L^3 / EI; stiffer than this is 'rigid'.
MAX_SUPPORT_STIFFNESS = 1e9
# Smallest non-zero damping (internal gamma or external): below it the damped search's
# round-off test cannot tell a growth rate from zero, so a column there is neither undamped
# nor resolved (its search can take very long); the small-damping limit of the worst case
# (robust) answers for damping that vanishes.
DAMPING_FLOOR = 1e-9
# The same limits by the names of the parameters a worst case varies (robust.NAMES).
RANGE_LIMITS = {
    'internal_damping': MAX_INTERNAL_DAMPING,
    'external_damping': MAX_COEFFICIENT,
    'kappa': MAX_COEFFICIENT,
    'support_stiffness': MAX_SUPPORT_STIFFNESS,
    'mass_ratio': MAX_COEFFICIENT,
}


def check_column(column: Column, source: str = '') -> None:
    """Refuse a column whose coefficients are beyond the engine's checked range (ValueError
    naming the first, and ``source``, where the column came from)."""
    where = f' ({source})' if source else ''
    checks = [
        ('kappa', column.kappa, MAX_COEFFICIENT),
        ('internal damping gamma', column.internal_damping, MAX_INTERNAL_DAMPING),
        ('external damping', column.external_damping, MAX_COEFFICIENT),
    ]
    checks += [('mass ratio', m.ratio, MAX_COEFFICIENT) for m in column.masses]
    checks += [('rotary inertia ratio', m.rotary, MAX_COEFFICIENT) for m in column.masses]
    checks += [
        ('support stiffness s', s.stiffness, MAX_SUPPORT_STIFFNESS)
        for s in column.supports
        if not s.rigid
    ]
    for name, value, limit in checks:
        if value > limit:
            raise ValueError(f'dimensionless {name} = {value:.4g}{where} is beyond {limit:g}')
    check_damping('internal damping gamma', column.internal_damping, where)
    check_damping('external damping', column.external_damping, where)


def check_damping(name: str, value: float, where: str = '') -> None:
    """Refuse a damping above zero but below ``DAMPING_FLOOR`` (ValueError)."""
    refusal = damping_refusal(value)
    if refusal:
        raise ValueError(f'dimensionless {name} = {value:.4g}{where} {refusal}')


def damping_refusal(value: float) -> str:
    """Why a damping above zero but below ``DAMPING_FLOOR`` is refused ('' otherwise), in
    words that follow the value."""
    if not 0.0 < value < DAMPING_FLOOR:
        return ''
    return (
        f'is below {DAMPING_FLOOR:g}, where the damped search cannot tell it from zero: '
        f'give 0 (or a damping range from 0 for the small-damping limit) or at least '
        f'{DAMPING_FLOOR:g}'
    )
