"""From a vibration record to the hull's damping, its critical thrust and a model-free check.

1. The record is checked (``records.check_record``) and cut into segments of constant thrust.
2. In each segment the lowest modes are identified by SSI-cov (``ssi``), where the model of
   the vehicle (with its starting damping) puts them: a frequency window around each model
   frequency and the MAC with its shape at the sensors.
3. The two dampings are fitted to every identified damping ratio (``updating``).
4. The updated vehicle's critical thrust (``engine.assessment``) and the worst case over the
   fitted intervals (``engine.robust``).
5. The flutter margin of the pair of modes that coalesce in the updated model, against the
   thrust, extrapolated to zero (``margin``); for a divergence, the frequency squared of the
   mode that goes to zero.
6. Agreement: the updated model's frequencies against the identified ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
import math
from typing import Any, TYPE_CHECKING

import numpy as np

from beck_monitor.engine.column import DAMPING_FLOOR
from beck_monitor.engine.ranges import PhysicalRanges
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.vehicle import Vehicle
from beck_monitor.measure import margin as margins
from beck_monitor.measure.hull import hull_matrices, HullModes, reduced_hull, ReducedHull
from beck_monitor.measure.records import (
    check_record,
    Record,
    RecordError,
    Segment,
    segments,
    THRUST_BAND,
)
from beck_monitor.measure.ssi import identify_modes, JACKKNIFE_BLOCKS, SegmentModes, Target
from beck_monitor.measure.updating import (
    damping_deviation,
    DampingFit,
    fit_damping,
    Observation,
)

if TYPE_CHECKING:
    from beck_monitor.engine.assessment import Assessment

# Modes identified per segment: the lowest, below BAND times the sampling rate (short of the
# Nyquist frequency, where the acquisition's anti-alias filter bends the response).
MODES = 3
BAND = 0.45
# A segment shorter than this many periods of its lowest model mode (or MIN_SEGMENT_S) is
# left out: its correlations cannot settle.
MIN_PERIODS = 100
MIN_SEGMENT_S = 10.0
# A target's search window: this fraction of the gap to its neighbouring model modes, and
# at most MAX_WINDOW of its frequency.
WINDOW_OF_GAP = 0.5
MAX_WINDOW = 0.15
# Two model modes closer than this (relative) have coalesced: the model flutters at that
# thrust, and gives the pair no window to look in.
COALESCED = 1e-6
# The updated model agrees with the measurement when no identified frequency differs from
# the model's by more than this relative error and by more than AGREEMENT_SIGMAS of its own
# standard deviation (``FrequencyCheck.beyond``): the node's parameter
# identification.frequency_tolerance has this default, and the identify tool reads it from
# the same file, so both judge a record alike.
AGREEMENT = 0.02
AGREEMENT_SIGMAS = 3.0
# Why no extrapolation was tried (``Extrapolation.code``, beside margin's own codes): no
# damping identified, no instability in the updated model, the coalescing modes unidentified.
NO_UPDATED_MODEL = 'no_updated_model'
NO_INSTABILITY = 'no_instability'
NOT_IDENTIFIED = 'modes_not_identified'


@dataclass(frozen=True)
class SegmentResult:
    """One segment: its thrust, start and duration, the identified modes, or the reason it
    was left out."""

    thrust_n: float
    start_s: float
    duration_s: float
    identified: SegmentModes | None
    model: HullModes
    reason: str = ''


@dataclass(frozen=True)
class FrequencyCheck:
    """One identified mode against the updated model at its segment's thrust."""

    thrust_n: float
    mode: int  # 0 for the lowest
    measured_hz: float
    std_hz: float
    model_hz: float

    @property
    def error(self) -> float:
        """Relative difference of the measured natural frequency from the model's."""
        return abs(self.measured_hz / self.model_hz - 1.0)

    def beyond(self, tolerance: float, sigmas: float = 3.0) -> bool:
        """Whether the two differ by more than ``tolerance`` (relative) and by more than
        ``sigmas`` of the measurement's standard deviation, which a heavily damped mode
        has larger than any fixed tolerance (doc/identification.md)."""
        if not math.isfinite(self.std_hz):
            return False  # a measurement of unknown deviation proves no disagreement
        difference = abs(self.measured_hz - self.model_hz)
        return difference > max(tolerance * self.model_hz, sigmas * self.std_hz)


