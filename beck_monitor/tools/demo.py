"""Watch the monitor fly the scripted mission, then learn the hull's damping: ``make demo``.

Starts the monitor (with config/monitor.yaml and an overlay in the demo's temporary directory
that adds three accelerometers and a short identification window) and, one after the other,
two publishers as child processes: the scenario (thrust ramps past flutter while the payload
moves), then ``simulate --publish``, the vibration of a hull whose damping is not the YAML's
(which has none) at a thrust staircase. The demo listens to their topics and prints a live
table, then a summary: the hull's true critical thrust, the YAML's nominal one, the worst case
over the prior box, and what the monitor identified. DDS stays on this machine. Exits 0 when
both phases ran to their end with the monitor alive and the identification done, non-zero
otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time
from typing import Any, IO

ROW_PERIOD = 0.5  # s between table rows of the mission
VIBRATION_ROW_PERIOD = 1.0  # s between table rows while the hull vibrates
READY_TIMEOUT = 30.0  # s for the monitor to publish its first critical thrust
STOP_TIMEOUT = 5.0  # s a child gets to exit on SIGINT before it is killed
# s for the last identification and its worst case after the vibration ends (a loaded machine).
SETTLE_TIMEOUT = 30.0

# The hull flown in the second phase: its damping differs from the YAML's (none). The critical
# thrust follows the ratio of the two dampings; with both this far from zero, one window of a
# minute bounds the external damping away from zero, so the worst case over the identified
# intervals rises clear of the prior box's (nearer zero the interval reaches zero and the worst
# case stays at the prior's paradox value), while the frequencies still match the model well
# within identification.frequency_tolerance (more damping blurs them).
TRUE_RETARDATION_TIME = 1.5e-4  # s
TRUE_EXTERNAL_DAMPING = 45.0  # N s/m^2
# Thrust staircase (N, s of sample time): two levels in every window (levels of half a window,
# windows a period apart starting with the record), so that each identification sees the
# damping at two thrusts, each piece long enough to identify (100 periods of the lowest mode);
# the last level runs on a little so that the last window fills.
LEVELS = ((2.0e5, 30.0), (3.0e5, 30.0), (2.0e5, 30.0), (3.0e5, 32.0))
SENSORS = (1.5, 4.0, 6.0)  # m from the clamped end
# Hz: the three lowest modes lie below 45 % of it.
SAMPLE_RATE = 100.0
# The record is sent this many times faster than real time: 3 sensors x SAMPLE_RATE x this
# messages a second, which a shared 2-core machine carries with few lost samples (the monitor
# reads them best effort; a lost sample is a gap that cuts a piece of the window).
RATE_FACTOR = 2.0
# s of sample stamps: shorter than the node's defaults (300, 60) so that the demo ends in a
# minute or two; the stamps, not the wall clock, measure the window.
WINDOW = 60.0
PERIOD = 30.0
# The payload the hull vibrates with: the YAML's (the mission's start), restored after the
# mission released it, so that the record and the monitor describe the same hull.
PAYLOAD = (60.0, 3.0)  # kg, m

HEADER = (
    '  time     thrust        payload     critical      worst  identified   margin  state'
    '        window  identification\n'
    '     s         kN         kg @ m           kN         kN          kN                 '
    '         s'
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


def write_overlay(directory: Path) -> Path:
    """Write the demo's parameter overlay (accelerometers, a short window) into ``directory``."""
    path = directory / 'vibration.yaml'
    from beck_monitor.core.params import params_file_text

    values = {
        'vibration.topics': [f'accelerometer_{i}' for i in range(len(SENSORS))],
        'vibration.positions': list(SENSORS),
        'identification.window': WINDOW,
        'identification.period': PERIOD,
    }
    comment = (
        "The demo's overlay on the monitor's parameter file: three accelerometers and an\n"
        'identification window shorter than the defaults, so that the demo ends soon.'
    )
    path.write_text(params_file_text(values, comment))
    return path


@dataclass(frozen=True)
class HullAnswers:
    """The critical thrusts the demo compares the monitor's with, N.

    Attributes
    ----------
    true : float
        Of the hull flown (``TRUE_RETARDATION_TIME``, ``TRUE_EXTERNAL_DAMPING``).
    nominal : float
        Of the parameter file's vehicle (its own damping).
    """

    true: float
    nominal: float


def hull_answers(config: Path) -> HullAnswers:
    """The true and the nominal critical thrust of the vehicle of parameter file ``config``."""
    from beck_monitor.core.params import load_params_file, model_settings_from, vehicle_from
    from beck_monitor.engine.assessment import assess

    values = load_params_file(config)
    vehicle, settings = vehicle_from(values), model_settings_from(values)
    flown = replace(
        vehicle,
        retardation_time=TRUE_RETARDATION_TIME,
        external_damping=TRUE_EXTERNAL_DAMPING,
    )
    return HullAnswers(
        assess(flown, settings, windows=False).critical_thrust,
        assess(vehicle, settings, windows=False).critical_thrust,
    )


