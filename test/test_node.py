"""The monitor node on real DDS: the wiring of topics, QoS, diagnostics, service, parameters,
worker threads and signals.

What the outputs mean in each situation is tested without ROS (test/test_monitor_core.py); here
each situation appears only as far as it proves the wiring. No launch_testing: each test gets a
fresh rclpy Context with the monitor and a probe node on one SingleThreadedExecutor, spun against
deadlines (the shape of ros2/rclpy's own tests). Expected numbers come from the engine itself
(``assess``) for the same parameters. test/conftest.py keeps DDS on loopback in a domain of its
own; each test also uses a namespace and hardware_id of its own.
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
import ipaddress
import json
import math
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import time
from typing import Any
import uuid

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Inertia
import numpy as np
import processes  # test/processes.py
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from beck_monitor.core import monitor as monitor_module
from beck_monitor.core import params
from beck_monitor.core.params import physical_ranges_from
from beck_monitor.engine.assessment import assess, Assessment
from beck_monitor.engine.robust import vehicle_worst_case
from beck_monitor.engine.sensitivity import sensitivities
from beck_monitor.engine.stability import State
from beck_monitor.ros import dds
from beck_monitor.ros import node as node_module
from beck_monitor.ros.node import SENSITIVITY_KEYS, StabilityMonitor, STATE_QOS

# Close enough for numbers that went through a Float64 or a '%.6g' diagnostics value.
REL = 1e-5

# Unstable below the restabilised window, stable inside it (a stiff support beside a heavy
# payload; found with the engine, and checked against it in the test).
RESTABILISING = {'support.stiffness': 2.0e6, 'payload.mass': 600.0, 'payload.position': 4.5}
# A rigid support near the tip: the first instability is divergence.
DIVERGING = {'support.rigid': True, 'payload.position': 5.5}
# No periodic diagnostics within a test: the deferred work (windows, sensitivities) waits for
# the service or a thrust that needs it, and /diagnostics comes only when the situation
# changes.
NO_TICKS = {'monitor.diagnostics_period': 60.0}


def engine(overrides: dict[str, Any] | None = None) -> Assessment:
    """The engine's own assessment for the monitor's parameters with ``overrides``."""
    values = params.validate(overrides or {})
    return assess(params.vehicle_from(values), params.model_settings_from(values))


def middle(a: Assessment, state: State, after: float = 0.0) -> float:
    """A thrust (N) in the middle of the first window in ``state`` starting above ``after``."""
    for window in a.windows:
        if window.state is state and window.start > after:
            return 0.5 * (window.start + window.end)
    raise AssertionError(f'no {state.value} window above {after} N in {a.windows}')


class Harness:
    """The monitor under test and a probe node talking to it, on one fresh Context."""

    def __init__(self, overrides: dict[str, Any], worker_processes: bool = True) -> None:
        tag = uuid.uuid4().hex[:8]
        self.namespace = f'/test_{tag}'
        self.hardware_id = f'hull-{tag}'
        # Fast diagnostics so tests wait on the periodic message for a fraction of a second.
        overrides = {
            'monitor.hardware_id': self.hardware_id,
            'monitor.diagnostics_period': 0.2,
            **overrides,
        }
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.monitor = StabilityMonitor(
            worker_processes,
            context=self.context,
            namespace=self.namespace,
            parameter_overrides=[
                Parameter(name, value=value) for name, value in overrides.items()
            ],
        )
        self.probe = rclpy.create_node('probe', context=self.context, namespace=self.namespace)
        # Reliable publishers: the monitor's sensor-data subscriptions accept them.
        self.publishers = {
            'thrust': self.probe.create_publisher(Float64, 'thrust', 10),
            'payload': self.probe.create_publisher(Inertia, 'payload', 10),
            'payload_mass': self.probe.create_publisher(Float64, 'payload_mass', 10),
            'payload_position': self.probe.create_publisher(Float64, 'payload_position', 10),
        }
        self.received: dict[str, list[Any]] = {
            'stability_margin': [],
            'stability_state': [],
            'critical_thrust': [],
            'stability_margin_worst': [],
            'critical_thrust_worst': [],
        }
        for topic, kind in (
            ('stability_margin', Float64),
            ('stability_state', String),
            ('critical_thrust', Float64),
            ('stability_margin_worst', Float64),
            ('critical_thrust_worst', Float64),
        ):
            self.probe.create_subscription(
                kind,
                topic,
                lambda msg, topic=topic: self.received[topic].append(msg.data),
                STATE_QOS,
            )
        self.status: DiagnosticStatus | None = None
        self.diagnostics = self.probe.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diagnostics, 10
        )
        self.client = self.probe.create_client(Trigger, 'beck_monitor/critical_load')
        self.executor.add_node(self.monitor)
        self.executor.add_node(self.probe)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == self.hardware_id:
                assert status.name == f'{self.namespace}/beck_monitor: stability'
                self.status = status

    def close(self) -> None:
        self.executor.shutdown()
        self.probe.destroy_node()
        self.monitor.destroy_node()
        self.context.try_shutdown()

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 5.0) -> bool:
        """Spin until ``predicate()`` holds or ``timeout`` seconds pass; return it."""
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def send(
        self, topic: str, msg: Any, predicate: Callable[[], bool], timeout: float = 5.0
    ) -> bool:
        """Publish ``msg`` every 0.1 s until ``predicate()`` holds.

        The monitor subscribes best-effort, so a message sent while discovery is still
        completing may be dropped; repeating it makes the tests independent of that timing.
        """
        publisher = self.publishers[topic]
        assert self.spin_until(lambda: publisher.get_subscription_count() > 0, timeout)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            publisher.publish(msg)
            if self.spin_until(predicate, 0.1):
                return True
        return predicate()

    def receives(self, topic: str, value: Any, timeout: float = 5.0) -> bool:
        """Spin until the latest message on ``topic`` is ``value`` (floats within REL).

        Each output topic is discovered on its own, so a latched value can arrive after the
        live messages of another topic.
        """
        expected = pytest.approx(value, rel=REL) if isinstance(value, float) else value
        return self.spin_until(lambda: self.last(topic) == expected, timeout)

    def last(self, topic: str) -> Any:
        values = self.received[topic]
        return values[-1] if values else None

    def values(self) -> dict[str, str]:
        assert self.status is not None
        return {kv.key: kv.value for kv in self.status.values}

    def diagnosed(self, level: int, **values: str) -> Callable[[], bool]:
        """A predicate: the latest status has ``level`` and these key-values."""

        def check() -> bool:
            if self.status is None or self.status.level != level:
                return False
            current = self.values()
            return all(current.get(key) == value for key, value in values.items())

        return check

    def apply_thrust(self, thrust: float) -> None:
        """Send a thrust and wait for the margin and state computed from it."""
        # Without periodic diagnostics (NO_TICKS) the status answering it is sent only once.
        assert self.spin_until(
            lambda: (
                self.diagnostics.get_publisher_count() > 0
                and self.monitor.count_subscribers('/diagnostics') > 0
            )
        )
        self.received['stability_margin'].clear()
        assert self.send('thrust', Float64(data=thrust), lambda: self.answered(thrust)), (
            f'no answer to {thrust} N'
        )

    def answered(self, thrust: float) -> bool:
        """The monitor took this thrust and a margin has arrived since it was sent."""
        return (
            self.monitor.core.thrust == thrust
            and self.last('stability_margin') is not None
            and not math.isnan(self.last('stability_margin'))
            and self.last('stability_state') is not None
            and self.status is not None
        )

    def call_service(self) -> Trigger.Response:
        assert self.spin_until(self.client.service_is_ready)
        # A ready service gets the request; its answer can still go out before the way back
        # is matched and be lost, so the request is repeated (it is only a query).
        for _ in range(5):
            future = self.client.call_async(Trigger.Request())
            if self.spin_until(future.done, 2.0):
                break
        assert future.done(), 'no answer from ~/critical_load'
        return future.result()

    def report(self, complete: bool = True) -> dict[str, Any]:
        """The service's JSON answer (strict: no NaN tokens); with ``complete``, asked again
        until the deferred work it starts has finished."""

        def strict(token: str) -> None:
            raise AssertionError(f'{token} in the service answer')

        deadline = time.monotonic() + 10.0
        while True:
            answer = self.call_service()
            assert answer.success, answer.message
            report = json.loads(answer.message, parse_constant=strict)
            done = (
                report['windows_complete']
                and 'pending' not in report['sensitivity']
                and 'pending' not in report['robust']
            )
            if done or not complete or time.monotonic() > deadline:
                return report
            self.spin_for(0.05)

    def critical_thrust(self) -> float | None:
        """The critical thrust (N) the monitor's service reports, None without a model."""
        answer = self.call_service()
        if not answer.success:
            return None
        return json.loads(answer.message)['critical_thrust_n']


