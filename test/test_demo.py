"""`make demo` as a user runs it: the monitor, the scenario, the vibration simulator and the live
table on DDS (in this test run's domain), from the source tree's parameter file."""

from __future__ import annotations

import os
from pathlib import Path
import re
import subprocess
import sys

import processes  # test/processes.py
import pytest

from beck_monitor.tools import demo

ROOT = Path(__file__).resolve().parent.parent


def test_the_demo_reads_the_source_trees_parameter_file_without_an_ament_index(monkeypatch):
    # ROS from PyPI wheels sets no AMENT_PREFIX_PATH: the source tree's file must be found.
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    assert demo.params_file() == ROOT / 'config' / 'monitor.yaml'


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    """One run of the demo for the module: its exit status and its output."""
    tmp_path = tmp_path_factory.mktemp('demo')
    log_path = tmp_path / 'demo.log'
    environment = {**os.environ, 'TMPDIR': str(tmp_path)}
    # ROS from PyPI wheels sets no AMENT_PREFIX_PATH: the source tree's file must be found.
    environment.pop('AMENT_PREFIX_PATH', None)
    with open(log_path, 'w') as log:
        process = processes.start(
            [sys.executable, '-m', 'beck_monitor.tools.demo'],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=environment,
        )
        try:
            code = process.wait(timeout=300.0)
        finally:
            processes.stop(process)
    return code, log_path.read_text()


def test_the_demo_runs_to_its_summary_and_exits_cleanly(run):
    code, output = run
    assert code == 0, output
    assert 'Traceback' not in output, output
    assert f'parameters from {ROOT / "config" / "monitor.yaml"}' in output, output
    # The thrust ramps past the critical thrust: the table shows the flutter the monitor
    # published, and the summary the worst case over the default uncertainty box.
    assert 'flutter (first at' in output, output
    assert 'worst critical    290.2 kN' in output, output


def _kilonewtons(output: str, label: str) -> float:
    found = re.search(rf'^  {label} +([0-9.]+) kN', output, re.MULTILINE)
    assert found is not None, f'no {label!r} line in:\n{output}'
    return float(found.group(1))


def test_the_demo_identifies_the_hulls_damping_and_raises_the_worst_case(run):
    code, output = run
    assert code == 0, output
    # The true critical thrust is the engine's for the hull flown, independent of the node;
    # the nominal and the prior box's are the parameter file's (doc/worst_case.md).
    true = _kilonewtons(output, 'true critical')
    assert true == round(demo.hull_answers(ROOT / 'config' / 'monitor.yaml').true / 1e3, 1)
    assert _kilonewtons(output, 'nominal critical') == 610.0, output
    prior = _kilonewtons(output, 'prior worst case')
    assert prior == 290.2, output
    identified = _kilonewtons(output, 'identified')
    assert abs(identified - true) <= 0.05 * true, output
    worst = _kilonewtons(output, 'worst case')
    assert prior < worst <= identified, output
    assert re.search(
        r'^  model agreement   identified: mode frequencies off the model by ',
        output,
        re.MULTILINE,
    ), output
    # The live table showed the identification converging: an identified row with a number.
    assert re.search(r'/\d+  identified \(mode frequencies', output), output