@dataclass(frozen=True)
class RecordIdentification:
    """Everything ``identify_record`` found; see the module docstring for the steps."""

    vehicle: Vehicle
    updated: Vehicle | None
    segments: tuple[SegmentResult, ...]
    fit: DampingFit | None
    fit_reason: str
    critical_thrust_n: float
    mode: str | None
    critical_reason: str
    worst_thrust_n: float
    worst_reason: str
    extrapolation: margins.Extrapolation
    worst_frequency_error: float
    pair: tuple[int, int] | None
    checks: tuple[FrequencyCheck, ...] = ()
    positions_m: tuple[float, ...] = ()

    def mismatch(
        self, tolerance: float = AGREEMENT, sigmas: float = AGREEMENT_SIGMAS
    ) -> FrequencyCheck | None:
        """The identified mode farthest from the updated model among those beyond
        ``tolerance`` and ``sigmas`` standard deviations (``FrequencyCheck.beyond``), None
        when the model matches every one."""
        beyond = [c for c in self.checks if c.beyond(tolerance, sigmas)]
        return max(beyond, key=lambda c: c.error) if beyond else None

    def agrees(
        self, tolerance: float = AGREEMENT, sigmas: float = AGREEMENT_SIGMAS
    ) -> bool | None:
        """Whether the updated model matches every identified mode (``mismatch``); None
        when there is nothing to judge: no damping identified (no updated model, as the
        node's 'identification failed'), or no mode to compare."""
        if self.updated is None or not self.checks:
            return None
        return self.mismatch(tolerance, sigmas) is None

    def to_dict(self, tolerance: float = AGREEMENT) -> dict[str, Any]:
        """The strict-JSON answer of the ``identify`` tool (nulls with reasons); the model
        agreement judged with ``tolerance`` (the parameter file's
        identification.frequency_tolerance)."""
        segs = []
        for s in self.segments:
            entry: dict[str, Any] = {
                'thrust_n': s.thrust_n,
                'start_s': s.start_s,
                'duration_s': s.duration_s,
                'modes': [],
            }
            if s.identified is None:
                entry['modes_reason'] = s.reason
            else:
                for k, m in enumerate(s.identified.modes):
                    mode: dict[str, Any] = {
                        'frequency_hz': m.frequency_hz if m.found else None,
                        'damping_ratio': m.damping_ratio if m.found else None,
                        'mac': m.mac if m.found else None,
                        'frequency_std_hz': m.frequency_std if m.found else None,
                        'damping_std': m.damping_std if m.found else None,
                        'model_frequency_hz': float(s.model.natural_hz[k]),
                    }
                    if not m.found:
                        for key in ('frequency_hz', 'damping_ratio', 'mac'):
                            mode[f'{key}_reason'] = m.reason
                    entry['modes'].append(mode)
            segs.append(entry)
        out: dict[str, Any] = {'segments': segs}
        if self.fit is None:
            out['identified'] = None
            out['identified_reason'] = self.fit_reason
        else:
            out['identified'] = {
                'internal_damping_time': self.fit.internal_damping_time.to_dict(),
                'external_damping': self.fit.external_damping.to_dict(),
                'chi_square': self.fit.chi_square,
                'observations': self.fit.observations,
                'foundation_stiffness': (
                    None
                    if self.fit.foundation_stiffness is None
                    else self.fit.foundation_stiffness.to_dict()
                ),
            }
        out['critical_thrust_n'] = self.critical_thrust_n
        if not math.isfinite(self.critical_thrust_n):
            out['critical_thrust_n_reason'] = self.critical_reason
        out['mode'] = self.mode
        if self.mode is None:
            out['mode_reason'] = self.critical_reason
        out['critical_thrust_worst_n'] = self.worst_thrust_n
        if not math.isfinite(self.worst_thrust_n):
            out['critical_thrust_worst_n_reason'] = self.worst_reason
        out['extrapolated_critical_thrust_n'] = self.extrapolation.to_dict()
        out['extrapolated_kind'] = self.extrapolation.kind
        if self.extrapolation.value is None:
            out['extrapolated_reason'] = self.extrapolation.reason
            out['extrapolated_code'] = self.extrapolation.code
        if self.fit is not None and self.fit.foundation_stiffness is None:
            out['identified']['foundation_stiffness_reason'] = (
                "held at the vehicle's (fitted with --fit-foundation)"
            )
        agrees = self.agrees(tolerance)
        mismatch = self.mismatch(tolerance) if agrees is False else None
        out['model_agreement'] = {
            'agrees': agrees,
            'worst_frequency_error': self.worst_frequency_error,
            'tolerance': tolerance,
            'sigmas': AGREEMENT_SIGMAS,
            'mismatch': None
            if mismatch is None
            else {
                'mode': mismatch.mode + 1,
                'thrust_n': mismatch.thrust_n,
                'measured_hz': mismatch.measured_hz,
                'std_hz': mismatch.std_hz,
                'model_hz': mismatch.model_hz,
            },
        }
        if agrees is None:
            out['model_agreement']['agrees_reason'] = (
                'no damping identified, so no updated model'
                if self.updated is None
                else 'no identified mode to compare'
            )
        return out