@pytest.fixture
def monitor():
    """A factory: ``monitor(**overrides)`` starts a Harness; all are closed after the test."""
    harnesses = []

    def start(worker_processes: bool = True, **overrides: Any) -> Harness:
        harness = Harness(overrides, worker_processes)
        harnesses.append(harness)
        return harness

    yield start
    for harness in harnesses:
        harness.close()


def is_nan(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


def test_outputs_are_latched_and_unknown_before_any_thrust(monitor):
    h = monitor()
    expected = engine()
    assert h.receives('stability_state', 'unknown')
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.spin_until(lambda: is_nan(h.last('stability_margin')))
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE, thrust_n='none', margin='nan'))
    assert h.status.message == 'No thrust received yet.'


def test_margin_state_and_critical_thrust_match_the_engine(monitor):
    h = monitor()
    expected = engine()
    thrust = 0.5 * expected.critical_thrust
    h.apply_thrust(thrust)
    assert h.last('stability_margin') == pytest.approx(expected.margin(thrust), rel=REL)
    assert h.receives('stability_state', 'stable')
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.OK))
    values = h.values()
    assert float(values['critical_thrust_n']) == pytest.approx(expected.critical_thrust, rel=REL)
    assert float(values['margin']) == pytest.approx(0.5, rel=REL)
    assert values['first_instability'] == expected.mode.value == 'flutter'
    assert float(values['payload_mass_kg']) == 60.0
    assert float(values['payload_position_m']) == 3.0
    assert values['rebuilds'] == '1'
    assert values['thrust_messages_lost'] == '0'
    for key in ('rejected_messages', 'rejected_thrust', 'rejected_payload', 'rejected_parameters'):
        assert values[key] == '0'


def test_the_documented_qos_is_what_discovery_shows(monitor):
    # doc/node.md's Publications table, as `ros2 topic info -v` reads the node's writers.
    doc = (Path(__file__).resolve().parent.parent / 'doc' / 'node.md').read_text()
    rows = {
        row.split('|')[1].strip(' `'): row.split('|')[3].strip()
        for row in doc.splitlines()
        if row.startswith('| `') and ('RELIABLE' in row or 'BEST_EFFORT' in row)
    }
    assert len(rows) == 8, rows
    h = monitor()
    for topic, documented in rows.items():
        name = topic if topic.startswith('/') else f'{h.namespace}/{topic}'
        assert h.spin_until(lambda: h.probe.get_publishers_info_by_topic(name), 10.0), name
        [info] = [
            i for i in h.probe.get_publishers_info_by_topic(name) if i.node_name == 'beck_monitor'
        ]
        qos = info.qos_profile
        shown = f'{qos.reliability.name}, {qos.durability.name}'
        assert documented.startswith(shown), (topic, documented, shown)


def test_a_late_subscriber_reads_the_current_outputs(monitor):
    h = monitor()
    h.apply_thrust(1.0e5)
    assert h.receives('stability_state', 'stable')
    late: dict[str, list[Any]] = {'stability_margin': [], 'stability_state': []}
    for topic, kind in (('stability_margin', Float64), ('stability_state', String)):
        h.probe.create_subscription(
            kind, topic, lambda msg, topic=topic: late[topic].append(msg.data), STATE_QOS
        )
    # The first message is the latched one; later ones (the completed windows may move the
    # critical thrust within its tolerance) follow as for everybody.
    assert h.spin_until(lambda: late['stability_margin'] and late['stability_state'])
    assert late['stability_margin'][0] == pytest.approx(h.last('stability_margin'), rel=1e-6)
    assert late['stability_state'] == ['stable']


def test_flutter_is_published_and_diagnosed_as_error(monitor):
    h = monitor()
    expected = engine()
    thrust = middle(expected, State.FLUTTER)
    h.apply_thrust(thrust)
    assert h.receives('stability_state', 'flutter')
    assert h.last('stability_margin') == pytest.approx(expected.margin(thrust), rel=REL)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, first_instability='flutter'))
    assert h.status.message.startswith('Flutter')


def test_a_stale_thrust_publishes_nan_and_unknown_at_once(monitor):
    h = monitor(**{'monitor.stale_timeout': 0.3})
    h.apply_thrust(1.0e5)
    assert h.receives('stability_state', 'stable')
    assert h.spin_until(lambda: is_nan(h.last('stability_margin')), timeout=2.0)
    assert h.receives('stability_state', 'unknown')
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE), timeout=2.0)
    assert h.status.message.startswith('No thrust for')
    report = h.report(complete=False)
    assert report['state'] == 'unknown' and report['margin'] is None
    assert report['margin_reason'].startswith('No thrust for')
    h.apply_thrust(1.0e5)
    assert h.receives('stability_state', 'stable')


def test_staleness_keeps_to_the_steady_clock_under_use_sim_time(monitor):
    # No /clock is published: simulation time stands still at zero.
    h = monitor(**{'use_sim_time': True, 'monitor.stale_timeout': 0.3})
    h.apply_thrust(1.0e5)
    assert h.receives('stability_state', 'stable')
    assert h.spin_until(lambda: is_nan(h.last('stability_margin')), timeout=2.0)
    assert h.receives('stability_state', 'unknown')
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE), timeout=2.0)


def test_the_service_answers_strict_json_with_windows_and_sensitivities(monitor):
    # The thrust stays fresh however long the engine worker takes to start on a busy machine.
    h = monitor(**NO_TICKS, **{'monitor.stale_timeout': 0.0})
    expected = engine()
    thrust = 0.25 * expected.critical_thrust
    h.apply_thrust(thrust)
    first = h.report(complete=False)  # starts the deferred work
    assert first['node'] == f'{h.namespace}/beck_monitor'
    report = h.report()
    assert report['windows_complete'] is True
    assert report['critical_thrust_n'] == pytest.approx(expected.critical_thrust, rel=REL)
    assert report['thrust_n'] == thrust and 0.0 <= report['thrust_age_s'] < 5.0
    assert (report['state'], report['mode'], report['level']) == ('stable', 'flutter', 'OK')
    assert report['payload'] == {'mass_kg': 60.0, 'position_m': 3.0, 'rotary_inertia_kg_m2': 0.0}
    assert [w['state'] for w in report['windows']] == [w.state.value for w in expected.windows]
    sensitivity = _sensitivity_of({}).to_dict()
    assert report['sensitivity']['hint'] == sensitivity['hint']
    for key in SENSITIVITY_KEYS:
        assert report['sensitivity'][key] == pytest.approx(sensitivity[key], rel=1e-9), key


def test_the_service_says_infinite_critical_thrust_with_a_reason(monitor):
    h = monitor(**{'model.p_max': 10.0})
    report = h.report(complete=False)
    assert report['critical_thrust_n'] is None
    assert report['critical_thrust_n_reason'] == 'stable up to p_max = 10'
    for key in ('critical_load', 'mode', 'flutter_frequency_hz'):
        assert report[key] is None
        assert report[f'{key}_reason'] == 'stable up to p_max = 10'


def test_the_service_says_why_a_divergence_has_no_flutter_frequency(monitor):
    # A rigid support at the tail (at mid-length a flutter window 0.0008 wide comes first).
    h = monitor(
        **{'support.rigid': True, 'support.follows_payload': False, 'support.position': 6.0}
    )
    report = h.report(complete=False)
    assert report['mode'] == 'divergence' and report['flutter_frequency_hz'] is None
    assert report['flutter_frequency_hz_reason'] == 'the first instability is divergence'


def test_a_service_answer_that_cannot_be_composed_is_a_failure_with_the_reason(
    monitor, monkeypatch
):
    h = monitor(**NO_TICKS)
    monkeypatch.setattr(h.monitor, '_report', _raise(KeyError('windows')))
    answer = h.call_service()
    assert not answer.success
    assert answer.message == "the ~/critical_load request failed: KeyError: 'windows'"
    monkeypatch.undo()
    assert h.call_service().success  # the node keeps answering


def _sensitivity_of(overrides: dict[str, Any]):
    values = params.validate(overrides)
    return sensitivities(params.vehicle_from(values), params.model_settings_from(values))


def test_diagnostics_carry_the_sensitivities_once_the_configuration_holds(monitor):
    h = monitor()
    expected = _sensitivity_of({})
    h.apply_thrust(1.0e5)
    assert h.spin_until(lambda: h.values()['sensitivity_hint'] == expected.hint())
    for key in SENSITIVITY_KEYS:
        assert h.values()[key] == f'{getattr(expected, key).value:.6g}', key
    assert h.values()['windows_complete'] == 'true'
    assert h.values()['rebuilds'] == '1'


