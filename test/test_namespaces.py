"""Two vehicles on one ROS graph: monitors in /v1 and /v2 from one parameter file, told apart.

Each monitor is a process of its own started as a ROS user would (``-r __ns:=/v1``,
``--params-file``, a ``-p`` override for its payload), so the remapping and the parameter file
go through rcl's own command-line and YAML parsing. The file is config/monitor.yaml with a
hardware_id of this test: a status carrying it shows that the file was applied under the
namespace. test/conftest.py keeps DDS on loopback in a domain of its own.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any
import uuid

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import processes  # test/processes.py
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64, String
import yaml

from beck_monitor.core import params
from beck_monitor.engine.assessment import assess
from beck_monitor.ros.node import STATE_QOS

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / 'config' / 'monitor.yaml'
READY_TIMEOUT = 60.0  # s; each process imports numpy and scipy and builds its model first
SHUTDOWN_TIMEOUT = 15.0  # s
# Close enough for numbers that went through a Float64.
REL = 1e-5
# The payload of each vehicle; /v1 keeps the file's, /v2 overrides it on the command line.
PAYLOADS = {'/v1': {}, '/v2': {'payload.mass': 300.0, 'payload.position': 4.5}}


def _critical_thrust(values: dict[str, Any]) -> float:
    full = params.validate(values)
    return assess(params.vehicle_from(full), params.model_settings_from(full)).critical_thrust


def _status_name(namespace: str) -> str:
    return f'{namespace}/{params.NODE_NAME}: stability'


class Vehicles:
    """The two monitor processes and a probe node on a fresh Context, watching both."""

    def __init__(self, params_file: Path, hardware_id: str, log_dir: Path) -> None:
        self.hardware_id = hardware_id
        self.logs = {
            namespace: log_dir / f'monitor{namespace.replace("/", "_")}.log'
            for namespace in PAYLOADS
        }
        env = {**os.environ, 'PYTHONUNBUFFERED': '1'}
        self.processes: dict[str, subprocess.Popen] = {}
        for namespace, payload in PAYLOADS.items():
            overrides = [
                word for name, value in payload.items() for word in ('-p', f'{name}:={value!r}')
            ]
            with open(self.logs[namespace], 'w') as log:
                self.processes[namespace] = processes.start(
                    [
                        sys.executable,
                        '-m',
                        'beck_monitor.ros',
                        '--ros-args',
                        '-r',
                        f'__ns:={namespace}',
                        '--params-file',
                        str(params_file),
                        *overrides,
                    ],
                    env=env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.probe = rclpy.create_node('namespaces_probe', context=self.context)
        self.executor.add_node(self.probe)
        self.received: dict[str, list[Any]] = {}
        for namespace in PAYLOADS:
            for topic, kind in (
                ('critical_thrust', Float64),
                ('stability_margin', Float64),
                ('stability_state', String),
            ):
                name = f'{namespace}/{topic}'
                self.received[name] = []
                self.probe.create_subscription(
                    kind,
                    name,
                    lambda msg, name=name: self.received[name].append(msg.data),
                    STATE_QOS,
                )
        self.statuses: dict[str, DiagnosticStatus] = {}
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.thrust = self.probe.create_publisher(Float64, '/v1/thrust', 10)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.hardware_id == self.hardware_id:
                self.statuses[status.name] = status

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            if any(process.poll() is not None for process in self.processes.values()):
                break
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def log(self, namespace: str) -> str:
        return self.logs[namespace].read_text()

    def all_logs(self) -> str:
        return '\n'.join(
            f'--- {namespace} (exit code {self.processes[namespace].poll()}):\n'
            f'{self.log(namespace)}'
            for namespace in PAYLOADS
        )

    def stop(self) -> dict[str, int]:
        """SIGINT to each monitor, as Ctrl-C in its terminal; their exit codes."""
        for process in self.processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        return {
            namespace: process.wait(timeout=SHUTDOWN_TIMEOUT)
            for namespace, process in self.processes.items()
        }

    def close(self) -> None:
        for process in self.processes.values():
            processes.stop(process)
        self.executor.shutdown()
        self.probe.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def file_values() -> dict[str, Any]:
    """config/monitor.yaml's parameters, as one flat mapping."""
    return params.load_params_file(CONFIG)


