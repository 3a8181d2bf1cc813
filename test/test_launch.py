"""launch/monitor.launch.py builds the node action a ROS user expects from its arguments.

``launch`` and ``launch_ros`` come with a ROS 2 installation (``/opt/ros/jazzy``) but are not
published on PyPI with the ROS wheels ``make venv`` installs, so these tests are skipped in the
repository's own environment and run where ``launch_ros`` imports. They use an ament prefix
made here that holds the package's marker, parameter file and a ``monitor`` executable running
this source tree's node. The description is built and its substitutions performed in a
``LaunchContext`` without starting a process; one test also launches it, as ``ros2 launch``
does, and finds the node on DDS (test/conftest.py keeps that on loopback, in its own domain).
"""

import os
from pathlib import Path
import signal
import subprocess
import sys
import time
import uuid

import pytest
import yaml

# launch_ros imports launch; importing launch alone would find this checkout's launch/ folder.
pytest.importorskip(
    'launch_ros', reason='launch_ros comes with a ROS 2 installation and is not on PyPI'
)

from launch.actions import DeclareLaunchArgument  # noqa: E402
from launch.launch_description_sources import get_launch_description_from_python_launch_file  # noqa: E402
from launch.substitutions import LocalSubstitution  # noqa: E402
from launch.utilities import perform_substitutions  # noqa: E402
from launch_ros.actions import Node  # noqa: E402
import processes  # test/processes.py

from launch import LaunchContext, LaunchDescription  # noqa: E402 - only where launch exists

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILE = ROOT / 'launch' / 'monitor.launch.py'
PACKAGE = 'beck_monitor'
READY_TIMEOUT = 60.0  # s; the node imports numpy and scipy and builds its model first
SHUTDOWN_TIMEOUT = 15.0  # s
# What `ros2 launch FILE name:=value ...` does, without ros2cli: argv[1] is the file.
LAUNCHER = """
import sys
from launch import LaunchDescription, LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
arguments = [argument.split(':=', 1) for argument in sys.argv[2:]]
service = LaunchService(argv=sys.argv[2:])
service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]), launch_arguments=arguments)]))
sys.exit(service.run())
"""


@pytest.fixture
def prefix(tmp_path, monkeypatch):
    """An ament prefix holding beck_monitor as colcon installs it, first on the search path."""
    root = tmp_path / 'install'
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (root / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).touch()
    (root / 'share' / PACKAGE / 'config').mkdir(parents=True)
    (root / 'share' / PACKAGE / 'config' / 'monitor.yaml').write_text(
        (ROOT / 'config' / 'monitor.yaml').read_text()
    )
    (root / 'lib' / PACKAGE).mkdir(parents=True)
    executable = root / 'lib' / PACKAGE / 'monitor'
    executable.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m beck_monitor.ros "$@"\n')
    executable.chmod(0o755)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(root))
    return root


def _description() -> LaunchDescription:
    return get_launch_description_from_python_launch_file(str(LAUNCH_FILE))


def _arguments(description: LaunchDescription) -> dict[str, DeclareLaunchArgument]:
    return {
        action.name: action
        for action in description.entities
        if isinstance(action, DeclareLaunchArgument)
    }


def _resolve(arguments: dict[str, str]) -> tuple[Node, LaunchContext, list[str]]:
    """The node action after ``ros2 launch ... name:=value`` for ``arguments``, and its command.

    The command's placeholders that launch fills in only when it starts the process (the
    ``__ns:=`` remapping) are shown as ``<expression>``.
    """
    description = _description()
    context = LaunchContext()
    context.launch_configurations.update(arguments)
    for action in _arguments(description).values():
        action.execute(context)  # fills in defaults and checks choices, as ros2 launch does
    [node] = [action for action in description.entities if isinstance(action, Node)]
    node._perform_substitutions(context)
    command = []
    for part in node.cmd:
        if len(part) == 1 and isinstance(part[0], LocalSubstitution):
            command.append(f'<{part[0].expression}>')
        else:
            command.append(perform_substitutions(context, part))
    return node, context, command


def _option(command: list[str], flag: str) -> list[str]:
    """Every value that follows ``flag`` in ``command``."""
    return [command[i + 1] for i, word in enumerate(command[:-1]) if word == flag]


def test_launch_file_declares_namespace_params_file_and_log_level():
    arguments = _arguments(_description())
    assert sorted(arguments) == ['log_level', 'namespace', 'params_file']
    assert all(action.description for action in arguments.values())