def _worst_of(overrides: dict[str, Any]):
    values = params.validate(overrides)
    return vehicle_worst_case(
        params.vehicle_from(values),
        physical_ranges_from(values),
        params.model_settings_from(values),
    )


def test_the_worst_case_topics_carry_the_worker_result_and_nan_before_it(monitor):
    h = monitor(**NO_TICKS, **{'monitor.stale_timeout': 0.0})
    nominal = engine()
    thrust = 0.6 * nominal.critical_thrust  # stable, but past the default worst case
    h.apply_thrust(thrust)
    # The startup configuration holds from the start, not from time zero: its worst case
    # waits for the hold (60 s) or a request.
    h.spin_for(0.3)
    assert is_nan(h.last('critical_thrust_worst'))
    h.report(complete=False)
    assert h.receives('critical_thrust_worst', _worst_of({}).critical_thrust_n, timeout=20.0)
    # A new configuration: the nominal value first, the worst case unknown at once, and
    # computed only when asked (NO_TICKS: the configuration would have to hold for 60 s).
    moved = {'payload.position': 4.0}
    nominal, worst = engine(moved), _worst_of(moved)
    assert worst.critical_thrust_n < thrust < nominal.critical_thrust
    assert h.send(
        'payload_position',
        Float64(data=4.0),
        lambda: h.last('critical_thrust') == pytest.approx(nominal.critical_thrust, rel=REL),
    )
    # Published together with it (each topic arrives on its own).
    assert h.spin_until(lambda: is_nan(h.last('critical_thrust_worst')))
    assert h.spin_until(lambda: is_nan(h.last('stability_margin_worst')))
    assert h.spin_until(
        h.diagnosed(DiagnosticStatus.OK, situation='stable', critical_thrust_worst_n='nan')
    )
    h.spin_for(0.3)
    assert is_nan(h.last('critical_thrust_worst'))  # nothing computed it meanwhile
    assert is_nan(h.last('stability_margin_worst'))
    report = h.report(complete=False)  # starts the deferred work
    assert report['critical_thrust_worst_n'] is None and report['margin_worst'] is None
    assert h.receives('critical_thrust_worst', worst.critical_thrust_n, timeout=20.0)
    assert h.receives('stability_margin_worst', worst.margin(thrust))
    assert h.spin_until(h.diagnosed(DiagnosticStatus.WARN, situation='past worst case'))
    assert 'worst-case critical thrust' in h.status.message
    values = h.values()
    assert float(values['critical_thrust_worst_n']) == pytest.approx(
        worst.critical_thrust_n, rel=REL
    )
    assert values['worst_case_limit'] == worst.result.limit == 'internal_damping -> 0+'
    report = h.report()
    assert report['level'] == 'WARN'
    expected = worst.to_dict(thrust)
    assert report['robust'].keys() == expected.keys()
    for key in ('critical_load', 'critical_thrust_n', 'nominal_critical_load', 'margin'):
        assert report['robust'][key] == pytest.approx(expected[key], rel=REL), key
    assert (report['robust']['mode'], report['robust']['limit']) == ('flutter', worst.result.limit)


def test_a_thrust_beyond_the_searched_range_is_searched_on_the_worker(monitor):
    # p_max 10 is below the default's first critical load (about 20): none found there.
    h = monitor(**{'model.p_max': 10.0}, **NO_TICKS)
    expected = engine()
    thrust = middle(expected, State.FLUTTER)
    h.apply_thrust(thrust)
    assert h.receives('stability_state', 'flutter')
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, state='flutter'))
    assert float(h.values()['searched_thrust_n']) >= thrust
    assert h.spin_until(
        lambda: h.last('critical_thrust') == pytest.approx(expected.critical_thrust, rel=1e-4)
    )


def test_thrust_is_answered_while_the_deferred_search_runs(monitor):
    # The full model with many elements: its window search runs for seconds on the worker.
    slow = {'model.modes': 0, 'model.elements': 100, 'model.p_max': 1000.0}
    h = monitor(**slow, **NO_TICKS)
    assert h.spin_until(
        lambda: h.last('critical_thrust') is not None and not is_nan(h.last('critical_thrust')),
        timeout=20.0,
    )
    h.apply_thrust(1.0e5)
    h.report(complete=False)  # starts the search
    assert h.spin_until(lambda: 'windows' in h.monitor.core.running)
    answered = 0
    for k in range(5):
        thrust = 1.0e5 + 1.0e3 * (k + 1)
        h.apply_thrust(thrust)
        answered += 'windows' in h.monitor.core.running
        assert h.last('stability_state') == 'stable'
    assert answered >= 1  # at least one answer came while the search was still running


def test_a_dead_input_thread_stops_the_node_saying_why(monitor):
    h = monitor()
    h.apply_thrust(1.0e5)
    # What InputThread keeps when its wait fails; the check timer looks for it.
    h.monitor._inputs.failed = RuntimeError('wait set gone')
    assert h.spin_until(lambda: h.monitor.fatal is not None)
    assert 'the input thread' in h.monitor.fatal and 'wait set gone' in h.monitor.fatal
    assert 'no thrust, payload or vibration is taken' in h.monitor.fatal


def test_thrust_lost_before_the_node_is_counted(monitor):
    h = monitor(**NO_TICKS)
    h.apply_thrust(1.0e5)
    loss = h.monitor.core.thrust_loss
    taken, lost, last = h.monitor.core.thrust_messages, loss.lost, loss.last_sequence
    publisher = h.publishers['thrust']
    sent = 0
    # The node busy (its callbacks wait for the lock): the burst overflows its queue.
    with h.monitor._lock:
        for _ in range(3 * node_module.THRUST_QOS.depth // 2):
            publisher.publish(Float64(data=2.0e5))
            sent += 1
        time.sleep(0.2)  # delivered into the queue meanwhile
    deadline = time.monotonic() + 10.0
    while loss.last_sequence != last + sent and time.monotonic() < deadline:
        publisher.publish(Float64(data=2.0e5))  # until the newest is seen, with every gap
        sent += 1
        h.spin_for(0.02)
    assert loss.last_sequence == last + sent
    # Every message after the first one seen is either taken or counted lost.
    new_lost = loss.lost - lost
    assert new_lost > 0
    assert (h.monitor.core.thrust_messages - taken) + new_lost == sent
    h.monitor._publish_diagnostics()
    assert h.spin_until(lambda: h.values()['thrust_messages_lost'] == str(loss.lost))


@pytest.mark.parametrize(
    'overrides, complaint',
    [
        ({'payload.position': 9.0}, 'off the hull'),
        # In the table's words, as a change at runtime is refused.
        ({'vehicle.length': -1.0}, 'vehicle.length must be >= 0.001 m, got -1.0'),
        ({'model.elements': 'forty'}, 'model.elements must be'),
    ],
)
def test_invalid_startup_parameters_leave_the_node_running_without_a_model(
    monitor, overrides, complaint
):
    h = monitor(**overrides)
    answer = h.call_service()
    assert not answer.success
    assert complaint in answer.message
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, critical_thrust_n='nan'))
    assert h.receives('stability_state', 'unknown')
    assert h.spin_until(lambda: is_nan(h.last('critical_thrust')))
    # Still useful: a valid change brings the model up.
    name = next(iter(overrides))
    [result] = h.monitor.set_parameters([Parameter(name, value=params.DEFAULTS[name])])
    assert result.successful, result.reason
    # Built on the worker: the request is answered before the model is.
    assert h.receives('critical_thrust', engine().critical_thrust, 60.0)
    assert h.critical_thrust() == pytest.approx(engine().critical_thrust, rel=REL)


def test_two_bad_startup_values_are_repaired_with_two_parameter_sets(monitor):
    h = monitor(
        **{'payload.position': 9.0, 'support.follows_payload': False, 'support.position': 9.5}
    )
    assert h.critical_thrust() is None
    [result] = h.monitor.set_parameters([Parameter('payload.position', value=3.0)])
    assert result.successful, result.reason
    assert h.critical_thrust() is None
    [result] = h.monitor.set_parameters([Parameter('support.position', value=3.0)])
    assert result.successful, result.reason
    expected = engine({'support.follows_payload': False, 'support.position': 3.0})
    assert h.receives('critical_thrust', expected.critical_thrust, 60.0)
    assert h.critical_thrust() == pytest.approx(expected.critical_thrust, rel=REL)


