"""Build the package with colcon, as a ROS user would, and run what it installs.

colcon comes from PyPI (the 'test' extra of setup.py): colcon-ros identifies the ament_python
package from package.xml, and colcon-python-setup-py reads setup.py. No ROS apt package and no
``ament_package`` module are needed for that.
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import sysconfig
import time

import processes  # test/processes.py
import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = 'beck_monitor'
# What setup.py installs; everything else in the checkout (tests, venv, bench) stays out.
PACKAGE_FILES = [
    'package.xml',
    'setup.py',
    'setup.cfg',
    'resource',
    'config',
    'launch',
    'scripts',
    PACKAGE,
]
NODE_READY_TIMEOUT = 60.0  # s; the node imports numpy and scipy and may solve a model first
SHUTDOWN_TIMEOUT = 15.0  # s


def _colcon() -> str:
    colcon = shutil.which('colcon', path=sysconfig.get_path('scripts'))
    assert colcon is not None, (
        f'colcon is not installed beside {sys.executable}: install the test extra '
        "(pip install -e '.[test]', as make venv does)"
    )
    return colcon


def _sourced_environment(setup_script: Path) -> dict[str, str]:
    """The environment after ``. install/setup.sh``, as a shell user would have it."""
    result = subprocess.run(
        ['bash', '-c', '. "$0" && env -0', str(setup_script)],
        env=os.environ.copy(),
        capture_output=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, f'sourcing {setup_script} failed:\n{result.stderr.decode()}'
    pairs = (item.split('=', 1) for item in result.stdout.decode().split('\0') if '=' in item)
    return dict(pairs)


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """A colcon workspace holding a copy of the package, built into ``install/``."""
    root = tmp_path_factory.mktemp('colcon_ws')
    source = root / 'src' / PACKAGE
    source.mkdir(parents=True)
    for name in PACKAGE_FILES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(
                path, source / name, ignore=shutil.ignore_patterns('__pycache__', '*.pyc')
            )
        else:
            shutil.copy2(path, source / name)
    result = subprocess.run(
        [
            _colcon(),
            '--log-base',
            str(root / 'log'),
            'build',
            '--base-paths',
            str(root / 'src'),
            '--build-base',
            str(root / 'build'),
            '--install-base',
            str(root / 'install'),
            '--event-handlers',
            'console_direct+',
        ],
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, f'colcon build failed:\n{result.stdout}'
    return root


@pytest.fixture(scope='module')
def installed_env(workspace):
    env = _sourced_environment(workspace / 'install' / 'setup.sh')
    env['PYTHONUNBUFFERED'] = '1'
    return env


def _prefix(workspace: Path) -> Path:
    return workspace / 'install' / PACKAGE


@pytest.mark.parametrize(
    'script', ['monitor', 'query', 'identify', 'simulate', 'scenario', 'stability_map']
)
def test_colcon_installs_each_executable_where_ros2_run_looks(workspace, script):
    path = _prefix(workspace) / 'lib' / PACKAGE / script
    assert path.is_file(), f'{path} missing'
    assert os.access(path, os.X_OK), f'{path} is not executable'


@pytest.mark.parametrize(
    'relative',
    [
        f'share/ament_index/resource_index/packages/{PACKAGE}',
        f'share/{PACKAGE}/package.xml',
        f'share/{PACKAGE}/config/monitor.yaml',
        # Where `ros2 launch beck_monitor monitor.launch.py` looks for it.
        f'share/{PACKAGE}/launch/monitor.launch.py',
    ],
)
def test_colcon_installs_the_ament_index_marker_manifest_params_and_launch_files(
    workspace, relative
):
    assert (_prefix(workspace) / relative).is_file(), f'{relative} missing from the install'


@pytest.mark.parametrize('relative', ['config/monitor.yaml', 'launch/monitor.launch.py'])
def test_colcon_installs_the_files_of_the_source_tree_unchanged(workspace, relative):
    installed = _prefix(workspace) / 'share' / PACKAGE / relative
    assert installed.read_bytes() == (ROOT / relative).read_bytes()


def test_sourced_install_puts_the_package_on_the_ament_prefix_path(workspace, installed_env):
    prefixes = installed_env.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    assert str(_prefix(workspace)) in prefixes


def test_installed_query_prints_help(workspace, installed_env):
    result = subprocess.run(
        [str(_prefix(workspace) / 'lib' / PACKAGE / 'query'), '--help'],
        env=installed_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, f'query --help exited {result.returncode}:\n{result.stdout}'
    assert 'usage' in result.stdout.lower()


def _wait_for_node(name: str, process: subprocess.Popen, timeout: float) -> bool:
    """Whether node ``name`` joins the ROS graph within ``timeout`` s, before the process ends."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        probe = rclpy.create_node('package_layout_probe', context=context)
        try:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and process.poll() is None:
                if name in probe.get_node_names():
                    return True
                time.sleep(0.1)
            return False
        finally:
            probe.destroy_node()
    finally:
        context.try_shutdown()


def test_installed_monitor_runs_with_installed_params_file_and_stops_on_sigint(
    workspace, installed_env, tmp_path
):
    params_file = _prefix(workspace) / 'share' / PACKAGE / 'config' / 'monitor.yaml'
    log_path = tmp_path / 'monitor.log'
    with open(log_path, 'w') as log:
        process = processes.start(
            [
                str(_prefix(workspace) / 'lib' / PACKAGE / 'monitor'),
                '--ros-args',
                '--params-file',
                str(params_file),
            ],
            env=installed_env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            joined = _wait_for_node(PACKAGE, process, NODE_READY_TIMEOUT)
            assert joined, (
                f'node {PACKAGE} did not appear (exit code {process.poll()}):\n'
                f'{log_path.read_text()}'
            )
            process.send_signal(signal.SIGINT)
            code = process.wait(timeout=SHUTDOWN_TIMEOUT)
        finally:
            processes.stop(process)
    assert code == 0, f'monitor exited {code} on SIGINT:\n{log_path.read_text()}'
    # Its Fast DDS profile (beck_monitor/ros/dds.py) is installed beside its module.
    assert 'shared-memory port of 8192 messages' in log_path.read_text(), log_path.read_text()


def test_the_installed_monitor_takes_a_signal_sent_while_its_interpreter_starts(
    workspace, installed_env, tmp_path
):
    # scripts/monitor blocks SIGINT and SIGTERM before the interpreter starts: one sent then
    # stays pending until the node's first line ends it with exit code 0.
    log_path = tmp_path / 'monitor.log'
    with open(log_path, 'w') as log:
        process = processes.start(
            [str(_prefix(workspace) / 'lib' / PACKAGE / 'monitor'), '--ros-args'],
            env=installed_env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            assert processes.past_its_launch(process), log_path.read_text()
            time.sleep(0.01)  # in the interpreter's start
            process.send_signal(signal.SIGINT)
            code = process.wait(timeout=SHUTDOWN_TIMEOUT)
        finally:
            processes.stop(process)
    output = log_path.read_text()
    assert code == 0, output
    assert 'Traceback' not in output and 'Fatal' not in output, output
