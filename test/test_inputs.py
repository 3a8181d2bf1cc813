"""The node's input thread (beck_monitor.ros.inputs) on real rclpy and DDS: it alone takes the
subscriptions of its callback group, with their message info or raw bytes, and stops at once."""

import threading
import time
import uuid

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64

from beck_monitor.ros.inputs import InputThread, unserved


@pytest.fixture
def ros():
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f'inputs_{uuid.uuid4().hex[:8]}', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    inputs = []
    yield context, node, executor, inputs
    for thread in inputs:
        thread.stop()
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def _spin_until(executor, condition, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return condition()


def test_only_the_input_thread_takes_its_subscriptions(ros):
    context, node, executor, inputs = ros
    topic = f'in_{uuid.uuid4().hex[:8]}'
    taken, served = [], []

    def on_input(msg, info):
        taken.append((msg.data, info['publication_sequence_number'], threading.current_thread()))

    fast = node.create_subscription(Float64, topic, on_input, 100, callback_group=unserved())
    # A subscription of the same node that the executor serves, as the node's other entities.
    node.create_subscription(Float64, topic, lambda m: served.append(m.data), 100)
    thread = InputThread(context, [fast], [True])
    inputs.append(thread)
    thread.start()
    publisher = node.create_publisher(Float64, topic, 100)
    assert _spin_until(
        executor, lambda: fast.get_publisher_count() and publisher.get_subscription_count() == 2
    )
    for k in range(50):
        publisher.publish(Float64(data=float(k)))
    assert _spin_until(executor, lambda: len(taken) == 50 and len(served) == 50)
    assert [value for value, _, _ in taken] == [float(k) for k in range(50)]
    sequences = [sequence for _, sequence, _ in taken]
    assert sequences == list(range(sequences[0], sequences[0] + 50))
    assert {t for _, _, t in taken} == {thread._thread}  # never the executor's thread
    assert not executor.can_execute(fast)


def test_a_raw_subscription_gets_the_serialized_message(ros):
    context, node, executor, inputs = ros
    topic = f'raw_{uuid.uuid4().hex[:8]}'
    taken = []
    sub = node.create_subscription(
        Float64, topic, taken.append, qos_profile_sensor_data, callback_group=unserved(), raw=True
    )
    thread = InputThread(context, [sub], [False])
    inputs.append(thread)
    thread.start()
    publisher = node.create_publisher(Float64, topic, qos_profile_sensor_data)
    assert _spin_until(executor, lambda: publisher.get_subscription_count() == 1)
    deadline = time.monotonic() + 10.0
    while not taken and time.monotonic() < deadline:
        publisher.publish(Float64(data=2.5))
        time.sleep(0.01)
    assert isinstance(taken[0], bytes)
    from rclpy.serialization import deserialize_message

    assert deserialize_message(taken[0], Float64).data == 2.5


def test_stop_ends_the_thread_at_once_while_nothing_arrives(ros):
    context, node, executor, inputs = ros
    sub = node.create_subscription(
        Float64, f'quiet_{uuid.uuid4().hex[:8]}', lambda m: None, 10, callback_group=unserved()
    )
    thread = InputThread(context, [sub], [False])
    thread.start()
    time.sleep(0.05)
    start = time.monotonic()
    thread.stop()
    assert time.monotonic() - start < 0.1  # woken, not the wait's timeout
    assert not thread._thread.is_alive() and thread.failed is None


def test_a_wait_that_fails_ends_the_thread_and_is_kept(ros, monkeypatch):
    context, node, executor, inputs = ros
    sub = node.create_subscription(
        Float64, f'bad_{uuid.uuid4().hex[:8]}', lambda m: None, 10, callback_group=unserved()
    )
    thread = InputThread(context, [sub], [False])
    inputs.append(thread)

    def broken(self):
        raise RuntimeError('wait set gone')

    monkeypatch.setattr(InputThread, '_loop', broken)
    thread.start()
    thread._thread.join(5.0)
    assert not thread._thread.is_alive()
    assert isinstance(thread.failed, RuntimeError) and 'wait set gone' in str(thread.failed)


def test_a_context_shut_down_under_it_ends_the_thread(ros):
    context, node, executor, inputs = ros
    sub = node.create_subscription(
        Float64, f'gone_{uuid.uuid4().hex[:8]}', lambda m: None, 10, callback_group=unserved()
    )
    thread = InputThread(context, [sub], [False])
    inputs.append(thread)
    thread.start()
    time.sleep(0.05)
    context.try_shutdown()
    thread._thread.join(1.0)
    assert not thread._thread.is_alive() and thread.failed is None


def test_work_that_falls_due_runs_on_time_without_any_message(ros):
    # A rebuild held back by the budget: due in 30 ms, with nothing arriving meanwhile.
    context, node, executor, inputs = ros
    sub = node.create_subscription(
        Float64, f'due_{uuid.uuid4().hex[:8]}', lambda m: None, 10, callback_group=unserved()
    )
    ran = []
    at = {'due': None}

    def due():
        return None if at['due'] is None else at['due'] - time.monotonic()

    def on_due():
        ran.append(time.monotonic())
        at['due'] = None

    thread = InputThread(context, [sub], [False], due=due, on_due=on_due)
    inputs.append(thread)
    thread.start()
    time.sleep(0.05)
    start = time.monotonic()
    at['due'] = start + 0.03
    thread.wake()  # asked again at once, not at the end of the idle wait
    while not ran and time.monotonic() < start + 2.0:
        time.sleep(0.005)
    assert len(ran) == 1
    assert 0.03 <= ran[0] - start < 0.15  # on time, well before the 0.2 s idle timeout