def test_a_model_repaired_at_runtime_is_logged_ready(monitor):
    h = monitor(**{'payload.position': 9.0})  # off the 6 m hull: no model
    lines: list[str] = []
    log = h.monitor._log
    h.monitor._log = lambda level, text, kind=None: (lines.append(text), log(level, text, kind))
    [result] = h.monitor.set_parameters([Parameter('payload.position', value=3.0)])
    assert result.successful, result.reason
    assert h.spin_until(lambda: any('ready: critical thrust' in line for line in lines))
    [line] = [line for line in lines if 'ready: critical thrust' in line]
    assert 'payload 60 kg at 3 m' in line


def test_parameter_change_rebuilds_the_model(monitor):
    h = monitor()
    before = engine()
    assert h.spin_until(lambda: h.last('critical_thrust') is not None)
    [result] = h.monitor.set_parameters([Parameter('vehicle.bending_stiffness', value=2.2e6)])
    assert result.successful, result.reason
    expected = engine({'vehicle.bending_stiffness': 2.2e6})
    assert expected.critical_thrust != pytest.approx(before.critical_thrust, rel=1e-3)
    assert h.receives('critical_thrust', expected.critical_thrust)
    # An integer for a double is taken as the double meant (`ros2 param set ... length 7`).
    [result] = h.monitor.set_parameters([Parameter('vehicle.length', value=7)])
    assert result.successful, result.reason
    assert h.monitor.get_parameter('vehicle.length').value == 7.0
    # Parameters of others (rclpy's own) are accepted untouched.
    [result] = h.monitor.set_parameters([Parameter('use_sim_time', value=False)])
    assert result.successful, result.reason
    # Ignored while the support follows the payload, so not held against the hull.
    [result] = h.monitor.set_parameters([Parameter('support.position', value=9.0)])
    assert result.successful, result.reason


@pytest.mark.parametrize(
    'name, value',
    [
        ('vehicle.length', -1.0),
        ('vehicle.length', math.nan),
        ('payload.position', 9.0),
        ('vehicle.length', 'six'),
        ('model.elements', 2.5),
        ('support.rigid', 1),
    ],
)
def test_invalid_parameter_change_is_rejected_and_the_old_model_kept(monitor, name, value):
    h = monitor()
    critical = h.critical_thrust()
    [result] = h.monitor.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert result.reason
    assert h.monitor.get_parameter(name).value == params.DEFAULTS[name]
    # The same model (the completed windows may move it within the search's tolerance).
    assert h.critical_thrust() == pytest.approx(critical, rel=1e-6)


def test_a_rejected_parameter_change_is_counted_and_says_what_keeps_running(monitor):
    h = monitor()
    [result] = h.monitor.set_parameters([Parameter('payload.position', value=9.0)])
    assert not result.successful
    assert result.reason == (
        'rejected: payload.position 9.0 m is off the hull (0 to 6.0 m); '
        'the current model keeps running'
    )
    assert h.spin_until(
        h.diagnosed(DiagnosticStatus.STALE, rejected_parameters='1', rejected_messages='0')
    )


def test_a_name_the_node_does_not_have_is_refused_over_the_service_with_its_name(monitor, capfd):
    # rclpy refuses an undeclared name itself, but its reason lists no name ('...: []') and
    # nothing counted or logged it.
    from rcl_interfaces.srv import SetParameters

    h = monitor()
    client = h.probe.create_client(SetParameters, 'beck_monitor/set_parameters')
    assert h.spin_until(client.service_is_ready)
    typo = Parameter('vehicle.lenght', value=7.0).to_parameter_msg()
    future = client.call_async(SetParameters.Request(parameters=[typo]))
    assert h.spin_until(future.done, 5.0)
    [result] = future.result().results
    assert not result.successful and "['vehicle.lenght']" in result.reason, result.reason
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE, rejected_parameters='1'))
    assert h.monitor.get_parameter('vehicle.length').value == params.DEFAULTS['vehicle.length']
    assert 'vehicle.lenght is not a parameter of beck_monitor (a typo?)' in capfd.readouterr().err


def test_a_payload_parameter_keeps_the_position_received_on_the_topic(monitor):
    h = monitor()
    h.apply_thrust(1.0e5)
    assert h.send(
        'payload_position', Float64(data=4.5), lambda: h.values()['payload_position_m'] == '4.5'
    )
    [result] = h.monitor.set_parameters([Parameter('payload.mass', value=120.0)])
    assert result.successful, result.reason
    expected = assess(params.vehicle_from(params.DEFAULTS).with_payload(120.0, 4.5))
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.spin_until(
        lambda: (
            h.values()['payload_mass_kg'] == '120' and h.values()['payload_position_m'] == '4.5'
        )
    )


def _inertia(m: float = 60.0, x: float = 3.0, iyy: float = 0.0) -> Inertia:
    msg = Inertia(m=m, iyy=iyy)
    msg.com.x = x
    return msg


@pytest.mark.parametrize(
    'topic, msg, kind',
    [
        ('thrust', Float64(data=math.nan), 'thrust'),
        ('thrust', Float64(data=math.inf), 'thrust'),
        ('payload_mass', Float64(data=-1.0), 'payload'),
        ('payload_mass', Float64(data=1e308), 'payload'),
        ('payload_position', Float64(data=9.0), 'payload'),
        ('payload', _inertia(m=math.nan), 'payload'),
        ('payload', _inertia(x=-0.5), 'payload'),
        ('payload', _inertia(iyy=math.inf), 'payload'),
    ],
    ids=[
        'nan-thrust',
        'inf-thrust',
        'negative-mass',
        'huge-mass',
        'off-hull-position',
        'nan-inertia-mass',
        'inertia-off-hull',
        'inf-iyy',
    ],
)
def test_bad_messages_are_rejected_counted_and_the_last_good_state_kept(monitor, topic, msg, kind):
    h = monitor()
    expected = engine()
    thrust = 0.5 * expected.critical_thrust
    h.apply_thrust(thrust)
    margins = len(h.received['stability_margin'])
    assert h.send(topic, msg, lambda: h.monitor.core.rejected[kind] > 0)
    assert h.spin_until(lambda: h.values()[f'rejected_{kind}'] != '0')
    values = h.values()
    assert int(values['rejected_messages']) == int(values[f'rejected_{kind}'])
    assert values['payload_mass_kg'] == '60' and values['payload_position_m'] == '3'
    assert values['rebuilds'] == '1'
    # Nothing else was published for it (the completed windows may republish the same
    # margin within the search's tolerance).
    assert h.received['stability_margin'][margins:] == pytest.approx(
        [0.5] * (len(h.received['stability_margin']) - margins), rel=1e-6
    )
    # Alive and still answering.
    h.apply_thrust(0.25 * expected.critical_thrust)
    assert h.last('stability_margin') == pytest.approx(0.75, rel=REL)


def test_payload_messages_rebuild_only_when_the_payload_changes(monitor):
    h = monitor()
    h.apply_thrust(1.0e5)
    # The same payload as the parameters: nothing to rebuild.
    h.send('payload', _inertia(m=60.0, x=3.0), lambda: False, timeout=0.3)
    assert h.values()['rebuilds'] == '1'
    moved = params.vehicle_from(params.DEFAULTS).with_payload(position=5.0, rotary_inertia=2.0)
    expected = assess(moved, params.model_settings_from(params.DEFAULTS))
    assert h.send(
        'payload',
        _inertia(m=60.0, x=5.0, iyy=2.0),
        lambda: h.values()['payload_position_m'] == '5',
    )
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.values()['rebuilds'] == '2'
    assert h.send('payload_mass', Float64(data=0.0), lambda: h.values()['payload_mass_kg'] == '0')
    # Inline, or on the worker where the newest rebuild cost more than INLINE_BUDGET.
    assert h.spin_until(lambda: h.values()['rebuilds'] == '3')
    report = h.report(complete=False)
    assert report['payload'] == {'mass_kg': 0.0, 'position_m': 5.0, 'rotary_inertia_kg_m2': 2.0}


def test_an_inline_rebuild_costs_the_pacing_its_processor_time(monitor, monkeypatch):
    from beck_monitor.core.pacing import RebuildPacer

    found = monitor_module.assess
    pause = 0.05

    def preempted(*args: Any, **kwargs: Any) -> Any:
        time.sleep(pause)  # the input thread off its core, as a busy machine would hold it
        return found(*args, **kwargs)

    class Recording(RebuildPacer):
        def __init__(self) -> None:
            super().__init__()
            self.rebuilds: list[tuple[float, float | None]] = []

        def spent(self, start: float, end: float, cost: float | None = None) -> None:
            self.rebuilds.append((end - start, cost))
            super().spent(start, end, cost)

    h = monitor()
    h.apply_thrust(1.0e5)
    pacer = h.monitor._pacer = Recording()
    monkeypatch.setattr(monitor_module, 'assess', preempted)
    assert h.send('payload', _inertia(x=4.0), lambda: h.values()['rebuilds'] == '2')
    [(held, cost)] = pacer.rebuilds  # the payload's, inline
    assert held >= pause
    assert cost is not None and 0.0 < cost < held - 0.5 * pause


