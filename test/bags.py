"""Small rosbag2 files for the tests, written with ``rosbags`` (no ROS needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def typestore() -> Any:
    from rosbags.typesys import get_typestore, Stores

    return get_typestore(Stores.ROS2_JAZZY)


def float64(value: float) -> tuple[str, Any]:
    store = typestore()
    return 'std_msgs/msg/Float64', store.types['std_msgs/msg/Float64'](float(value))


def inertia(mass: float, position: float, rotary_inertia: float = 0.0) -> tuple[str, Any]:
    types = typestore().types
    vector = types['geometry_msgs/msg/Vector3']
    return 'geometry_msgs/msg/Inertia', types['geometry_msgs/msg/Inertia'](
        m=float(mass),
        com=vector(float(position), 0.0, 0.0),
        ixx=0.0,
        ixy=0.0,
        ixz=0.0,
        iyy=float(rotary_inertia),
        iyz=0.0,
        izz=0.0,
    )


def imu(stamp: float, lateral: float, frame_id: str = '') -> tuple[str, Any]:
    """An Imu sample stamped ``stamp`` (s), lateral acceleration ``lateral`` (m/s^2) in
    ``linear_acceleration.y``; orientation and angular velocity marked not measured (REP 145)."""
    import numpy as np

    types = typestore().types
    vector = types['geometry_msgs/msg/Vector3']
    sec, nanosec = divmod(int(round(stamp * 1e9)), 1_000_000_000)
    unmeasured = np.array([-1.0] + [0.0] * 8)
    return 'sensor_msgs/msg/Imu', types['sensor_msgs/msg/Imu'](
        header=types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
            frame_id=frame_id,
        ),
        orientation=types['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0),
        orientation_covariance=unmeasured,
        angular_velocity=vector(0.0, 0.0, 0.0),
        angular_velocity_covariance=unmeasured,
        linear_acceleration=vector(0.0, float(lateral), 0.0),
        linear_acceleration_covariance=np.zeros(9),
    )


def text(value: str) -> tuple[str, Any]:
    return 'std_msgs/msg/String', typestore().types['std_msgs/msg/String'](value)


def write(path: Path, messages: list[tuple[str, float, tuple[str, Any]]], source=None) -> None:
    """A bag at ``path`` of ``(topic, receive time s, (msgtype, message))``, merged in time
    order with every message of the bag ``source`` (if given)."""
    from rosbags.rosbag2 import Reader, Writer

    store = typestore()
    raw: list[tuple[int, str, str, bytes]] = [
        (int(round(t * 1e9)), topic, msgtype, store.serialize_cdr(message, msgtype))
        for topic, t, (msgtype, message) in messages
    ]
    if source is not None:
        with Reader(source) as reader:
            for connection, timestamp, data in reader.messages():
                raw.append((timestamp, connection.topic, connection.msgtype, bytes(data)))
    raw.sort(key=lambda item: item[0])
    with Writer(path, version=9) as writer:
        connections: dict[str, Any] = {}
        for timestamp, topic, msgtype, data in raw:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], timestamp, data)
