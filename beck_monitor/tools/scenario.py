"""A scripted mission for the monitor: thrust ramps past flutter while the payload moves.

Publishes ``thrust`` (std_msgs/Float64, N) and ``payload`` (geometry_msgs/Inertia) at a fixed
rate, then exits. With the default vehicle (critical thrust about 610 kN, flutter) the script
goes: thrust ramps from 0 to ``peak_thrust`` over the first 70 % of the run while the payload
moves aft in steps; the payload is released (mass 0) at 75 %; the thrust is held, then ramps back
to 0 over the last 20 %.
"""

from __future__ import annotations

from typing import Any

from geometry_msgs.msg import Inertia
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float64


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
                    self.done = True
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


def main(args: list[str] | None = None) -> None:
    """Run the scripted mission once and exit (the ``scenario`` executable)."""
    rclpy.init(args=args)
    node = None
    try:
        node = Scenario()
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