def test_a_burst_of_payload_messages_is_answered_for_the_newest(monitor):
    h = monitor()
    h.apply_thrust(1.0e5)
    positions = [2.0 + 0.1 * i for i in range(20)]
    settings = params.model_settings_from(params.DEFAULTS)
    vehicle = params.vehicle_from(params.DEFAULTS)
    expected = assess(vehicle.with_payload(position=positions[-1]), settings)
    publisher = h.publishers['payload']
    assert h.spin_until(lambda: publisher.get_subscription_count() > 0)
    bursts = 0
    deadline = time.monotonic() + 5.0
    while h.values()['payload_position_m'] != f'{positions[-1]:.6g}':
        assert time.monotonic() < deadline, 'the newest payload was never applied'
        for position in positions:  # faster than any rebuild
            publisher.publish(_inertia(x=position))
        bursts += 1
        h.spin_until(lambda: h.values()['payload_position_m'] == f'{positions[-1]:.6g}', 0.2)
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.receives('stability_margin', expected.margin(1.0e5))
    # The node took the newest of each burst, not a queue of stale ones.
    assert int(h.values()['rebuilds']) <= 1 + bursts


def test_a_damped_payload_failing_its_check_is_answered_by_the_full_model_from_the_worker(monitor):
    """A stiff foundation with a little internal damping: at mid-length the richer reduced
    model answers; with the payload near the tail the check fails inline and the full model,
    built on the worker, answers, saying why."""
    overrides = {'vehicle.foundation_stiffness': 1.0e6, 'vehicle.internal_damping_time': 5.0e-4}
    h = monitor(**overrides)
    h.apply_thrust(1.0e5)
    assert h.values()['model'] == 'reduced (24 modes, 40 elements)'
    values = params.validate({**overrides, 'payload.position': 5.4})
    expected = assess(
        params.vehicle_from(values), params.model_settings_from(values), windows=False
    )
    assert expected.model.kind == 'full'
    assert h.send(
        'payload_position',
        Float64(data=5.4),
        lambda: h.values()['model'] == 'full (40 elements)',
        timeout=30.0,
    )
    assert 'from 16 to 24 modes' in h.values()['model_note']
    assert h.receives('critical_thrust', expected.critical_thrust, timeout=10.0)


def _raise(error: Exception) -> Callable[..., Any]:
    def fail(*args: Any, **kwargs: Any) -> Any:
        raise error

    return fail


def test_an_engine_failure_at_the_thrust_is_diagnosed_and_the_node_recovers(monitor, monkeypatch):
    h = monitor(**NO_TICKS)
    expected = engine()
    monkeypatch.setattr(
        Assessment, 'state_at', _raise(np.linalg.LinAlgError('eigenvalues did not converge'))
    )
    thrust = middle(expected, State.FLUTTER)
    assert h.send(
        'thrust',
        Float64(data=thrust),
        h.diagnosed(DiagnosticStatus.ERROR, thrust_n=f'{thrust:.6g}', state='unknown'),
    )
    assert 'LinAlgError: eigenvalues did not converge' in h.status.message
    assert int(h.values()['engine_errors']) >= 1
    monkeypatch.undo()
    h.apply_thrust(0.25 * expected.critical_thrust)
    assert h.receives('stability_state', 'stable')


def test_failures_of_the_deferred_work_are_counted_once(monitor, monkeypatch):
    monkeypatch.setattr(Assessment, 'with_windows', _raise(RuntimeError('no windows')))
    sensitivity = monitor_module.DEFERRED['sensitivity']
    monkeypatch.setitem(
        monitor_module.DEFERRED,
        'sensitivity',
        dataclasses.replace(sensitivity, run=_raise(RuntimeError('no sensitivity'))),
    )
    h = monitor(worker_processes=False)  # the patches hold in this process only
    h.apply_thrust(1.0e5)
    assert h.spin_until(lambda: h.values()['engine_errors'] == '2')
    assert h.values()['windows_complete'] == 'false'
    assert 'no sensitivity' in h.values()['sensitivity_hint']
    h.spin_for(0.5)  # not retried every tick
    assert h.values()['engine_errors'] == '2'
    assert h.status.level == DiagnosticStatus.OK  # the fast-path result stands


def test_a_failed_rebuild_leaves_the_outputs_unknown_until_one_builds(monitor, monkeypatch):
    h = monitor()
    before = engine()
    h.apply_thrust(0.5 * before.critical_thrust)
    # The rebuild runs here, where the patch holds (not on the worker), however long the
    # newest one took on a loaded machine.
    monkeypatch.setattr(monitor_module, 'INLINE_BUDGET', math.inf)
    monkeypatch.setattr(monitor_module, 'assess', _raise(np.linalg.LinAlgError('singular matrix')))
    [result] = h.monitor.set_parameters([Parameter('payload.mass', value=70.0)])
    assert result.successful, result.reason
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, engine_errors='1'))
    assert 'Model rebuild failed: LinAlgError: singular matrix' in h.status.message
    assert h.spin_until(lambda: is_nan(h.last('critical_thrust')))
    assert h.receives('stability_state', 'unknown')
    assert h.spin_until(lambda: is_nan(h.last('stability_margin')))
    monkeypatch.undo()
    [result] = h.monitor.set_parameters([Parameter('payload.mass', value=60.0)])
    assert result.successful, result.reason
    assert h.receives('critical_thrust', before.critical_thrust)


def _child(worker: Any, timeout: float = 60.0) -> Any:
    """The worker's child process, once it runs (a loaded machine may take seconds)."""
    deadline = time.monotonic() + timeout
    while (worker._process is None or not worker._process.is_alive()) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.02)
    assert worker._process is not None, 'the worker started no process'
    return worker._process


def _held(h: Harness, worker: Any, start: Callable[[], None], kind: str) -> Any:
    """Stop the worker's child (SIGSTOP), then ``start`` a job of ``kind``: it is out to the
    child, which cannot finish it. Return that child."""
    child = _child(worker)
    os.kill(child.pid, signal.SIGSTOP)
    start()
    assert h.spin_until(
        lambda: worker._current is not None and worker._current.kind == kind, 30.0
    ), f'no {kind} job out'
    return child


def _ask(h: Harness, kind: str) -> Callable[[], None]:
    def start() -> None:
        h.monitor.core.request(kind)
        h.monitor._dispatch()

    return start


@pytest.mark.parametrize('kind', ['windows', 'worst_case', 'sensitivity'])
def test_a_deferred_job_whose_engine_process_is_killed_is_retried_on_a_fresh_one(monitor, kind):
    h = monitor(**NO_TICKS, **{'monitor.stale_timeout': 0.0})
    h.apply_thrust(1.0e5)
    warm = 'windows' if kind != 'windows' else 'sensitivity'
    _ask(h, warm)()  # the deferred worker's child starts with its first job
    assert h.spin_until(
        lambda: warm in h.monitor.core.results or h.monitor.core.assessment.complete, 60.0
    )
    worker = h.monitor._deferred_worker
    child = _held(h, worker, _ask(h, kind), kind)
    os.kill(child.pid, signal.SIGKILL)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.OK, engine_errors='1'), 10.0)
    assert 'killed by SIGKILL' in h.values()['last_engine_error']
    # Retried on a fresh process: the result arrives without a configuration change.
    core = h.monitor.core
    if kind == 'windows':
        done = lambda: core.assessment.complete  # noqa: E731
    else:
        done = lambda: kind in core.results  # noqa: E731
    assert h.spin_until(done, 60.0)
    assert not isinstance(core.results.get(kind), monitor_module.Failure)
    assert worker._process is not child
    report = h.report()
    assert report['windows_complete'] and 'error' not in report['robust']
    assert h.values()['engine_errors'] == '1'


def test_a_full_rebuild_whose_engine_process_is_killed_is_retried(monitor):
    h = monitor(
        **{**NO_TICKS, 'monitor.stale_timeout': 0.0, 'model.modes': 0, 'model.elements': 20}
    )
    h.apply_thrust(1.0e5)
    worker = h.monitor._rebuild_worker

    def heavier() -> None:
        [result] = h.monitor.set_parameters([Parameter('payload.mass', value=90.0)])
        assert result.successful, result.reason

    child = _held(h, worker, heavier, 'rebuild')
    os.kill(child.pid, signal.SIGKILL)
    assert h.spin_until(lambda: h.values()['engine_errors'] == '1', 10.0)
    assert 'killed by SIGKILL' in h.values()['last_engine_error']
    expected = engine({'model.modes': 0, 'model.elements': 20, 'payload.mass': 90.0})
    assert h.receives('critical_thrust', expected.critical_thrust, 60.0)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.OK, engine_errors='1'), 10.0)


