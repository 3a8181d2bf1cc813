"""The answer of the ``~/critical_load`` service: what the outputs say, with the windows, the
worst case and the sensitivities, and the reason beside every null.

Built from the engine's result objects (``Assessment.summary``, ``VehicleWorstCase.to_dict``,
``Sensitivity.to_dict``) and the core's ``Outputs``; the node only serialises it.
"""

from __future__ import annotations

import math
from typing import Any

from beck_monitor.core.monitor import Failure, MonitorCore, Outputs
from beck_monitor.engine.robust import VehicleWorstCase
from beck_monitor.engine.sensitivity import Sensitivity

PENDING = {'pending': 'being computed; ask again'}
NO_INSTABILITY = 'no instability up to searched_thrust_n'


def _deferred(result: Any, kind: type, known: Any) -> dict[str, Any]:
    """A deferred job's section: its answer, its failure, or that it is pending."""
    if isinstance(result, kind):
        return known(result)
    if isinstance(result, Failure):
        return {'error': result.reason}
    return dict(PENDING)


def service_report(
    core: MonitorCore, out: Outputs, now: float, node: str
) -> dict[str, Any] | None:
    """The service's answer for the monitor ``node`` at steady time ``now``; None without a
    configuration shown (the outputs' message says why)."""
    a = core.shown
    if a is None:
        return None
    thrust_known = not math.isnan(out.margin)
    robust = _deferred(
        core.results.get('worst_case'),
        VehicleWorstCase,
        lambda worst: worst.to_dict(core.thrust if thrust_known else None),
    )
    summary = a.summary()
    del summary['model']
    report = {
        'node': node,
        **summary,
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
        'robust': robust,
        'sensitivity': _deferred(
            core.results.get('sensitivity'), Sensitivity, lambda s: s.to_dict()
        ),
    }
    if math.isinf(out.critical_thrust):
        report['critical_thrust_n_reason'] = NO_INSTABILITY
    if a.mode is None:
        for key in ('critical_load', 'mode', 'flutter_frequency_hz'):
            report[f'{key}_reason'] = NO_INSTABILITY
    elif a.flutter_frequency_hz is None:
        report['flutter_frequency_hz_reason'] = f'the first instability is {a.mode.value}'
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
