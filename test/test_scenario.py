"""The ``scenario`` executable as a user or the demo runs it: its usage, arguments it does not
take, and a mission no monitor listens to."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import uuid

import processes  # test/processes.py
import pytest

SCENARIO = Path(sys.executable).parent / 'scenario'


def _run(*argv: str) -> tuple[int, str, str]:
    process = processes.start(
        [str(SCENARIO), *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        out, err = process.communicate(timeout=60)
    finally:
        processes.stop(process)
    return process.returncode, out, err


def test_help_prints_the_usage_and_flies_nothing():
    code, out, err = _run('--help')
    assert code == 0 and out.startswith('usage: scenario'), (out, err)
    assert 'peak_thrust' in out and 'mission started' not in out + err


@pytest.mark.parametrize(
    'argv', [('--duration', '5'), ('--ros-args', '-p', 'duration:=5.0', '--', 'extra')]
)
def test_arguments_outside_ros_args_are_refused_in_one_line(argv):
    code, out, err = _run(*argv)
    assert code == 2 and out == '', (out, err)
    assert err.count('\n') == 1 and 'unrecognized arguments' in err, err


def test_a_mission_no_monitor_listens_to_ends_with_status_1():
    # A namespace of its own: no monitor of another test can be its subscriber.
    code, out, err = _run(
        '--ros-args', '-r', f'__ns:=/scenario_{uuid.uuid4().hex[:8]}', '-p', 'wait_timeout:=1.0'
    )
    assert code == 1, (out, err)
    assert 'no subscriber on thrust after 1 s, giving up' in out + err
    assert 'Traceback' not in out + err