def test_a_configuration_change_abandons_the_older_configurations_job(monitor):
    h = monitor(**NO_TICKS, **{'monitor.stale_timeout': 0.0})
    h.apply_thrust(1.0e5)
    _ask(h, 'sensitivity')()
    assert h.spin_until(lambda: 'sensitivity' in h.monitor.core.results, 60.0)
    worker = h.monitor._deferred_worker
    # A job that never ends on its own: its child is stopped.
    child = _held(h, worker, _ask(h, 'worst_case'), 'worst_case')
    [result] = h.monitor.set_parameters([Parameter('payload.mass', value=90.0)])
    assert result.successful, result.reason
    child.join(timeout=10.0)
    assert not child.is_alive()  # the child was killed, not left to hold the worker
    _ask(h, 'worst_case')()
    expected = _worst_of({'payload.mass': 90.0})
    assert h.receives('critical_thrust_worst', expected.critical_thrust_n, 60.0)
    assert h.values()['engine_errors'] == '0'  # an abandonment is no fault


def _given_jobs(monkeypatch, worker: Any) -> list[str]:
    """The kinds of the jobs ``worker`` is given from now on."""
    given: list[str] = []
    submit = worker.submit

    def recorded(job: Any) -> None:
        given.append(job.kind)
        submit(job)

    monkeypatch.setattr(worker, 'submit', recorded)
    return given


def test_a_new_element_count_is_rebuilt_on_the_worker(monitor, monkeypatch):
    h = monitor(**NO_TICKS)
    h.apply_thrust(1.0e5)
    given = _given_jobs(monkeypatch, h.monitor._rebuild_worker)
    [result] = h.monitor.set_parameters([Parameter('model.elements', value=53)])
    assert result.successful, result.reason
    expected = engine({'model.elements': 53})
    assert h.receives('critical_thrust', expected.critical_thrust, 60.0)
    assert given == ['rebuild']  # not on the thrust thread


def test_a_damped_reduced_rebuild_runs_on_the_worker(monitor, monkeypatch):
    # Its search solves many state-space eigenproblems: too long for the thrust thread.
    h = monitor(**NO_TICKS)
    h.apply_thrust(1.0e5)
    given = _given_jobs(monkeypatch, h.monitor._rebuild_worker)
    damped = {'vehicle.internal_damping_time': 1.0e-4}
    [result] = h.monitor.set_parameters([Parameter('vehicle.internal_damping_time', value=1.0e-4)])
    assert result.successful, result.reason
    expected = engine(damped)
    assert expected.model.kind == 'reduced'
    assert h.receives('critical_thrust', expected.critical_thrust, 60.0)
    assert given == ['rebuild']
    assert h.monitor.core.assessment.model.kind == 'reduced'


def test_the_rebuild_workers_process_is_ready_before_any_rebuild_is_sent(monitor, monkeypatch):
    h = monitor(**NO_TICKS)
    h.apply_thrust(1.0e5)
    worker = h.monitor._rebuild_worker
    given = _given_jobs(monkeypatch, worker)
    assert h.spin_until(lambda: worker._process is not None and worker._process.is_alive())
    assert given == []  # the first model was built here, and nothing sent since
    process = worker._process
    [result] = h.monitor.set_parameters([Parameter('model.elements', value=53)])
    assert result.successful, result.reason
    assert h.receives('critical_thrust', engine({'model.elements': 53}).critical_thrust, 60.0)
    assert given == ['rebuild'] and worker._process is process  # the one started with the node


def test_more_modes_than_degrees_of_freedom_are_rejected(monitor):
    h = monitor()
    critical = h.critical_thrust()
    [result] = h.monitor.set_parameters([Parameter('model.modes', value=100)])
    assert not result.successful and 'model.modes' in result.reason
    # Within its range, but more than the 2 * 5 degrees of freedom of 5 elements.
    [result] = h.monitor.set_parameters([Parameter('model.elements', value=5)])
    assert not result.successful
    assert 'model.modes' in result.reason
    assert h.monitor.get_parameter('model.elements').value == 40
    # The same model (the completed windows may move it within the search's tolerance).
    assert h.critical_thrust() == pytest.approx(critical, rel=1e-6)
    assert h.spin_until(
        h.diagnosed(DiagnosticStatus.STALE, rejected_parameters='2', engine_errors='0')
    )


def test_an_integer_startup_override_of_a_double_is_the_double_meant(monitor):
    h = monitor(**{'vehicle.length': 7, 'payload.position': 3})
    value = h.monitor.get_parameter('vehicle.length')
    assert value.type_ is Parameter.Type.DOUBLE and value.value == 7.0
    expected = engine({'vehicle.length': 7.0})
    assert h.critical_thrust() == pytest.approx(expected.critical_thrust, rel=REL)


def test_values_ros_rejects_itself_are_counted(monitor):
    h = monitor()
    bad = [
        ('vehicle.length', -1.0),
        ('vehicle.length', math.nan),
        ('vehicle.length', 'abc'),
        ('model.elements', 40.0),
        ('support.rigid', 1),
        ('monitor.stale_timeout', -1.0),
        # Within ROS's tolerance at the bound, beyond the spec: rejected once, by on-set.
        ('vehicle.length', 1e4 * (1.0 + 1e-7)),
    ]
    for name, value in bad:
        [result] = h.monitor.set_parameters([Parameter(name, value=value)])
        assert not result.successful, (name, value)
        assert h.monitor.get_parameter(name).value == params.DEFAULTS[name]
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE, rejected_parameters=str(len(bad))))
    [result] = h.monitor.set_parameters([Parameter('monitor.stale_timeout', value=0.0)])
    assert result.successful, result.reason


class MonitorProcess:
    """``python -m beck_monitor.ros`` in a namespace of its own, and a probe driving it."""

    def __init__(
        self, *arguments: str, env: dict[str, str] | None = None, prefix: tuple[str, ...] = ()
    ) -> None:
        self.namespace = f'/proc_{uuid.uuid4().hex[:8]}'
        # The environment from conftest.py (loopback, test domain) is inherited; ``env``
        # adds to it. ``prefix`` runs the node under another program (strace).
        self.process = processes.start(
            [
                *prefix,
                sys.executable,
                '-m',
                'beck_monitor.ros',
                '--ros-args',
                '-r',
                f'__ns:={self.namespace}',
                *arguments,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, **(env or {})},
        )
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.probe = rclpy.create_node('probe', context=self.context, namespace=self.namespace)
        self.executor.add_node(self.probe)
        self.margins: list[float] = []
        self.probe.create_subscription(
            Float64, 'stability_margin', lambda msg: self.margins.append(msg.data), STATE_QOS
        )
        self.thrust = self.probe.create_publisher(Float64, 'thrust', 10)
        self.payload = self.probe.create_publisher(Inertia, 'payload', 10)
        self.client = self.probe.create_client(Trigger, 'beck_monitor/critical_load')
        self.output = ''

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline and self.process.poll() is None:
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def answered(self, thrust: float, timeout: float = 20.0) -> bool:
        """Stream ``thrust`` until a margin (not NaN) for it arrives."""
        assert self.spin_until(lambda: self.thrust.get_subscription_count() > 0, timeout)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.process.poll() is None:
            self.thrust.publish(Float64(data=thrust))
            if self.spin_until(
                lambda: bool(self.margins) and not math.isnan(self.margins[-1]), 0.1
            ):
                return True
        return False

    def load(self, seconds: float) -> None:
        """Thrust as fast as this loop goes and a new payload position every 5 ms."""
        deadline = time.monotonic() + seconds
        next_payload = 0.0
        k = 0
        while time.monotonic() < deadline:
            self.thrust.publish(Float64(data=1.0e5 + k))
            now = time.monotonic()
            if now >= next_payload:
                self.payload.publish(_inertia(x=2.0 + 0.01 * (k % 100)))
                next_payload = now + 0.005
            k += 1
            self.executor.spin_once(timeout_sec=0.0005)

    def stop(self, signum: int = signal.SIGINT, group: bool = False) -> float:
        """Send ``signum`` to the process, or with ``group`` to its process group (as Ctrl-C
        does); return the seconds until the process ended. Whatever of the group outlives 10
        s is ended (SIGTERM, then SIGKILL)."""
        start = time.monotonic()
        if self.process.poll() is None:
            if group:
                processes.signal_group(self.process, signum)
            else:
                self.process.send_signal(signum)
        try:
            self.output, _ = self.process.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            processes.stop(self.process)
            self.output, _ = self.process.communicate()
        seconds = time.monotonic() - start
        processes.stop(self.process)  # the worker children too, were any left
        return seconds

    def close(self) -> None:
        self.executor.shutdown()
        self.probe.destroy_node()
        self.context.try_shutdown()


