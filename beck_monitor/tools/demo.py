"""Watch the monitor fly the scripted mission: ``make demo``.

Starts the monitor (with config/monitor.yaml) and the scenario as child processes, listens to
their topics and prints a live table, then a summary. DDS stays on this machine. Exits 0 when the
mission ran to its end with the monitor alive, non-zero otherwise.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, IO

ROW_PERIOD = 0.5  # s between table rows
READY_TIMEOUT = 30.0  # s for the monitor to publish its first critical thrust
STOP_TIMEOUT = 5.0  # s a child gets to exit on SIGINT before it is killed
HEADER = (
    '  time     thrust        payload     critical   margin  state\n'
    '     s         kN         kg @ m           kN'
)


def params_file() -> Path | None:
    """The monitor's parameter file: the source tree's, else the installed share directory's."""
    source = Path(__file__).resolve().parents[2] / 'config' / 'monitor.yaml'  # beside setup.py
    if source.is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = Path(get_package_share_directory('beck_monitor')) / 'config' / 'monitor.yaml'
    except (ImportError, LookupError, ValueError, OSError):
        # No ament index (OSError: AMENT_PREFIX_PATH unset, as with ROS from PyPI wheels).
        return None
    return installed if installed.is_file() else None


class _Child:
    """A child process whose output goes to a log file, stopped with SIGINT like Ctrl-C."""

    def __init__(self, name: str, command: list[str], log_dir: Path) -> None:
        self.name = name
        self.log_path = log_dir / f'{name}.log'
        self._log: IO[str] = open(self.log_path, 'w')
        self.process = subprocess.Popen(command, stdout=self._log, stderr=subprocess.STDOUT)

    def running(self) -> bool:
        return self.process.poll() is None

    def stop(self, grace: float = 0.0) -> int:
        """Stop the child: wait ``grace`` s, then SIGINT, then kill after STOP_TIMEOUT."""
        if grace > 0.0:
            try:
                self.process.wait(grace)
            except subprocess.TimeoutExpired:
                pass
        if self.running():
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()
        return self.process.returncode

    def tail(self, lines: int = 15) -> str:
        return ''.join(self.log_path.read_text().splitlines(True)[-lines:])


class _Watcher:
    """Subscribes to the monitor's inputs and outputs and keeps what the table needs."""

    def __init__(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Inertia
        from rclpy.qos import qos_profile_sensor_data
        from std_msgs.msg import Float64, String

        from beck_monitor.ros.node import STATE_QOS, STATUS_NAME

        self._status_name = STATUS_NAME
        self.thrust: float | None = None
        self.payload: tuple[float, float] | None = None
        self.critical: float | None = None
        self.critical_worst: float | None = None
        self.min_critical_worst = math.inf
        self.margin: float | None = None
        self.state = 'unknown'
        self.diagnostics: dict[str, str] = {}
        self.max_thrust = -math.inf
        self.min_margin = math.inf
        self.first_seen: dict[str, float | None] = {}
        node.create_subscription(Float64, 'thrust', self._on_thrust, qos_profile_sensor_data)
        node.create_subscription(Inertia, 'payload', self._on_payload, qos_profile_sensor_data)
        node.create_subscription(Float64, 'critical_thrust', self._on_critical, STATE_QOS)
        node.create_subscription(
            Float64, 'critical_thrust_worst', self._on_critical_worst, STATE_QOS
        )
        node.create_subscription(Float64, 'stability_margin', self._on_margin, STATE_QOS)
        node.create_subscription(String, 'stability_state', self._on_state, STATE_QOS)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)

    def _on_thrust(self, msg: Any) -> None:
        self.thrust = msg.data
        self.max_thrust = max(self.max_thrust, msg.data)

    def _on_payload(self, msg: Any) -> None:
        self.payload = (msg.m, msg.com.x)

    def _on_critical(self, msg: Any) -> None:
        self.critical = msg.data

    def _on_critical_worst(self, msg: Any) -> None:
        self.critical_worst = msg.data
        if not math.isnan(msg.data):  # NaN: not known for the configuration of the moment
            self.min_critical_worst = min(self.min_critical_worst, msg.data)

    def _on_margin(self, msg: Any) -> None:
        self.margin = msg.data
        self.min_margin = min(self.min_margin, msg.data)

    def _on_state(self, msg: Any) -> None:
        self.state = msg.data
        self.first_seen.setdefault(msg.data, self.thrust)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name == self._status_name:
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostics['message'] = status.message

    def row(self, t: float) -> str:
        thrust = '-' if self.thrust is None else f'{self.thrust / 1e3:.1f}'
        payload = '-' if self.payload is None else f'{self.payload[0]:.1f} @ {self.payload[1]:.2f}'
        critical = '-' if self.critical is None else f'{self.critical / 1e3:.1f}'
        # NaN: the monitor does not know the margin (no fresh thrust, no model).
        margin = '-' if self.margin is None or math.isnan(self.margin) else f'{self.margin:+.3f}'
        return f'{t:6.1f}  {thrust:>9}  {payload:>13}  {critical:>11}  {margin:>7}  {self.state}'

    def summary(self) -> str:
        seen = ', '.join(
            f'{state} (first at {"-" if thrust is None else f"{thrust / 1e3:.1f}"} kN)'
            for state, thrust in self.first_seen.items()
        )
        return '\n'.join(
            [
                'summary',
                f'  max thrust        {self.max_thrust / 1e3:.1f} kN',
                f'  min margin        {self.min_margin:+.3f}',
                f'  states seen       {seen}',
                f'  worst critical    {_kilonewtons(self.min_critical_worst)} kN (the lowest '
                f'published, over the uncertainty.* ranges)',
                f'  model rebuilds    {self.diagnostics.get("rebuilds", "-")}',
                f'  rejected messages {self.diagnostics.get("rejected_messages", "-")}',
                f'  last diagnostics  {self.diagnostics.get("message", "-")}',
            ]
        )


