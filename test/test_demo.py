"""`make demo` as a user runs it: the monitor, the scenario publisher and the live table on
DDS (in this test run's domain), from the source tree's parameter file."""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

import processes  # test/processes.py

from beck_monitor.tools import demo

ROOT = Path(__file__).resolve().parent.parent


def test_the_demo_reads_the_source_trees_parameter_file_without_an_ament_index(monkeypatch):
    # ROS from PyPI wheels sets no AMENT_PREFIX_PATH: the source tree's file must be found.
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    assert demo.params_file() == ROOT / 'config' / 'monitor.yaml'


def test_the_demo_runs_to_its_summary_and_exits_cleanly(tmp_path):
    log_path = tmp_path / 'demo.log'
    environment = {**os.environ, 'TMPDIR': str(tmp_path)}
    environment.pop('AMENT_PREFIX_PATH', None)
    with open(log_path, 'w') as log:
        process = processes.start(
            [sys.executable, '-m', 'beck_monitor.tools.demo'],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=environment,
        )
        try:
            code = process.wait(timeout=180.0)
        finally:
            processes.stop(process)
    output = log_path.read_text()
    assert code == 0, output
    assert 'Traceback' not in output, output
    assert f'parameters from {ROOT / "config" / "monitor.yaml"}' in output, output
    # The thrust ramps past the critical thrust: the table shows the flutter the monitor
    # published, and the summary the worst case over the default uncertainty box.
    assert 'flutter (first at' in output, output
    assert 'worst critical    290.2 kN' in output, output