def test_launch_file_runs_the_installed_monitor_executable(prefix):
    node, _, command = _resolve({})
    assert (node.node_package, node.node_executable) == (PACKAGE, 'monitor')
    assert command[0] == str(prefix / 'lib' / PACKAGE / 'monitor')


def test_launch_file_defaults_to_the_installed_params_file_info_log_and_root_namespace(prefix):
    node, _, command = _resolve({})
    assert _option(command, '--params-file') == [
        str(prefix / 'share' / PACKAGE / 'config' / 'monitor.yaml')
    ]
    assert _option(command, '--log-level') == ['info']
    # The root namespace: the node is /beck_monitor, its topics /thrust, /stability_margin, ...
    assert node.expanded_node_namespace == '/'


def test_launch_file_puts_the_node_in_the_namespace_given(prefix):
    node, _, command = _resolve({'namespace': '/v1'})
    assert node.expanded_node_namespace == '/v1'
    assert _option(command, '-r') == ["<ros_specific_arguments['ns']>"]


def test_launch_file_passes_the_params_file_and_log_level_given(prefix, tmp_path):
    params_file = tmp_path / 'vehicle_2.yaml'
    params_file.write_text((ROOT / 'config' / 'monitor.yaml').read_text())
    _, _, command = _resolve({'params_file': str(params_file), 'log_level': 'warn'})
    assert _option(command, '--params-file') == [str(params_file)]
    assert _option(command, '--log-level') == ['warn']


def test_launch_file_refuses_an_unknown_log_level(prefix):
    with pytest.raises(RuntimeError, match='log_level'):
        _resolve({'log_level': 'loud'})


def test_launch_file_starts_the_monitor_in_the_namespace_with_the_params_file_and_log_level(
    prefix, tmp_path
):
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    tag = uuid.uuid4().hex[:8]
    namespace = f'/launched_{tag}'
    document = yaml.safe_load((ROOT / 'config' / 'monitor.yaml').read_text())
    document['/**']['ros__parameters']['monitor']['hardware_id'] = f'hull-{tag}'
    document['/**']['ros__parameters']['monitor']['diagnostics_period'] = 0.2
    params_file = tmp_path / 'vehicle.yaml'
    params_file.write_text(yaml.safe_dump(document))
    env = {
        **os.environ,
        'PYTHONUNBUFFERED': '1',
        'PYTHONPATH': os.pathsep.join([str(ROOT), os.environ.get('PYTHONPATH', '')]),
    }
    log_path = tmp_path / 'launch.log'
    statuses = []
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    probe = rclpy.create_node('launch_probe', context=context)
    executor.add_node(probe)
    probe.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda msg: statuses.extend(s for s in msg.status if s.hardware_id == f'hull-{tag}'),
        10,
    )
    with open(log_path, 'w') as log:
        process = processes.start(
            [
                sys.executable,
                '-c',
                LAUNCHER,
                str(LAUNCH_FILE),
                f'namespace:={namespace}',
                f'params_file:={params_file}',
                'log_level:=warn',
            ],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + READY_TIMEOUT
        while not statuses and time.monotonic() < deadline and process.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        assert statuses, f'no diagnostics from the launched monitor:\n{log_path.read_text()}'
        # The namespace and the file both reached the node (the hardware_id is the file's).
        # Its diagnostics can arrive before the probe's discovery has the node's name.
        deadline = time.monotonic() + READY_TIMEOUT
        while (PACKAGE, namespace) not in probe.get_node_names_and_namespaces() and (
            time.monotonic() < deadline
        ):
            executor.spin_once(timeout_sec=0.1)
        assert (PACKAGE, namespace) in probe.get_node_names_and_namespaces()
        assert {status.name for status in statuses} == {f'{namespace}/{PACKAGE}: stability'}
        process.send_signal(signal.SIGINT)
        code = process.wait(timeout=SHUTDOWN_TIMEOUT)
    finally:
        # The launcher and the monitor it started are one group: neither outlives the test.
        processes.stop(process)
        executor.shutdown()
        probe.destroy_node()
        context.try_shutdown()
    output = log_path.read_text()
    assert code == 0, output
    assert 'process has finished cleanly' in output, output
    # log_level:=warn: the node's INFO line on start-up is not printed.
    node_lines = [line for line in output.splitlines() if f'[{namespace[1:]}.{PACKAGE}]' in line]
    assert not [line for line in node_lines if '[INFO]' in line], output