def test_monitor_runs_as_a_process_and_exits_cleanly_on_sigint():
    run = MonitorProcess('-p', 'monitor.warn_margin:=0.3')
    try:
        expected = engine()
        thrust = 0.5 * expected.critical_thrust
        assert run.answered(thrust)
        assert run.margins[-1] == pytest.approx(0.5, rel=REL)
        assert run.spin_until(run.client.service_is_ready, 10.0)
        for _ in range(5):  # repeated if its answer is lost, as in Harness.call_service
            future = run.client.call_async(Trigger.Request())
            if run.spin_until(future.done, 2.0):
                break
        assert future.done() and future.result().success
        assert json.loads(future.result().message)['thrust_n'] == thrust
    finally:
        run.close()
        run.stop(signal.SIGINT)
    assert run.process.returncode == 0, run.output
    assert f'{run.namespace}/beck_monitor: ready: critical thrust' in run.output


# Thrust messages from each of two publishing processes' participants while the node is
# stopped: each within what Fast DDS lets one participant have in flight by default (512
# buffers of its shared-memory segment), together more than its default port holds (512),
# and fewer than the node's own thrust queue (node.THRUST_QOS).
BURST = 400
# Messages from each sender once the node runs again.
AFTER = 20
# Fast DDS gives up on a shared-memory port whose reader's process has not run for about a
# second, and drops what the port held: its watchdog finds the reader's counter unchanged
# over two checks 1 s apart (healthy_check_timeout_ms), and a sender waits at most 1 s for
# the port's lock, which the stopped process may hold. That is the middleware's, not the
# node's; a stop the machine stretched that long (this process did not run, or the senders
# waited on that lock) does not test the port's depth, so the burst is sent again.
STOP_LIMIT_S = 0.5


@dataclasses.dataclass
class Burst:
    taken: int  # of the 2 * BURST messages sent while the node was stopped
    after: int  # of the 2 * AFTER sent once it ran again
    stops: list[float]  # how long each try kept the node stopped (s)


def _burst_while_stopped(run: MonitorProcess) -> Burst:
    """Publish ``BURST`` thrust messages (best effort, as sensors do) from each of two DDS
    participants while ``run``'s process is stopped, then ``AFTER`` each while it runs; say
    how many it took of each."""
    taken: list[int] = []
    status = f'{run.namespace}/beck_monitor: stability'

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for entry in msg.status:
            if entry.name == status:
                values = {kv.key: kv.value for kv in entry.values}
                taken.append(int(values['thrust_messages']))

    def settled(count: int, expected: int) -> int:
        """How many came since ``taken`` read ``count``, read 0.5 s (diagnostics come every
        0.2 s) after ``expected`` more came or 5 s passed, so that a surplus counts too."""
        run.spin_until(lambda: taken[-1] - count >= expected, 5.0)
        run.spin_until(lambda: False, 0.5)
        return taken[-1] - count

    run.probe.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 100)
    run.probe.destroy_publisher(run.thrust)
    # A second participant, as a second sensor process would have.
    other = Context()
    rclpy.init(context=other)
    sender = rclpy.create_node('sender', context=other, namespace=run.namespace)
    try:
        publishers = [
            node.create_publisher(Float64, 'thrust', qos_profile_sensor_data)
            for node in (run.probe, sender)
        ]
        # Until the node has taken messages of both and said so.
        assert run.spin_until(lambda: publishers[1].get_subscription_count() > 0, 20.0)
        deadline = time.monotonic() + 20.0
        while not (taken and taken[-1] >= 10) and time.monotonic() < deadline:
            for publisher in publishers:
                publisher.publish(Float64(data=1.0e5))
            run.spin_until(lambda: False, 0.2)
        assert taken and taken[-1] >= 10, run.output
        run.spin_until(lambda: False, 0.5)  # diagnostics come every 0.2 s
        stops: list[float] = []
        while len(stops) < 3 and (not stops or stops[-1] >= STOP_LIMIT_S):
            before = taken[-1]
            os.kill(run.process.pid, signal.SIGSTOP)
            start = time.monotonic()
            try:
                for k in range(BURST):
                    for publisher in publishers:
                        publisher.publish(Float64(data=1.0e5 + k))
            finally:
                stops.append(time.monotonic() - start)
                os.kill(run.process.pid, signal.SIGCONT)
            burst = settled(before, 2 * BURST)
        before = taken[-1]
        for k in range(AFTER):
            for publisher in publishers:
                publisher.publish(Float64(data=2.0e5 + k))
            run.spin_until(lambda: False, 0.01)
        return Burst(burst, settled(before, 2 * AFTER), stops)
    finally:
        sender.destroy_node()
        other.try_shutdown()


def test_a_burst_from_two_sensors_while_the_node_is_stopped_waits_in_its_profiles_port():
    run = MonitorProcess('-p', 'monitor.diagnostics_period:=0.2')
    try:
        burst = _burst_while_stopped(run)
    finally:
        run.close()
        run.stop(signal.SIGINT)
    assert burst.stops[-1] < STOP_LIMIT_S, f'the node stayed stopped {burst.stops} s'
    assert burst.taken == 2 * BURST, (burst, run.output)
    assert burst.after == 2 * AFTER, (burst, run.output)
    assert f'shared-memory port of {dds.PORT_QUEUE} messages' in run.output, run.output


def test_a_users_choice_of_fast_dds_defaults_is_kept_and_said():
    # With Fast DDS's own defaults the same burst overflowed the port in some runs and not in
    # others (bench/latency.py --parts freeze measures that loss); what the node owns is that
    # the user's choice is kept and said, and that input is taken again after the stop.
    run = MonitorProcess(
        '-p', 'monitor.diagnostics_period:=0.2', env={dds.PROFILE_VARIABLE: str(dds.DEFAULTS)}
    )
    try:
        burst = _burst_while_stopped(run)
    finally:
        run.close()
        run.stop(signal.SIGINT)
    assert burst.after == 2 * AFTER, (burst, run.output)
    assert 'Fast DDS defaults (shared-memory port of 512 messages)' in run.output, run.output
    assert f'port of {dds.PORT_QUEUE}' not in run.output


# Where a sendto or sendmsg of strace's trace sends an IP datagram.
_DESTINATION = re.compile(r'sin_addr=inet_addr\("([^"]+)"\)|inet_pton\(AF_INET6, "([^"]+)"')


@pytest.mark.skipif(shutil.which('strace') is None, reason='needs strace to see the sends')
def test_under_localhost_discovery_the_node_on_its_profile_sends_to_loopback_only(tmp_path):
    # The node's Fast DDS profile declares its own UDPv4 transport; the discovery range of the
    # environment (LOCALHOST here, conftest.py) must still keep every datagram on this host,
    # discovery and data alike, while a peer (this process) discovers it and is answered.
    trace = tmp_path / 'sends.txt'
    strace = ('strace', '-f', '-qq', '-e', 'trace=sendto,sendmsg,sendmmsg', '-o', str(trace))
    run = MonitorProcess('-p', 'monitor.diagnostics_period:=0.2', prefix=strace)
    try:
        assert run.answered(1.0e5, timeout=60.0)
        run.spin_until(lambda: False, 4.0)  # participant announcements go out every few s
    finally:
        run.close()
        # strace blocks fatal signals while it runs a program (-o): the group's SIGINT ends
        # the node, and strace with it.
        run.stop(signal.SIGINT, group=True)
    destinations = [v4 or v6 for v4, v6 in _DESTINATION.findall(trace.read_text(errors='replace'))]
    assert destinations, 'the trace holds no IP datagram: strace saw no sends'
    assert all(ipaddress.ip_address(a).is_loopback for a in destinations), sorted(
        set(destinations)
    )
    assert f'port of {dds.PORT_QUEUE}' in run.output, run.output  # it was on its profile


def _answered_once(*arguments: str) -> MonitorProcess:
    """A monitor process with ``arguments`` that answered a thrust and stopped on SIGINT with
    exit code 0."""
    run = MonitorProcess(*arguments)
    try:
        assert run.answered(1.0e5)
    finally:
        run.close()
        run.stop(signal.SIGINT)
    assert run.process.returncode == 0, run.output
    return run


def test_a_wrong_type_override_after_a_params_file_is_reported_like_any_refusal():
    config = Path(__file__).resolve().parent.parent / 'config' / 'monitor.yaml'
    run = _answered_once(
        '--params-file', str(config), '-p', 'payload.mass:=heavy', '-p', 'model.modes:=20.5'
    )
    assert 'parameter override rejected: payload.mass:=heavy' in run.output, run.output
    assert 'payload.mass is 60.0' in run.output  # the file's value holds
    assert 'parameter override rejected: model.modes:=20.5' in run.output


