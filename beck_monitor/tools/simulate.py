"""Simulated vibration records of a vehicle: ``simulate`` (``beck_monitor.measure.simulate``).

::

    simulate --params config/monitor.yaml --levels 0:300,2e5:300,3.5e5:300 \\
        --sensors 1.5,4,6 --output flight.csv

The vehicle is the parameter file's, with its damping values as the truth (or those given by
``--internal-damping-time`` and ``--external-damping``); the thrust follows the staircase of
``--levels`` (THRUST_N:DURATION_S, in order). The output is CSV (``.csv``) or, for any other
name, a rosbag2 directory of the ``thrust`` and ``accelerometer_<i>`` topics.

``--publish`` sends the record on those topics in real time (or ``--rate-factor`` times
faster), after waiting for ``--wait-for-subscribers`` subscribers on each: ``thrust``
(``std_msgs/msg/Float64``, N, at 20 Hz and at every change) and ``accelerometer_<i>``
(``sensor_msgs/msg/Imu``, one message per sample, lateral acceleration in
``linear_acceleration.y``, ``header.stamp`` the sample's time from the start of publishing,
``header.frame_id`` = ``accel_<position_m>``). A ``ros2 bag record`` of them is a record that
``identify`` reads. Only this option needs ROS (rclpy).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
from pathlib import Path
import sys
from typing import TYPE_CHECKING

from beck_monitor.core.params import load_params_file, vehicle_from
from beck_monitor.tools import cli

if TYPE_CHECKING:
    import numpy as np

    from beck_monitor.measure.records import Record

# Longest record simulated, s: a day of flight testing at most, and bounded memory.
MAX_DURATION = 86400.0
MAX_SENSORS = 16
MAX_RATE = 10000.0
MAX_RATE_FACTOR = 1000.0
# Publishers keep this many messages for a subscriber that falls behind (0.5 s at 200 Hz).
PUBLISH_DEPTH = 100
# The thrust stream's rate while it is constant, Hz (the node treats a silent thrust as lost).
THRUST_RATE_HZ = 20.0
# s the first thrust leads the first samples by (see publish).
FIRST_THRUST_LEAD = 0.1


def _levels(text: str) -> list[tuple[float, float]]:
    levels = []
    for part in text.split(','):
        pieces = part.split(':')
        if len(pieces) != 2:
            raise ValueError(f'--levels takes THRUST_N:DURATION_S,..., got {cli.shown(part)}')
        thrust = cli.number(
            cli.literal(pieces[0]), '--levels thrust', -cli.MAX_THRUST, cli.MAX_THRUST
        )
        duration = cli.number(
            cli.literal(pieces[1]), '--levels duration', 0.0, MAX_DURATION, low_open=True
        )
        levels.append((thrust, duration))
    if sum(d for _, d in levels) > MAX_DURATION:
        raise ValueError(f'--levels: at most {MAX_DURATION:g} s in all')
    return levels


def _sensors(text: str) -> tuple[float, ...]:
    parts = text.split(',')
    if len(parts) > MAX_SENSORS:
        raise ValueError(f'--sensors: at most {MAX_SENSORS} positions')
    return tuple(
        cli.number(cli.literal(p), '--sensors position', 0.0, low_open=True) for p in parts
    )


def _nyquist_note(
    rate: float,
    levels: list[tuple[float, float]],
    frequencies: list[np.ndarray],
    wanted: int,
    band: float,
) -> str:
    """'' when the lowest ``wanted`` modes of every level lie below ``band`` times the rate
    (where ``identify`` looks), else a note of the level losing the most (or that the hull
    oscillates in no mode at all); ValueError when no level keeps its first mode below the
    Nyquist frequency.

    A mode above the Nyquist frequency is filtered out before decimation, so such a record
    holds nothing of it for ``identify`` to find.
    """
    nyquist = rate / 2.0
    oscillating = [float(f[0]) for f in frequencies if f.size]
    if not oscillating:
        return (
            'the hull is overdamped in every mode at every level: the record holds no mode '
            'for identify to find, whatever the rate'
        )
    first = min(oscillating)
    if nyquist <= first:
        raise ValueError(
            f'--rate {rate:g} Hz samples up to {nyquist:g} Hz, below the first mode '
            f'({first:.3g} Hz): the record would hold no mode'
        )
    looked = band * rate
    counts = [int((f < looked).sum()) for f in frequencies]
    # Modes the rate loses, level by level: an overdamped mode has no frequency to lose.
    lost = [min(wanted, f.size) - count for f, count in zip(frequencies, counts)]
    worst = max(range(len(lost)), key=lost.__getitem__)
    if lost[worst] <= 0:
        return ''
    count = counts[worst]
    held = 'none' if count == 0 else f'only {count}'
    return (
        f'--rate {rate:g} Hz samples up to {nyquist:g} Hz: at {levels[worst][0]:g} N {held} '
        f'of the {wanted} modes identify looks for {"lies" if count == 1 else "lie"} below '
        f'{looked:g} Hz, where it looks'
    )


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(prog='simulate', description='Simulated accelerometer records of a hull.')
    parser.add_argument(
        '--params', required=True, metavar='FILE', help="the node's YAML parameter file"
    )
    parser.add_argument('--levels', required=True, metavar='P:T,...', help='thrust staircase, N:s')
    parser.add_argument(
        '--sensors', required=True, metavar='X,...', help='accelerometer positions, m'
    )
    parser.add_argument('--output', metavar='FILE', help='.csv, or a bag directory')
    parser.add_argument(
        '--publish', action='store_true', help='publish the record on the ROS topics as well'
    )
    parser.add_argument(
        '--rate-factor', default='1', help='publish this many times faster than real time'
    )
    parser.add_argument(
        '--wait-for-subscribers',
        default='0',
        help='before publishing, wait for this many subscribers on every topic (default 0)',
    )
    parser.add_argument(
        '--wait-timeout', default='30', help='give up waiting for subscribers after this, s'
    )
    parser.add_argument(
        '--rate',
        default='200',
        help="sampling rate, Hz (default 200); its half must lie above the hull's first mode",
    )
    parser.add_argument(
        '--noise', default='0.05', help='sensor noise, fraction of RMS (default 0.05)'
    )
    parser.add_argument('--seed', default='0', help='random seed (default 0)')
    parser.add_argument('--internal-damping-time', default=None, help='true retardation time, s')
    parser.add_argument('--external-damping', default=None, help='true flow damping, N s/m^2')
    return parser


@cli.quiet_on_broken_pipe
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        levels = _levels(args.levels)
        sensors = _sensors(args.sensors)
        rate = cli.number(cli.literal(args.rate), '--rate', 0.0, MAX_RATE, low_open=True)
        noise = cli.number(cli.literal(args.noise), '--noise', 0.0, 10.0)
        seed = cli.integer(cli.literal(args.seed), '--seed', 0, 2**32 - 1)
        factor = cli.number(
            cli.literal(args.rate_factor), '--rate-factor', 0.0, MAX_RATE_FACTOR, low_open=True
        )
        subscribers = cli.integer(
            cli.literal(args.wait_for_subscribers), '--wait-for-subscribers', 0, 1000
        )
        wait_timeout = cli.number(cli.literal(args.wait_timeout), '--wait-timeout', 0.0, 3600.0)
        if args.output is None and not args.publish:
            raise ValueError('give --output FILE, --publish, or both')
        if args.publish and importlib.util.find_spec('rclpy') is None:
            raise ValueError('--publish needs ROS 2 (rclpy), which is not importable here')
        output = None if args.output is None else Path(args.output)
        if output is None:
            pass
        elif output.suffix.lower() == '.csv':
            cli.check_output(args.output, '.csv')
        elif output.exists():
            raise ValueError(f'--output {args.output!r} exists (a bag is a new directory)')
        elif not output.parent.is_dir():
            raise ValueError(f'--output directory {str(output.parent)!r} does not exist')
        values = load_params_file(args.params)
        vehicle = vehicle_from(values)
        changes = {}
        if args.internal_damping_time is not None:
            changes['retardation_time'] = cli.number(
                cli.literal(args.internal_damping_time), '--internal-damping-time', 0.0, 1.0
            )
        if args.external_damping is not None:
            changes['external_damping'] = cli.number(
                cli.literal(args.external_damping), '--external-damping', 0.0, 1e6
            )
        vehicle = dataclasses.replace(vehicle, **changes)
        for x in sensors:
            if x > vehicle.length:
                raise ValueError(f'--sensors: {x:g} m is off the hull (0 to {vehicle.length:g} m)')
        samples = sum(d for _, d in levels) * rate * len(sensors)
        if samples > 2e8:
            raise ValueError(f'the record would hold {samples:.3g} values, at most 2e8')
    except cli.ENGINE_ERRORS as error:
        parser.error(cli.engine_failure(error))
    from threadpoolctl import threadpool_limits

    from beck_monitor.measure.identification import BAND, MODES
    from beck_monitor.measure.records import write_bag, write_csv
    from beck_monitor.measure.simulate import Level, natural_frequencies, simulate

    steps = [Level(p, d) for p, d in levels]
    with threadpool_limits(limits=1, user_api='blas'):
        try:
            note = _nyquist_note(
                rate, levels, natural_frequencies(vehicle, steps, sensors), MODES, BAND
            )
            record = simulate(
                vehicle,
                steps,
                sensors,
                rate_hz=rate,
                noise=noise,
                seed=seed,
            )
        except cli.ENGINE_ERRORS as error:
            parser.error(cli.engine_failure(error))
    # Only about a record that is made: a refusal stays the one line it is.
    if note:
        print(f'{parser.prog}: note: {note}', file=sys.stderr)
    comment = (
        f'simulated by beck_monitor: retardation time {vehicle.retardation_time:g} s, '
        f'external damping {vehicle.external_damping:g} N s/m^2, noise {noise:g}, seed {seed}'
    )
    if output is not None:
        csv = output.suffix.lower() == '.csv'
        if csv:
            write_csv(record, output, comment)
        else:
            write_bag(record, output, THRUST_RATE_HZ)
        kind = 'CSV record' if csv else 'rosbag2 directory'
        print(
            f'wrote {record.time_s.size} samples of {len(record.positions_m)} accelerometers '
            f'({record.time_s[-1] - record.time_s[0]:.0f} s at {rate:g} Hz) to {kind} {output}'
        )
    if args.publish:
        return publish(record, factor, subscribers, wait_timeout)
    return 0


def publish(
    record: Record, rate_factor: float = 1.0, subscribers: int = 0, wait_timeout: float = 30.0
) -> int:
    """Publish ``record`` on ``thrust`` and ``accelerometer_<i>`` at its samples' times
    divided by ``rate_factor``; 0 once sent, 1 when nobody subscribed in time or ROS stopped.

    The stamps count the record's time from the moment publishing starts, at the record's
    own rate whatever ``rate_factor`` is, so that a recording keeps the sampling rate.
    """
    import time

    import numpy as np
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    from beck_monitor.measure.records import ACCELEROMETER_TOPIC, imu_fields, thrust_messages

    rclpy.init()
    node = None
    try:
        node = rclpy.create_node('beck_simulate')
        qos = QoSProfile(depth=PUBLISH_DEPTH)
        thrust_pub = node.create_publisher(Float64, 'thrust', qos)
        accel_pubs = [
            node.create_publisher(Imu, ACCELEROMETER_TOPIC.format(i), qos)
            for i in range(len(record.positions_m))
        ]
        deadline = time.monotonic() + wait_timeout
        everyone = [thrust_pub, *accel_pubs]
        while min(p.get_subscription_count() for p in everyone) < subscribers:
            if time.monotonic() > deadline:
                node.get_logger().error(
                    f'fewer than {subscribers} subscriber(s) on every topic after '
                    f'{wait_timeout:g} s; nothing published'
                )
                return 1
            time.sleep(0.05)
        messages = []
        for x in record.positions_m:
            f = imu_fields(x, 0.0)
            m = Imu()
            m.header.frame_id = f['frame_id']
            m.orientation.w = 1.0
            m.orientation_covariance = np.array(f['orientation_covariance'])
            m.angular_velocity_covariance = np.array(f['angular_velocity_covariance'])
            messages.append(m)
        thrust_at = set(thrust_messages(record, THRUST_RATE_HZ).tolist())
        # The first thrust goes out alone, a moment ahead of the first samples: a subscriber
        # (a recorder, the monitor) takes messages of different topics in its own order, and
        # a sample taken before any thrust has no thrust to pair with.
        thrust_pub.publish(Float64(data=float(record.thrust_n[0])))
        thrust_at.discard(0)
        time.sleep(FIRST_THRUST_LEAD)
        start_ns = node.get_clock().now().nanoseconds
        start = time.monotonic()
        t0 = float(record.time_s[0])
        for k, t in enumerate(record.time_s):
            wait = start + (float(t) - t0) / rate_factor - time.monotonic()
            if wait > 0.0:
                time.sleep(wait)
            if not rclpy.ok():
                return 1
            if k in thrust_at:
                thrust_pub.publish(Float64(data=float(record.thrust_n[k])))
            ns = start_ns + int(round((float(t) - t0) * 1e9))
            for publisher, m, value in zip(accel_pubs, messages, record.accel[k]):
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                m.linear_acceleration.y = float(value)
                publisher.publish(m)
        # Let the last reliable messages reach the subscribers before the node goes.
        time.sleep(0.5)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