def _targets(model: HullModes, rate_hz: float, count: int) -> list[Target]:
    f = model.natural_hz
    usable = [k for k in range(len(f)) if 0.0 < f[k] < BAND * rate_hz][:count]
    targets = []
    for k in usable:
        gaps = [f[k] - f[k - 1] if k else f[k], f[k + 1] - f[k] if k + 1 < len(f) else f[k]]
        window = min(WINDOW_OF_GAP * min(gaps), MAX_WINDOW * f[k])
        targets.append(Target(float(f[k]), float(window), model.shapes[:, k]))
    return targets


def _segment(hull: ReducedHull, piece, prior: Vehicle, count: int) -> SegmentResult:
    model = hull.modes(piece.thrust_n, prior.retardation_time, prior.external_damping)
    duration = piece.duration_s
    if len(model.frequency_hz) == 0:
        return SegmentResult(piece.thrust_n, piece.start_s, duration, None, model, 'no model mode')
    needed = max(MIN_SEGMENT_S, MIN_PERIODS / float(model.frequency_hz[0]))
    if duration < needed:
        return SegmentResult(
            piece.thrust_n,
            piece.start_s,
            duration,
            None,
            model,
            f'{duration:.3g} s at this thrust, at least {needed:.3g} s needed '
            f'({MIN_PERIODS} periods of the lowest mode)',
        )
    targets = _targets(model, piece.rate_hz, count)
    if not targets:
        return SegmentResult(
            piece.thrust_n,
            piece.start_s,
            duration,
            None,
            model,
            'no model mode below 45 % of the sampling rate',
        )
    found = identify_modes(piece.accel, piece.rate_hz, targets)
    return SegmentResult(piece.thrust_n, piece.start_s, duration, found, model)


def _coalesced(model: HullModes, count: int) -> bool:
    """Whether two of the ``count`` lowest modes of ``model`` have coalesced (its flutter)."""
    f = np.asarray(model.natural_hz[:count], dtype=float)
    return len(f) > 1 and bool(np.any(np.diff(f) <= COALESCED * f[1:]))


def _fit(
    hull: ReducedHull, used: Sequence[SegmentResult], fit_foundation: bool
) -> tuple[DampingFit | None, str]:
    """The damping fit to every mode found in ``used``, or None and why not."""
    observations = [
        Observation(r.thrust_n, k, m.damping_ratio, m.damping_std, m.frequency_hz, m.frequency_std)
        for r in used
        for k, m in enumerate(r.identified.modes)
        if m.found
    ]
    try:
        return fit_damping(hull, observations, fit_foundation=fit_foundation), ''
    except ValueError as error:
        return None, str(error)