@pytest.fixture
def vehicles(tmp_path, file_values):
    document = yaml.safe_load(CONFIG.read_text())
    hardware_id = f'hull-{uuid.uuid4().hex[:8]}'
    section = document['/**']['ros__parameters']['monitor']
    section['hardware_id'] = hardware_id
    section['diagnostics_period'] = 0.2
    params_file = tmp_path / 'monitor.yaml'
    params_file.write_text(yaml.safe_dump(document))
    graph = Vehicles(params_file, hardware_id, tmp_path)
    try:
        ready = graph.spin_until(
            lambda: (
                all(graph.received[f'{namespace}/critical_thrust'] for namespace in PAYLOADS)
                and len(graph.statuses) == len(PAYLOADS)
            ),
            READY_TIMEOUT,
        )
        assert ready, (
            f'the monitors did not both publish critical_thrust and /diagnostics '
            f'(statuses {sorted(graph.statuses)}):\n{graph.all_logs()}'
        )
        yield graph
    finally:
        graph.close()


def test_two_namespaced_monitors_from_one_file_are_told_apart(vehicles, file_values):
    expected = {
        namespace: _critical_thrust({**file_values, **payload})
        for namespace, payload in PAYLOADS.items()
    }
    assert expected['/v2'] != pytest.approx(expected['/v1'], rel=1e-2)

    # Each monitor's outputs are under its own namespace, for its own payload.
    for namespace in PAYLOADS:
        assert vehicles.received[f'{namespace}/critical_thrust'][-1] == pytest.approx(
            expected[namespace], rel=REL
        )
    nodes = set(vehicles.probe.get_node_names_and_namespaces())
    assert {(params.NODE_NAME, namespace) for namespace in PAYLOADS} <= nodes

    # On /diagnostics each status is named by its node's fully qualified name, and carries the
    # hardware_id of the shared file, which therefore applied under both namespaces.
    assert sorted(vehicles.statuses) == sorted(_status_name(ns) for ns in PAYLOADS)
    for namespace, payload in PAYLOADS.items():
        values = {kv.key: kv.value for kv in vehicles.statuses[_status_name(namespace)].values}
        mass = payload.get('payload.mass', file_values['payload.mass'])
        assert float(values['payload_mass_kg']) == pytest.approx(mass, rel=REL)


def test_thrust_in_one_namespace_reaches_only_that_monitor(vehicles, file_values):
    critical = vehicles.received['/v1/critical_thrust'][-1]

    def v1_stable() -> bool:
        vehicles.thrust.publish(Float64(data=0.5 * critical))
        margins = vehicles.received['/v1/stability_margin']
        states = vehicles.received['/v1/stability_state']
        return (
            bool(states)
            and states[-1] == 'stable'
            and bool(margins)
            and math.isfinite(margins[-1])
        )

    assert vehicles.spin_until(
        lambda: vehicles.thrust.get_subscription_count() > 0, READY_TIMEOUT
    ), vehicles.all_logs()
    assert vehicles.spin_until(v1_stable, 10.0), (
        f'/v1 did not turn stable: {vehicles.received["/v1/stability_state"]}'
    )
    assert vehicles.received['/v1/stability_margin'][-1] == pytest.approx(0.5, rel=REL)
    # /v2 never saw that thrust: no state and no margin are known there.
    assert vehicles.received['/v2/stability_state'][-1] == 'unknown'
    assert not any(math.isfinite(m) for m in vehicles.received['/v2/stability_margin'])


def _loggers(log: str) -> set[str]:
    """The logger names in rcl's console format: [LEVEL] [stamp] [logger]: message."""
    return set(re.findall(r'^\S*\[[A-Z]+\] \[[\d.]+\] \[([^\]]+)\]', log, flags=re.MULTILINE))


def test_each_monitor_logs_under_its_fully_qualified_name_and_stops_on_sigint(vehicles):
    # A namespaced node's logger is its fully qualified name with dots. The start-up line may
    # follow the first outputs, so wait for it rather than stop the node before it.
    own = {namespace: f'{namespace[1:]}.{params.NODE_NAME}' for namespace in PAYLOADS}
    assert vehicles.spin_until(
        lambda: all(own[ns] in _loggers(vehicles.log(ns)) for ns in PAYLOADS), READY_TIMEOUT
    ), vehicles.all_logs()
    codes = vehicles.stop()
    assert codes == {namespace: 0 for namespace in PAYLOADS}, vehicles.all_logs()
    for namespace in PAYLOADS:
        loggers = _loggers(vehicles.log(namespace))
        assert own[namespace] in loggers, vehicles.all_logs()
        assert params.NODE_NAME not in loggers, vehicles.all_logs()
        assert 'Traceback' not in vehicles.log(namespace), vehicles.all_logs()
