"""A vehicle's stability in physical units: the engine's result converted back to SI."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
import math
import time
from typing import Any

from beck_monitor.engine.column import Column, DAMPING_FLOOR
from beck_monitor.engine.model import (
    build_model,
    checked_modes,
    DAMPED_AGREEMENT,
    DAMPED_CHECK_MODES,
    full_model,
    reduced_model,
    StructuralModel,
    trusted_model,
)
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import (
    critical_load,
    DEFAULT_TOLERANCE,
    refine_windows,
    refine_windows_from,
    sampled_near_misses,
    spectrum,
    stability_windows,
    StabilityResult,
    State,
)
from beck_monitor.engine.vehicle import Vehicle


def known_bound(critical_thrust: float, searched_thrust: float) -> float:
    """The critical thrust (N), or with no instability up to the searched thrust
    (``critical_thrust`` infinite) the searched thrust, a lower bound of it."""
    return critical_thrust if math.isfinite(critical_thrust) else searched_thrust


def stability_margin(thrust: float, critical_thrust: float, searched_thrust: float) -> float:
    """The margin 1 - thrust / critical thrust (N), the one rule of every margin.

    With no instability up to the searched thrust (``critical_thrust`` infinite) the searched
    thrust stands in for the critical thrust (``known_bound``): a conservative margin, since
    the critical thrust is at least that. NaN for a NaN thrust.
    """
    return 1.0 - thrust / known_bound(critical_thrust, searched_thrust)


@dataclass(frozen=True)
class ThrustWindow:
    """Thrusts start <= P <= end (N) share ``state``."""

    start: float
    end: float
    state: State


@dataclass(frozen=True)
class Assessment:
    """Stability of one vehicle configuration.

    Attributes
    ----------
    vehicle : Vehicle
        The configuration assessed.
    result : StabilityResult
        The dimensionless window search (its boundaries located on the full model, see
        ``all_windows``), or only up to the first instability when ``complete`` is false.
    build_seconds : float
        Wall time of the model rebuild and search, s.
    model : StructuralModel
        The model the result was computed on.
    complete : bool
        Whether ``result`` holds every window up to p_max (see ``with_windows``).
    cpu_seconds : float
        Processor time of the thread that ran the rebuild and search (and of the one that
        completed the windows, ``with_windows``), s: their cost, which a busy machine does
        not stretch as it does the wall time (NaN: not measured).
    """

    vehicle: Vehicle
    result: StabilityResult
    build_seconds: float
    model: StructuralModel
    complete: bool = True
    cpu_seconds: float = math.nan

    def with_windows(self) -> Assessment:
        """This assessment with every window up to p_max: the search on the same model, the
        boundaries after the first located again on the full model (``all_windows``)."""
        if self.complete:
            return self
        start, cpu = time.perf_counter(), time.thread_time()
        result = all_windows(self.model, self.result.p_max)
        return replace(
            self,
            result=result,
            complete=True,
            build_seconds=self.build_seconds + time.perf_counter() - start,
            cpu_seconds=self.cpu_seconds + time.thread_time() - cpu,
        )

    @property
    def critical_load(self) -> float | None:
        """Dimensionless first critical load, None when stable up to p_max."""
        return self.result.critical_load

    @property
    def critical_thrust(self) -> float:
        """First critical thrust, N; ``math.inf`` when stable up to p_max."""
        if self.result.critical_load is None:
            return math.inf
        return self.vehicle.load_to_thrust(self.result.critical_load)

    @property
    def mode(self) -> State | None:
        return self.result.mode

    @property
    def flutter_frequency_hz(self) -> float | None:
        """Frequency at the flutter onset, Hz; None unless the first instability is flutter."""
        if self.result.mode is not State.FLUTTER or self.result.frequency is None:
            return None
        return self.vehicle.frequency_to_hz(self.result.frequency)

    @property
    def windows(self) -> tuple[ThrustWindow, ...]:
        """Windows in newtons; up to the first instability only unless ``complete``."""
        to_n = self.vehicle.load_to_thrust
        return tuple(
            ThrustWindow(to_n(w.start), to_n(w.end), w.state) for w in self.result.windows
        )

    def state_at(self, thrust: float) -> State:
        """State at ``thrust`` (N); tension is stable.

        Below the first critical load the column is stable by definition; beyond it the
        windows answer, or, while they are not computed, the spectrum at that load.
        """
        load = self.vehicle.thrust_to_load(thrust)
        critical = self.result.critical_load
        if self.complete or critical is None or load < critical:
            return self.result.state_at(load)
        return spectrum(self.model, load).state

    @property
    def searched_thrust(self) -> float:
        """Thrust of p_max, N: the end of the searched range."""
        return self.vehicle.load_to_thrust(self.result.p_max)

    @property
    def bound_thrust(self) -> float:
        """``known_bound`` of this assessment (N): the scale of the thrust's changes that
        keep a level of constant thrust (``identification.thrust_band``)."""
        return known_bound(self.critical_thrust, self.searched_thrust)

    def covers(self, thrust: float) -> bool:
        """Whether ``thrust`` (N) lies in the searched range, where the state is known."""
        return thrust <= self.searched_thrust

    def margin(self, thrust: float) -> float:
        """``stability_margin`` of ``thrust`` (N) against this critical thrust."""
        return stability_margin(thrust, self.critical_thrust, self.searched_thrust)

    def summary(self) -> dict[str, Any]:
        """The JSON-ready fields that do not depend on the thrust, as far as they are known
        (windows up to the first instability unless ``complete``), with the reason beside
        each null (``<key>_reason``)."""
        v = self.vehicle
        critical = self.critical_thrust
        answer = {
            'critical_thrust_n': None if math.isinf(critical) else critical,
            'critical_load': self.result.critical_load,
            'mode': None if self.mode is None else self.mode.value,
            'flutter_frequency_hz': self.flutter_frequency_hz,
            'payload': {
                'mass_kg': v.payload_mass,
                'position_m': v.payload_position,
                'rotary_inertia_kg_m2': v.payload_rotary_inertia,
            },
            'searched_thrust_n': self.searched_thrust,
            'windows_complete': self.complete,
            'windows': [
                {'from_n': w.start, 'to_n': w.end, 'state': w.state.value} for w in self.windows
            ],
            'model': model_description(self.model),
        }
        if self.mode is None:
            stable = f'stable up to p_max = {self.result.p_max:g}'
            for key in ('critical_thrust_n', 'critical_load', 'mode', 'flutter_frequency_hz'):
                answer[f'{key}_reason'] = stable
        elif answer['flutter_frequency_hz'] is None:
            answer['flutter_frequency_hz_reason'] = f'the first instability is {self.mode.value}'
        return answer

    def to_dict(self, thrust: float) -> dict[str, Any]:
        """JSON-ready summary at ``thrust`` (N), with every window up to p_max."""
        if not self.complete:
            return self.with_windows().to_dict(thrust)
        answer = {
            **self.summary(),
            'margin': self.margin(thrust),
            'state': self.state_at(thrust).value if self.covers(thrust) else 'unknown',
            'thrust_n': thrust,
        }
        if answer['state'] == 'unknown':
            answer['state_reason'] = 'the thrust is beyond the searched range (p_max)'
        return answer


def model_description(model: StructuralModel) -> dict[str, Any]:
    """Which model answered: ``kind`` (reduced or full), modes, elements and a ``note`` saying
    why it is not the one asked for (empty when it is); ``modes_reason`` beside the null
    modes of the full model."""
    answer: dict[str, Any] = {
        'kind': model.kind,
        'modes': model.modes,
        'elements': model.elements,
        'note': model.note,
    }
    if model.modes is None:
        answer['modes_reason'] = 'the full model is not reduced to modes'
    return answer


def all_windows(model: StructuralModel, p_max: float) -> StabilityResult:
    """Every window up to ``p_max``, each boundary as accurate as the first critical load.

    The search runs on ``model``. For a reduced model, whose first critical load is within
    its truncation error of the full model's while a later boundary (at a higher load, or
    where the damping of the truncated modes matters) can be several times further off,
    every boundary after the first is then located again on the full model of the same
    column and element count (``refine_windows_from``: Newton's method on the eigenvalues
    that cross at each boundary, a few full-model factorisations per boundary), off the
    payload path. The first boundary stays, so the critical load ``critical_load`` gives on
    the payload path and the one of the completed windows agree.
    """
    return _completed(model, stability_windows(model, p_max))


def _completed(model: StructuralModel, result: StabilityResult) -> StabilityResult:
    """``all_windows`` from the search ``result`` on ``model``."""
    if model.modes is None or len(result.windows) < 3:
        return result
    full = build_model(model.column, model.elements, None)
    return refine_windows_from(result, model, full, keep=1)


def answered_windows(
    column: Column,
    settings: ModelSettings = ModelSettings(),
    *,
    full: bool = True,
    escalate: FullModelMaker | None = None,
) -> tuple[StructuralModel, StabilityResult]:
    """The answering model of ``column`` (``answering_model``) and every window up to p_max
    on it (``all_windows``), or the full model's where the reduced one comes close to an
    instability below its first critical load without reaching it (``_missed_instability``;
    ``full`` and ``escalate`` as ``first_instability``'s)."""
    model = answering_model(column, settings, full=full, escalate=escalate)
    result = stability_windows(model, settings.p_max)
    why = _missed_instability(model, result)
    if not why:
        return model, _completed(model, result)
    model = _instead(model, why, full, escalate)
    return model, stability_windows(model, settings.p_max)


def _instead(
    model: StructuralModel, why: str, full: bool, escalate: FullModelMaker | None
) -> StructuralModel:
    """The full model answering in ``model``'s place because of ``why``; with ``full=False``
    ``UntrustedReduction`` instead, for the caller to build it elsewhere."""
    if not full:
        raise UntrustedReduction(why)
    return (escalate or escalated_model)(model.column, model.elements, why)


def _missed_instability(model: StructuralModel, result: StabilityResult) -> str:
    """Why the reduced ``model``'s search ``result`` is not trusted below its first critical
    load (p_max if none), or ''.

    Where a configuration is close to one whose windows differ (a flutter window opening
    as a support stiffens beside its node), the reduced model's error decides whether two
    eigenvalues that come close there meet: its pair may turn back where the full model's
    meet, and a window below the first critical load is missed. Those loads are the near
    misses, on the search's own samples (``stability.sampled_near_misses``). The full
    model's state at the reduced model's closest approach does not settle it (its window
    can lie beside that load, narrower than the reduced model's samples are apart), and a
    search of the full model across the dip costs what answering with it does: so a near
    miss hands the answer to the full model. An ordinary configuration has none, and only
    their parabolas are computed.
    """
    if model.modes is None or result.samples is None:
        return ''
    near = sampled_near_misses(result.samples)
    if not near:
        return ''
    return (
        f'the reduced model comes close to an instability at p = {min(near):.6g} without '
        'reaching it, where its truncation may decide whether it does'
    )


class UntrustedReduction(Exception):
    """A reduced answer the full model must replace: a damped one that moved beyond
    ``DAMPED_AGREEMENT`` with more modes, or one that comes close to an instability below
    its first critical load without reaching it (the message says which, and where)."""


# How the full model is made where the reduced one is not trusted: (column, elements, why)
# -> the model (``escalated_model``); a caller that must refuse the full model's cost raises.
FullModelMaker = Callable[[Column, int, str], StructuralModel]


def first_instability(
    column: Column,
    settings: ModelSettings = ModelSettings(),
    *,
    full: bool = True,
    tolerance: float = DEFAULT_TOLERANCE,
    escalate: FullModelMaker | None = None,
) -> tuple[StructuralModel, StabilityResult]:
    """The model the engine answers with for ``column`` and its first critical load.

    The trusted model (``model.trusted_model``). A reduced answer that comes close to an
    instability below its first critical load without reaching it gives way to the full
    model (``_missed_instability``); for a damped column the reduced answer is then
    located again on ``DAMPED_CHECK_MODES`` more modes (an answer stable up to p_max must be
    stable there with them too), and that richer model answers if the two agree, the full
    model (its ``note`` says why) if they do not. With ``full=False`` a
    disagreement raises ``UntrustedReduction`` instead of building the full model (whose
    search takes far longer: a monitor runs it elsewhere), and ``escalate`` (by default
    ``escalated_model``) builds it otherwise. ``tolerance`` is the relative accuracy of the
    located load (``critical_load``'s).

    This is the one answering path: every answer of a first critical load (the node, the
    tools, the worst case, the sensitivities) comes from it.
    """
    return _checked(trusted_model(column, settings), settings, full, tolerance, escalate)


def _checked(
    model: StructuralModel,
    settings: ModelSettings,
    full: bool,
    tolerance: float = DEFAULT_TOLERANCE,
    escalate: FullModelMaker | None = None,
) -> tuple[StructuralModel, StabilityResult]:
    """``first_instability`` from the trusted model, built already."""
    result = critical_load(model, settings.p_max, tolerance=tolerance)
    why = _missed_instability(model, result)
    if not why:
        checked = _damped_check(model, result, settings)
        if not isinstance(checked, str):
            return checked
        why = checked
    exact = _instead(model, why, full, escalate)
    return exact, critical_load(exact, settings.p_max, tolerance=tolerance)


def _damped_check(
    model: StructuralModel, result: StabilityResult, settings: ModelSettings
) -> tuple[StructuralModel, StabilityResult] | str:
    """``model``'s answer ``result``, or the richer model's where a damped one is checked
    and agrees (``DAMPED_CHECK_MODES``); why it is not trusted where it does not."""
    column = model.column
    modes = _richer_modes(model)
    if modes is None:
        return model, result
    richer = reduced_model(column, model.elements, modes)
    if modes != settings.modes:
        richer = replace(
            richer,
            note=f'{modes} modes instead of {settings.modes}: a damped '
            f'answer is checked against {DAMPED_CHECK_MODES} more '
            f'modes and the richer one answers',
        )
    if result.critical_load is None:
        # Stable up to p_max: the richer model must be stable at p_max too.
        if spectrum(richer, settings.p_max).state is State.STABLE:
            return model, result
        checked = None
        why = f'stable up to p_max with {model.modes} modes, unstable at p_max with {modes}'
    else:
        checked = refine_windows(result, richer, search=False)
        why = f'the damped first instability is not found near the same load with {modes} modes'
    if (
        checked is not None
        and checked.mode is result.mode
        and checked.critical_load is not None
        and result.critical_load is not None
    ):
        moved = abs(checked.critical_load - result.critical_load) / max(1.0, result.critical_load)
        if moved <= DAMPED_AGREEMENT:
            return richer, checked
        # Two digits: the loads are located to the search's tolerance, and the third digit
        # of their difference moves with the BLAS kernel.
        why = (
            f'the damped first critical load moved {100.0 * moved:.2g} % from '
            f'{model.modes} to {modes} modes (more than {100.0 * DAMPED_AGREEMENT:g} %)'
        )
    return why


def _richer_modes(model: StructuralModel) -> int | None:
    """The modes a damped answer of ``model`` is checked on; None where nothing is checked:
    an undamped column, the full model, a reduced model holding every mode of its basis
    already, or a damping below the one the search resolves (neither model's answer moves
    with it)."""
    column = model.column
    if (
        model.modes is None
        or max(column.internal_damping, column.external_damping) < DAMPING_FLOOR
    ):
        return None
    modes = checked_modes(model.modes, model.elements)
    return None if modes == model.modes else modes


def answering_model(
    column: Column,
    settings: ModelSettings = ModelSettings(),
    *,
    full: bool = True,
    escalate: FullModelMaker | None = None,
) -> StructuralModel:
    """The model ``first_instability`` answers with (``full`` and ``escalate`` as there),
    searched only where its damped check needs the first critical load (a caller that
    searches every window then does not search twice). An undamped reduced model comes
    unsearched, so without the check of its near misses: ``first_instability`` and
    ``answered_windows`` make it."""
    model = trusted_model(column, settings)
    if _richer_modes(model) is None:
        return model
    return _checked(model, settings, full, escalate=escalate)[0]


def escalated_model(column: Column, elements: int, why: str) -> StructuralModel:
    """The full model answering for ``column`` because of ``why`` (an ``UntrustedReduction``),
    its ``note`` saying so."""
    return replace(
        full_model(column, elements), note=f'full model instead of the reduced one: {why}'
    )


def assess(
    vehicle: Vehicle,
    settings: ModelSettings = ModelSettings(),
    *,
    windows: bool = True,
    full: bool = True,
    model: StructuralModel | None = None,
    escalate: FullModelMaker | None = None,
) -> Assessment:
    """Rebuild the model of ``vehicle`` and find its stability windows up to p_max.

    With ``windows=False`` the search stops at the first instability: the critical thrust,
    margin and state are the same, at a fraction of the cost (a monitor's payload update);
    ``Assessment.with_windows`` completes it later on the same model. The model is
    ``first_instability``'s (``full`` and ``escalate`` as there), or ``model`` when the
    caller chose it (the full model after an ``UntrustedReduction``, say).
    """
    start, cpu = time.perf_counter(), time.thread_time()
    if windows:
        if model is None:
            model, result = answered_windows(
                vehicle.column(), settings, full=full, escalate=escalate
            )
        else:
            result = all_windows(model, settings.p_max)
    elif model is None:
        model, result = first_instability(vehicle.column(), settings, full=full, escalate=escalate)
    else:
        result = critical_load(model, settings.p_max)
    return Assessment(
        vehicle,
        result,
        time.perf_counter() - start,
        model,
        windows,
        cpu_seconds=time.thread_time() - cpu,
    )
