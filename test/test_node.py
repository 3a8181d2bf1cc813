"""The monitor node on real DDS: topics, diagnostics, service, parameters and bad input.

No launch_testing: each test gets a fresh rclpy Context with the monitor and a probe node on one
SingleThreadedExecutor, spun against deadlines (the shape of ros2/rclpy's own tests). Expected
numbers come from the engine itself (``assess``) for the same parameters, so these tests check
the adapter, not the mechanics. test/conftest.py keeps DDS on loopback in a domain of its own;
each test also uses a namespace and hardware_id of its own.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from typing import Any, Callable
import uuid

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Inertia
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from beck_monitor import node as node_module, params
from beck_monitor.assessment import assess, Assessment
from beck_monitor.node import SENSITIVITY_KEYS, STATE_QOS, STATUS_NAME, StabilityMonitor
from beck_monitor.sensitivity import sensitivities
from beck_monitor.stability import State

# Close enough for numbers that went through a Float64 or a '%.6g' diagnostics value.
REL = 1e-5

# Unstable below the restabilised window, stable inside it (a stiff support beside a heavy
# payload; found with the engine, and checked against it in the test).
RESTABILISING = {'support.stiffness': 2.0e6, 'payload.mass': 600.0, 'payload.position': 4.5}
# A rigid support near the tip: the first instability is divergence.
DIVERGING = {'support.rigid': True, 'payload.position': 5.5}
# No periodic diagnostics within a test: the deferred work (windows, sensitivities) waits for
# the service, and /diagnostics comes only when the state or level changes.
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

    def __init__(self, overrides: dict[str, Any]) -> None:
        tag = uuid.uuid4().hex[:8]
        self.namespace = f'/test_{tag}'
        self.hardware_id = f'hull-{tag}'
        # Fast diagnostics so tests wait on the periodic message for a fraction of a second.
        overrides = {'monitor.hardware_id': self.hardware_id,
                     'monitor.diagnostics_period': 0.2, **overrides}
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.monitor = StabilityMonitor(
            context=self.context, namespace=self.namespace,
            parameter_overrides=[Parameter(name, value=value)
                                 for name, value in overrides.items()])
        self.probe = rclpy.create_node('probe', context=self.context, namespace=self.namespace)
        # Reliable publishers: the monitor's sensor-data subscriptions accept them.
        self.publishers = {
            'thrust': self.probe.create_publisher(Float64, 'thrust', 10),
            'payload': self.probe.create_publisher(Inertia, 'payload', 10),
            'payload_mass': self.probe.create_publisher(Float64, 'payload_mass', 10),
            'payload_position': self.probe.create_publisher(Float64, 'payload_position', 10),
        }
        self.received: dict[str, list[Any]] = {
            'stability_margin': [], 'stability_state': [], 'critical_thrust': []}
        for topic, kind in (('stability_margin', Float64), ('stability_state', String),
                            ('critical_thrust', Float64)):
            self.probe.create_subscription(
                kind, topic, lambda msg, topic=topic: self.received[topic].append(msg.data),
                STATE_QOS)
        self.status: DiagnosticStatus | None = None
        self.diagnostics = self.probe.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.client = self.probe.create_client(Trigger, 'beck_monitor/critical_load')
        self.executor.add_node(self.monitor)
        self.executor.add_node(self.probe)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == self.hardware_id:
                assert status.name == f'{self.namespace}{STATUS_NAME}'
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

    def send(self, topic: str, msg: Any, predicate: Callable[[], bool],
             timeout: float = 5.0) -> bool:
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
        assert self.spin_until(lambda: self.diagnostics.get_publisher_count() > 0
                               and self.monitor.count_subscribers('/diagnostics') > 0)
        self.received['stability_margin'].clear()
        self.received['stability_state'].clear()
        assert self.send('thrust', Float64(data=thrust),
                         lambda: self.answered(thrust)), f'no answer to {thrust} N'

    def answered(self, thrust: float) -> bool:
        """Margin, state and diagnostics have all arrived since the thrust was sent."""
        return (self.last('stability_margin') is not None
                and self.last('stability_state') is not None and self.status is not None
                and self.values()['thrust_n'] == f'{thrust:.6g}')

    def call_service(self) -> Trigger.Response:
        assert self.spin_until(self.client.service_is_ready)
        future = self.client.call_async(Trigger.Request())
        assert self.spin_until(future.done)
        return future.result()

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

    def start(**overrides: Any) -> Harness:
        harness = Harness(overrides)
        harnesses.append(harness)
        return harness

    yield start
    for harness in harnesses:
        harness.close()


def test_state_is_unknown_and_diagnostics_stale_before_any_thrust(monitor):
    h = monitor()
    expected = engine()
    assert h.receives('stability_state', 'unknown')
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE, thrust_n='none'))
    assert h.status.message == 'No thrust received yet.'
    assert h.received['stability_margin'] == []


def test_margin_state_and_critical_thrust_match_the_engine(monitor):
    h = monitor()
    expected = engine()
    thrust = 0.5 * expected.critical_thrust
    h.apply_thrust(thrust)
    assert h.last('stability_margin') == pytest.approx(expected.margin(thrust), rel=REL)
    assert h.last('stability_state') == 'stable'
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.OK))
    values = h.values()
    assert float(values['critical_thrust_n']) == pytest.approx(expected.critical_thrust, rel=REL)
    assert float(values['margin']) == pytest.approx(0.5, rel=REL)
    assert values['first_instability'] == expected.mode.value == 'flutter'
    assert float(values['flutter_frequency_hz']) == pytest.approx(
        expected.flutter_frequency_hz, rel=REL)
    assert float(values['payload_mass_kg']) == 60.0
    assert float(values['payload_position_m']) == 3.0
    assert float(values['last_rebuild_ms']) > 0.0
    assert values['rebuilds'] == '1'
    for key in ('rejected_messages', 'rejected_thrust', 'rejected_payload',
                'rejected_parameters'):
        assert values[key] == '0'


def test_tension_is_stable_with_a_margin_above_one(monitor):
    h = monitor()
    h.apply_thrust(-1.0e5)
    assert h.last('stability_state') == 'stable'
    assert h.last('stability_margin') > 1.0
    assert h.spin_until(h.diagnosed(DiagnosticStatus.OK))


def test_diagnostics_warn_below_the_warning_margin(monitor):
    h = monitor(**{'monitor.warn_margin': 0.2})
    expected = engine()
    h.apply_thrust(0.9 * expected.critical_thrust)
    assert h.last('stability_state') == 'stable'
    assert h.spin_until(h.diagnosed(DiagnosticStatus.WARN))
    assert 'below' in h.status.message


def test_flutter_is_reached_and_reported_as_error(monitor):
    h = monitor()
    expected = engine()
    assert expected.mode is State.FLUTTER
    thrust = middle(expected, State.FLUTTER)
    h.apply_thrust(thrust)
    assert h.last('stability_state') == 'flutter'
    assert h.last('stability_margin') == pytest.approx(expected.margin(thrust), rel=REL)
    assert h.last('stability_margin') < 0.0
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, first_instability='flutter'))
    assert h.status.message.startswith('Flutter')


def test_divergence_is_reached_with_a_rigid_support_near_the_tip(monitor):
    h = monitor(**DIVERGING)
    expected = engine(DIVERGING)
    assert expected.mode is State.DIVERGENCE
    h.apply_thrust(middle(expected, State.DIVERGENCE))
    assert h.last('stability_state') == 'divergence'
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, first_instability='divergence',
                                    flutter_frequency_hz='none'))


def test_a_restabilised_window_beyond_the_critical_thrust_still_warns(monitor):
    h = monitor(**RESTABILISING)
    expected = engine(RESTABILISING)
    thrust = middle(expected, State.STABLE, after=expected.critical_thrust)
    h.apply_thrust(thrust)
    assert h.last('stability_state') == 'stable'
    assert h.spin_until(h.diagnosed(DiagnosticStatus.WARN))
    assert 'beyond the first critical thrust' in h.status.message


def test_a_restabilised_window_warns_before_and_after_the_windows_are_complete(monitor):
    # Only the fast path (up to the first instability) has run until the service asks.
    h = monitor(**RESTABILISING, **NO_TICKS)
    expected = engine(RESTABILISING)
    restabilised = middle(expected, State.STABLE, after=expected.critical_thrust)
    h.apply_thrust(restabilised)
    assert h.last('stability_state') == 'stable'
    assert h.spin_until(h.diagnosed(DiagnosticStatus.WARN, windows_complete='false'))
    assert 'beyond the first critical thrust' in h.status.message
    h.apply_thrust(middle(expected, State.FLUTTER))
    assert h.last('stability_state') == 'flutter'
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, windows_complete='false'))
    report = json.loads(h.call_service().message)
    assert [w['state'] for w in report['windows']] == [w.state.value for w in expected.windows]
    h.apply_thrust(restabilised)
    assert h.last('stability_state') == 'stable'
    assert h.spin_until(h.diagnosed(DiagnosticStatus.WARN, windows_complete='true'))
    assert 'beyond the first critical thrust' in h.status.message


def test_windows_are_completed_by_the_timer_once_the_configuration_holds(monitor):
    h = monitor(**RESTABILISING)
    expected = engine(RESTABILISING)
    h.apply_thrust(middle(expected, State.STABLE, after=expected.critical_thrust))
    assert h.spin_until(h.diagnosed(DiagnosticStatus.WARN, windows_complete='true'))
    assert 'beyond the first critical thrust' in h.status.message
    assert h.last('stability_state') == 'stable'
    assert h.values()['rebuilds'] == '1'
    assert h.receives('critical_thrust', expected.critical_thrust)


def test_critical_load_service_answers_the_assessment_as_json(monitor):
    h = monitor()
    expected = engine()
    thrust = 0.25 * expected.critical_thrust
    h.apply_thrust(thrust)
    answer = h.call_service()
    assert answer.success
    report = json.loads(answer.message)
    assert set(report) == set(expected.to_dict(thrust)) | {'sensitivity', 'thrust_age_s'}
    assert report['critical_thrust_n'] == pytest.approx(expected.critical_thrust, rel=REL)
    assert report['thrust_n'] == thrust
    assert 0.0 <= report['thrust_age_s'] < 5.0
    assert report['state'] == 'stable'
    assert report['mode'] == 'flutter'
    assert report['payload'] == {'mass_kg': 60.0, 'position_m': 3.0,
                                 'rotary_inertia_kg_m2': 0.0}
    assert [w['state'] for w in report['windows']] == [w.state.value for w in expected.windows]


def _sensitivity_of(overrides: dict[str, Any]):
    values = params.validate(overrides)
    return sensitivities(params.vehicle_from(values), params.model_settings_from(values))


def test_critical_load_service_reports_the_sensitivities_of_the_configuration(monitor):
    h = monitor(**NO_TICKS)
    h.apply_thrust(1.0e5)
    # Not computed before anyone asks, and saying so.
    assert h.values()['sensitivity_hint'].startswith('not computed yet')
    assert all(h.values()[key].startswith('not computed yet') for key in SENSITIVITY_KEYS)
    expected = _sensitivity_of({}).to_dict()
    assert set(expected) >= {*SENSITIVITY_KEYS, 'reasons', 'hint'}
    report = json.loads(h.call_service().message)['sensitivity']
    assert set(report) == set(expected)
    assert report['hint'] == expected['hint']
    assert report['reasons'] == expected['reasons'] == {}
    for key in ('critical_thrust_n', *SENSITIVITY_KEYS):
        assert report[key] == pytest.approx(expected[key], rel=1e-9), key
    # Cached per configuration, and recomputed for a new one.
    moved = {'payload.position': 4.0}
    [result] = h.monitor.set_parameters([Parameter('payload.position', value=4.0)])
    assert result.successful, result.reason
    expected = _sensitivity_of(moved).to_dict()
    report = json.loads(h.call_service().message)['sensitivity']
    assert report['critical_thrust_n'] == pytest.approx(expected['critical_thrust_n'], rel=1e-9)
    assert report['hint'] == expected['hint']


def test_diagnostics_carry_the_sensitivities_and_hint_after_a_tick(monitor):
    h = monitor()
    expected = _sensitivity_of({})
    h.apply_thrust(1.0e5)
    assert h.spin_until(lambda: h.values()['sensitivity_hint'] == expected.hint())
    assert h.values()['sensitivity_hint'].startswith('moving the payload 0.1 m ')
    for key in SENSITIVITY_KEYS:
        assert h.values()[key] == f'{getattr(expected, key).value:.6g}', key
    assert h.values()['rebuilds'] == '1'


def test_diagnostics_give_the_reason_where_a_sensitivity_does_not_exist(monitor):
    h = monitor(**DIVERGING)
    expected = _sensitivity_of(DIVERGING)
    h.apply_thrust(1.0e5)
    assert h.spin_until(lambda: h.values()['sensitivity_hint'] == expected.hint())
    assert h.values()['d_critical_thrust_d_support_stiffness'] == 'none (the support is rigid)'


@pytest.mark.parametrize('overrides, complaint', [
    ({'payload.position': 9.0}, 'off the hull'),
    ({'vehicle.length': -1.0}, 'vehicle.length'),
    ({'model.elements': 'forty'}, 'model.elements'),
])
def test_invalid_startup_parameters_leave_the_node_running_without_a_model(
        monitor, overrides, complaint):
    h = monitor(**overrides)
    answer = h.call_service()
    assert not answer.success
    assert complaint in answer.message
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, critical_thrust_n='none'))
    assert h.receives('stability_state', 'unknown')
    # Still useful: a valid change brings the model up.
    name = next(iter(overrides))
    [result] = h.monitor.set_parameters([Parameter(name, value=params.DEFAULTS[name])])
    assert result.successful, result.reason
    assert h.critical_thrust() == pytest.approx(engine().critical_thrust, rel=REL)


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


@pytest.mark.parametrize('name, value', [
    ('vehicle.length', -1.0),
    ('vehicle.length', math.nan),
    ('payload.position', 9.0),
    ('support.position', 6.5),
    ('vehicle.length', 'six'),
    ('model.elements', 2.5),
    ('support.rigid', 1),
])
def test_invalid_parameter_change_is_rejected_and_the_old_model_kept(monitor, name, value):
    h = monitor()
    critical = h.critical_thrust()
    [result] = h.monitor.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert result.reason
    assert h.monitor.get_parameter(name).value == params.DEFAULTS[name]
    assert h.critical_thrust() == critical


def test_a_rejected_parameter_change_is_counted_and_names_the_problem(monitor):
    h = monitor()
    [result] = h.monitor.set_parameters([Parameter('payload.position', value=9.0)])
    assert not result.successful
    assert 'payload_position 9.0 m is off the hull (0 to 6.0 m)' in result.reason
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE, rejected_parameters='1',
                                    rejected_messages='0'))


def _inertia(m: float = 60.0, x: float = 3.0, iyy: float = 0.0) -> Inertia:
    msg = Inertia(m=m, iyy=iyy)
    msg.com.x = x
    return msg


@pytest.mark.parametrize('topic, msg, kind', [
    ('thrust', Float64(data=math.nan), 'thrust'),
    ('thrust', Float64(data=math.inf), 'thrust'),
    ('payload_mass', Float64(data=-1.0), 'payload'),
    ('payload_position', Float64(data=9.0), 'payload'),
    ('payload', _inertia(m=math.nan), 'payload'),
    ('payload', _inertia(x=-0.5), 'payload'),
    ('payload', _inertia(iyy=-1.0), 'payload'),
    ('payload', _inertia(iyy=math.inf), 'payload'),
], ids=['nan-thrust', 'inf-thrust', 'negative-mass', 'off-hull-position', 'nan-inertia-mass',
        'inertia-off-hull', 'negative-iyy', 'inf-iyy'])
def test_bad_messages_are_rejected_counted_and_the_last_good_state_kept(
        monitor, topic, msg, kind):
    h = monitor()
    expected = engine()
    thrust = 0.5 * expected.critical_thrust
    h.apply_thrust(thrust)
    margins = len(h.received['stability_margin'])
    assert h.send(topic, msg, lambda: h.status is not None
                  and h.values()[f'rejected_{kind}'] != '0')
    values = h.values()
    assert int(values['rejected_messages']) == int(values[f'rejected_{kind}'])
    assert values['thrust_n'] == f'{thrust:.6g}'
    assert values['payload_mass_kg'] == '60' and values['payload_position_m'] == '3'
    assert values['rebuilds'] == '1'
    assert len(h.received['stability_margin']) == margins
    assert h.last('stability_state') == 'stable'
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
    assert h.send('payload', _inertia(m=60.0, x=5.0, iyy=2.0),
                  lambda: h.values()['payload_position_m'] == '5')
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.values()['rebuilds'] == '2'
    assert h.send('payload_mass', Float64(data=0.0),
                  lambda: h.values()['payload_mass_kg'] == '0')
    assert h.values()['rebuilds'] == '3'
    report = json.loads(h.call_service().message)
    assert report['payload'] == {'mass_kg': 0.0, 'position_m': 5.0,
                                 'rotary_inertia_kg_m2': 2.0}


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


def test_state_turns_unknown_and_diagnostics_stale_when_thrust_stops(monitor):
    h = monitor(**{'monitor.stale_timeout': 0.3})
    h.apply_thrust(1.0e5)
    assert h.last('stability_state') == 'stable'
    assert h.spin_until(lambda: h.last('stability_state') == 'unknown', timeout=2.0)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE), timeout=2.0)
    assert h.status.message.startswith('No thrust for')
    h.apply_thrust(1.0e5)
    assert h.last('stability_state') == 'stable'


def test_no_thrust_or_a_stale_one_is_unknown_in_the_service_too(monitor):
    h = monitor(**{'monitor.stale_timeout': 0.3})
    report = json.loads(h.call_service().message)
    assert report['state'] == 'unknown'
    assert report['thrust_n'] is None and report['thrust_age_s'] is None
    assert report['margin'] is None
    thrust = 1.0e5
    h.apply_thrust(thrust)
    report = json.loads(h.call_service().message)
    assert report['state'] == h.last('stability_state') == 'stable'
    assert report['thrust_n'] == thrust and 0.0 <= report['thrust_age_s'] < 0.3
    assert h.spin_until(lambda: h.last('stability_state') == 'unknown', timeout=2.0)
    report = json.loads(h.call_service().message)
    assert report['state'] == 'unknown'
    assert report['thrust_n'] == thrust and report['thrust_age_s'] > 0.3


def test_a_thrust_beyond_the_searched_range_is_unknown_and_warns(monitor):
    # p_max 10 is below the default's first critical load (~20): no instability found.
    short = {'model.p_max': 10.0}
    h = monitor(**short)
    expected = engine(short)
    assert math.isinf(expected.critical_thrust)
    searched = expected.searched_thrust
    h.apply_thrust(0.5 * searched)
    assert h.last('stability_state') == 'stable'
    assert h.last('stability_margin') == pytest.approx(expected.margin(0.5 * searched), rel=REL)
    assert h.spin_until(h.diagnosed(DiagnosticStatus.OK))
    beyond = 1.5 * searched
    assert h.send('thrust', Float64(data=beyond),
                  h.diagnosed(DiagnosticStatus.WARN, thrust_n=f'{beyond:.6g}', state='unknown'))
    assert h.receives('stability_state', 'unknown')
    assert (f'is beyond the searched range (p_max 10 = {searched / 1e3:.2f} kN); '
            f'raise model.p_max') in h.status.message
    assert json.loads(h.call_service().message)['state'] == 'unknown'


def _raise(error: Exception) -> Callable[..., Any]:
    def fail(*args: Any, **kwargs: Any) -> Any:
        raise error
    return fail


def test_engine_failures_never_leave_a_callback_and_are_diagnosed(monitor, monkeypatch):
    h = monitor(**NO_TICKS)
    expected = engine()
    h.apply_thrust(0.5 * expected.critical_thrust)
    margins = len(h.received['stability_margin'])
    # The state at a thrust (the spectrum there, on an extreme model) fails.
    monkeypatch.setattr(Assessment, 'state_at',
                        _raise(np.linalg.LinAlgError('eigenvalues did not converge')))
    thrust = 0.6 * expected.critical_thrust
    assert h.send('thrust', Float64(data=thrust), h.diagnosed(
        DiagnosticStatus.ERROR, thrust_n=f'{thrust:.6g}', engine_errors='1', state='stable'))
    assert 'LinAlgError: eigenvalues did not converge' in h.status.message
    assert 'the last good state (stable) is kept' in h.status.message
    assert 'LinAlgError' in h.values()['last_engine_error']
    assert len(h.received['stability_margin']) == margins
    assert h.last('stability_state') == 'stable'
    answer = h.call_service()
    assert not answer.success and 'LinAlgError' in answer.message
    # The margin fails.
    monkeypatch.undo()
    monkeypatch.setattr(Assessment, 'margin', _raise(ZeroDivisionError('float division')))
    thrust = 0.55 * expected.critical_thrust
    assert h.send('thrust', Float64(data=thrust), h.diagnosed(
        DiagnosticStatus.ERROR, thrust_n=f'{thrust:.6g}'))
    assert 'ZeroDivisionError: float division' in h.status.message
    # Anything else a callback raises.
    monkeypatch.undo()
    monkeypatch.setattr(StabilityMonitor, '_update_payload', _raise(RuntimeError('boom')))
    assert h.send('payload', _inertia(x=4.0), lambda: 'boom' in h.status.message)
    assert h.status.level == DiagnosticStatus.ERROR
    assert 'Payload message failed: RuntimeError: boom.' in h.status.message
    errors = int(h.values()['engine_errors'])
    assert errors >= 4
    # Recovered: the node kept spinning and answers again.
    monkeypatch.undo()
    assert h.send('payload', _inertia(x=4.0), h.diagnosed(
        DiagnosticStatus.OK, payload_position_m='4', engine_errors=str(errors)))
    moved = assess(params.vehicle_from(params.DEFAULTS).with_payload(position=4.0))
    thrust = 0.25 * moved.critical_thrust
    assert h.send('thrust', Float64(data=thrust), lambda: h.last('stability_margin')
                  == pytest.approx(moved.margin(thrust), rel=REL))
    assert h.last('stability_state') == 'stable'
    assert h.call_service().success


def test_failures_of_the_deferred_work_are_counted(monitor, monkeypatch):
    monkeypatch.setattr(Assessment, 'with_windows', _raise(RuntimeError('no windows')))
    monkeypatch.setattr(node_module, 'sensitivities', _raise(RuntimeError('no sensitivity')))
    h = monitor()
    h.apply_thrust(1.0e5)
    assert h.spin_until(lambda: h.values()['engine_errors'] == '2')
    assert h.values()['windows_complete'] == 'false'
    assert 'no sensitivity' in h.values()['sensitivity_hint']
    h.spin_for(0.5)  # not retried every tick
    assert h.values()['engine_errors'] == '2'
    assert h.status.level == DiagnosticStatus.OK  # the fast-path result stands


def test_a_failed_rebuild_keeps_the_previous_model_and_settings(monitor, monkeypatch):
    h = monitor()
    before = engine()
    h.apply_thrust(0.5 * before.critical_thrust)
    calls = []

    def fail_once(*args: Any, **kwargs: Any) -> Assessment:
        calls.append(args)
        if len(calls) == 1:
            raise np.linalg.LinAlgError('singular matrix')
        return assess(*args, **kwargs)

    monkeypatch.setattr(node_module, 'assess', fail_once)
    # Accepted by ROS and on-set (valid), but its rebuild fails: nothing of it applies.
    [result] = h.monitor.set_parameters([Parameter('model.p_max', value=10.0)])
    assert result.successful, result.reason
    assert h.spin_until(h.diagnosed(DiagnosticStatus.ERROR, engine_errors='1'))
    assert ('Model rebuild for the new parameters failed: LinAlgError: singular matrix; the '
            'previous model and settings keep running.') in h.status.message
    assert h.receives('critical_thrust', before.critical_thrust)
    assert h.critical_thrust() == pytest.approx(before.critical_thrust, rel=REL)
    assert h.last('stability_state') == 'stable'
    # A payload rebuild still uses the old settings (p_max 10 would find no instability).
    moved = params.vehicle_from(params.DEFAULTS).with_payload(position=4.0)
    expected = assess(moved, params.model_settings_from(params.DEFAULTS))
    assert h.send('payload_position', Float64(data=4.0),
                  lambda: h.values()['payload_position_m'] == '4')
    assert h.receives('critical_thrust', expected.critical_thrust)
    assert h.status.level == DiagnosticStatus.ERROR  # the parameters are still not applied
    # A parameter rebuild that succeeds clears it.
    [result] = h.monitor.set_parameters([Parameter('model.p_max', value=150.0)])
    assert result.successful, result.reason
    assert h.spin_until(h.diagnosed(DiagnosticStatus.OK, engine_errors='1'))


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
    assert h.critical_thrust() == critical
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE, rejected_parameters='2',
                                    engine_errors='0'))


def test_an_integer_startup_override_of_a_double_is_the_double_meant(monitor):
    h = monitor(**{'vehicle.length': 7, 'payload.position': 3})
    value = h.monitor.get_parameter('vehicle.length')
    assert value.type_ is Parameter.Type.DOUBLE and value.value == 7.0
    expected = engine({'vehicle.length': 7.0})
    assert h.critical_thrust() == pytest.approx(expected.critical_thrust, rel=REL)


def test_values_ros_rejects_itself_are_counted(monitor):
    h = monitor()
    bad = [('vehicle.length', -1.0), ('vehicle.length', math.nan), ('vehicle.length', 'abc'),
           ('model.elements', 40.0), ('support.rigid', 1),
           # Within ROS's tolerance at the bound, beyond the spec: rejected once, by on-set.
           ('vehicle.length', 1e4 * (1.0 + 1e-7))]
    for name, value in bad:
        [result] = h.monitor.set_parameters([Parameter(name, value=value)])
        assert not result.successful, (name, value)
        assert h.monitor.get_parameter(name).value == params.DEFAULTS[name]
    assert h.spin_until(h.diagnosed(DiagnosticStatus.STALE, rejected_parameters=str(len(bad))))


def test_monitor_runs_as_a_process_and_exits_cleanly_on_sigint():
    namespace = f'/proc_{uuid.uuid4().hex[:8]}'
    # The environment from conftest.py (loopback, test domain) is inherited.
    process = subprocess.Popen(
        [sys.executable, '-m', 'beck_monitor.node', '--ros-args', '-r', f'__ns:={namespace}',
         '-p', 'monitor.warn_margin:=0.3'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ))
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    probe = rclpy.create_node('probe', context=context, namespace=namespace)
    executor.add_node(probe)
    margins = []
    probe.create_subscription(
        Float64, 'stability_margin', lambda msg: margins.append(msg.data), STATE_QOS)
    publisher = probe.create_publisher(Float64, 'thrust', 10)
    client = probe.create_client(Trigger, 'beck_monitor/critical_load')

    def spin_until(predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline and process.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        return predicate()

    try:
        assert spin_until(lambda: publisher.get_subscription_count() > 0, 20.0)
        expected = engine()
        thrust = 0.5 * expected.critical_thrust
        deadline = time.monotonic() + 10.0
        while not margins and time.monotonic() < deadline:
            publisher.publish(Float64(data=thrust))
            spin_until(lambda: bool(margins), 0.1)
        assert margins and margins[-1] == pytest.approx(0.5, rel=REL)
        assert spin_until(client.service_is_ready, 10.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(future.done, 10.0)
        assert future.result().success
        assert json.loads(future.result().message)['thrust_n'] == thrust
    finally:
        executor.shutdown()
        probe.destroy_node()
        context.try_shutdown()
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
    assert process.returncode == 0, output
    assert 'beck_monitor ready: critical thrust' in output
