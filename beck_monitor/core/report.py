"""The answer of the ``~/critical_load`` service: what the outputs say, with the windows, the
worst case and the sensitivities, and the reason beside every null.

Built from the engine's result objects (``Assessment.summary``, and each deferred
computation's own ``to_json``) and the core's ``Outputs``; the node only serialises it.
"""

from __future__ import annotations

import math
from typing import Any

from beck_monitor.core.monitor import DEFERRED, Deferred, Failure, MonitorCore, Outputs

PENDING = {'pending': 'being computed; ask again'}


def _section(
    core: MonitorCore, task: Deferred, thrust: float | None, now: float
) -> dict[str, Any]:
    """A deferred computation's section: its answer, its failure, or that it is pending."""
    result = core.results.get(task.kind)
    if isinstance(result, Failure):
        return {'error': result.reason}
    fault = core.faults.get(task.kind)
    if result is None and fault is not None:
        return {'pending': fault.describe(task.kind in core.running, now)}
    if result is None or task.to_json is None:
        return dict(PENDING)
    return task.to_json(result, thrust)


def _identification(core: MonitorCore, out: Outputs, now: float) -> dict[str, Any]:
    """The identification section: its row, and what the newest identification found."""
    status = core.identification_status(now)
    section: dict[str, Any] = {
        'situation': status.situation,
        'message': status.message,
        'in_use': status.used is not None and bool(core.parameters['identification.use']),
        'critical_thrust_identified_n': out.critical_thrust_identified,
        'margin_identified': out.margin_identified,
    }
    if status.used is None:
        section['critical_thrust_identified_n_reason'] = status.message or 'no vibration.topics'
    if math.isnan(out.margin_identified):
        section['margin_identified_reason'] = status.message or out.message
    found = core.identified
    if found is None:
        section['newest'] = None
        section['newest_reason'] = status.message or 'no vibration.topics'
        return section
    section['age_s'] = now - found.arrived_at
    section['window_end_stamp_s'] = found.end_s
    if isinstance(found.found, Failure):
        section['newest'] = None
        section['newest_reason'] = found.found.reason
        return section
    section['pieces'] = found.found.pieces.note
    section['newest'] = found.found.result.to_dict()
    return section


def service_report(
    core: MonitorCore, out: Outputs, now: float, node: str
) -> dict[str, Any] | None:
    """The service's answer for the monitor ``node`` at steady time ``now``; None without a
    configuration shown (the outputs' message says why)."""
    a = core.shown
    if a is None:
        return None
    thrust_known = not math.isnan(out.margin)
    sections = {
        task.section: _section(core, task, core.thrust if thrust_known else None, now)
        for task in DEFERRED.values()
        if task.section is not None
    }
    report = {
        'node': node,
        # Including which model answers (``model``: kind, modes, elements, note), as query's.
        **a.summary(),
        # The published values, which the contract may hold back (NaN) where the
        # configuration alone would give one.
        'critical_thrust_n': out.critical_thrust,
        'margin': out.margin,
        'state': out.state,
        'situation': out.situation,
        'level': out.level.name,
        'message': out.message,
        'thrust_n': core.thrust,
        'thrust_age_s': core.thrust_age(now),
        'critical_thrust_worst_n': out.critical_thrust_worst,
        'margin_worst': out.margin_worst,
        **sections,
    }
    if core.thrust is None:
        report['thrust_n_reason'] = report['thrust_age_s_reason'] = 'no thrust received yet'
    report['identification'] = _identification(core, out, now)
    robust = sections['robust']
    if math.isnan(out.margin):
        report['margin_reason'] = out.message
    if math.isnan(out.critical_thrust_worst):
        report['critical_thrust_worst_n_reason'] = (
            robust.get('error') or robust.get('pending') or 'no valid model'
        )
    if math.isnan(out.margin_worst):
        report['margin_worst_reason'] = (
            out.message if not thrust_known else report['critical_thrust_worst_n_reason']
        )
    return report
