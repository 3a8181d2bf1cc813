"""The monitor's /diagnostics status, composed from pure task functions (no ROS).

In diagnostic_updater's spirit: each task reads one snapshot (the core and its ``Outputs`` at
one moment) and contributes string key-values; ``compose`` runs them in order and adds the
summary (level and message) the output contract gives. The node converts the ``Report`` into
a diagnostic_msgs/DiagnosticStatus. A deferred computation added to ``monitor.DEFERRED`` adds
its values here with one more task.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math
from typing import Any

from beck_monitor.core import params
from beck_monitor.core.monitor import (
    Deferred,
    Failure,
    Level,
    MonitorCore,
    Outputs,
    SENSITIVITY,
    WORST_CASE,
)
from beck_monitor.engine.quantities import significant
from beck_monitor.engine.sensitivity import Derivative, Sensitivity

SENSITIVITY_KEYS = (
    'd_critical_thrust_d_payload_mass',
    'd_critical_thrust_d_payload_position',
    'd_critical_thrust_d_support_stiffness',
)


@dataclass(frozen=True)
class Report:
    """One diagnostics status: diagnostic_msgs/DiagnosticStatus without ROS."""

    level: Level
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


def _derivative(derivative: Derivative) -> str:
    if derivative.value is None:
        return f'none ({derivative.reason})'
    return significant(derivative.value)


Task = Callable[[MonitorCore, Outputs, float], dict[str, str]]


def stability_values(core: MonitorCore, out: Outputs, now: float) -> dict[str, str]:
    """The published outputs and what the model says about the first instability."""
    a = core.shown
    return {
        'state': out.state,
        'situation': out.situation,
        'thrust_n': significant(core.thrust),
        'thrust_age_s': significant(core.thrust_age(now), 3),
        'critical_thrust_n': significant(out.critical_thrust),
        'margin': significant(out.margin),
        'first_instability': 'none' if a is None or a.mode is None else a.mode.value,
        'flutter_frequency_hz': significant(None if a is None else a.flutter_frequency_hz),
        'searched_thrust_n': significant(None if a is None else a.searched_thrust),
        'windows_complete': 'none' if a is None else str(a.complete).lower(),
    }


def payload_values(core: MonitorCore, out: Outputs, now: float) -> dict[str, str]:
    """The effective payload (parameters, with the fields received on topics)."""
    v = core.vehicle
    return {
        'payload_mass_kg': significant(None if v is None else v.payload_mass),
        'payload_position_m': significant(None if v is None else v.payload_position),
        'payload_rotary_inertia_kg_m2': significant(
            None if v is None else v.payload_rotary_inertia
        ),
        'payload_from_topic': ','.join(sorted(core.payload_override)) or 'none',
    }


def model_values(core: MonitorCore, out: Outputs, now: float) -> dict[str, str]:
    """Rebuilds, engine failures and the configuration generation."""
    seconds, cpu = core.last_rebuild_seconds, core.last_rebuild_cpu_seconds
    model = None if core.shown is None else core.shown.model
    return {
        # Which model answers: the reduced one, or the full one where the reduced model is
        # not trusted (model_note says why).
        'model': 'none'
        if model is None
        else (
            f'{model.kind} ({model.modes} modes, {model.elements} elements)'
            if model.modes
            else f'{model.kind} ({model.elements} elements)'
        ),
        'model_note': 'none' if model is None or not model.note else model.note,
        'last_rebuild_ms': significant(None if seconds is None else 1e3 * seconds, 3),
        # Its processor time: far below the wall time, other processes preempted it.
        'last_rebuild_cpu_ms': significant(
            None if cpu is None or not math.isfinite(cpu) else 1e3 * cpu, 3
        ),
        'rebuilds': str(core.rebuilds),
        'generation': str(core.generation),
        'deferred_running': ','.join(sorted(core.running)) or 'none',
        'engine_errors': str(core.engine_errors),
        'last_engine_error': core.last_engine_error or 'none',
    }


def input_values(core: MonitorCore, out: Outputs, now: float) -> dict[str, str]:
    """Messages taken, lost before the node and rejected."""
    rejected = core.rejected
    return {
        'thrust_messages': str(core.thrust_messages),
        'thrust_messages_lost': core.thrust_loss.describe(),
        'rejected_messages': str(rejected['thrust'] + rejected['payload'] + rejected['vibration']),
        **{f'rejected_{kind}': str(count) for kind, count in rejected.items()},
    }


def _pending(core: MonitorCore, task: Deferred, now: float) -> str:
    known = core.results.get(task.kind) if core.model_running else None
    if isinstance(known, Failure):
        return known.reason
    if not core.model_running:
        return 'not computed: no valid model'
    fault = core.faults.get(task.kind)
    if fault is not None:
        return fault.describe(task.kind in core.running, now)
    if task.kind in core.running:
        return 'being computed'
    return (
        'not computed yet: once the configuration has held for one diagnostics '
        'period, or on a ~/critical_load request'
    )


def sensitivity_values(core: MonitorCore, out: Outputs, now: float) -> dict[str, str]:
    """The derivatives of the critical thrust, or why they are not known."""
    known = core.results.get(SENSITIVITY.kind) if core.model_running else None
    if isinstance(known, Sensitivity):
        answer = {key: _derivative(getattr(known, key)) for key in SENSITIVITY_KEYS}
        answer['sensitivity_hint'] = known.hint()
        return answer
    reason = _pending(core, SENSITIVITY, now)
    return {**{key: reason for key in SENSITIVITY_KEYS}, 'sensitivity_hint': reason}


def worst_case_values(core: MonitorCore, out: Outputs, now: float) -> dict[str, str]:
    """The worst case over the uncertain parameters, or why it is not known."""
    answer = {
        'critical_thrust_worst_n': significant(out.critical_thrust_worst),
        'margin_worst': significant(out.margin_worst),
    }
    worst, over = core.worst_case_shown(now)
    if worst is None:
        used = core.identification_status(now).used
        known = core.identified_worst
        if used is not None and core.parameters['identification.use']:
            failed = known[2] if known is not None and known[0] == used.serial else None
            if isinstance(failed, Failure):
                reason = f'over the identified damping intervals: {failed.reason}'
            else:
                reason = 'being computed over the identified damping intervals'
        else:
            reason = _pending(core, WORST_CASE, now)
        return {**answer, 'worst_case_at': reason, 'worst_case_limit': reason}
    answer['worst_case_over'] = over
    if math.isinf(worst.critical_thrust_n) and math.isfinite(out.critical_thrust_worst):
        # Stable up to the worst case's searched thrust, and the configuration itself found
        # unstable beyond it (an extended search): the worst case lies between the two.
        searched = significant(worst.searched_thrust_n)
        return {
            **answer,
            'worst_case_at': (
                f'between {searched} N, up to which the ranges are stable, and the '
                f'configuration as given'
            ),
            'worst_case_limit': f'none (every case stable up to {searched} N)',
        }
    if out.critical_thrust_worst < worst.critical_thrust_n:
        # The ranges leave out the configuration's own values, and it is worse.
        return {
            **answer,
            'worst_case_at': 'the configuration as given, outside the ranges',
            'worst_case_limit': 'none (attained)',
        }
    at = ', '.join(
        f'{name} {value:.6g} {params.SPECS[f"uncertainty.{name}_min"].unit}'
        for name, value in worst.at_si.items()
    )
    return {
        **answer,
        'worst_case_at': at or 'the configuration as given (nothing uncertain)',
        'worst_case_limit': worst.result.limit or 'none (attained)',
    }


def _interval(interval: Any, unit: str) -> str:
    return (
        f'{significant(interval.value, 4)} {unit} ({significant(interval.low, 4)} to '
        f'{significant(interval.high, 4)})'
    )


def identification_values(core: MonitorCore, out: Outputs, now: float) -> dict[str, str]:
    """What the accelerometers told of the hull, or why nothing yet."""
    window = core.window
    status = core.identification_status(now)
    if window is None:
        if core.vibration_problem is not None:
            return {'identification': status.situation, 'identification_message': status.message}
        return {'identification': 'off (no vibration.topics)'}
    counts = window.counts
    values = {
        'identification': out.identification,
        'identification_message': status.message,
        'vibration_window_s': (
            f'{min(window.span(), core.parameters["identification.window"]):.1f} of '
            f'{core.parameters["identification.window"]:g}'
        ),
        **{f'vibration_{name}': str(count) for name, count in counts.items()},
        'identifications': str(core.identifications),
        'critical_thrust_identified_n': significant(out.critical_thrust_identified),
        'margin_identified': significant(out.margin_identified),
    }
    found = core.identified
    result = getattr(getattr(found, 'found', None), 'result', None)
    if found is not None:
        values['identification_age_s'] = f'{now - found.arrived_at:.1f}'
    if result is None or result.fit is None:
        why = f'none ({status.message or "not identified yet"})'
        values['identified_internal_damping_time'] = values['identified_external_damping'] = why
        return values
    # What the newest identification found, marked when it is not in use (stale, mismatch).
    mark = '' if status.used is not None else f' (not in use: {status.situation})'
    fit = result.fit
    values['identified_internal_damping_time'] = _interval(fit.internal_damping_time, 's') + mark
    values['identified_external_damping'] = _interval(fit.external_damping, 'N s/m^2') + mark
    band = result.extrapolation
    values['extrapolated_critical_thrust_n'] = (
        f'none ({band.reason})'
        if band.value is None
        else f'{significant(band.value, 4)} ({significant(band.low, 4)} to '
        f'{"open" if band.high is None else significant(band.high, 4)}, {band.kind})'
    )
    values['model_frequency_error'] = (
        'none (no mode identified)'
        if not math.isfinite(result.worst_frequency_error)
        else f'{100 * result.worst_frequency_error:.2f} %'
    )
    return values


TASKS: tuple[Task, ...] = (
    stability_values,
    payload_values,
    model_values,
    input_values,
    worst_case_values,
    identification_values,
    sensitivity_values,
)


def compose(core: MonitorCore, out: Outputs, now: float, hardware_id: str) -> Report:
    """The status of ``core`` at steady time ``now``, with ``out = core.outputs(now)``."""
    values: dict[str, str] = {}
    for task in TASKS:
        values.update(task(core, out, now))
    return Report(out.level, core.status_name, out.message, hardware_id, tuple(values.items()))
