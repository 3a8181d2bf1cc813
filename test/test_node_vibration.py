"""The node learning from accelerometers on real DDS: sensor_msgs/Imu in, the identified
critical thrust out, equal to the core fed the same samples without ROS (what ``replay``
runs)."""

from __future__ import annotations

from dataclasses import replace
import math

import pytest
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64
from test_identification_core import feed, STAMP0
import test_node
from test_node import is_nan

from beck_monitor.core import params
from beck_monitor.core.monitor import MonitorCore
from beck_monitor.measure.simulate import Level as Stair
from beck_monitor.measure.simulate import simulate
from beck_monitor.ros.node import STATE_QOS

TOPICS = ['accelerometer_0', 'accelerometer_1', 'accelerometer_2']
POSITIONS = [1.5, 4.0, 6.0]
VIBRATION = {
    'vibration.topics': TOPICS,
    'vibration.positions': POSITIONS,
    'identification.window': 30.0,
    'identification.period': 60.0,
    'monitor.stale_timeout': 0.0,
}
RATE = 200.0
monitor = test_node.monitor  # the fixture
CHUNK = 100  # instants per burst: below the subscription's depth of 500


@pytest.fixture(scope='module')
def record():
    true = replace(
        params.vehicle_from(params.DEFAULTS), retardation_time=1e-4, external_damping=10.0
    )
    return simulate(true, [Stair(3e5, 40.0)], POSITIONS, rate_hz=RATE, seed=5)


def _imu(stamp: float, value: float) -> Imu:
    msg = Imu()
    msg.header.stamp.sec = int(stamp)
    msg.header.stamp.nanosec = round((stamp - int(stamp)) * 1e9)
    msg.linear_acceleration.y = value
    return msg


def test_accelerometers_are_identified_as_the_core_does_offline(monitor, record):
    h = monitor(**VIBRATION)
    identified = []
    h.probe.create_subscription(
        Float64, 'critical_thrust_identified', lambda m: identified.append(m.data), STATE_QOS
    )
    publishers = [h.probe.create_publisher(Imu, topic, 10) for topic in TOPICS]
    thrust = h.publishers['thrust']
    assert h.spin_until(
        lambda: (
            all(p.get_subscription_count() > 0 for p in publishers)
            and thrust.get_subscription_count() > 0
        )
    )
    assert h.spin_until(lambda: h.monitor.core.model_running, 20.0)
    assert h.spin_until(lambda: identified and is_nan(identified[-1]))  # latched NaN at once
    window = h.monitor.core.window
    for start in range(0, len(record.time_s), CHUNK):
        thrust.publish(Float64(data=float(record.thrust_n[start])))
        stop = min(start + CHUNK, len(record.time_s))
        for k in range(start, stop):
            for s, publisher in enumerate(publishers):
                publisher.publish(
                    _imu(STAMP0 + float(record.time_s[k]), float(record.accel[k, s]))
                )
        assert h.spin_until(lambda: window.counts['samples'] == 3 * stop, 10.0), window.counts
    assert h.spin_until(lambda: identified and not is_nan(identified[-1]), 30.0)
    # The same samples through the core without DDS (the same stamps; jobs inline).
    offline = MonitorCore(h.monitor.core.parameters, now=0.0)
    job = offline.rebuild_job(0.0)
    offline.commit(job, job.run(), 0.0)
    end = feed(offline, record, 1.0)
    expected = offline.outputs(end).critical_thrust_identified
    assert math.isfinite(expected)
    assert identified[-1] == pytest.approx(expected, rel=1e-9)
    assert window.counts['late'] == window.counts['duplicated'] == window.counts['gaps'] == 0
    assert h.spin_until(
        lambda: h.status is not None and h.values().get('identification') == 'identified', 5.0
    )


def test_a_bad_sample_is_rejected_counted_and_the_window_kept(monitor):
    h = monitor(**VIBRATION)
    publisher = h.probe.create_publisher(Imu, TOPICS[0], 10)
    window = h.monitor.core.window
    assert h.spin_until(lambda: h.monitor.core.model_running, 20.0)
    for k in range(10):
        publisher.publish(_imu(STAMP0 + k / RATE, 0.1))
    assert h.spin_until(lambda: window.counts['samples'] == 10, 10.0)

    def rejected() -> bool:
        return h.status is not None and h.values().get('rejected_vibration') == '1'

    bad = _imu(STAMP0 + 1.0, math.nan)
    publisher.publish(bad)
    assert h.spin_until(rejected, 5.0)
    assert window.counts['samples'] == 10 and h.monitor.core.rejected['vibration'] == 1
    unstamped = _imu(0.0, 0.1)
    publisher.publish(unstamped)
    assert h.spin_until(lambda: h.monitor.core.rejected['vibration'] == 2, 5.0)
    assert h.values()['rejected_messages'] != '0'


def test_accelerometer_topics_are_sensor_data_and_read_only(monitor):
    h = monitor(**VIBRATION)
    for topic in TOPICS:
        name = f'{h.namespace}/{topic}'
        assert h.spin_until(lambda name=name: h.probe.get_subscriptions_info_by_topic(name))
        (info,) = h.probe.get_subscriptions_info_by_topic(name)
        assert info.topic_type == 'sensor_msgs/msg/Imu'
        assert info.qos_profile.reliability is ReliabilityPolicy.BEST_EFFORT
    result = h.monitor.set_parameters([Parameter('vibration.positions', value=[1.0, 2.0, 3.0])])[0]
    assert not result.successful and 'read-only' in result.reason.lower()
    assert tuple(h.monitor.core.parameters['vibration.positions']) == tuple(POSITIONS)


def test_a_bad_accelerometer_name_turns_the_vibration_input_off_not_the_monitor(monitor):
    h = monitor(**{**VIBRATION, 'vibration.topics': ['accelerometer_0', '9lives', 'x']})
    assert h.spin_until(lambda: h.monitor.core.model_running, 20.0)
    assert h.spin_until(lambda: h.status is not None and 'Vibration input off' in h.status.message)
    assert 'is not a relative ROS topic name' in h.status.message
    assert h.values()['identification'] == 'vibration refused'
    assert h.monitor.core.window is None and not h.monitor._vibration_subs