def _assessed(vehicle: Vehicle, settings: ModelSettings) -> Assessment:
    """The first instability of ``vehicle`` as the node assesses it."""
    from beck_monitor.engine.assessment import assess, escalated_model, UntrustedReduction

    try:
        return assess(vehicle, settings, windows=False, full=False)
    except UntrustedReduction as why:
        # The node's worker then answers on the full model, saying why.
        model = escalated_model(vehicle.column(), settings.elements, str(why))
        return assess(vehicle, settings, windows=False, model=model)


def _critical(
    vehicle: Vehicle, settings: ModelSettings
) -> tuple[float, str | None, float | None, str]:
    a = _assessed(vehicle, settings)
    if a.critical_load is None:
        return math.inf, None, None, f'stable up to p_max = {settings.p_max:g}'
    return a.critical_thrust, a.mode.value, a.flutter_frequency_hz, ''


def _snapped(value_si: float, factor: float) -> float:
    """A damping below the engine's floor (dimensionless) is zero for the engine."""
    return 0.0 if value_si * factor < DAMPING_FLOOR else value_si


def _pair(model: HullModes, flutter_hz: float | None, identified: int) -> tuple[int, int] | None:
    """The adjacent pair of model modes nearest the flutter frequency."""
    f = model.frequency_hz[:identified]
    if flutter_hz is None or len(f) < 2:
        return None
    k = int(np.argmin(np.abs(f[:-1] - flutter_hz) + np.abs(f[1:] - flutter_hz)))
    return k, k + 1


def identify_record(
    vehicle: Vehicle,
    record: Record,
    settings: ModelSettings = ModelSettings(),
    *,
    modes: int = MODES,
    worst_case: bool = True,
    fit_foundation: bool = False,
    thrust_band: float = THRUST_BAND,
) -> RecordIdentification:
    """Identify, update and extrapolate from ``record`` for ``vehicle`` (its damping values
    are the starting point only; with ``fit_foundation`` its foundation stiffness too).
    Segments of constant thrust are cut as the node cuts its window
    (``records.segments``): the thrust's running median within ``thrust_band`` of the
    prior's critical thrust (of its searched thrust where it is stable) around its value at
    each segment's first sample. RecordError for a record that cannot be used."""
    check_record(record)
    band_n = thrust_band * _assessed(vehicle, settings).bound_thrust
    return identify_segments(
        vehicle,
        record.positions_m,
        segments(record, band_n),
        settings,
        modes=modes,
        worst_case=worst_case,
        fit_foundation=fit_foundation,
    )


