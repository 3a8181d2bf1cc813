"""Model updating: the hull's two dampings fitted to identified damping ratios.

Unknowns: the Kelvin-Voigt retardation time tau_r (s), whose damping acts as the bending
stiffness (a mode's damping ratio grows about as tau_r omega / 2), and the flow's viscous
damping c (N s/m^2), acting on the distributed mass (about c / (2 m omega)). Two or three
modes at one thrust, or one mode at several, separate them. The residuals are the differences
between the model's damping ratios (its complex eigenvalues at each segment's thrust) and the
identified ones, each divided by its standard deviation (the jackknife's, with a floor). The
start is the linear least-squares solution of the small-damping expansion, where a damping
ratio is linear in (tau_r, c); the exact model then refines it with bounds tau_r, c >= 0.

Intervals: the fit's covariance (J^T J)^-1, inflated by the reduced chi-square when the fit
is worse than the identification's scatter explains, times ``INTERVAL_SIGMAS``, clipped at 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import least_squares, nnls

from beck_monitor.measure.hull import ReducedHull

# Half-width of the intervals in standard deviations of the fit: the worst case over them
# must lie at or below the true critical thrust in nine cases out of ten with both
# parameters uncertain at once (doc/identification.md).
INTERVAL_SIGMAS = 3.0
# Floor of a damping ratio's standard deviation: relative, and absolute. The jackknife's
# scatter over ten sub-records itself scatters, and SSI's damping has a bias of this order.
RELATIVE_FLOOR = 0.05
ABSOLUTE_FLOOR = 2e-5
# Floor of a natural frequency's standard deviation, relative: the scatter and bias of SSI's
# frequencies of lightly damped modes (doc/identification.md: median 0.3 %).
FREQUENCY_FLOOR = 0.003
# Unit of the fitted foundation stiffness when the prior one is smaller, N/m^2.
FOUNDATION_UNIT = 100.0
# Probes of the small-damping expansion: far below any hull's damping, where a damping ratio
# is linear in both (in the units of each: s and N s/m^2).
_PROBE = (1e-8, 1e-4)


@dataclass(frozen=True)
class Observation:
    """An identified mode used by the fit: segment thrust (N), model mode index (by
    frequency), damping ratio and its standard deviation, and frequency (Hz)."""

    thrust_n: float
    index: int
    damping_ratio: float
    damping_std: float
    frequency_hz: float
    frequency_std: float = math.nan


@dataclass(frozen=True)
class Interval:
    """A fitted value with its interval (``low`` <= ``value`` <= ``high``), in SI."""

    value: float
    low: float
    high: float

    def to_dict(self) -> dict[str, float]:
        return {'value': self.value, 'low': self.low, 'high': self.high}


@dataclass(frozen=True)
class DampingFit:
    """The fitted dampings and how well they explain the observations.

    Attributes
    ----------
    internal_damping_time : Interval
        Kelvin-Voigt retardation time, s.
    external_damping : Interval
        Viscous damping of the flow, N s/m^2.
    chi_square : float
        Sum of squared normalised residuals at the fit.
    observations : int
        Damping ratios fitted.
    correlation : float
        Correlation of the two damping estimates (-1 to 1; NaN when one is not resolved).
    foundation_stiffness : Interval or None
        Winkler stiffness of the flow, N/m^2, when it was fitted too (to the natural
        frequencies); None when it was held at the vehicle's.
    """

    internal_damping_time: Interval
    external_damping: Interval
    chi_square: float
    observations: int
    correlation: float
    foundation_stiffness: Interval | None = None


def damping_deviation(damping_ratio: float, std: float) -> float:
    """The standard deviation a damping ratio is given: its jackknife's ``std`` with the
    floors (``RELATIVE_FLOOR`` of the ratio, ``ABSOLUTE_FLOOR``); inf for an unknown one."""
    if not math.isfinite(std):
        return math.inf
    return max(std, RELATIVE_FLOOR * abs(damping_ratio), ABSOLUTE_FLOOR)


def _ratios(
    hull: ReducedHull,
    observations: Sequence[Observation],
    tau: float,
    c: float,
    foundation: float | None = None,
    natural: bool = False,
):
    """The model's damping ratios (or natural frequencies, Hz) of the observed modes."""
    out = np.empty(len(observations))
    cache: dict[float, np.ndarray] = {}
    for k, obs in enumerate(observations):
        if obs.thrust_n not in cache:
            modes = hull.modes(obs.thrust_n, tau, c, foundation)
            cache[obs.thrust_n] = modes.natural_hz if natural else modes.damping_ratio
        values = cache[obs.thrust_n]
        out[k] = values[obs.index] if obs.index < len(values) else math.nan
    return out