def test_a_name_the_node_does_not_have_is_warned_of_not_left_silently(tmp_path):
    # rclpy keeps overrides of undeclared names aside: a typo would leave the default with no
    # word of it.
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**:\n  ros__parameters:\n    vehicle:\n      lenght: 6.0\n')
    run = _answered_once('--params-file', str(typo), '-p', 'payload.mas:=80.0')
    for name in ('vehicle.lenght', 'payload.mas'):
        assert f'{name} is not a parameter of beck_monitor: ignored' in run.output, run.output
    assert 'use_sim_time' not in run.output


def test_accelerometers_refused_at_the_start_are_logged_at_once():
    # vibration.* are read-only: nothing repairs them while the node runs, so the log says
    # why at the start, not only once a thrust arrives.
    run = _answered_once(
        '-p', 'vibration.topics:=[accelerometer_0]', '-p', 'vibration.positions:=[9.0]'
    )
    # Before the first thrust's state change (whose line quotes the diagnostics' summary).
    lines = run.output.splitlines()
    first = next(k for k, line in enumerate(lines) if 'Vibration input off' in line)
    assert lines[first].startswith('[WARN]'), run.output
    assert 'vibration.positions[0] = 9.0 m is off the hull' in lines[first]
    assert all('stability state' not in line for line in lines[:first])


SLOW = ('-p', 'model.modes:=0', '-p', 'model.elements:=100', '-p', 'model.p_max:=1000.0')


def _handles_sigterm(process: subprocess.Popen, timeout: float = 30.0) -> bool:
    """Wait until ``process`` catches SIGTERM: its first line (``beck_monitor.ros.main``)
    has run."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        masks = processes.signal_masks(process.pid)
        if masks is None:
            return False
        if masks[1] & (1 << (signal.SIGTERM - 1)):
            return True
        time.sleep(0.0005)
    return False


def _signal_ends_it_cleanly(
    argv: list[str], ready: Callable[[subprocess.Popen], bool], delay: float, k: int, tmp: Path
) -> float:
    """Start ``argv``, wait for ``ready``, then ``delay`` s, send SIGINT or SIGTERM (by ``k``)
    to the process or its group, and check the run ended cleanly: exit 0, no traceback, no
    temporary directory and no process of its group left. Return the seconds to the exit."""
    signum = signal.SIGINT if k % 2 == 0 else signal.SIGTERM
    group = k % 4 >= 2
    temp = tmp / f'run{k}'
    temp.mkdir()
    log_path = tmp / f'run{k}.log'
    with open(log_path, 'w') as log:  # a pipe would also wait for the children
        process = processes.start(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, 'TMPDIR': str(temp)},  # multiprocessing's temporary dir
        )
    try:
        assert ready(process), log_path.read_text()
        time.sleep(delay)
        start = time.monotonic()
        if group:
            processes.signal_group(process, signum)
        else:
            process.send_signal(signum)
        process.wait(timeout=20.0)
        seconds = time.monotonic() - start
        what = (k, signum.name, 'group' if group else 'process', delay, log_path.read_text())
        # Before any clean-up of ours: whatever the run left behind is its own.
        assert processes.lingering(process.pid) == [], what
        assert process.returncode == 0, what
        output = log_path.read_text()
        assert 'Traceback' not in output and 'Fatal' not in output, what
        assert list(temp.iterdir()) == [], what
    finally:
        processes.stop(process, timeout=2.0)
    return seconds


# When the signal comes after the node's first line (s): in the imports, in rclpy.init,
# while the node is made, and running; the SLOW runs in the middle of a full-model rebuild.
SIGNAL_DELAYS = (0.0, 0.001, 0.005, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0, 1.5, 2.5)


def test_signals_at_any_moment_end_the_node_cleanly_beside_a_busy_core(tmp_path):
    # SIGINT and SIGTERM alternately, to the process or to its whole group (as Ctrl-C does),
    # from the first millisecond on; every fourth run while a worker process computes.
    busy = processes.start([sys.executable, '-c', 'while True: pass'])
    seconds = []
    try:
        for k in range(20):
            mid_job = k % 4 == 3
            seconds.append(
                _signal_ends_it_cleanly(
                    [
                        sys.executable,
                        '-m',
                        'beck_monitor.ros',
                        '--ros-args',
                        *(SLOW if mid_job else ()),
                    ],
                    _handles_sigterm,
                    3.0 if mid_job else SIGNAL_DELAYS[k % len(SIGNAL_DELAYS)],
                    k,
                    tmp_path,
                )
            )
    finally:
        processes.stop(busy, timeout=1.0)
    # Each run is allowed a loaded machine's stall; the requirement is about the usual case.
    print('seconds from signal to exit:', [round(t, 3) for t in seconds])
    assert sorted(seconds)[len(seconds) // 2] < 1.0, seconds


# After the executable blocked the signals (s): in the interpreter's own start (twice, as the
# ROS wheels re-execute it), then in the node's first imports.
EARLY_DELAYS = (0.0, 0.002, 0.005, 0.01, 0.02, 0.04, 0.07, 0.12)


def test_a_signal_in_the_interpreters_start_ends_the_monitor_executable_cleanly(tmp_path):
    # The executable blocks both signals before the interpreter starts (scripts/monitor):
    # without that, Python dies in its start with a traceback or "Fatal Python error".
    executable = Path(sys.executable).parent / 'monitor'
    busy = processes.start([sys.executable, '-c', 'while True: pass'])
    try:
        for k in range(2 * len(EARLY_DELAYS)):
            _signal_ends_it_cleanly(
                [str(executable), '--ros-args'],
                processes.past_its_launch,
                EARLY_DELAYS[k % len(EARLY_DELAYS)],
                k,
                tmp_path,
            )
    finally:
        processes.stop(busy, timeout=1.0)


def test_the_node_process_holds_blas_to_one_thread():
    # Two BLAS threads asked for, so that the check fails on any machine if the hold is lost.
    code = (
        'import json, threadpoolctl\n'
        'from beck_monitor.ros.node import _one_blas_thread\n'
        'before = [i["num_threads"] for i in threadpoolctl.threadpool_info()'
        ' if i["user_api"] == "blas"]\n'
        '_one_blas_thread()\n'
        'after = [i["num_threads"] for i in threadpoolctl.threadpool_info()'
        ' if i["user_api"] == "blas"]\n'
        'print(json.dumps([before, after]))\n'
    )
    env = {**os.environ, 'OPENBLAS_NUM_THREADS': '2', 'OMP_NUM_THREADS': '2'}
    done = subprocess.run(
        [sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    before, after = json.loads(done.stdout.strip().splitlines()[-1])
    assert before and max(before) == 2
    assert after == [1] * len(before)


@pytest.mark.parametrize(
    'argv, code, expected',
    [
        (['--help'], 0, 'usage: monitor'),
        (['-h', '--ros-args', '-p', 'payload.mass:=1.0'], 0, 'usage: monitor'),
        (['--ros-args', '--params-file', '{missing}'], 1, "Couldn't parse params file"),
        (['--ros-args', '--params-file', '{broken}'], 1, "Couldn't parse params file"),
        # Without --ros-args rcl would ignore them, and the node run on its defaults.
        (['--params-file', '{broken}'], 2, 'unrecognized arguments: --params-file'),
        (['--ros-args', '-p', 'payload.mass:=1.0', '--', 'extra'], 2, 'arguments: extra'),
    ],
)
def test_the_executable_answers_help_and_a_bad_parameter_file_in_words(
    tmp_path, argv, code, expected
):
    """``monitor --help`` prints its usage and starts no node; a parameter file rcl cannot
    open or parse ends it with one line of rcl's reason and status 1, arguments outside
    ``--ros-args`` with one line and status 2; no traceback."""
    broken = tmp_path / 'broken.yaml'
    broken.write_text('/**:\n  ros__parameters:\n    payload: [\n')
    names = {'missing': str(tmp_path / 'nosuch.yaml'), 'broken': str(broken)}
    executable = Path(sys.executable).parent / 'monitor'
    process = processes.start(
        [str(executable), *(a.format(**names) for a in argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = process.communicate(timeout=60)
    finally:
        processes.stop(process)
    assert process.returncode == code, (out, err)
    assert expected in out + err and 'Traceback' not in out + err, (out, err)
    if code == 0:
        assert 'ready' not in out + err
    elif code == 2:
        assert 'ready' not in out + err
        assert sum('monitor: error:' in line for line in err.splitlines()) == 1
    else:
        assert sum('monitor: cannot start' in line for line in err.splitlines()) == 1
