"""End-to-end benchmark of the running node: payload latency, thrust rate, stalls, memory.

Five parts, each against a fresh ``python -m beck_monitor.ros`` process:

1. latency (below): payload -> updated margin, loss, CPU and memory at 1 kHz thrust, run
   twice in one run: without and then with vibration (below), and the two side by side;
2. rate: the highest thrust rate (with payload at 200 Hz) the node takes without losing a
   message, from a ladder of rates; a rate is sustained when every thrust message sent was
   taken (``thrust_messages`` in /diagnostics) and the node counted no gap in the
   publication sequence numbers (``thrust_messages_lost``); then the ladder again up to the
   target (5 kHz) with vibration;
3. stall: the slowest settings the parameter table allows (``model.modes 0``,
   ``model.elements 100``, ``model.p_max 1000``), the deferred window search started by a
   ``~/critical_load`` request, thrust at 200 Hz with a distinct value per message: the
   thrust -> margin latency of every message (until a margin for it or a newer thrust;
   target: all within 20 ms), first without and then during the search (A/B in one run), the
   ``unknown`` states published while thrust was fresh (target none) and the time SIGTERM
   takes in the middle of the search (target 1 s);
4. parameters: thrust at 200 Hz with a distinct value per message while a parameter changes
   every half second (``PARAMETER_STEPS``: element counts not used before, payload, search
   range, a rigid support, a heavy payload, many modes, damping, uncertain ranges): how long
   each parameter request takes to answer (target 20 ms) and the thrust -> margin latency of
   every message through the changes (target 20 ms; a NaN margin while a model is rebuilt on
   the worker is an answer too);
5. soak (not in the default parts; ``--soak-minutes``, default 10): vibration, thrust at
   200 Hz (values 1 N apart, one segment of constant thrust for the identification, each
   naming its margin), a payload change every 150 s (each starts a new identification
   window): the node's RSS every 5 s and the PSS of the node and its engine processes summed
   (where identification runs; each flat, below), the identifications done
   (``identifications`` in /diagnostics), thrust loss and thrust -> margin latency, also in
   the intervals in which an identification ran.

Vibration: three accelerometers (``accelerometer_0..2`` at 1.5, 4.0 and 6.0 m, given to the
node in an overlay params file) at 500 Hz each, 1500 ``sensor_msgs/Imu`` a second, from a
second process (``--publish-vibration``; this process already paces 1 kHz of thrust and
200 Hz of payload and takes the arrivals, and the publisher's CPU is
then measured apart). The samples are a 120 s record of the default vehicle with some damping
(0.1 ms internal damping time, 10 N s/m^2) simulated at the benchmark's thrust
(``beck_monitor.measure.simulate``), published in a loop with stamps 1 s + k / 500 Hz. Parts
latency and rate set ``identification.window`` 10 s and ``identification.period`` 5 s, the
soak 60 s and 20 s; but a payload change starts a new window, so under payload at 200 Hz no
identification runs: the identifications beside the thrust path are the soak's.

The node is started with ``config/monitor.yaml`` less its empty arrays (``vibration.topics:
[]``): ROS reads an empty array in a params file as a parameter without a type, which the
node refuses at start.

Part 1 in detail:

Starts ``python -m beck_monitor.ros --ros-args --params-file config/monitor.yaml`` as a
separate process, on loopback only (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, no static
peers) and on a domain of its own, and drives it from this process for ``--duration`` seconds
(default 20, ``--quick`` 5): ``thrust`` at 1 kHz, a constant THRUST, and ``payload`` at 200 Hz.

How a margin is matched to the payload it answers (no data is encoded in the messages):

- the payload messages cycle through K = 64 distinct positions (same mass, no rotary inertia),
  so every message differs from the one before and, if the node takes it, triggers a rebuild;
- before the run, ``beck_monitor.engine.assessment.assess`` computes, on the vehicle of the same
  config file and with the node's fast path (``windows=False``), the critical thrust of each
  position, hence the margin 1 - THRUST / critical the node must publish for it; an arriving
  ``stability_margin`` (or ``critical_thrust``) value therefore names the position it was
  computed for (nearest, within 1e-9 relative);
- the first margin naming a position different from the previous margin's is the updated
  margin; it answers the latest payload message with that position sent before its arrival.
  This is exact while the latency is below K / 200 Hz = 320 ms (beyond that the attribution
  could alias to a later message and understate the latency; any latency above 250 ms is
  flagged). Payload messages whose position never appears were skipped (the node keeps only
  the newest payload and paces its rebuilds, so a stream faster than it cannot queue up).

Two latency figures are printed: per answered payload message, and per sent message the time
until the published margin reflects it *or a newer payload* (the staleness of the output; this
one also counts messages the node skipped). Times are ``time.perf_counter`` in this process;
the margins and critical thrusts are taken on a wait-set thread of their own
(``beck_monitor.ros.inputs``), so that their arrival times do not queue behind this process's
executor.
Where the time of an answer went comes from the DDS stamps of the margin (its source and
reception stamps, system clock): payload sent -> margin written (the payload's delivery and
the node's work), written -> received by this process's middleware, received -> taken; the
five slowest answers are printed so split. The CPU time the hypervisor gave to others during
the run (``steal`` in /proc/stat) is printed too: on a shared virtual machine it moves the
tail more than anything the node does.

Messages: the node counts the thrust messages it takes (``thrust_messages`` in /diagnostics)
and the ones lost before it (``thrust_messages_lost``, gaps in the publication sequence
numbers); no loss means every thrust sent was taken. The CPU time of the node
(``/proc/PID/stat``) and of this process over the run are printed too, with the load average:
on a busy machine the node loses thrust for want of a core.

Memory: VmRSS of the node every 0.5 s, VmHWM at the end; flat means the RSS grows by at most
2 MiB from the first quarter of the run (a warm-up: allocator, caches) to its end; the growth
from the very start is printed too. The soak's inputs repeat every two payload periods, and
the node's live memory with them (its glibc returns large blocks), so there flat compares the
highest RSS of the last cycle with that of the cycle before it. The soak samples the engine
processes too (the forkserver and what it forks, the resource tracker): their PSS summed with
the node's (shared pages counted once), flat by the same rule on the median of each cycle's
samples (one sample that catches an identification in flight is its arrays, not growth).

Usage: ``python bench/latency.py [--quick] [--duration S] [--parts latency,rate,stall,soak]
[--soak-minutes N]``.
"""

from __future__ import annotations

import argparse
import bisect
from collections.abc import Sequence
import gc
import math
import os
from pathlib import Path
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config' / 'monitor.yaml'
THRUST = 300e3  # N, constant compression, well inside the stable range
THRUST_HZ = 1000.0
PAYLOAD_HZ = 200.0
STATUS_NAME = '/beck_monitor: stability'
RATES = (1000.0, 2000.0, 3000.0, 5000.0, 7000.0, 10000.0, 15000.0, 20000.0)  # Hz, part 2
RATE_TARGET = 5000.0
STALL_ARGS = ('-p', 'model.modes:=0', '-p', 'model.elements:=100', '-p', 'model.p_max:=1000.0')
# Part 4: each a parameter set request, half a second apart.
PARAMETER_STEPS = (
    ('model.elements', 87),
    ('model.elements', 71),
    ('model.elements', 53),
    ('payload.mass', 80.0),
    ('model.p_max', 200.0),
    ('model.elements', 40),
    # Undamped rebuilds far from a millisecond: a rigid support, a heavy payload, many modes.
    ('support.rigid', True),
    ('payload.mass', 5000.0),
    ('model.modes', 48),
    ('payload.mass', 60.0),
    ('vehicle.internal_damping_time', 0.0001),
    ('uncertainty.payload_mass_max', 90.0),
    ('model.modes', 12),
    ('payload.position', 4.0),
)
# Part freeze: the node's process stopped this long, this far into a run of this length (s).
FREEZE_S = 0.15
FREEZE_AT_S = 3.0
FREEZE_RUN_S = 6.0
STALL_HZ = 200.0
STALL_TARGET_MS = 20.0
SIGNAL_TARGET_S = 1.0
POSITIONS = tuple(2.0 + 0.03 * i for i in range(64))  # m, none equal to the initial 3.0
PAYLOAD_MASS = 60.0
SAMPLE_PERIOD = 0.5
ALIAS_WARN = 0.25  # s
P99_TARGET_MS = 5.0
# The wake-up probe: a sleeper at the lowest real-time priority, every 10 ms (about 0.3 % of
# a core, so that it takes from the node as little as it can), beside each latency run.
PROBE_PERIOD_S = 0.01
FLAT_BYTES = 2 * 1024 * 1024
# Vibration beside the thrust: three accelerometers (sensor_msgs/Imu) at 500 Hz each, from a
# record of the default vehicle with some damping, simulated at the benchmark's thrust.
IMU_TOPICS = ('accelerometer_0', 'accelerometer_1', 'accelerometer_2')
IMU_POSITIONS = (1.5, 4.0, 6.0)  # m from the clamped end
IMU_HZ = 500.0
RECORD_S = 120.0  # s of simulated record, published in a loop with increasing stamps
TRUE_DAMPING = {'retardation_time': 1e-4, 'external_damping': 10.0}
# Windows short enough that identifications run during a 20 s measurement, and during a soak.
BENCH_WINDOW = (10.0, 5.0)  # s: identification.window, identification.period
SOAK_WINDOW = (60.0, 20.0)
SOAK_THRUST_HZ = 200.0
SOAK_PAYLOAD_PERIOD = 150.0  # s between payload changes (each starts a new window)
SOAK_SAMPLE_PERIOD = 5.0  # s between RSS samples
SOAK_RESIDUES = 500  # distinct thrust values, 1 N apart


