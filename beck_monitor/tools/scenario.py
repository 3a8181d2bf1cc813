"""A scripted mission for the monitor: thrust ramps past flutter while the payload moves.

Publishes ``thrust`` (std_msgs/Float64, N) and ``payload`` (geometry_msgs/Inertia) at a fixed
rate, then exits. With the default vehicle (critical thrust about 610 kN, flutter) the script
goes: thrust ramps from 0 to ``peak_thrust`` over the first 70 % of the run while the payload
moves aft in steps; the payload is released (mass 0) at 75 %; the thrust is held, then ramps back
to 0 over the last 20 %.
"""

from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import Inertia
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from std_msgs.msg import Float64

USAGE = """usage: scenario [-h] [--ros-args ...]

A scripted mission for the beck_monitor node: thrust ramps from 0 to peak_thrust and back
while the payload moves aft in steps and is released, published on thrust and payload once a
monitor listens (exit status 1 when none does within wait_timeout).

  ros2 run beck_monitor scenario --ros-args -p peak_thrust:=8.0e5 -p duration:=14.0

Parameters (ROS, after --ros-args): duration (s), rate (Hz), peak_thrust (N), payload_mass
(kg), start_position and end_position (m from the clamped end), position_step (m),
min_subscribers, wait_timeout (s)."""


class Scenario(Node):
    """Publishes the scripted thrust and payload; ``done`` turns true at the end.

    Parameters
    ----------
    **kwargs
        Forwarded to ``rclpy.node.Node``.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('beck_scenario', **kwargs)
        self.duration = self.declare_parameter('duration', 14.0).value  # s
        rate = self.declare_parameter('rate', 50.0).value  # Hz
        self.peak_thrust = self.declare_parameter('peak_thrust', 8.0e5).value  # N
        self.mass = self.declare_parameter('payload_mass', 60.0).value  # kg
        self.start_position = self.declare_parameter('start_position', 3.0).value  # m
        self.end_position = self.declare_parameter('end_position', 5.0).value  # m
        # A payload on a winch moves in steps; each step costs the monitor one model rebuild.
        self.position_step = self.declare_parameter('position_step', 0.25).value  # m
        self.min_subscribers = self.declare_parameter('min_subscribers', 1).value
        self.wait_timeout = self.declare_parameter('wait_timeout', 15.0).value  # s

        self._thrust_pub = self.create_publisher(Float64, 'thrust', 10)
        self._payload_pub = self.create_publisher(Inertia, 'payload', 10)
        self._created = self.get_clock().now()
        self._started = None
        self.done = False
        self.gave_up = False
        self.create_timer(1.0 / rate, self._tick)

    def profile(self, t: float) -> tuple[float, float, float]:
        """Thrust (N), payload mass (kg) and position (m) at ``t`` seconds into the mission."""
        d = self.duration
        if t < 0.7 * d:
            thrust = self.peak_thrust * t / (0.7 * d)
        elif t < 0.8 * d:
            thrust = self.peak_thrust
        else:
            thrust = self.peak_thrust * max(0.0, (d - t) / (0.2 * d))
        travel = min(1.0, max(0.0, (t - 0.15 * d) / (0.45 * d)))
        position = self.start_position + travel * (self.end_position - self.start_position)
        if self.position_step > 0.0:
            position = self.start_position + self.position_step * round(
                (position - self.start_position) / self.position_step
            )
        mass = self.mass if t < 0.75 * d else 0.0
        return thrust, mass, position

    def _tick(self) -> None:
        now = self.get_clock().now()
        if self._started is None:
            # Start the clock once the monitor listens, so the ramp is seen from its beginning.
            waited = (now - self._created).nanoseconds * 1e-9
            if self._thrust_pub.get_subscription_count() < self.min_subscribers:
                if waited > self.wait_timeout:
                    self.get_logger().error(
                        f'no subscriber on thrust after {self.wait_timeout:g} s, giving up'
                    )
                    self.done = self.gave_up = True
                return
            self._started = now
            self.get_logger().info(f'mission started: {self.duration:g} s')
        t = (now - self._started).nanoseconds * 1e-9
        if t > self.duration:
            self.done = True
            return
        thrust, mass, position = self.profile(t)
        self._thrust_pub.publish(Float64(data=thrust))
        payload = Inertia(m=mass)
        payload.com.x = position
        self._payload_pub.publish(payload)


def main(args: list[str] | None = None) -> int:
    """Run the scripted mission once and exit (the ``scenario`` executable): 0 when flown
    or interrupted, 1 when no monitor listened in time, 2 on arguments outside --ros-args."""
    own = remove_ros_args(sys.argv if args is None else args)[1:]
    if any(a in ('-h', '--help') for a in own):
        print(USAGE)
        return 0
    if own:
        # rcl would ignore them, and the mission fly on its defaults.
        print(
            f'scenario: error: unrecognized arguments: {" ".join(own)} (its parameters go '
            'after --ros-args: scenario --ros-args -p duration:=20.0)',
            file=sys.stderr,
        )
        return 2
    rclpy.init(args=args)
    node = None
    try:
        node = Scenario()
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        gave_up = node is not None and node.gave_up
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 1 if gave_up else 0


if __name__ == '__main__':
    sys.exit(main())