def frequency_deviation(frequency_hz: float, std: float) -> float:
    """The standard deviation a natural frequency is given: its jackknife's ``std`` with a
    floor of ``FREQUENCY_FLOOR`` of it; inf for an unknown one."""
    if not math.isfinite(std):
        return math.inf
    return max(std, FREQUENCY_FLOOR * abs(frequency_hz))


def fit_damping(
    hull: ReducedHull, observations: Sequence[Observation], *, fit_foundation: bool = False
) -> DampingFit:
    """Fit the retardation time and the flow damping to ``observations``.

    With ``fit_foundation`` the foundation stiffness is fitted too, to the identified
    natural frequencies (the foundation moves the frequencies, the dampings hardly do).
    Raises ValueError when there are fewer than two observations (two unknowns).
    """
    observations = list(observations)
    if len(observations) < 2:
        raise ValueError(
            f'{len(observations)} identified damping ratio(s): at least two are needed to '
            'separate internal from external damping'
        )
    zeta = np.array([o.damping_ratio for o in observations])
    sigma = np.array([damping_deviation(o.damping_ratio, o.damping_std) for o in observations])
    weight = np.where(np.isfinite(sigma), 1.0 / sigma, 0.0)
    # Small-damping expansion: zeta ~ tau a + c b.
    base = _ratios(hull, observations, 0.0, 0.0)
    a = (_ratios(hull, observations, _PROBE[0], 0.0) - base) / _PROBE[0]
    b = (_ratios(hull, observations, 0.0, _PROBE[1]) - base) / _PROBE[1]
    design = np.column_stack([a, b]) * weight[:, None]
    start, _ = nnls(design, (zeta - base) * weight)
    # Unknowns in units where each moves the damping ratios alike.
    unit = np.array(
        [1.0 / max(np.max(np.abs(a)), 1e-30), 1.0 / max(np.max(np.abs(b)), 1e-30)]
    ) * max(float(np.median(np.abs(zeta))), 1e-6)
    frequency = np.array([o.frequency_hz for o in observations])
    f_sigma = np.array(
        [frequency_deviation(o.frequency_hz, o.frequency_std) for o in observations]
    )
    f_weight = np.where(np.isfinite(f_sigma), 1.0 / f_sigma, 0.0)
    prior_k = hull.vehicle.foundation_stiffness
    if fit_foundation:
        start = np.append(start, prior_k)
        unit = np.append(unit, max(prior_k, FOUNDATION_UNIT))

    def residuals(x: np.ndarray) -> np.ndarray:
        values = x * unit
        ratios = (_ratios(hull, observations, values[0], values[1]) - zeta) * weight
        if not fit_foundation:
            return ratios
        ratios = (_ratios(hull, observations, values[0], values[1], values[2]) - zeta) * weight
        natural = _ratios(hull, observations, values[0], values[1], values[2], natural=True)
        return np.concatenate([ratios, (natural - frequency) * f_weight])

    unknowns = len(unit)
    x0 = start / unit
    solution = least_squares(
        residuals, x0, bounds=(np.zeros(unknowns), np.full(unknowns, np.inf)), x_scale=1.0
    )
    x = solution.x
    r = residuals(x)
    chi = float(np.sum(r**2))
    jac = solution.jac
    dof = max(len(r) - unknowns, 1)
    inflation = max(1.0, chi / dof)
    try:
        cov = np.linalg.inv(jac.T @ jac) * inflation
        std = np.sqrt(np.maximum(np.diag(cov), 0.0)) * unit
        corr = float(cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]))
    except np.linalg.LinAlgError:
        std, corr = np.full(unknowns, math.inf), math.nan
    values = x * unit
    intervals = [
        Interval(
            float(v), max(0.0, float(v - INTERVAL_SIGMAS * s)), float(v + INTERVAL_SIGMAS * s)
        )
        for v, s in zip(values, std)
    ]
    names = ('internal damping time', 'external damping', 'foundation stiffness')
    for name, fitted, deviation in zip(names, intervals, std):
        if not (math.isfinite(fitted.value) and math.isfinite(fitted.high)):
            # Observations that leave a damping unbounded identify nothing: an interval to
            # infinity cannot replace the prior's (doc/identification.md).
            raise ValueError(
                f'the {len(observations)} identified damping ratios do not bound the {name} '
                f'(fitted {fitted.value:.4g}, standard deviation {deviation:.4g})'
            )
    return DampingFit(
        intervals[0],
        intervals[1],
        chi,
        len(observations),
        corr,
        intervals[2] if fit_foundation else None,
    )