def _kilonewtons(thrust: float) -> str:
    return '-' if math.isinf(thrust) else f'{thrust / 1e3:.1f}'


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(args: list[str] | None = None) -> int:
    """Run the demo; returns the process exit status."""
    # Before rclpy loads: the demo and its children talk over loopback only, in a domain of
    # their own unless the caller chose one.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    # Ctrl-C and SIGTERM (a CI timeout) both end in the cleanup below, even when the caller
    # started the demo with SIGINT ignored (a background job of a shell script).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    config = params_file()
    log_dir = Path(tempfile.mkdtemp(prefix='beck_monitor_demo_'))
    monitor_command = [sys.executable, '-m', 'beck_monitor.ros.node', '--ros-args']
    if config is not None:
        monitor_command += ['--params-file', str(config)]
    scenario_command = [
        sys.executable,
        '-m',
        'beck_monitor.tools.scenario',
        '--ros-args',
        '-p',
        'min_subscribers:=2',
    ]
    print(
        f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, parameters from '
        f'{config or "built-in defaults"}, child logs in {log_dir}'
    )

    # Ctrl-C as a plain KeyboardInterrupt: the demo stops its children before rclpy goes down.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('beck_demo')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    watcher = _Watcher(node)
    children: list[_Child] = []
    status = 0
    try:
        monitor = _Child('monitor', monitor_command, log_dir)
        children.append(monitor)
        deadline = time.monotonic() + READY_TIMEOUT
        while watcher.critical is None and monitor.running() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        if watcher.critical is None:
            print(f'the monitor did not come up; its log:\n{monitor.tail()}', file=sys.stderr)
            status = 1
            return status
        print(f'monitor ready: critical thrust {watcher.critical / 1e3:.1f} kN')
        scenario = _Child('scenario', scenario_command, log_dir)
        children.append(scenario)
        print(HEADER)
        start = None  # the table's clock starts with the mission's first thrust
        next_row = 0.0
        while scenario.running():
            executor.spin_once(timeout_sec=0.05)
            if not monitor.running():
                print(f'the monitor died; its log:\n{monitor.tail()}', file=sys.stderr)
                status = 1
                return status
            now = time.monotonic()
            if start is None and watcher.thrust is not None:
                start = next_row = now
            if start is not None and now >= next_row:
                print(watcher.row(now - start), flush=True)
                next_row += ROW_PERIOD
        # Let the last state and a diagnostics period arrive before summing up.
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        print(watcher.row(time.monotonic() - (start or time.monotonic())))
        print(watcher.summary())
        if scenario.process.returncode != 0:
            print(f'the scenario failed; its log:\n{scenario.tail()}', file=sys.stderr)
            status = 1
        if not monitor.running():
            print(f'the monitor died; its log:\n{monitor.tail()}', file=sys.stderr)
            status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        print('interrupted', file=sys.stderr)
        status = 130
    finally:
        for child in reversed(children):
            # After Ctrl-C in a terminal the children got SIGINT too; a second one would
            # interrupt their own clean shutdown.
            code = child.stop(grace=2.0 if status == 130 else 0.0)
            if status == 0 and code != 0:
                print(
                    f'{child.name} exited with {code}; its log:\n{child.tail()}', file=sys.stderr
                )
                status = 1
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
