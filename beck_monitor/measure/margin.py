"""Model-free extrapolation of the critical thrust from modes measured at several thrusts.

Flutter: the Zimmerman-Weissenburger flutter margin of the two modes that will coalesce, with
roots lambda_i = beta_i +/- i omega_i (beta_i = -zeta_i omega_n,i < 0 while stable),

    F = b1 b2 [(b1 + b2)^2 + (w1 - w2)^2] [(b1 + b2)^2 + (w1 + w2)^2] / (b1 + b2)^2

(Zimmerman & Weissenburger, J. Aircraft 1(4), 1964; shared/REFERENCE.md), is the Routh
discriminant of the two-mode characteristic quartic: F > 0 stable, F = 0 at flutter. For
M s^2 + C s + K - P L with C independent of P it is exactly quadratic in the thrust, so a
quadratic fitted over the measured levels, extrapolated to F = 0, gives the flutter thrust
without the model.

Divergence: the frequency squared of the mode that goes to zero, fitted against the thrust
and extrapolated to zero: the vibration correlation technique (Lurie, J. Appl. Mech. 19,
1952), whose straight line is exact only when the vibration mode is the buckling mode. On a
hull whose lowest mode changes shape as the thrust rises (a payload near the tip) the line
through noise-free levels at 0-70 % of critical was 18.6 % unconservative, a quadratic 2.4 %
conservative (doc/identification.md), so a quadratic is fitted here too.

Model-form error: the quadratic is exact only for two modes alone. With more modes, or a
vibration mode unlike the buckling mode, the root of the quadratic through exact values at
the measured levels differs from the critical thrust (by up to 1.4 % for flutter and 2.6 %
for divergence at 0-70 % of critical over the calibration vehicles of doc/identification.md);
``model_form_error`` measures it on the updated model at the measured levels, and the band
takes it in.

Band: each level's value is drawn about the measured one with its standard deviation, the
fit and its root repeated (``BAND_DRAWS`` times), and the 5 % and 95 % quantiles taken. Two
things widen the draws beyond a normal law with the measured deviation:

- the deviation is itself estimated (a jackknife over ten sub-records has nine degrees of
  freedom), so the draws follow Student's t with those degrees of freedom;
- when the fit leaves residuals larger than the deviations explain, every deviation is
  scaled by the Birge ratio sqrt(chi^2 / (levels - parameters)) (Birge, Phys. Rev. 40,
  1932), as the Particle Data Group does for inconsistent measurements.

When the data do not reach far enough the answer is None and the reason says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

BAND_DRAWS = 2000
BAND_QUANTILES = (0.05, 0.95)
# Draws in the band's upper tail, counted (1 - 0.95 in floats is not 0.05).
_TAIL = round((1.0 - BAND_QUANTILES[1]) * BAND_DRAWS)
# The levels must reach this fraction of the extrapolated thrust: below it an extrapolation
# is a guess (the vibration correlation technique is reliable from about 60 %; flutter
# margins from about half the flutter speed: Dimitriadis & Cooper, J. Aircraft 38(2), 2001).
MIN_REACH = 0.5
# A band wider than this fraction of the extrapolated thrust says too little to report.
MAX_BAND = 1.0
# When more than 5 % of the draws never fall to zero the band is open upwards (only its
# lower end is reported); when more than this share, even the value is a guess.
MAX_OPEN = 0.25

# Why an Extrapolation has no value, as a key for scripts (``Extrapolation.code``); the
# sentence (``reason``) says it with the figures.
FEW_LEVELS = 'few_levels'  # fewer levels than the quadratic needs
AT_ZERO = 'at_zero'  # the indicator is at or below zero at a measured level
NOT_FORESEEN = 'not_foreseen'  # the trend does not fall to zero, nor in the draws
UNCERTAIN_TREND = 'uncertain_trend'  # the trend does not fall to zero, some draws do
FAR_FROM_CRITICAL = 'far_from_critical'  # the levels reach too little of the value
OPEN_DRAWS = 'open_draws'  # too many draws never fall to zero
WIDE_BAND = 'wide_band'  # the band is wider than MAX_BAND of the value


def flutter_margin(b1: float, w1: float, b2: float, w2: float) -> float:
    """Zimmerman-Weissenburger flutter margin of two modes, (rad/s)^4 (decay rates
    ``b`` < 0 and damped frequencies ``w`` in rad/s); broadcasts over arrays."""
    b1, w1, b2, w2 = (np.asarray(v, dtype=float) for v in (b1, w1, b2, w2))
    s = b1 + b2
    return b1 * b2 * (s**2 + (w1 - w2) ** 2) * (s**2 + (w1 + w2) ** 2) / s**2


def propagated_std(
    frequencies_hz: Sequence[float],
    damping_ratios: Sequence[float],
    frequency_stds: Sequence[float],
    damping_stds: Sequence[float],
) -> float:
    """Standard deviation of the flutter margin of two modes ((rad/s)^4) from those of their
    natural frequencies (Hz) and damping ratios, to first order, as if independent.

    The margin is far more sensitive to the decay rates than to the frequencies: with
    b1 b2 as a factor, a relative error of a damping ratio passes into it whole.
    """
    theta = np.array(
        [frequencies_hz[0], damping_ratios[0], frequencies_hz[1], damping_ratios[1]], float
    )
    sd = np.array([frequency_stds[0], damping_stds[0], frequency_stds[1], damping_stds[1]], float)

    def margin_of(t: np.ndarray) -> float:
        return float(flutter_margin(*roots_of(t[1], t[0]), *roots_of(t[3], t[2])))

    variance = 0.0
    for j in range(4):
        step = 1e-6 * max(abs(theta[j]), 1e-9)
        up, down = theta.copy(), theta.copy()
        up[j] += step
        down[j] -= step
        variance += ((margin_of(up) - margin_of(down)) / (2.0 * step) * sd[j]) ** 2
    return math.sqrt(variance)


def roots_of(zeta: float, frequency_hz: float) -> tuple[float, float]:
    """(beta, omega) of a mode from its damping ratio and natural frequency |s| / (2 pi),
    in 1/s and rad/s; broadcasts over arrays."""
    zeta = np.asarray(zeta, dtype=float)
    wn = 2.0 * math.pi * np.asarray(frequency_hz, dtype=float)
    return -zeta * wn, wn * np.sqrt(np.maximum(1.0 - zeta * zeta, 0.0))


@dataclass(frozen=True)
class Extrapolation:
    """An extrapolated critical thrust with its band, or None and the reason.

    Attributes
    ----------
    kind : str
        'flutter' (flutter margin) or 'divergence' (frequency squared).
    value, low, high : float or None
        The extrapolated thrust and its 5-95 % band, N.
    reason : str
        Why there is no value ('' when there is one).
    code : str
        The same as a key: one of this module's codes (``FEW_LEVELS`` ...) or the caller's
        (``no_extrapolation``); '' when there is a value.
    thrusts, indicator, indicator_std : ndarray
        The levels (N), the flutter margin ((rad/s)^4) or frequency squared (Hz^2) there and
        its standard deviation.
    coefficients : ndarray
        The fit, highest power first (empty without one).
    birge_ratio : float
        sqrt(chi^2 / degrees of freedom) of the fit (NaN without a degree of freedom); the
        band's deviations are scaled by it when it exceeds 1.
    high_reason : str
        Why ``high`` is None while there is a value: the band is open upwards (within the
        levels' uncertainty the indicator may not fall to zero at all).
    """

    kind: str
    value: float | None
    low: float | None
    high: float | None
    reason: str
    thrusts: np.ndarray
    indicator: np.ndarray
    indicator_std: np.ndarray
    coefficients: np.ndarray
    birge_ratio: float = math.nan
    high_reason: str = ''
    code: str = ''

    def to_dict(self) -> dict[str, float | str | None] | None:
        if self.value is None:
            return None
        out: dict[str, float | str | None] = {
            'value': self.value,
            'low': self.low,
            'high': self.high,
        }
        if self.high is None:
            out['high_reason'] = self.high_reason
        return out


def no_extrapolation(kind: str, reason: str, code: str) -> Extrapolation:
    """An Extrapolation without data: None, ``reason`` and its key ``code``."""
    empty = np.array([])
    return Extrapolation(kind, None, None, None, reason, empty, empty, empty, empty, code=code)


def model_form_error(
    thrusts: Sequence[float],
    exact: Sequence[float],
    stds: Sequence[float],
    critical_thrust: float,
) -> float:
    """Relative error of the quadratic extrapolation itself: the root of the weighted fit
    (weights 1 / ``stds``, those of the measured fit) through a model's ``exact`` indicator
    values at ``thrusts`` (N), against the model's ``critical_thrust`` (N); NaN when the
    fit does not fall to zero."""
    p = np.asarray(thrusts, dtype=float)
    f = np.asarray(exact, dtype=float)
    w = 1.0 / np.maximum(np.asarray(stds, dtype=float), 1e-12 * np.max(np.abs(f)))
    scale = float(np.max(p)) or 1.0
    design = np.vander(p / scale, 3) * w[:, None]
    coefficients = np.linalg.lstsq(design, f * w, rcond=None)[0]
    root = _first_root(coefficients, float(np.max(p)) / scale) * scale
    if not (math.isfinite(root) and math.isfinite(critical_thrust) and critical_thrust > 0.0):
        return math.nan
    return root / critical_thrust - 1.0


def _first_root(coefficients: np.ndarray, above: float) -> float:
    """The smallest real root of the polynomial above ``above`` where it falls to zero."""
    roots = np.roots(coefficients)
    real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(np.abs(roots), 1.0)].real
    real = np.sort(real[real > above])
    return float(real[0]) if real.size else math.inf


def extrapolate(
    kind: str,
    thrusts: Sequence[float],
    values: Sequence[float],
    stds: Sequence[float],
    *,
    dof: float = math.inf,
    seed: int = 0,
    form_error: float = 0.0,
) -> Extrapolation:
    """Fit ``values`` against ``thrusts`` and extrapolate to zero; see the module docstring.

    Parameters
    ----------
    kind : {'flutter', 'divergence'}
        'flutter': ``values`` are flutter margins ((rad/s)^4); 'divergence': frequencies
        squared (Hz^2) of the mode that goes to zero. Both are fitted by a quadratic.
    thrusts, values, stds : sequence of float
        The levels (N), the indicator there and its standard deviation.
    dof : float
        Degrees of freedom of each standard deviation (inf when it is known exactly).
    seed : int
        Seed of the band's draws.
    form_error : float
        Relative error of the quadratic itself at these levels, (its root from exact
        indicator values) / (the true critical thrust) - 1, as a model of the hull gives it
        (``model_form_error``). The band is widened to hold both its draws and the draws
        corrected by it; the value is left as measured.
    """
    if kind not in ('flutter', 'divergence'):
        raise ValueError(f"kind must be 'flutter' or 'divergence', got {kind!r}")
    if not (dof > 0.0):
        raise ValueError(f'dof must be > 0, got {dof!r}')
    if not (math.isfinite(form_error) and form_error > -1.0):
        raise ValueError(f'form_error must be a finite number > -1, got {form_error!r}')
    p = np.asarray(thrusts, dtype=float)
    f = np.asarray(values, dtype=float)
    s = np.asarray(stds, dtype=float)
    degree = 2
    empty = np.array([])

    def none(code: str, reason: str, coefficients: np.ndarray = empty) -> Extrapolation:
        return Extrapolation(kind, None, None, None, reason, p, f, s, coefficients, code=code)

    ok = np.isfinite(f) & np.isfinite(s)
    p, f, s = p[ok], f[ok], s[ok]
    if len(np.unique(p)) < degree + 1:
        return none(
            FEW_LEVELS,
            f'{len(np.unique(p))} thrust level(s) with the modes identified; a '
            f'quadratic needs at least {degree + 1}',
        )
    if np.any(f <= 0.0):
        return none(AT_ZERO, 'the indicator is already at or below zero at a measured level')
    scale = float(np.max(p)) or 1.0
    x = p / scale
    sigma = np.maximum(s, 1e-12 * np.max(np.abs(f)))
    weight = 1.0 / sigma

    def fit(y: np.ndarray) -> np.ndarray:
        design = np.vander(x, degree + 1) * weight[:, None]
        return np.linalg.lstsq(design, y * weight, rcond=None)[0]

    coefficients = fit(f)
    top = float(np.max(x))
    root = _first_root(coefficients, top)
    rescaled = coefficients / scale ** np.arange(degree, -1, -1)
    free = len(f) - (degree + 1)
    residual = (np.polyval(coefficients, x) - f) * weight
    birge = math.sqrt(float(np.sum(residual**2)) / free) if free > 0 else math.nan
    rng = np.random.default_rng(seed)
    shape = (BAND_DRAWS, len(f))
    unit = rng.standard_t(dof, shape) if math.isfinite(dof) else rng.standard_normal(shape)
    spread = sigma * (birge if birge > 1.0 else 1.0)
    draws = f[None, :] + spread[None, :] * unit
    found = np.array([_first_root(fit(y), top) for y in draws])
    if not math.isfinite(root):
        # Whether the measured trend says "no instability ahead" or only "not sure": the
        # share of the levels' uncertainty in which the fit does fall to zero.
        closed = int(np.count_nonzero(np.isfinite(found)))
        ratio = f[np.argmax(p)] / f[np.argmin(p)]
        moved = 'falls' if ratio < 1.0 else 'rises'
        # From a twentieth of the draws on (the band's 5 % quantile, by nearest rank, is
        # finite one draw later): at the edge the cautious verdict.
        uncertain = closed >= _TAIL
        told = (
            'too uncertain to extrapolate'
            if uncertain
            else 'no instability foreseen from the measured trend'
        )
        return none(
            UNCERTAIN_TREND if uncertain else NOT_FORESEEN,
            'the fitted indicator does not fall to zero beyond the highest level (from '
            f'the lowest level to the highest it {moved} to {ratio:.0%}), and within the '
            f"levels' uncertainty it does in {closed} of {BAND_DRAWS} draws: {told}",
            rescaled,
        )
    value = root * scale
    # A draw whose fit never falls to zero has its root at +inf: it counts above the band.
    capped = np.where(np.isfinite(found), found, np.finfo(float).max)
    lo, hi = (float(np.quantile(capped, q, method='nearest')) * scale for q in BAND_QUANTILES)
    # The band holds the measured draws and the same draws corrected for the quadratic's own
    # error: which of the two is nearer the truth, the data cannot tell.
    lo = min(lo, lo / (1.0 + form_error))
    hi = max(hi, hi / (1.0 + form_error))
    unclosed = int(np.count_nonzero(~np.isfinite(found)))
    open_share = unclosed / BAND_DRAWS
    reach = float(np.max(p)) / value
    if reach < MIN_REACH:
        return none(
            FAR_FROM_CRITICAL,
            f'the highest level ({np.max(p):.4g} N) is {reach:.0%} of the extrapolated '
            f'{value:.4g} N: too far from critical to extrapolate (at least '
            f'{MIN_REACH:.0%} needed)',
            rescaled,
        )
    if open_share > MAX_OPEN:
        return none(
            OPEN_DRAWS,
            f'the extrapolation ({value:.4g} N) is too uncertain: within the measured '
            f"levels' uncertainty the fit does not fall to zero at all in {open_share:.0%} "
            f'of the draws',
            rescaled,
        )
    if unclosed > _TAIL:
        # The lower end is known, the upper is not: the conservative half of the answer.
        return Extrapolation(
            kind,
            value,
            lo,
            None,
            '',
            p,
            f,
            s,
            rescaled,
            birge,
            f"the band is open upwards: within the measured levels' uncertainty the fit "
            f'does not fall to zero at all in {open_share:.0%} of the draws',
        )
    if (hi - lo) > MAX_BAND * value:
        return none(
            WIDE_BAND,
            f'the extrapolation ({value:.4g} N) is too uncertain: its band reaches '
            f'{lo:.4g} to {hi:.4g} N',
            rescaled,
        )
    return Extrapolation(kind, value, lo, hi, '', p, f, s, rescaled, birge)