def identify_segments(
    vehicle: Vehicle,
    positions_m: tuple[float, ...],
    pieces: Sequence[Segment],
    settings: ModelSettings = ModelSettings(),
    *,
    modes: int = MODES,
    worst_case: bool = True,
    fit_foundation: bool = False,
) -> RecordIdentification:
    """``identify_record`` on segments of constant thrust cut already (each gap-free and
    checked, ``records.check_channels``), with accelerometers at ``positions_m``: the
    monitor's sliding window is such a set of pieces."""
    hull = reduced_hull(hull_matrices(vehicle, positions_m))
    results = tuple(_segment(hull, piece, vehicle, modes) for piece in pieces)
    used = [r for r in results if r.identified is not None]
    if not used:
        shown = '; '.join(r.reason for r in results[:3])
        more = f'; and {len(results) - 3} more segments' if len(results) > 3 else ''
        raise RecordError(f'no segment of the record can be identified: {shown}{more}')
    fit, fit_reason = _fit(hull, used, fit_foundation)
    coalesced = [i for i, r in enumerate(results) if _coalesced(r.model, modes)]
    if fit is not None and coalesced:
        # The prior flutters at those levels (the hull, which carried them, has more damping
        # than the prior): its coalesced pair has no window to look in. The model the other
        # levels updated tells where the hull's modes are; those levels are identified again
        # with it, and the fit takes them in.
        guide = replace(
            vehicle,
            retardation_time=fit.internal_damping_time.value,
            external_damping=fit.external_damping.value,
        )
        again = {i: _segment(hull, pieces[i], guide, modes) for i in coalesced}
        results = tuple(again.get(i, r) for i, r in enumerate(results))
        used = [r for r in results if r.identified is not None]
        fit, fit_reason = _fit(hull, used, fit_foundation)
    scales = vehicle.scales
    updated = None
    critical, mode, flutter_hz, critical_reason = math.inf, None, None, 'no damping identified'
    worst, worst_reason = math.inf, 'no damping identified'
    if fit is not None:
        updated = replace(
            vehicle,
            retardation_time=_snapped(fit.internal_damping_time.value, scales.retardation_time),
            external_damping=_snapped(fit.external_damping.value, scales.external_damping),
            foundation_stiffness=(
                vehicle.foundation_stiffness
                if fit.foundation_stiffness is None
                else fit.foundation_stiffness.value
            ),
        )
        critical, mode, flutter_hz, critical_reason = _critical(updated, settings)
        if worst_case:
            worst, worst_reason = _worst(updated, fit, settings)
        else:
            worst_reason = 'not asked for'
    # The pair that coalesces, from the updated model near the highest level.
    top = max(used, key=lambda r: r.thrust_n)
    damping = (
        (updated.retardation_time, updated.external_damping, updated.foundation_stiffness)
        if updated is not None
        else (vehicle.retardation_time, vehicle.external_damping, vehicle.foundation_stiffness)
    )
    pair = (
        _pair(hull.modes(top.thrust_n, *damping), flutter_hz, modes) if mode == 'flutter' else None
    )
    extrapolation = (
        _extrapolate(used, mode, pair, lambda thrust: hull.modes(thrust, *damping), critical)
        if updated is not None
        else margins.no_extrapolation(
            'flutter',
            'no damping identified, so no updated model to tell which modes to follow',
            NO_UPDATED_MODEL,
        )
    )
    checks = []
    for r in used:
        model = hull.modes(r.thrust_n, *damping)
        for k, m in enumerate(r.identified.modes):
            if m.found and k < len(model.frequency_hz):
                checks.append(
                    FrequencyCheck(
                        r.thrust_n, k, m.frequency_hz, m.frequency_std, float(model.natural_hz[k])
                    )
                )
    worst_error = max(c.error for c in checks) if checks else math.nan
    return RecordIdentification(
        vehicle,
        updated,
        results,
        fit,
        fit_reason,
        critical,
        mode,
        critical_reason,
        worst,
        worst_reason,
        extrapolation,
        worst_error,
        pair,
        tuple(checks),
        tuple(positions_m),
    )


def identified_ranges(
    updated: Vehicle, fit: DampingFit, base: PhysicalRanges = PhysicalRanges()
) -> PhysicalRanges:
    """``base`` with the fitted intervals in place of its damping ranges (and of its
    foundation range where the foundation was fitted); dampings below the engine's floor
    are zero."""
    s = updated.scales
    tau = fit.internal_damping_time
    c = fit.external_damping
    foundation = fit.foundation_stiffness
    return replace(
        base,
        internal_damping_time=(
            _snapped(tau.low, s.retardation_time),
            _snapped(tau.high, s.retardation_time),
        ),
        external_damping=(
            _snapped(c.low, s.external_damping),
            _snapped(c.high, s.external_damping),
        ),
        foundation_stiffness=(
            base.foundation_stiffness if foundation is None else (foundation.low, foundation.high)
        ),
    )


def _worst(updated: Vehicle, fit: DampingFit, settings: ModelSettings) -> tuple[float, str]:
    from beck_monitor.engine.robust import vehicle_worst_case

    ranges = identified_ranges(updated, fit)
    try:
        result = vehicle_worst_case(updated, ranges, settings)
    except ValueError as error:
        return math.inf, f'the worst case is refused: {error}'
    thrust = result.critical_thrust_n
    return thrust, '' if math.isfinite(thrust) else f'stable up to p_max = {settings.p_max:g}'