def _proc_kib(pid: int, key: str) -> int | None:
    try:
        with open(f'/proc/{pid}/status') as status:
            for line in status:
                if line.startswith(key + ':'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (parents read from /proc/*/stat): the node and its
    engine processes (the forkserver, the engine processes it forks, the resource tracker)."""
    parents: dict[int, int] = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as stat:
                parents[int(entry)] = int(stat.read().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
    tree, frontier = [pid], [pid]
    while frontier:
        frontier = [child for child, parent in parents.items() if parent in frontier]
        tree += frontier
    return tree


def _pss_kib(pid: int) -> int | None:
    """Proportional set size of ``pid`` (its pages, each shared one divided among its
    sharers), KiB: summed over the processes of a tree it counts the pages forked processes
    share once, as RSS would not."""
    try:
        with open(f'/proc/{pid}/smaps_rollup') as rollup:
            for line in rollup:
                if line.startswith('Pss:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _tree_pss_kib(pid: int) -> tuple[int, int] | None:
    """Summed PSS (KiB) of ``pid``'s tree and the count of its processes; None when the node
    itself cannot be read."""
    sizes = [_pss_kib(p) for p in _descendants(pid)]
    if not sizes or sizes[0] is None:
        return None
    known = [kib for kib in sizes if kib is not None]
    return sum(known), len(known)


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid``, s."""
    try:
        with open(f'/proc/{pid}/stat') as stat:
            fields = stat.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _stolen_seconds() -> float | None:
    """CPU time the hypervisor gave to others so far (steal, /proc/stat), all cores."""
    try:
        with open('/proc/stat') as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return None


class _WakeProbe:
    """How late the machine itself wakes a thread that nothing on it may hold up: on each CPU
    a process pinned there at SCHED_FIFO priority 1 (above every normal thread, the node's
    and this process's included) sleeping ``PROBE_PERIOD_S`` at a time. What delays it is the
    hypervisor taking that virtual CPU (steal) and the kernel, not the node; its lateness is
    a floor under any answer's. One per CPU, because the hypervisor takes one virtual CPU at
    a time: a sleeper on the other would not see it. Without the right to real-time
    scheduling each runs as a normal thread and says so (its lateness then includes the other
    processes' share of the cores)."""

    def __init__(self) -> None:
        self.processes: list[subprocess.Popen] = []

    def start(self, timeout: float = 30.0) -> None:
        self.processes = [
            subprocess.Popen(
                [sys.executable, str(Path(__file__).resolve()), '--wake-probe', str(cpu)],
                cwd=ROOT,
                env=dict(os.environ),
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
                start_new_session=True,
            )
            for cpu in sorted(os.sched_getaffinity(0))
        ]
        # Each interpreter's start costs a core for a few hundred ms: the run starts once
        # they sleep, or its first payloads wait behind them.
        deadline = time.monotonic() + timeout
        for process in self.processes:
            line = _first_line(process, deadline - time.monotonic())
            if line != 'ready':
                print(f'a wake probe did not start (it said {line!r})')

    def stop(self) -> dict:
        """Stop the probes; return their figures together (``p50``, ``p99`` and ``max`` in
        ms, the largest over the CPUs; ``count`` and ``over_1ms`` summed; ``policy``; and
        ``max_per_cpu``), or {} if none gave any."""
        processes, self.processes = self.processes, []
        reports = [r for r in (_interrupted_report(p, 10.0) for p in processes) if r]
        if not reports:
            return {}
        return {
            'p50': max(r['p50'] for r in reports),
            'p99': max(r['p99'] for r in reports),
            'max': max(r['max'] for r in reports),
            'count': sum(r['count'] for r in reports),
            'over_1ms': sum(r['over_1ms'] for r in reports),
            'policy': reports[0]['policy'],
            'max_per_cpu': {r['cpu']: r['max'] for r in reports},
        }


def _first_line(process: subprocess.Popen, timeout: float) -> str:
    """The first line a helper process prints on its stdout (text mode), stripped, or ''
    when none comes within ``timeout`` s."""
    ready, _, _ = select.select([process.stdout], [], [], max(0.0, timeout))
    return process.stdout.readline().strip() if ready else ''


def _interrupted_report(process: subprocess.Popen | None, timeout: float) -> dict:
    """SIGINT to a helper process that prints its report as a JSON line when interrupted
    (killed after ``timeout`` s); the report, or {} if it gave none."""
    import json

    if process is None:
        return {}
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        out, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        out, _ = process.communicate()
    lines = [line for line in (out or '').splitlines() if line.startswith('{')]
    return json.loads(lines[-1]) if lines else {}


def _wake_probe(cpu: int) -> int:
    """The probe process (``_WakeProbe``) on ``cpu``: sleeps to absolute deadlines
    ``PROBE_PERIOD_S`` apart until SIGINT, then prints its lateness figures as one JSON
    line."""
    import json

    try:
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError):
        pass  # the scheduler's choice of CPU, then
    policy = 'SCHED_FIFO 1'
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (AttributeError, OSError) as error:
        policy = f'normal ({type(error).__name__}: no real-time scheduling)'
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    late: list[float] = []
    print('ready', flush=True)
    due = time.monotonic() + PROBE_PERIOD_S
    while not stop.is_set():
        wait = due - time.monotonic()
        if wait > 0.0:
            time.sleep(wait)
        now = time.monotonic()
        late.append((now - due) * 1e3)
        # A deadline missed by whole periods is one late wake-up, not many.
        due = max(due + PROBE_PERIOD_S, now + 0.5 * PROBE_PERIOD_S)
    figures = {
        'count': len(late),
        'p50': _percentile(late, 50.0),
        'p99': _percentile(late, 99.0),
        'max': max(late, default=math.nan),
        'over_1ms': sum(1 for x in late if x > 1.0),
        'policy': policy,
        'cpu': cpu,
    }
    print(json.dumps(figures), flush=True)
    return 0


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, math.ceil(q / 100.0 * len(ordered)) - 1))
    return ordered[index]


def _match(value: float, table: list[tuple[float, int]]) -> int | None:
    """Index whose expected value is nearest ``value`` within 1e-9 relative, else None."""
    best = min(table, key=lambda entry: abs(entry[0] - value))
    if abs(best[0] - value) <= 1e-9 * max(1.0, abs(value)):
        return best[1]
    return None


def _verdict(ok: bool) -> str:
    return 'PASS' if ok else 'MISS'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='5 s run')
    parser.add_argument('--duration', type=float, default=None, help='seconds (default 20)')
    parser.add_argument(
        '--parts',
        default='latency,rate,stall,parameters',
        help='comma-separated parts to run (default all)',
    )
    parser.add_argument(
        '--soak-minutes', type=float, default=10.0, help='length of part soak (default 10)'
    )
    parser.add_argument('--profile', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--publish-vibration', default=None, help=argparse.SUPPRESS)
    parser.add_argument('--wake-probe', type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument(
        '--no-probe',
        action='store_true',
        help='part latency without the real-time sleeper beside it (an A/B of its own cost)',
    )
    args, _ = parser.parse_known_args(argv)
    if args.profile:
        return 0  # run.py forwards engine.py's --profile; nothing to profile here
    if args.soak_minutes <= 0.0 or not math.isfinite(args.soak_minutes):
        print(f'--soak-minutes must be > 0, got {args.soak_minutes!r}', file=sys.stderr)
        return 2
    duration = args.duration if args.duration is not None else (5.0 if args.quick else 20.0)
    parts = args.parts.split(',')
    unknown = sorted(set(parts) - {'latency', 'rate', 'stall', 'parameters', 'soak', 'freeze'})
    if unknown:
        print(f'--parts: no part {unknown[0]!r}', file=sys.stderr)
        return 2

    # Loopback only, a domain of our own: set before rclpy is imported.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_STATIC_PEERS'] = ''
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    if args.publish_vibration is not None:
        return _vibration_publisher(args.publish_vibration)
    if args.wake_probe is not None:
        return _wake_probe(args.wake_probe)
    import rclpy

    rclpy.init(args=[])
    status = 0
    scratch = tempfile.TemporaryDirectory(prefix='beck_latency_')
    try:
        record = None
        if {'latency', 'rate', 'soak', 'freeze'} & set(parts):
            record = _vibration_record(Path(scratch.name))
        if 'latency' in parts:
            probe = not args.no_probe
            quiet, quiet_status = _latency_part(duration, probe=probe)
            loud, loud_status = _latency_part(
                duration, _Vibration(record, Path(scratch.name), BENCH_WINDOW), probe=probe
            )
            status |= quiet_status | loud_status
            _print_ab(quiet, loud)
        if 'rate' in parts:
            status |= _rate_part(2.0 if args.quick else 4.0)
            status |= _rate_part(
                2.0 if args.quick else 4.0, _Vibration(record, Path(scratch.name), BENCH_WINDOW)
            )
        if 'freeze' in parts:
            status |= _freeze_part(_Vibration(record, Path(scratch.name), BENCH_WINDOW))
        if 'stall' in parts:
            status |= _stall_part(5.0 if args.quick else 10.0)
        if 'parameters' in parts:
            status |= _parameters_part()
        if 'soak' in parts:
            status |= _soak_part(
                60.0 * args.soak_minutes, _Vibration(record, Path(scratch.name), SOAK_WINDOW)
            )
    finally:
        rclpy.try_shutdown()
        scratch.cleanup()
    return status


def _latency_part(
    duration: float, vibration: _Vibration | None = None, probe: bool = True
) -> tuple[dict, int]:
    """Part 1: payload -> updated margin latency, loss, CPU and memory; with ``vibration``,
    three accelerometers stream beside thrust and payload. Returns the figures and a status."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Inertia
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        qos_profile_sensor_data,
        QoSProfile,
        ReliabilityPolicy,
    )
    from std_msgs.msg import Float64

    from beck_monitor.core import params
    from beck_monitor.engine.assessment import assess
    from beck_monitor.ros.inputs import InputThread, unserved

    print()
    print(
        f'# Node latency benchmark ({duration:g} s, thrust {THRUST_HZ:g} Hz, payload '
        f'{PAYLOAD_HZ:g} Hz, {"with " + vibration.describe() if vibration else "no vibration"},'
        f' domain {os.environ["ROS_DOMAIN_ID"]}, loopback only)'
    )

    # Expected outputs of every payload the run sends (and of the initial one, index -1).
    values = params.load_params_file(CONFIG)
    vehicle = params.vehicle_from(values)
    settings = params.model_settings_from(values)
    start = time.perf_counter()
    critical = {-1: assess(vehicle, settings, windows=False).critical_thrust}
    for k, position in enumerate(POSITIONS):
        critical[k] = assess(
            vehicle.with_payload(mass=PAYLOAD_MASS, position=position, rotary_inertia=0.0),
            settings,
            windows=False,
        ).critical_thrust
    build_ms = 1e3 * (time.perf_counter() - start) / len(critical)
    margin_table = [(1.0 - THRUST / c, k) for k, c in critical.items()]
    critical_table = [(c, k) for k, c in critical.items()]
    print(
        f'precomputed {len(critical)} configurations in this process, {build_ms:.1f} ms '
        f'per rebuild (critical thrust {min(critical.values()):.0f} to '
        f'{max(critical.values()):.0f} N)'
    )

    log = tempfile.TemporaryFile(mode='w+')
    sleeper = _WakeProbe()
    monitor = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'beck_monitor.ros',
            '--ros-args',
            '--params-file',
            str(CONFIG),
            *(vibration.arguments() if vibration else ()),
        ],
        cwd=ROOT,
        env=dict(os.environ),
        stdout=log,
        stderr=subprocess.STDOUT,
    )

    margins: list[tuple[float, float]] = []
    # Per margin, its DDS source and reception stamps (system clock) on this time line.
    margin_stamps: list[tuple[float, float]] = []
    criticals: list[tuple[float, float]] = []
    diagnostics: list[tuple[float, dict[str, str]]] = []
    node = rclpy.create_node(f'beck_latency_bench_{os.getpid()}')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    readers = None
    status = 0
    try:
        reliable = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10000,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10000,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        thrust_pub = node.create_publisher(Float64, 'thrust', qos_profile_sensor_data)
        payload_pub = node.create_publisher(Inertia, 'payload', qos_profile_sensor_data)

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for entry in msg.status:
                if entry.name == STATUS_NAME:
                    diagnostics.append(
                        (time.perf_counter(), {kv.key: kv.value for kv in entry.values})
                    )

        # The outputs timed are taken on a wait-set thread of their own (the node's input
        # thread, beck_monitor.ros.inputs), so that their arrival times do not queue behind
        # this process's executor, which waits on every entity on every message.
        group = unserved()
        offset = time.perf_counter() - 1e-9 * time.time_ns()

        def on_margin(msg: Float64, info: dict) -> None:
            margins.append((time.perf_counter(), msg.data))
            margin_stamps.append(
                (
                    1e-9 * info['source_timestamp'] + offset,
                    1e-9 * info['received_timestamp'] + offset,
                )
            )

        margin_sub = node.create_subscription(
            Float64, 'stability_margin', on_margin, reliable, callback_group=group
        )
        critical_sub = node.create_subscription(
            Float64,
            'critical_thrust',
            lambda msg: criticals.append((time.perf_counter(), msg.data)),
            latched,
            callback_group=group,
        )
        readers = InputThread(
            node.context, [margin_sub, critical_sub], [True, False], 'latency readers'
        )
        node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
        thread.start()
        readers.start()

        # Discovery both ways, then the node's initial model (the latched critical thrust).
        deadline = time.perf_counter() + 60.0
        while not (
            thrust_pub.get_subscription_count()
            and payload_pub.get_subscription_count()
            and margin_sub.get_publisher_count()
            and critical_sub.get_publisher_count()
            and criticals
            and diagnostics
        ):
            if monitor.poll() is not None or time.perf_counter() > deadline:
                log.seek(0)
                print(
                    'monitor did not come up (exit code '
                    f'{monitor.poll()}); its output:\n{log.read()[-3000:]}'
                )
                return {}, 1
            time.sleep(0.05)
        if vibration is not None and not vibration.start():
            return {}, 1
        rebuilds_before = int(diagnostics[-1][1].get('rebuilds', '0'))
        taken_before = int(diagnostics[-1][1].get('thrust_messages', '0'))
        print(f'monitor pid {monitor.pid} discovered and ready')

        rss: list[tuple[float, int]] = []
        payload_sends: list[list[float]] = [[] for _ in POSITIONS]
        payload_log: list[tuple[float, int]] = []
        thrust_sent = 0
        thrust_msg = Float64(data=THRUST)
        payload_msgs = _inertias(POSITIONS)
        if probe:
            sleeper.start()
        cpu_start = _cpu_seconds(monitor.pid)
        stolen_start = _stolen_seconds()
        publisher_start = vibration.cpu() if vibration else None
        own_start = time.process_time()
        # No collection in this process while it paces and stamps: a full one over the
        # arrivals gathered so far stopped its sends for up to 90 ms, which the node's
        # latency then carried (the node took no thrust at all meanwhile).
        gc.freeze()
        gc.disable()
        t0 = time.perf_counter()
        t_end = t0 + duration
        next_thrust = next_payload = next_sample = t0
        now = t0
        while now < t_end:
            if now >= next_sample:
                kib = _proc_kib(monitor.pid, 'VmRSS')
                if kib is not None:
                    rss.append((now - t0, kib))
                next_sample += SAMPLE_PERIOD
            if now >= next_thrust:
                thrust_pub.publish(thrust_msg)
                thrust_sent += 1
                next_thrust += 1.0 / THRUST_HZ
                if now - next_thrust > 0.01:  # fell behind: no burst to catch up
                    next_thrust = now
            if now >= next_payload:
                k = len(payload_log) % len(POSITIONS)
                sent = time.perf_counter()
                payload_pub.publish(payload_msgs[k])
                payload_sends[k].append(sent)
                payload_log.append((sent, k))
                next_payload += 1.0 / PAYLOAD_HZ
                if now - next_payload > 0.01:
                    next_payload = now
            wait = min(next_thrust, next_payload, next_sample) - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            now = time.perf_counter()
        t_stop = time.perf_counter()
        gc.enable()
        gc.unfreeze()  # the part runs twice in one invocation
        cpu_stop = _cpu_seconds(monitor.pid)
        stolen_stop = _stolen_seconds()
        woken = sleeper.stop()
        publisher_stop = vibration.cpu() if vibration else None
        published = vibration.stop() if vibration else {}  # before the count of samples taken
        own_cpu = time.process_time() - own_start
        load = os.getloadavg()[0]
        # Let the backlog drain, then take a periodic /diagnostics (1 s period).
        time.sleep(0.5)
        count = len(diagnostics)
        drain_deadline = time.perf_counter() + 3.0
        while len(diagnostics) == count and time.perf_counter() < drain_deadline:
            time.sleep(0.05)
        kib = _proc_kib(monitor.pid, 'VmRSS')
        if kib is not None:
            rss.append((time.perf_counter() - t0, kib))
        hwm = _proc_kib(monitor.pid, 'VmHWM')
        final = diagnostics[-1][1] if diagnostics else {}
    finally:
        sleeper.stop()
        if vibration is not None:
            vibration.stop()
        if monitor.poll() is None:
            monitor.send_signal(signal.SIGINT)
        try:
            code = monitor.wait(timeout=15)
        except subprocess.TimeoutExpired:
            monitor.kill()
            code = monitor.wait()
            status = 1
        if readers is not None:
            readers.stop()
        executor.shutdown()
        node.destroy_node()

    # Updated margins: the first margin of each new configuration after the run started.
    def changes(arrivals: list[tuple[float, float]], table) -> tuple[list, int]:
        """(arrival, configuration, index in ``arrivals``) of each change, and the count of
        values matching no configuration."""
        events, previous, unmatched = [], None, 0
        for index, (arrival, value) in enumerate(arrivals):
            if math.isnan(value):  # not known (before the first thrust): not a configuration
                continue
            k = _match(value, table)
            if k is None:
                unmatched += 1
                continue
            if k != previous and arrival >= t0 and k >= 0:
                events.append((arrival, k, index))
            previous = k
        return events, unmatched

    def latencies(events) -> list[tuple[float, int, float, int]]:
        """(arrival, index of the payload message answered, latency, index of the output)
        per event."""
        result = []
        for arrival, k, index in events:
            sends = payload_sends[k]
            i = bisect.bisect_right(sends, arrival) - 1
            if i >= 0:
                result.append((arrival, i * len(POSITIONS) + k, arrival - sends[i], index))
        return result

    margin_events, margin_unmatched = changes(margins, margin_table)
    critical_events, _ = changes(criticals, critical_table)
    answers = latencies(margin_events)
    margin_lat = [latency for _, _, latency, _ in answers]
    critical_lat = [latency for _, _, latency, _ in latencies(critical_events)]
    answered = [j for _, j, _, _ in answers]
    out_of_order = sum(1 for a, b in zip(answered, answered[1:]) if b <= a)
    # Staleness: for each sent payload, until a margin answers it or a newer one.
    staleness, pending = [], 0
    for arrival, j, _, _ in answers:
        while pending <= j:
            staleness.append(arrival - payload_log[pending][0])
            pending += 1
    never = len(payload_log) - pending

    ms = [1e3 * x for x in margin_lat]
    p50, p99, worst = _percentile(ms, 50), _percentile(ms, 99), max(ms, default=math.nan)
    stale_ms = [1e3 * x for x in staleness]
    sent_payloads = len(payload_log)
    elapsed = t_stop - t0
    print(
        f'sent {thrust_sent} thrust ({thrust_sent / elapsed:.0f} Hz) and {sent_payloads} '
        f'payload ({sent_payloads / elapsed:.0f} Hz) messages in {elapsed:.2f} s'
    )
    print()
    print(
        'payload -> updated margin latency, answered payload messages '
        f'({len(ms)} of {sent_payloads}, {sent_payloads - len(ms)} never answered):'
    )
    print(
        f'  p50 {p50:.2f} ms   p99 {p99:.2f} ms   max {worst:.2f} ms   '
        f'target p99 <= {P99_TARGET_MS:g} ms: {_verdict(p99 <= P99_TARGET_MS)}'
    )
    crit_ms = [1e3 * x for x in critical_lat]
    print(
        f'  (critical_thrust: p50 {_percentile(crit_ms, 50):.2f} ms, p99 '
        f'{_percentile(crit_ms, 99):.2f} ms, {len(crit_ms)} updates)'
    )
    print(
        f'payload -> margin reflecting it or a newer payload, every sent message '
        f'({len(stale_ms)}; {never} at the end never reflected):'
    )
    longest = max(range(len(stale_ms)), key=stale_ms.__getitem__, default=None)
    print(
        f'  p50 {_percentile(stale_ms, 50):.2f} ms   p99 {_percentile(stale_ms, 99):.2f} ms'
        f'   max {max(stale_ms, default=math.nan):.2f} ms'
        + ('' if longest is None else f' (sent {payload_log[longest][0] - t0:.2f} s into the run)')
    )
    _print_legs(answers, payload_sends, margin_stamps)
    if worst > 1e3 * ALIAS_WARN:
        print(
            f'  WARNING: latency above {1e3 * ALIAS_WARN:.0f} ms; attribution may alias '
            f'(K / {PAYLOAD_HZ:g} Hz = {1e3 * len(POSITIONS) / PAYLOAD_HZ:.0f} ms)'
        )
    if out_of_order or margin_unmatched:
        print(
            f'  note: {out_of_order} out-of-order attributions, {margin_unmatched} margins '
            'matching no precomputed configuration'
        )

    rebuilds_after = int(final.get('rebuilds', rebuilds_before))
    rebuilds = rebuilds_after - rebuilds_before
    run_margins = sum(1 for arrival, _ in margins if arrival >= t0)
    # While thrust streams (after it stops, the margin turns NaN once the thrust is stale).
    unknown_margins = sum(
        1 for arrival, value in margins if t0 <= arrival <= t_stop and math.isnan(value)
    )
    print()
    print(
        f'node rebuilds {rebuilds} for {sent_payloads} payload messages '
        f'({sent_payloads - rebuilds} payload messages skipped); last rebuild '
        f'{final.get("last_rebuild_ms", "?")} ms'
    )
    taken, lost = None, final.get('thrust_messages_lost', '?')
    if 'thrust_messages' in final:
        taken = int(final['thrust_messages']) - taken_before
        print(
            f'thrust messages taken by the node {taken} of {thrust_sent}, lost before it '
            f'(sequence gaps) {lost}   target no loss: '
            f'{_verdict(taken == thrust_sent and lost == "0")}'
        )
    # Thrust that queued up is taken in one callback and answered once, so a margin per
    # thrust message is not expected; each rebuild publishes one more.
    print(
        f'margins received {run_margins} (one per thrust callback and per rebuild), NaN '
        f'(unknown) among them {unknown_margins}   target none: '
        f'{_verdict(unknown_margins == 0)}'
    )
    node_cpu = math.nan
    if cpu_start is not None and cpu_stop is not None:
        node_cpu = 100.0 * (cpu_stop - cpu_start) / elapsed
        print(
            f'CPU during the run: node {node_cpu:.0f} %, this process '
            f'{100.0 * own_cpu / elapsed:.0f} % of one core ({os.cpu_count()} cores, load '
            f'average {load:.2f} at the end)'
        )
    stolen = math.nan
    if stolen_start is not None and stolen_stop is not None:
        stolen = 100.0 * (stolen_stop - stolen_start) / elapsed
        print(f'CPU taken by the hypervisor (steal) during the run: {stolen:.0f} % of one core')
    probe_p99 = woken.get('p99', math.nan)
    if woken:
        print(
            f'the machine itself woke a sleeper on each CPU ({woken["policy"]}, every '
            f'{PROBE_PERIOD_S * 1e3:g} ms, {woken["count"]} wake-ups) late by p50 / p99 / max '
            f'{woken["p50"]:.2f} / {woken["p99"]:.2f} / {woken["max"]:.2f} ms (the largest '
            'of the CPUs; max per CPU '
            + ', '.join(f'{cpu}: {m:.2f}' for cpu, m in sorted(woken['max_per_cpu'].items()))
            + f'), {woken["over_1ms"]} times by more than 1 ms'
        )
    publisher_cpu = math.nan
    if vibration is not None:
        if publisher_start is not None and publisher_stop is not None:
            publisher_cpu = 100.0 * (publisher_stop - publisher_start) / elapsed
        _print_vibration(final, published, publisher_cpu)
    print(
        f'node rejected (from /diagnostics): thrust {final.get("rejected_thrust", "?")}, '
        f'payload {final.get("rejected_payload", "?")}, parameters '
        f'{final.get("rejected_parameters", "?")}'
    )

    print()
    if rss:
        first, last = rss[0][1], rss[-1][1]
        warm = next(kib for t, kib in rss if t >= duration / 4.0 or (t, kib) == rss[-1])
        peak = max(kib for _, kib in rss)
        flat = (last - warm) * 1024 <= FLAT_BYTES
        print(
            f'node memory: RSS start {first / 1024:.1f} MiB, end {last / 1024:.1f} MiB, max '
            f'{peak / 1024:.1f} MiB ({len(rss)} samples every {SAMPLE_PERIOD:g} s); VmHWM '
            f'{(hwm or 0) / 1024:.1f} MiB'
        )
        print(
            f'  growth {(last - first) / 1024:+.1f} MiB from the start, '
            f'{(last - warm) / 1024:+.1f} MiB after the first quarter   target flat '
            f'(<= 2 MiB after the first quarter): {_verdict(flat)}'
        )
        trace = ' '.join(f'{kib / 1024:.1f}' for _, kib in rss[:: max(1, len(rss) // 10)])
        print(f'  RSS trace (MiB): {trace}')
    else:
        print('node memory: no samples (/proc not readable)')
    print(f'monitor stopped with SIGINT, exit code {code}')
    if code not in (0, -signal.SIGINT):
        log.seek(0)
        print(log.read()[-2000:])
        status = 1
    summary = {
        'p50': p50,
        'p99': p99,
        'max': worst,
        'answered': f'{len(ms)} of {sent_payloads}',
        'thrust': f'{taken} of {thrust_sent}, lost {lost}',
        'thrust_ok': taken == thrust_sent and lost == '0',
        'node_cpu': node_cpu,
        'publisher_cpu': publisher_cpu,
        'load': load,
        'stolen': stolen,
        'probe_p99': probe_p99,
        'rss': f'{rss[0][1] / 1024:.1f} -> {rss[-1][1] / 1024:.1f} MiB' if rss else '?',
        'identifications': final.get('identifications', '-'),
        'vibration': (
            f'{final.get("vibration_samples", "?")} of {published.get("sent", "?")}'
            if vibration
            else '-'
        ),
    }
    return summary, status


def _print_legs(answers, payload_sends, stamps) -> None:
    """Where the time of each answer went, from the margin's DDS stamps: payload sent ->
    margin written by the node (the payload's delivery and the node's work), written ->
    received by this process's middleware (the margin's delivery), received -> taken here."""
    legs = []
    for arrival, j, latency, index in answers:
        source, received = stamps[index]
        sent = payload_sends[j % len(POSITIONS)][j // len(POSITIONS)]
        legs.append((latency, source - sent, received - source, arrival - received))
    if not legs:
        return
    names = ('payload sent -> margin written', 'written -> received here', 'received -> taken')
    parts = []
    for name, column in zip(names, list(zip(*legs))[1:]):
        ms = [1e3 * x for x in column]
        parts.append(
            f'{name} {_percentile(ms, 50):.2f} / {_percentile(ms, 99):.2f} / {max(ms):.2f}'
        )
    print('  of which (p50 / p99 / max, ms): ' + ', '.join(parts))
    slow = sorted(legs, reverse=True)[:5]
    print(
        '  slowest: '
        + '; '.join(
            f'{1e3 * total:.1f} = {1e3 * a:.1f} + {1e3 * b:.1f} + {1e3 * c:.1f}'
            for total, a, b, c in slow
        )
    )


def _print_vibration(final: dict[str, str], published: dict, publisher_cpu: float) -> None:
    """The accelerometer figures of a run: samples sent and taken, identifications."""
    sent = published.get('sent', '?')
    print(
        f'vibration: {sent} Imu messages sent ({published.get("rate_hz", math.nan):.0f} /s, '
        f'publisher process CPU {publisher_cpu:.0f} %), node took '
        f'{final.get("vibration_samples", "?")} (late {final.get("vibration_late", "?")}, '
        f'duplicated {final.get("vibration_duplicated", "?")}, gaps '
        f'{final.get("vibration_gaps", "?")}, restarts {final.get("vibration_restarts", "?")}, '
        f'rejected {final.get("rejected_vibration", "?")})'
    )
    print(
        f'identifications done {final.get("identifications", "?")}; window '
        f'{final.get("vibration_window_s", "?")} s; state {final.get("identification", "?")}'
        f' ({final.get("identification_message", "")})'
    )


def _print_ab(quiet: dict, loud: dict) -> None:
    """Part 1 without and with vibration side by side."""
    if not quiet or not loud:
        return
    print()
    print('# Payload -> margin and thrust, without and with vibration (same run)')
    print(f'| figure | without | with 3 x {IMU_HZ:g} Hz Imu |')
    print('|---|---:|---:|')
    rows = (
        ('payload -> margin p50 / p99 / max, ms', lambda r: _ms3(r)),
        ('payload messages answered', lambda r: r['answered']),
        ('thrust messages taken', lambda r: r['thrust']),
        ('node CPU, % of one core', lambda r: f'{r["node_cpu"]:.0f}'),
        ('vibration publisher CPU, % of one core', lambda r: f'{r["publisher_cpu"]:.0f}'),
        ('Imu samples taken of sent', lambda r: r['vibration']),
        ('identifications during the run', lambda r: r['identifications']),
        ('node RSS', lambda r: r['rss']),
        ('load average at the end', lambda r: f'{r["load"]:.2f}'),
        ('CPU taken by the hypervisor, % of one core', lambda r: f'{r["stolen"]:.0f}'),
        ('a real-time sleeper woken late, p99 ms', lambda r: f'{r["probe_p99"]:.2f}'),
    )
    for label, cell in rows:
        print(f'| {label} | {cell(quiet)} | {cell(loud)} |')
    both = all(r['p99'] <= P99_TARGET_MS and r['thrust_ok'] for r in (quiet, loud))
    print(f'p99 <= {P99_TARGET_MS:g} ms and no thrust lost, both runs: {_verdict(both)}')


def _ms3(r: dict) -> str:
    return f'{r["p50"]:.2f} / {r["p99"]:.2f} / {r["max"]:.2f}'


class _Session:
    """A monitor process and this process's node talking to it, spun on a thread."""

    def __init__(self, *arguments: str, env: dict[str, str] | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.log = tempfile.TemporaryFile(mode='w+')
        self.monitor = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'beck_monitor.ros',
                '--ros-args',
                '--params-file',
                str(CONFIG),
                *arguments,
            ],
            cwd=ROOT,
            env={**os.environ, **(env or {})},
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.node = rclpy.create_node(f'beck_latency_bench_{os.getpid()}')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.diagnostics: list[dict[str, str]] = []
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)

    def start(self, ready, diagnostics: bool = True) -> bool:
        """Spin, and wait until ``ready()`` (discovery, the initial model) and, with
        ``diagnostics``, a first /diagnostics, or 60 s."""
        from diagnostic_msgs.msg import DiagnosticArray

        def on_diagnostics(msg) -> None:
            for entry in msg.status:
                if entry.name == STATUS_NAME:
                    self.diagnostics.append({kv.key: kv.value for kv in entry.values})

        self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
        self._thread.start()
        deadline = time.perf_counter() + 60.0
        while not (ready() and (self.diagnostics or not diagnostics)):
            if self.monitor.poll() is not None or time.perf_counter() > deadline:
                self.log.seek(0)
                print(
                    f'monitor did not come up (exit code {self.monitor.poll()}); its '
                    f'output:\n{self.log.read()[-3000:]}'
                )
                return False
            time.sleep(0.05)
        # A full collection over this process's own imports would hold its send and arrival
        # timestamps back, and be counted against the node.
        gc.freeze()
        return True

    def periodic_diagnostics(self, timeout: float = 3.0) -> dict[str, str]:
        """The next /diagnostics (periodic, 1 s) after now, or the last one."""
        count = len(self.diagnostics)
        deadline = time.perf_counter() + timeout
        while len(self.diagnostics) == count and time.perf_counter() < deadline:
            time.sleep(0.05)
        return self.diagnostics[-1] if self.diagnostics else {}

    def stop(self, signum: int = signal.SIGINT) -> tuple[int, float]:
        """Signal the monitor; return its exit code and the seconds it took to end."""
        start = time.perf_counter()
        if self.monitor.poll() is None:
            self.monitor.send_signal(signum)
        try:
            code = self.monitor.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.monitor.kill()
            code = self.monitor.wait()
        seconds = time.perf_counter() - start
        self.executor.shutdown()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        return code, seconds

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read()


def _latched() -> Any:
    """The node's latched outputs with every message kept: a reader that must see each
    margin (rclpy is imported once the environment is set, see main)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=10000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def _watch_outputs(session: _Session) -> tuple[list[tuple[float, float]], list[float]]:
    """The margins (arrival time, value) and critical thrusts ``session``'s node receives."""
    from std_msgs.msg import Float64

    latched = _latched()
    margins: list[tuple[float, float]] = []
    critical: list[float] = []
    session.node.create_subscription(
        Float64,
        'stability_margin',
        lambda m: margins.append((time.perf_counter(), m.data)),
        latched,
    )
    session.node.create_subscription(
        Float64, 'critical_thrust', lambda m: critical.append(m.data), latched
    )
    return margins, critical


def _pace(rates: dict[str, float], send, duration: float) -> dict[str, int]:
    """Call ``send(name, k)`` for the k-th message of each stream at its rate (Hz)."""
    sent = {name: 0 for name in rates}
    t0 = time.perf_counter()
    due = {name: t0 for name in rates}
    now = t0
    while now < t0 + duration:
        for name, rate in rates.items():
            # Behind by a whole message: send the backlog now rather than drop it, so the
            # sent count is the rate's.
            while due[name] <= now:
                send(name, sent[name])
                sent[name] += 1
                due[name] += 1.0 / rate
        wait = min(due.values()) - time.perf_counter()
        if wait > 0.0:
            time.sleep(wait)
        now = time.perf_counter()
    return sent


def _inertias(positions: Sequence[float]) -> list[Any]:
    """Payload messages of PAYLOAD_MASS at each of ``positions`` (m), without rotary inertia."""
    from geometry_msgs.msg import Inertia

    out = []
    for position in positions:
        msg = Inertia(m=PAYLOAD_MASS, iyy=0.0)
        msg.com.x = position
        out.append(msg)
    return out


def _thrust_and_payload(session: _Session) -> tuple[Any, Any]:
    """Publishers on ``session``'s node of thrust (THRUST) and payload (the POSITIONS in
    turn), best effort as sensors publish: whether the node matched both, and ``_pace``'s
    ``send`` for the streams 'thrust' and 'payload'."""
    from geometry_msgs.msg import Inertia
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import Float64

    thrust_pub = session.node.create_publisher(Float64, 'thrust', qos_profile_sensor_data)
    payload_pub = session.node.create_publisher(Inertia, 'payload', qos_profile_sensor_data)
    thrust_msg = Float64(data=THRUST)
    payloads = _inertias(POSITIONS)

    def matched() -> bool:
        return bool(thrust_pub.get_subscription_count() and payload_pub.get_subscription_count())

    def send(name: str, k: int) -> None:
        if name == 'thrust':
            thrust_pub.publish(thrust_msg)
        else:
            payload_pub.publish(payloads[k % len(payloads)])

    return matched, send


def _rate_part(duration: float, vibration: _Vibration | None = None) -> int:
    """Part 2: the highest thrust rate taken without loss, with payload at 200 Hz; with
    ``vibration``, the accelerometers beside it, up to the target rate."""
    print()
    print(
        f'# Thrust rate without loss ({duration:g} s per rate, payload {PAYLOAD_HZ:g} Hz, '
        f'{"with " + vibration.describe() if vibration else "no vibration"})'
    )
    best = 0.0
    rates = [r for r in RATES if r <= RATE_TARGET] if vibration else RATES
    for rate in rates:
        session = _Session(*(vibration.arguments() if vibration else ()))
        matched, send = _thrust_and_payload(session)
        if not session.start(matched):
            session.stop()
            return 1
        if vibration is not None and not vibration.start():
            session.stop()
            return 1
        before = session.diagnostics[-1]
        cpu_start = _cpu_seconds(session.monitor.pid)
        start = time.perf_counter()
        sent = _pace({'thrust': rate, 'payload': PAYLOAD_HZ}, send, duration)
        elapsed = time.perf_counter() - start
        cpu = _cpu_seconds(session.monitor.pid)
        time.sleep(0.5)  # the backlog drains
        published = vibration.stop() if vibration else {}
        final = session.periodic_diagnostics()
        session.stop()
        taken = int(final.get('thrust_messages', 0)) - int(before.get('thrust_messages', 0))
        lost = final.get('thrust_messages_lost', '?')
        ok = taken == sent['thrust'] and lost == '0'
        node_cpu = (
            '?'
            if cpu is None or cpu_start is None
            else f'{100.0 * (cpu - cpu_start) / elapsed:.0f} %'
        )
        print(
            f'  {rate:6.0f} Hz: sent {sent["thrust"]} ({sent["thrust"] / elapsed:.0f} Hz), '
            f'taken {taken}, counted lost {lost}, rebuilds '
            f'{int(final.get("rebuilds", 0)) - int(before.get("rebuilds", 0))}, node CPU '
            f'{node_cpu}: {"no loss" if ok else "LOSS"}'
            + (
                f'; Imu taken {final.get("vibration_samples", "?")} of '
                f'{published.get("sent", "?")}, identifications '
                f'{final.get("identifications", "?")}'
                if vibration
                else ''
            )
        )
        if not ok:
            break
        best = rate
    print(
        f'highest thrust rate sustained without loss'
        f'{" (ladder up to the target)" if vibration else ""}: {best:.0f} Hz   target '
        f'{RATE_TARGET:.0f} Hz: {_verdict(best >= RATE_TARGET)}   (load average '
        f'{os.getloadavg()[0]:.2f})'
    )
    return 0


def _freeze_part(vibration: _Vibration) -> int:
    """Part freeze: the node's process stopped for FREEZE_S while thrust streams at the
    target rate beside the accelerometers; what reaches it, with its Fast DDS profile and with
    Fast DDS's defaults. Inputs that arrive while it is stopped wait in the middleware: the
    node's shared-memory port (512 descriptors by default, for every topic together; its
    profile's 8192), the buffers of each sending participant's segment (512 by default, for
    everything it has in flight; more where the sender runs with a profile like the node's:
    FASTRTPS_DEFAULT_PROFILES_FILE for this benchmark) and the node's own queues (node.py)."""
    from beck_monitor.ros import dds

    sender = os.environ.get(dds.PROFILE_VARIABLE) or None
    print()
    print(
        f'# Node stopped for {FREEZE_S * 1e3:g} ms ({FREEZE_RUN_S:g} s runs, thrust '
        f'{RATE_TARGET:g} Hz, payload {PAYLOAD_HZ:g} Hz, {vibration.describe()}; the senders '
        f'with {"the Fast DDS profile " + sender if sender else "Fast DDS defaults"})'
    )
    rows = []
    for label, env in (
        ("the node's profile", {dds.PROFILE_VARIABLE: str(dds.PROFILE)}),
        ('Fast DDS defaults', {dds.PROFILE_VARIABLE: str(dds.DEFAULTS)}),
    ):
        session = _Session(*vibration.arguments(), env=env)
        matched, send = _thrust_and_payload(session)
        if not session.start(matched) or not vibration.start():
            vibration.stop()
            session.stop()
            return 1
        before = session.diagnostics[-1]
        pid = session.monitor.pid
        # One thread stops and resumes, in that order, however late it is woken.
        cancelled = threading.Event()

        def freeze(pid: int = pid) -> None:
            if not cancelled.wait(FREEZE_AT_S):
                os.kill(pid, signal.SIGSTOP)
                time.sleep(FREEZE_S)
                os.kill(pid, signal.SIGCONT)

        # A stop that catches the node's receive thread holding its port's lock makes each
        # send wait for it (up to 1 s) until Fast DDS drops the port (doc/node.md): the
        # longest send tells such a run from one the port's depth decides.
        longest = 0.0

        def timed(name: str, k: int) -> None:
            nonlocal longest
            start = time.perf_counter()
            send(name, k)
            longest = max(longest, time.perf_counter() - start)

        freezer = threading.Thread(target=freeze, daemon=True)
        freezer.start()
        try:
            sent = _pace({'thrust': RATE_TARGET, 'payload': PAYLOAD_HZ}, timed, FREEZE_RUN_S)
        finally:
            cancelled.set()
            freezer.join()
            os.kill(pid, signal.SIGCONT)  # whatever the thread did
        time.sleep(0.5)  # the backlog drains
        published = vibration.stop()
        final = session.periodic_diagnostics()
        session.stop()
        taken = int(final.get('thrust_messages', 0)) - int(before.get('thrust_messages', 0))
        samples = int(final.get('vibration_samples', 0)) - int(before.get('vibration_samples', 0))
        log = session.output()
        line = next((x[x.find('middleware') :] for x in log.splitlines() if 'middleware' in x), '')
        print(f'  {label}: {line or "(the node logged no middleware line)"}')
        print(f'  {label}: the longest send took {longest * 1e3:.2f} ms')
        rows.append(
            [
                label,
                f'{taken} of {sent["thrust"]}',
                final.get('thrust_messages_lost', '?'),
                f'{samples} of {published.get("sent", "?")}',
            ]
        )
    print('| node | thrust taken | thrust counted lost | Imu samples taken |')
    print('|---|---:|---:|---:|')
    for row in rows:
        print('| ' + ' | '.join(row) + ' |')
    return 0


def _stall_part(duration: float) -> int:
    """Part 3: thrust latency before and during the slowest deferred search, SIGTERM in it."""
    import json

    from geometry_msgs.msg import Inertia
    from rclpy.qos import (
        qos_profile_sensor_data,
    )
    from std_msgs.msg import Float64, String
    from std_srvs.srv import Trigger

    print()
    print(
        f'# Thrust during the deferred search ({" ".join(STALL_ARGS[1::2])}, thrust '
        f'{STALL_HZ:g} Hz, {duration:g} s without the search, then {duration:g} s with it)'
    )
    # No periodic deferred work: the search starts only when the request asks for it.
    session = _Session(*STALL_ARGS, '-p', 'monitor.diagnostics_period:=60.0')
    margins, critical = _watch_outputs(session)
    states: list[tuple[float, str]] = []
    session.node.create_subscription(
        String,
        'stability_state',
        lambda m: states.append((time.perf_counter(), m.data)),
        _latched(),
    )
    thrust_pub = session.node.create_publisher(Float64, 'thrust', qos_profile_sensor_data)
    payload_pub = session.node.create_publisher(Inertia, 'payload', qos_profile_sensor_data)
    client = session.node.create_client(Trigger, 'beck_monitor/critical_load')
    # Its /diagnostics come only on a change of situation here: not waited for.
    if not session.start(
        lambda: (
            thrust_pub.get_subscription_count()
            and critical
            and math.isfinite(critical[-1])
            and client.service_is_ready()
        ),
        diagnostics=False,
    ):
        session.stop()
        return 1
    base = 1.0e5
    sends: list[float] = []

    def send(name: str, k: int) -> None:
        sends.append(time.perf_counter())
        thrust_pub.publish(Float64(data=base + 1.0 + len(sends) - 1))

    start = time.perf_counter()
    _pace({'thrust': STALL_HZ}, send, duration)
    split = len(sends)
    client.call_async(Trigger.Request())  # starts the full window search and sensitivities
    _pace({'thrust': STALL_HZ}, send, duration)
    time.sleep(0.1)  # the last answers arrive
    end, critical_thrust = time.perf_counter(), critical[-1]
    # A new payload and a request again, so that SIGTERM comes in the middle of a search.
    payload_pub.publish(_inertias(POSITIONS[:1])[0])
    time.sleep(0.5)
    client.call_async(Trigger.Request())
    time.sleep(1.0)
    future = client.call_async(Trigger.Request())
    deadline = time.perf_counter() + 5.0
    while not future.done() and time.perf_counter() < deadline:
        time.sleep(0.01)
    running = (
        not json.loads(future.result().message)['windows_complete']
        if future.done() and future.result().success
        else None
    )
    code, seconds = session.stop(signal.SIGTERM)
    # Each margin names its thrust: T = (1 - margin) * critical thrust, T = base + 1 + k. A
    # thrust is answered by the first margin for it or a newer one (the node answers the
    # newest of the thrust that queued up behind a busy moment).
    latency: dict[int, float] = {}
    pending = 0
    for arrival, margin in margins:
        if not start <= arrival <= end or math.isnan(margin):
            continue
        k = round((1.0 - margin) * critical_thrust - base - 1.0)
        while pending <= min(k, len(sends) - 1):
            latency[pending] = arrival - sends[pending]
            pending += 1
    unknown = sum(1 for arrival, state in states if start <= arrival <= end and state == 'unknown')
    ok = unknown == 0
    for label, keys in (
        ('without the search', range(split)),
        ('during the search', range(split, len(sends))),
    ):
        ms = [1e3 * latency[k] for k in keys if k in latency]
        late = sum(1 for x in ms if x > STALL_TARGET_MS)
        missing = len(keys) - len(ms)
        print(
            f'  {label}: {len(keys)} sent, {missing} never answered; thrust -> margin p50 '
            f'{_percentile(ms, 50):.2f} ms   p99 {_percentile(ms, 99):.2f} ms   max '
            f'{max(ms, default=math.nan):.2f} ms; {late} above {STALL_TARGET_MS:g} ms'
        )
        ok = ok and late == 0 and missing == 0
    print(f'  unknown states published while thrust was fresh: {unknown}')
    print(
        f'  every thrust within {STALL_TARGET_MS:g} ms and never unknown: {_verdict(ok)}   '
        f'(load average {os.getloadavg()[0]:.2f})'
    )
    print(
        f'  SIGTERM (search of a new payload running: {running}): exit code {code} after '
        f'{seconds:.2f} s   target '
        f'exit 0 within {SIGNAL_TARGET_S:g} s: '
        f'{_verdict(code == 0 and seconds <= SIGNAL_TARGET_S)}'
    )
    if code != 0 or 'Traceback' in session.output():
        print(session.output()[-2000:])
        return 1
    return 0


def _parameters_part() -> int:
    """Part 4: parameter requests and thrust -> margin through parameter changes."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.qos import (
        qos_profile_sensor_data,
    )
    from std_msgs.msg import Float64

    print()
    print(
        f'# Parameter changes under thrust ({len(PARAMETER_STEPS)} requests 0.5 s apart, '
        f'thrust {STALL_HZ:g} Hz)'
    )
    session = _Session('-p', 'monitor.diagnostics_period:=60.0')
    margins, critical = _watch_outputs(session)
    thrust_pub = session.node.create_publisher(Float64, 'thrust', qos_profile_sensor_data)
    client = session.node.create_client(SetParameters, 'beck_monitor/set_parameters')
    if not session.start(
        lambda: (
            thrust_pub.get_subscription_count()
            and critical
            and math.isfinite(critical[-1])
            and client.service_is_ready()
        ),
        diagnostics=False,
    ):
        session.stop()
        return 1
    base = 1.0e5
    sends: list[float] = []
    answers: list[tuple[str, float, Any]] = []

    def send(name: str, k: int) -> None:
        if name == 'thrust':
            sends.append(time.perf_counter())
            thrust_pub.publish(Float64(data=base + 1.0 + len(sends) - 1))
            return
        if k >= len(PARAMETER_STEPS):
            return
        key, value = PARAMETER_STEPS[k]
        request = SetParameters.Request(
            parameters=[Parameter(key, value=value).to_parameter_msg()]
        )
        sent = time.perf_counter()
        future = client.call_async(request)
        entry = [f'{key} {value}', sent, None]
        answers.append(entry)
        future.add_done_callback(lambda _, entry=entry: entry.__setitem__(2, time.perf_counter()))

    start = time.perf_counter()
    _pace({'thrust': STALL_HZ, 'parameter': 2.0}, send, 0.5 * len(PARAMETER_STEPS) + 1.0)
    time.sleep(0.5)  # the last answers arrive
    end = time.perf_counter()
    code, _ = session.stop(signal.SIGTERM)
    # A margin names its thrust T = base + 1 + k through one of the critical thrusts seen,
    # T = (1 - margin) Tc; a NaN margin (a model being rebuilt) answers what was sent before.
    known = sorted(set(c for c in critical if math.isfinite(c)))
    latency: dict[int, float] = {}
    pending = 0
    for arrival, margin in margins:
        if not start <= arrival <= end:
            continue
        if math.isnan(margin):
            k = bisect.bisect_left(sends, arrival) - 1
        else:
            fits = [(1.0 - margin) * c - base - 1.0 for c in known]
            # Only a thrust sent before the margin arrived can be its thrust: with several
            # critical thrusts seen, a margin can also fit a later one by chance.
            ks = [
                round(x)
                for x in fits
                if abs(x - round(x)) < 1e-3
                and 0 <= round(x) < len(sends)
                and sends[round(x)] <= arrival
            ]
            if not ks:
                continue
            k = max(ks)
        while pending <= min(k, len(sends) - 1):
            latency[pending] = arrival - sends[pending]
            pending += 1
    ms = [1e3 * latency[k] for k in range(len(sends)) if k in latency]
    missing = len(sends) - len(ms)
    late = sum(1 for x in ms if x > STALL_TARGET_MS)
    print(
        f'  thrust: {len(sends)} sent, {missing} never answered; thrust -> margin p50 '
        f'{_percentile(ms, 50):.2f} ms   p99 {_percentile(ms, 99):.2f} ms   max '
        f'{max(ms, default=math.nan):.2f} ms; {late} above {STALL_TARGET_MS:g} ms'
    )
    slowest = 0.0
    for what, sent, done in answers:
        took = math.nan if done is None else 1e3 * (done - sent)
        slowest = max(slowest, took) if math.isfinite(took) else math.inf
        print(f'  set {what}: answered in {took:.1f} ms')
    ok = late == 0 and missing == 0 and slowest <= STALL_TARGET_MS
    print(
        f'  every request and every thrust within {STALL_TARGET_MS:g} ms: {_verdict(ok)}   '
        f'(load average {os.getloadavg()[0]:.2f})'
    )
    return 0 if code == 0 else 1


def _vibration_record(scratch: Path) -> Path:
    """Simulate RECORD_S of the default vehicle with TRUE_DAMPING at THRUST, three sensors at
    IMU_HZ; saved as an .npy array (samples x sensors, m/s^2) in ``scratch``."""
    from dataclasses import replace

    import numpy as np

    from beck_monitor.core import params
    from beck_monitor.measure.simulate import Level, simulate

    start = time.perf_counter()
    vehicle = params.vehicle_from(params.load_params_file(CONFIG))
    truth = replace(vehicle, **TRUE_DAMPING)
    record = simulate(truth, [Level(THRUST, RECORD_S)], IMU_POSITIONS, rate_hz=IMU_HZ)
    path = scratch / 'vibration.npy'
    np.save(path, np.ascontiguousarray(record.accel))
    print(
        f'simulated {RECORD_S:g} s of vibration ({len(IMU_POSITIONS)} sensors at '
        f'{IMU_HZ:g} Hz, internal damping time {TRUE_DAMPING["retardation_time"]:g} s, '
        f'external damping {TRUE_DAMPING["external_damping"]:g} N s/m^2, thrust '
        f'{THRUST:.0f} N) in {time.perf_counter() - start:.1f} s'
    )
    return path


class _Vibration:
    """Three accelerometers beside thrust and payload: the node's parameters for them (an
    overlay params file) and a publisher process of their own, so that this process paces
    thrust and payload alone (its one executor thread already carries them and the arrivals)
    and the publisher's CPU is measured apart."""

    def __init__(self, record: Path | None, scratch: Path, window: tuple[float, float]) -> None:
        if record is None:
            raise ValueError('a vibration run needs the simulated record')
        self.record = record
        self.window = window
        self.overlay = scratch / f'vibration_{window[0]:g}_{window[1]:g}.yaml'
        from beck_monitor.core.params import params_file_text

        values = {
            'vibration.topics': list(IMU_TOPICS),
            'vibration.positions': list(IMU_POSITIONS),
            'identification.window': float(window[0]),
            'identification.period': float(window[1]),
        }
        self.overlay.write_text(params_file_text(values))
        self.process: subprocess.Popen | None = None
        self._log = None

    def describe(self) -> str:
        return (
            f'{len(IMU_TOPICS)} x {IMU_HZ:g} Hz Imu, identification window '
            f'{self.window[0]:g} s every {self.window[1]:g} s'
        )

    def arguments(self) -> tuple[str, ...]:
        return ('--params-file', str(self.overlay))

    def start(self, timeout: float = 60.0) -> bool:
        """Start the publisher and wait until it has found the node's subscriptions."""
        self._log = tempfile.TemporaryFile(mode='w+')
        self.process = subprocess.Popen(
            [
                sys.executable,
                str(Path(__file__).resolve()),
                '--publish-vibration',
                str(self.record),
            ],
            cwd=ROOT,
            env=dict(os.environ),
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )
        line = _first_line(self.process, timeout)
        if line != 'ready':
            self.stop()
            self._log.seek(0)
            print(f'vibration publisher did not come up: {line!r} {self._log.read()[-2000:]}')
            return False
        return True

    def cpu(self) -> float | None:
        return None if self.process is None else _cpu_seconds(self.process.pid)

    def stop(self) -> dict:
        """Stop the publisher; return what it sent (``sent``, ``seconds``, ``rate_hz``)."""
        process, self.process = self.process, None
        return _interrupted_report(process, 15.0)


def _vibration_publisher(record: str) -> int:
    """The publisher process: the record's samples on IMU_TOPICS at IMU_HZ, looped, stamps
    1 s + k / IMU_HZ (one stamp for the three sensors of an instant, as sampled together);
    prints ``ready`` once the node's subscriptions are found and, on SIGINT, what it sent."""
    import json

    import numpy as np
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import Imu

    accel = np.load(record)
    samples = [[float(x) for x in accel[:, i]] for i in range(len(IMU_TOPICS))]
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'beck_latency_vibration_{os.getpid()}')
    try:
        pubs = [node.create_publisher(Imu, t, qos_profile_sensor_data) for t in IMU_TOPICS]
        deadline = time.perf_counter() + 60.0
        while not all(pub.get_subscription_count() for pub in pubs):
            if stop or time.perf_counter() > deadline:
                return 1
            time.sleep(0.05)
        print('ready', flush=True)
        messages = [Imu() for _ in pubs]
        period_ns = round(1e9 / IMU_HZ)
        length = len(samples[0])
        k = 0
        t0 = time.perf_counter()
        while not stop:
            wait = t0 + k / IMU_HZ - time.perf_counter()
            if wait > 0.0:
                time.sleep(wait)
            sec, nanosec = divmod(1_000_000_000 + k * period_ns, 1_000_000_000)
            for pub, msg, values in zip(pubs, messages, samples):
                msg.header.stamp.sec = sec
                msg.header.stamp.nanosec = nanosec
                msg.linear_acceleration.y = values[k % length]
                pub.publish(msg)
            k += 1
        seconds = time.perf_counter() - t0
        sent = k * len(pubs)
        print(json.dumps({'sent': sent, 'seconds': seconds, 'rate_hz': sent / seconds}))
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _soak_part(duration: float, vibration: _Vibration) -> int:
    """Part 5: memory over a long run with vibration, thrust at 200 Hz and a payload change
    every SOAK_PAYLOAD_PERIOD (each starts a new identification window).

    The thrust of message k is THRUST + (k mod SOAK_RESIDUES) N: one segment of constant
    thrust for the identification (a spread far inside ``identification.thrust_band``), and
    a margin names its message as in part stall, so the thrust -> margin latency is measured
    through the identifications too (exact while below SOAK_RESIDUES / 200 Hz)."""
    from geometry_msgs.msg import Inertia
    from rclpy.qos import (
        qos_profile_sensor_data,
    )
    from std_msgs.msg import Float64

    print()
    print(
        f'# Soak ({duration / 60.0:g} min, thrust {SOAK_THRUST_HZ:g} Hz, payload change every '
        f'{SOAK_PAYLOAD_PERIOD:g} s, {vibration.describe()}; RSS every '
        f'{SOAK_SAMPLE_PERIOD:g} s)'
    )
    session = _Session(*vibration.arguments())
    margins, critical = _watch_outputs(session)
    thrust_pub = session.node.create_publisher(Float64, 'thrust', qos_profile_sensor_data)
    payload_pub = session.node.create_publisher(Inertia, 'payload', qos_profile_sensor_data)
    if not session.start(
        lambda: (
            thrust_pub.get_subscription_count()
            and payload_pub.get_subscription_count()
            and critical
            and math.isfinite(critical[-1])
        )
    ):
        session.stop()
        return 1
    if not vibration.start():
        session.stop()
        return 1
    before = session.diagnostics[-1]
    sends: list[float] = []
    # The configured payload and one beside it, in turn.
    payloads = _inertias((3.0, 3.3))
    pid = session.monitor.pid
    rss: list[tuple[float, int]] = []
    # The node's process and its engine processes (where identification runs), PSS summed.
    tree: list[tuple[float, int, int]] = []
    identifications: list[tuple[float, str]] = []
    t0 = time.perf_counter()

    def sample_tree() -> None:
        found = _tree_pss_kib(pid)
        if found is not None:
            tree.append((time.perf_counter() - t0, *found))

    def send(name: str, k: int) -> None:
        if name == 'thrust':
            sends.append(time.perf_counter())
            thrust_pub.publish(Float64(data=THRUST + float(k % SOAK_RESIDUES)))
        elif name == 'payload':
            if k:  # the first change after one period
                payload_pub.publish(payloads[k % len(payloads)])
        else:
            kib = _proc_kib(pid, 'VmRSS')
            if kib is not None:
                rss.append((time.perf_counter() - t0, kib))
            sample_tree()
            last = session.diagnostics[-1] if session.diagnostics else {}
            identifications.append((time.perf_counter() - t0, last.get('identifications', '?')))

    status = 0
    cpu_start = _cpu_seconds(pid)
    publisher_start = vibration.cpu()
    try:
        sent = _pace(
            {
                'thrust': SOAK_THRUST_HZ,
                'payload': 1.0 / SOAK_PAYLOAD_PERIOD,
                'rss': 1.0 / SOAK_SAMPLE_PERIOD,
            },
            send,
            duration,
        )
        elapsed = time.perf_counter() - t0
        cpu = _cpu_seconds(pid)
        publisher_cpu = vibration.cpu()
        load = os.getloadavg()[0]
        published = vibration.stop()  # before the count of samples taken
        time.sleep(0.5)
        final = session.periodic_diagnostics()
        kib = _proc_kib(pid, 'VmRSS')
        if kib is not None:
            rss.append((time.perf_counter() - t0, kib))
        sample_tree()
        hwm = _proc_kib(pid, 'VmHWM')
    finally:
        vibration.stop()
        code, _ = session.stop()
    taken = int(final.get('thrust_messages', 0)) - int(before.get('thrust_messages', 0))
    lost = final.get('thrust_messages_lost', '?')
    print(
        f'thrust: sent {sent["thrust"]}, taken {taken}, counted lost {lost}; payload changes '
        f'{max(0, sent["payload"] - 1)}, rebuilds '
        f'{int(final.get("rebuilds", 0)) - int(before.get("rebuilds", 0))}'
    )
    _print_soak_thrust(t0, sends, margins, critical, identifications)
    node_cpu = math.nan if cpu is None or cpu_start is None else 100 * (cpu - cpu_start) / elapsed
    pub_cpu = (
        math.nan
        if publisher_cpu is None or publisher_start is None
        else 100.0 * (publisher_cpu - publisher_start) / elapsed
    )
    print(f'node CPU {node_cpu:.0f} % of one core (load average {load:.2f} at the end)')
    _print_vibration(final, published, pub_cpu)
    steps = ' '.join(
        f'{t / 60.0:.1f} min: {n}'
        for t, n in identifications[:: max(1, len(identifications) // 8)]
    )
    print(f'  identifications done, over the run: {steps}')
    if not rss:
        print('node memory: no samples (/proc not readable)')
        return 1
    first, last = rss[0][1], rss[-1][1]
    warm, growth, compared = _soak_growth(rss, duration)
    peak = max(kib for _, kib in rss)
    print(
        f'node memory: RSS start {first / 1024:.1f} MiB, end of the first quarter '
        f'{warm / 1024:.1f} MiB, end {last / 1024:.1f} MiB, max {peak / 1024:.1f} MiB '
        f'({len(rss)} samples); VmHWM {(hwm or 0) / 1024:.1f} MiB'
    )
    print(
        f'  growth {(last - first) / 1024:+.1f} MiB from the start, '
        f'{(last - warm) / 1024:+.1f} MiB from the end of the first quarter to the end; '
        f'RSS {compared}: {growth / 1024:+.1f} MiB   target flat (<= 2 MiB cycle to '
        f'cycle): {_verdict(growth * 1024 <= FLAT_BYTES)}   (load average {load:.2f})'
    )
    trace = ' '.join(f'{kib / 1024:.1f}' for _, kib in rss[:: max(1, len(rss) // 12)])
    print(f'  RSS trace (MiB, every {duration / 12.0:.0f} s): {trace}')
    if tree:
        # Identification runs in the engine processes: their memory is the monitor's too.
        sums = [(t, kib) for t, kib, _ in tree]
        # An engine process holds an identification's arrays only while it runs one: a
        # sample that catches one in flight is a peak, not growth. The median of each cycle
        # judges; the highest is printed beside it.
        tree_warm, tree_growth, compared = _soak_growth(sums, duration, 'median')
        _, peak_growth, peaks = _soak_growth(sums, duration)
        counts = sorted({n for _, _, n in tree})
        print(
            f'node and engine processes ({"/".join(map(str, counts))} processes), PSS summed: '
            f'start {sums[0][1] / 1024:.1f} MiB, end of the first quarter '
            f'{tree_warm / 1024:.1f} MiB, end {sums[-1][1] / 1024:.1f} MiB, max '
            f'{max(kib for _, kib in sums) / 1024:.1f} MiB; {compared}: '
            f'{tree_growth / 1024:+.1f} MiB   target flat (<= 2 MiB cycle to cycle): '
            f'{_verdict(tree_growth * 1024 <= FLAT_BYTES)}; {peaks}: {peak_growth / 1024:+.1f} MiB'
        )
        trace = ' '.join(f'{kib / 1024:.1f}' for _, kib in sums[:: max(1, len(sums) // 12)])
        print(f'  PSS trace (MiB, every {duration / 12.0:.0f} s): {trace}')
    else:
        print('node and engine processes: no PSS samples (/proc/PID/smaps_rollup not readable)')
    if code != 0 or 'Traceback' in session.output():
        print(session.output()[-2000:])
        status = 1
    return status


def _soak_growth(
    samples: list[tuple[float, int]], duration: float, statistic: str = 'highest'
) -> tuple[int, int, str]:
    """The value at the end of the first quarter of a soak, and the growth that decides
    flat: the inputs repeat every two payload periods (the two payloads in turn, each with
    its own window and identifications), and so does the live memory, so compared at the
    same phase, the ``statistic`` ('highest' or 'median') of the last cycle's samples against
    that of the cycle before it (from the first quarter to the end when the soak holds fewer
    than two cycles)."""
    import statistics

    warm = next(kib for t, kib in samples if t >= duration / 4.0 or (t, kib) == samples[-1])
    cycle = 2.0 * SOAK_PAYLOAD_PERIOD
    last_cycle = [kib for t, kib in samples if t > duration - cycle]
    cycle_before = [kib for t, kib in samples if duration - 2.0 * cycle < t <= duration - cycle]
    if cycle_before and last_cycle:
        of = max if statistic == 'highest' else statistics.median
        compared = f'{statistic} of the last {cycle:g} s against the {cycle:g} s before'
        return warm, int(of(last_cycle) - of(cycle_before)), compared
    return warm, samples[-1][1] - warm, 'from the end of the first quarter to the end'


def _print_soak_thrust(
    t0: float,
    sends: list[float],
    margins: list[tuple[float, float]],
    critical: list[float],
    identifications: list[tuple[float, str]],
) -> None:
    """Thrust -> margin latency over the soak, and in the sampling intervals in which an
    identification was done (the count in /diagnostics rose; widened by its 1 s period)."""
    known = sorted(set(c for c in critical if math.isfinite(c)))
    latency: dict[int, float] = {}
    pending = 0
    for arrival, margin in margins:
        if arrival < t0 or math.isnan(margin):
            continue
        # The newest message sent before the arrival whose residue fits a critical thrust.
        limit = bisect.bisect_right(sends, arrival) - 1
        best = None
        for c in known:
            x = (1.0 - margin) * c - THRUST
            r = round(x)
            if abs(x - r) > 1e-3 or not 0 <= r < SOAK_RESIDUES:
                continue
            k = limit - (limit - r) % SOAK_RESIDUES
            if k >= 0 and (best is None or k > best):
                best = k
        if best is None:
            continue
        while pending <= best:
            latency[pending] = arrival - sends[pending]
            pending += 1
    busy = []
    for (a, n0), (b, n1) in zip(identifications, identifications[1:]):
        if n0 != n1:
            busy.append((t0 + a - 1.0, t0 + b))
    groups: dict[str, list[float]] = {'all': [], 'during identifications': []}
    for k, sent in enumerate(sends):
        if k not in latency:
            continue
        ms = 1e3 * latency[k]
        groups['all'].append(ms)
        if any(a <= sent <= b for a, b in busy):
            groups['during identifications'].append(ms)
    print(f'thrust -> margin ({len(sends) - len(latency)} of {len(sends)} never answered):')
    for label, ms in groups.items():
        late = sum(1 for x in ms if x > STALL_TARGET_MS)
        print(
            f'  {label} ({len(ms)}): p50 {_percentile(ms, 50):.2f} ms   p99 '
            f'{_percentile(ms, 99):.2f} ms   max {max(ms, default=math.nan):.2f} ms; {late} '
            f'above {STALL_TARGET_MS:g} ms'
        )


if __name__ == '__main__':
    sys.exit(main())