def last_window_lead() -> float:
    """How long (s, wall) before the record has been sent the samples that close its last
    identification window arrived at the latest: the record's tail beyond that window, the
    simulator's half second before it exits, and half a period to spare."""
    total = sum(duration for _, duration in LEVELS)
    last_end = WINDOW + PERIOD * math.floor((total - 1.0 / SAMPLE_RATE - WINDOW) / PERIOD)
    return 0.5 + (total - last_end + 0.5 * PERIOD) / RATE_FACTOR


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
        self.critical_identified: float | None = None
        self.diagnostics_at = -math.inf  # time.monotonic() of the last diagnostics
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
        node.create_subscription(
            Float64, 'critical_thrust_identified', self._on_critical_identified, STATE_QOS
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

    def _on_critical_identified(self, msg: Any) -> None:
        self.critical_identified = msg.data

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
                self.diagnostics_at = time.monotonic()

    def row(self, t: float) -> str:
        thrust = '-' if self.thrust is None else f'{self.thrust / 1e3:.1f}'
        payload = '-' if self.payload is None else f'{self.payload[0]:.1f} @ {self.payload[1]:.2f}'
        # NaN: not known (no fresh thrust, no model, the worst case being computed, nothing
        # identified yet).
        critical = _shown(self.critical)
        worst = _shown(self.critical_worst)
        identified = _shown(self.critical_identified)
        margin = '-' if self.margin is None or math.isnan(self.margin) else f'{self.margin:+.3f}'
        window = self.diagnostics.get('vibration_window_s', '-').replace(' of ', '/')
        identification = self.diagnostics.get('identification', '-')
        if identification not in ('-', 'no vibration data', 'too little data'):
            identification += f' ({self.agreement()})'
        return (
            f'{t:6.1f}  {thrust:>9}  {payload:>13}  {critical:>11}  {worst:>9}  '
            f'{identified:>10}  {margin:>7}  {self.state:<11}  {window:>8}  {identification}'
        )

    def agreement(self) -> str:
        """The model's agreement with the hull: the largest relative difference of an
        identified mode frequency from the updated model's, or why it is not known."""
        error = self.diagnostics.get('model_frequency_error')
        if error is None:
            return self.diagnostics.get('identification_message', '-').rstrip('.')
        return f'mode frequencies off the model by {error}'

    def identification_done(self, since: float) -> bool:
        """Whether the diagnostics show an identification whose newest sample arrived at or
        after ``since`` (time.monotonic(), s), with its worst case no longer being computed."""
        age = self.diagnostics.get('identification_age_s')
        if age is None or self.diagnostics.get('identifications', '0') == '0':
            return False
        arrived = self.diagnostics_at - float(age)
        computing = self.diagnostics.get('worst_case_at', '').startswith('being computed')
        return arrived >= since and not computing and not _is_nan(self.critical_worst)

    def vibration_summary(self, answers: HullAnswers, prior_worst: float) -> list[str]:
        """The second phase's lines: what the monitor learnt against what is true."""
        get = self.diagnostics.get
        return [
            f'  true critical     {_kilonewtons(answers.true)} kN (the hull flown: internal '
            f'damping time {TRUE_RETARDATION_TIME:g} s, external damping '
            f'{TRUE_EXTERNAL_DAMPING:g} N s/m^2)',
            f"  nominal critical  {_kilonewtons(answers.nominal)} kN (the parameter file's "
            'damping)',
            f'  prior worst case  {_shown(prior_worst)} kN (over the uncertainty.* ranges, '
            'before identification)',
            f'  identified        {_shown(self.critical_identified)} kN '
            '(critical_thrust_identified, last)',
            f'  worst case        {_shown(self.critical_worst)} kN (critical_thrust_worst, '
            'last: over the identified damping intervals)',
            f'  damping           internal {get("identified_internal_damping_time", "-")}, '
            f'external {get("identified_external_damping", "-")}',
            f'  model agreement   {self.diagnostics.get("identification", "-")}: '
            f'{self.agreement()}',
            f'  identifications   {self.diagnostics.get("identifications", "-")} (window '
            f'{WINDOW:g} s, period {PERIOD:g} s of sample stamps; vibration gaps '
            f'{self.diagnostics.get("vibration_gaps", "-")})',
        ]

    def summary(self) -> str:
        seen = ', '.join(
            f'{state} (first '
            + ('before any thrust' if thrust is None else f'at {thrust / 1e3:.1f} kN')
            + ')'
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


def _is_nan(value: float | None) -> bool:
    return value is None or math.isnan(value)


def _shown(thrust: float | None) -> str:
    """kN with one decimal; '-' when not known (None, NaN), 'inf' when stable throughout."""
    if _is_nan(thrust):
        return '-'
    return 'inf' if math.isinf(thrust) else f'{thrust / 1e3:.1f}'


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
    overlay = write_overlay(log_dir)
    vehicle_file = config or overlay  # the overlay alone: the built-in vehicle
    monitor_command = [sys.executable, '-m', 'beck_monitor.ros', '--ros-args']
    if config is not None:
        monitor_command += ['--params-file', str(config)]
    monitor_command += ['--params-file', str(overlay)]
    scenario_command = [
        sys.executable,
        '-m',
        'beck_monitor.tools.scenario',
        '--ros-args',
        '-p',
        'min_subscribers:=2',
    ]
    vibration_command = [
        sys.executable,
        '-m',
        'beck_monitor.tools.simulate',
        '--params',
        str(vehicle_file),
        '--levels',
        ','.join(f'{thrust:.0f}:{duration:g}' for thrust, duration in LEVELS),
        '--sensors',
        ','.join(f'{x:g}' for x in SENSORS),
        '--rate',
        f'{SAMPLE_RATE:g}',
        '--publish',
        '--rate-factor',
        f'{RATE_FACTOR:g}',
        '--wait-for-subscribers',
        '1',
        '--internal-damping-time',
        f'{TRUE_RETARDATION_TIME:g}',
        '--external-damping',
        f'{TRUE_EXTERNAL_DAMPING:g}',
    ]
    print(
        f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, parameters from '
        f'{config or "built-in defaults"} and {overlay} (accelerometers; identification '
        f'window {WINDOW:g} s, period {PERIOD:g} s of sample stamps, shorter than the '
        f'defaults so that the demo ends soon), child logs in {log_dir}'
    )
    answers = hull_answers(vehicle_file)

    # Ctrl-C as a plain KeyboardInterrupt: the demo stops its children before rclpy goes down.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    from geometry_msgs.msg import Inertia

    node = rclpy.create_node('beck_demo')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    watcher = _Watcher(node)
    payload_pub = node.create_publisher(Inertia, 'payload', 10)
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

        # Two phases, one publisher of thrust at a time: the mission's ramp and the vibration
        # record's staircase would otherwise fight over the thrust topic, and a payload that
        # moves makes a new hull, which starts the identification window again.
        print('phase 1: the scripted mission (thrust past flutter, the payload moves)')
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
        if scenario.process.returncode != 0:
            print(f'the scenario failed; its log:\n{scenario.tail()}', file=sys.stderr)
            status = 1
            return status

        print(
            f'phase 2: the hull vibrates at {", ".join(f"{p / 1e3:g} kN" for p, _ in LEVELS)} '
            f'with the payload of {PAYLOAD[0]:g} kg @ {PAYLOAD[1]:g} m back aboard; its '
            f"damping is not the parameter file's: true critical thrust "
            f'{_kilonewtons(answers.true)} kN, nominal {_kilonewtons(answers.nominal)} kN; '
            f'{len(SENSORS)} accelerometers at {SAMPLE_RATE:g} Hz sent {RATE_FACTOR:g} x '
            'faster than real time (first the record is simulated)'
        )
        payload = Inertia(m=PAYLOAD[0])
        payload.com.x = PAYLOAD[1]
        vibration = _Child('vibration', vibration_command, log_dir)
        children.append(vibration)
        print(HEADER)
        start = time.monotonic()
        next_row = next_payload = start
        prior_worst = math.nan
        ended: float | None = None  # time.monotonic() when the record had been sent
        while ended is None or not watcher.identification_done(ended - last_window_lead()):
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if now >= next_payload:
                # Repeated: the monitor reads the payload best effort; the same one is no change.
                payload_pub.publish(payload)
                next_payload += 0.5
            worst = watcher.critical_worst
            if watcher.diagnostics.get('identifications', '0') == '0' and worst is not None:
                # The worst case before anything was identified: the prior box's.
                prior_worst = worst if not math.isnan(worst) else prior_worst
            if not monitor.running():
                print(f'the monitor died; its log:\n{monitor.tail()}', file=sys.stderr)
                status = 1
                return status
            if ended is None and not vibration.running():
                if vibration.process.returncode != 0:
                    print(f'the vibration failed; its log:\n{vibration.tail()}', file=sys.stderr)
                    status = 1
                    return status
                ended = now
            if ended is not None and now > ended + SETTLE_TIMEOUT:
                shown = {
                    k: v for k, v in watcher.diagnostics.items() if 'identif' in k or 'worst' in k
                }
                print(
                    f'no identification of the last window within {SETTLE_TIMEOUT:g} s; '
                    f'diagnostics: {shown}',
                    file=sys.stderr,
                )
                status = 1
                break
            if now >= next_row:
                print(watcher.row(now - start), flush=True)
                next_row += VIBRATION_ROW_PERIOD
        print(watcher.row(time.monotonic() - start))
        print(watcher.summary())
        print('\n'.join(watcher.vibration_summary(answers, prior_worst)))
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