def _extrapolate(
    used: list[SegmentResult],
    mode: str | None,
    pair: tuple[int, int] | None,
    model: Callable[[float], HullModes],
    critical: float,
) -> margins.Extrapolation:
    """The model-free extrapolation of the identified modes; ``model`` (the updated hull's
    modes at a thrust) and its ``critical`` thrust (N) size only the quadratic's own error."""
    thrusts, values, stds, exact = [], [], [], []
    if mode == 'flutter' and pair is not None:
        kind = 'flutter'
        for r in used:
            if max(pair) >= len(r.identified.modes):
                continue  # a segment sampled too slowly to hold the pair's upper mode
            m1, m2 = (r.identified.modes[k] for k in pair)
            if not (m1.found and m2.found):
                continue
            value = margins.flutter_margin(
                *margins.roots_of(m1.damping_ratio, m1.frequency_hz),
                *margins.roots_of(m2.damping_ratio, m2.frequency_hz),
            )
            # The jackknife replicates hold both modes of one sub-record set together.
            reps = [
                margins.flutter_margin(*margins.roots_of(z1, f1), *margins.roots_of(z2, f2))
                for (f1, z1), (f2, z2) in zip(m1.replicates, m2.replicates)
            ]
            reps = np.array([x for x in reps if np.isfinite(x)])
            jackknife = (
                math.sqrt((len(reps) - 1) / len(reps) * np.sum((reps - reps.mean()) ** 2))
                if len(reps) > 2
                else math.nan
            )
            # The margin's deviation is at least what the modes' deviations give it, with
            # the damping ratios' floors of the damping fit (the bias SSI's damping has).
            propagated = margins.propagated_std(
                (m1.frequency_hz, m2.frequency_hz),
                (m1.damping_ratio, m2.damping_ratio),
                (m1.frequency_std, m2.frequency_std),
                tuple(damping_deviation(m.damping_ratio, m.damping_std) for m in (m1, m2)),
            )
            std = max(jackknife, propagated) if math.isfinite(propagated) else jackknife
            thrusts.append(r.thrust_n)
            values.append(float(value))
            stds.append(std)
            roots = model(r.thrust_n).roots
            if max(pair) < len(roots):
                r1, r2 = roots[pair[0]], roots[pair[1]]
                exact.append(float(margins.flutter_margin(r1.real, r1.imag, r2.real, r2.imag)))
            else:
                exact.append(math.nan)
        if not thrusts:
            return margins.no_extrapolation(
                'flutter', 'the modes that coalesce are identified at no level', NOT_IDENTIFIED
            )
    elif mode == 'divergence':
        kind = 'divergence'
        for r in used:
            m = r.identified.modes[0]
            if m.found:
                thrusts.append(r.thrust_n)
                values.append(m.frequency_hz**2)
                stds.append(2.0 * m.frequency_hz * m.frequency_std)
                natural = model(r.thrust_n).natural_hz
                exact.append(float(natural[0]) ** 2 if len(natural) else math.nan)
    else:
        if mode is None:
            return margins.no_extrapolation(
                'flutter',
                'no instability in the updated model to tell which modes to follow',
                NO_INSTABILITY,
            )
        return margins.no_extrapolation(
            'flutter', 'the modes that coalesce are not among those identified', NOT_IDENTIFIED
        )
    ok = np.isfinite(values) & np.isfinite(stds) & np.isfinite(exact)
    form = (
        margins.model_form_error(
            np.array(thrusts)[ok], np.array(exact)[ok], np.array(stds)[ok], critical
        )
        if ok.sum() >= 3
        else math.nan
    )
    # Each level's deviation comes from a delete-one jackknife over the sub-records.
    return margins.extrapolate(
        kind,
        thrusts,
        values,
        stds,
        dof=JACKKNIFE_BLOCKS - 1,
        form_error=form if math.isfinite(form) else 0.0,
    )
