"""The end of a test run fails on any process a test started and left behind."""

from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import processes  # test/processes.py

HERE = Path(__file__).resolve().parent

LEAKY = """
import sys

import processes


def test_leaves_a_process_behind():
    processes.start([sys.executable, '-c', 'import time; time.sleep(120)'])
"""


def test_a_process_left_behind_fails_the_run_and_is_ended(tmp_path):
    for name in ('conftest.py', 'processes.py'):
        shutil.copy(HERE / name, tmp_path / name)
    (tmp_path / 'test_leaky.py').write_text(LEAKY)
    run = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode != 0, run.stdout
    assert '1 passed' in run.stdout  # the test itself passed; the run did not
    assert 'processes left behind by the tests' in run.stdout, run.stdout
    [line] = [line for line in run.stdout.splitlines() if 'time.sleep(120)' in line]
    pid = int(line.split(':')[0])
    assert not [member for member in processes.members(pid) if member[0] == pid]


def test_a_group_is_stopped_with_the_children_its_leader_left():
    # The leader starts a child that ignores SIGTERM, then exits: the child is an orphan.
    script = (
        'import signal, subprocess, sys; '
        "subprocess.Popen([sys.executable, '-c', "
        "'import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(120)']); "
        'import time; time.sleep(120)'
    )
    leader = processes.start([sys.executable, '-c', script])
    try:
        deadline = time.monotonic() + 30.0
        while len(processes.members(leader.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(processes.members(leader.pid)) == 2
        processes.stop(leader, timeout=1.0)
        assert processes.members(leader.pid) == []
    finally:
        processes.signal_group(leader, signal.SIGKILL)
