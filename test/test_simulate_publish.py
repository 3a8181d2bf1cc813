"""``simulate --publish`` on real DDS: a listener receives every sample, and what it received,
stored as ``ros2 bag record`` stores it, is the record ``identify`` reads.

The publisher runs as the console tool in a subprocess (it inherits test/conftest.py's
loopback discovery and domain); the listener is a node on a fresh Context, spun against a
deadline (the shape of ros2/rclpy's own tests).
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from beck_monitor.measure.records import read_bag, read_csv, thrust_messages

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'monitor.yaml'
SENSORS = 3


@pytest.fixture
def listener():
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node('listener', context=context)
    received: dict[str, list] = {'thrust': []}
    keep_all = QoSProfile(depth=10000)

    def keep(topic):
        # The middleware's reception stamp, as rosbag2 records it: the executor takes ready
        # messages of different topics in its own order, so the time of the callback could
        # put a sample received after the first thrust before it.
        return lambda msg, info: received[topic].append((msg, info['received_timestamp']))

    node.create_subscription(Float64, 'thrust', keep('thrust'), keep_all)
    for i in range(SENSORS):
        topic = f'accelerometer_{i}'
        received[topic] = []
        node.create_subscription(Imu, topic, keep(topic), keep_all)
    executor.add_node(node)
    yield executor, received
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()


def _write_bag_as_recorded(received: dict[str, list], path: Path) -> None:
    """Serialized messages with their receive times, as ``ros2 bag record`` keeps them."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import get_typestore, Stores

    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9) as writer:
        connections = {
            topic: writer.add_connection(
                f'/{topic}',
                'std_msgs/msg/Float64' if topic == 'thrust' else 'sensor_msgs/msg/Imu',
                typestore=store,
            )
            for topic in received
        }
        # A bag is written in receive order.
        messages = sorted(
            (ns, topic, msg) for topic, pairs in received.items() for msg, ns in pairs
        )
        for ns, topic, msg in messages:
            writer.write(connections[topic], ns, serialize_message(msg))


def test_published_record_is_received_whole_and_recorded_as_the_same_record(listener, tmp_path):
    executor, received = listener
    csv = tmp_path / 'flight.csv'
    tool = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'beck_monitor.tools.simulate',
            '--params',
            str(CONFIG),
            '--levels',
            '0:1,1e5:1',
            '--sensors',
            '1.5,4,6',
            '--rate',
            '50',
            '--internal-damping-time',
            '1e-4',
            '--external-damping',
            '10',
            '--output',
            str(csv),
            '--publish',
            '--rate-factor',
            '2',
            '--wait-for-subscribers',
            '1',
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120.0
    while tool.poll() is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    # The last messages may still be on their way when the tool exits.
    settle = time.monotonic() + 2.0
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.01)
    if tool.poll() is None:
        tool.kill()
    _, err = tool.communicate()
    assert tool.returncode == 0, err
    record = read_csv(csv)
    samples = len(record.time_s)
    assert samples == 100
    for i in range(SENSORS):
        messages = [msg for msg, _ in received[f'accelerometer_{i}']]
        assert len(messages) == samples
        np.testing.assert_allclose(
            [m.linear_acceleration.y for m in messages], record.accel[:, i], rtol=1e-8
        )
        assert {m.header.frame_id for m in messages} == {('accel_1.5', 'accel_4', 'accel_6')[i]}
        stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in messages])
        # Stamps at the record's own sampling interval, whatever the rate factor.
        np.testing.assert_allclose(np.diff(stamps), 1.0 / 50.0, atol=1e-6)
    thrusts = [msg.data for msg, _ in received['thrust']]
    assert thrusts == list(record.thrust_n[thrust_messages(record, 20.0)])
    _write_bag_as_recorded(received, tmp_path / 'bag')
    bag = read_bag(tmp_path / 'bag')
    assert bag.positions_m == record.positions_m
    np.testing.assert_allclose(bag.accel, record.accel, rtol=1e-8)
    np.testing.assert_array_equal(bag.thrust_n, record.thrust_n)
    np.testing.assert_allclose(np.diff(bag.time_s), 1.0 / 50.0, atol=1e-6)


def test_simulate_without_publish_does_not_load_ros(tmp_path):
    argv = [
        '--params',
        str(CONFIG),
        '--levels',
        '0:1',
        '--sensors',
        '6',
        '--external-damping',
        '10',
        '--rate',
        '50',
        '--output',
        str(tmp_path / 'r.csv'),
    ]
    script = (
        'import sys\n'
        'from beck_monitor.tools import simulate\n'
        f'assert simulate.main({argv!r}) == 0\n'
        "assert 'rclpy' not in sys.modules, 'rclpy was imported'\n"
    )
    done = subprocess.run(
        [sys.executable, '-c', script], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert read_csv(tmp_path / 'r.csv').accel.shape == (50, 1)
