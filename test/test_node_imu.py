"""The node reads an accelerometer sample from the serialized ``sensor_msgs/Imu``: the stamp
and ``linear_acceleration.y`` it finds must be what rclpy's own deserialization gives, for
every frame_id length (which moves the doubles' alignment) and any other field's values."""

from __future__ import annotations

import random

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from beck_monitor.ros.node import imu_sample


def _imu(rng: random.Random, frame_length: int) -> Imu:
    msg = Imu()
    msg.header.stamp.sec = rng.randint(0, 2**31 - 1)
    msg.header.stamp.nanosec = rng.randint(0, 999_999_999)
    msg.header.frame_id = 'f' * frame_length
    for vector in (msg.angular_velocity, msg.linear_acceleration):
        vector.x, vector.y, vector.z = (rng.gauss(0.0, 10.0) for _ in range(3))
    msg.orientation.w = rng.random()
    for covariance in (
        msg.orientation_covariance,
        msg.angular_velocity_covariance,
        msg.linear_acceleration_covariance,
    ):
        covariance[rng.randrange(9)] = rng.random()
    return msg


@pytest.mark.parametrize('frame_length', range(0, 20))
def test_stamp_and_lateral_acceleration_are_those_rclpy_deserializes(frame_length):
    rng = random.Random(frame_length)
    for _ in range(20):
        msg = _imu(rng, frame_length)
        stamp, value = imu_sample(serialize_message(msg))
        assert value == msg.linear_acceleration.y
        assert stamp == msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def test_bytes_too_short_for_an_imu_are_refused_not_read():
    raw = serialize_message(_imu(random.Random(0), 4))
    with pytest.raises(Exception):  # noqa: B017 - rclpy's deserialization error, not a number
        imu_sample(raw[: len(raw) - 16])
