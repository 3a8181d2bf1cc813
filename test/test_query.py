"""The ``query`` command-line tool: its JSON answers, batches and refusals."""

from __future__ import annotations

import json
import math
from pathlib import Path
import subprocess
import sys

import pytest

from beck_monitor import params
from beck_monitor.assessment import assess
from beck_monitor.column import Column, PointMass, Support
from beck_monitor.model import build_model
from beck_monitor.query import main
from beck_monitor.stability import stability_windows

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'monitor.yaml'


def run(capsys, *argv: str) -> dict:
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_dimensionless_json_matches_the_engine(capsys):
    answer = run(capsys, '--kappa', '10', '--mass', '0.6:0.5:0.01', '--support', '0.8:rigid',
                 '--json')
    column = Column(kappa=10.0, masses=(PointMass(0.6, 0.5, 0.01),), supports=(Support(0.8),))
    expected = stability_windows(build_model(column), 150.0)
    assert answer['critical_load'] == pytest.approx(expected.critical_load, rel=1e-9)
    assert answer['mode'] == expected.mode.value
    assert answer['frequency'] == pytest.approx(expected.frequency, rel=1e-9)
    assert [w['state'] for w in answer['windows']] == [w.state.value for w in expected.windows]
    for got, want in zip(answer['windows'], expected.windows):
        assert (got['from'], got['to']) == pytest.approx((want.start, want.end), rel=1e-9)
    assert answer['windows'][0]['from'] == 0.0
    assert answer['windows'][-1]['to'] == 150.0
    assert set(answer['sensitivity']) >= {'d_critical_load_d_mass_ratio',
                                          'd_critical_load_d_position'}


def test_stable_column_reports_nulls(capsys):
    answer = run(capsys, '--p-max', '10', '--json')
    assert answer['critical_load'] is None
    assert answer['mode'] is None
    assert answer['frequency'] is None
    assert answer['windows'] == [{'from': 0.0, 'to': 10.0, 'state': 'stable'}]


def test_full_model_and_mode_count_are_honoured(capsys):
    full = run(capsys, '--mass', '1:1', '--modes', 'full', '--json')
    reduced = run(capsys, '--mass', '1:1', '--modes', '12', '--elements', '30', '--json')
    assert full['critical_load'] == pytest.approx(16.21, rel=1e-3)
    assert reduced['critical_load'] == pytest.approx(16.21, rel=2e-3)


def test_physical_case_reads_the_node_parameter_file(capsys):
    answer = run(capsys, '--params', str(CONFIG), '--thrust', '3e5', '--payload-position',
                 '4.5', '--payload-mass', '80', '--json')
    values = params.load_params_file(CONFIG)
    vehicle = params.vehicle_from(values).with_payload(mass=80.0, position=4.5)
    expected = assess(vehicle, params.model_settings_from(values))
    assert answer['critical_thrust_n'] == pytest.approx(expected.critical_thrust, rel=1e-9)
    assert answer['margin'] == pytest.approx(1.0 - 3e5 / expected.critical_thrust, rel=1e-9)
    assert answer['state'] == expected.state_at(3e5).value
    assert answer['flutter_frequency_hz'] == pytest.approx(expected.flutter_frequency_hz,
                                                           rel=1e-9)
    sensitivity = answer['sensitivity']
    assert math.isfinite(sensitivity['d_critical_thrust_d_payload_mass'])
    assert math.isfinite(sensitivity['d_critical_thrust_d_payload_position'])


def test_thrust_beyond_the_searched_range_is_unknown_with_a_bounded_margin(capsys):
    answer = run(capsys, '--params', str(CONFIG), '--p-max', '10', '--thrust', '5e5', '--json')
    values = params.load_params_file(CONFIG)
    searched = params.vehicle_from(values).load_to_thrust(10.0)
    assert answer['critical_thrust_n'] is None
    assert answer['state'] == 'unknown'
    assert answer['margin'] == pytest.approx(1.0 - 5e5 / searched)
    assert answer['margin'] < 0.0


def test_batch_answers_every_line_in_order_and_survives_bad_ones(tmp_path, capsys):
    cases = tmp_path / 'cases.jsonl'
    cases.write_text('\n'.join([
        json.dumps({'kappa': 100.0}),
        'not json',
        json.dumps({'masses': [[1.0, 1.0]], 'p_max': 40.0, 'modes': 'full'}),
        json.dumps({'supports': [[0.5, -1.0]]}),
        json.dumps({'supports': [[1.0, 'rigid']], 'elements': 20}),
        json.dumps({'colour': 'red'}),
    ]) + '\n')
    assert main(['--batch', str(cases)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == 6
    assert lines[0]['critical_load'] == pytest.approx(20.05, rel=5e-4)
    assert 'not valid JSON' in lines[1]['error']
    assert [w['state'] for w in lines[2]['windows']] == ['stable', 'flutter', 'divergence']
    assert lines[2]['windows'][-1]['to'] == 40.0
    assert 'support stiffness' in lines[3]['error']
    assert lines[4]['mode'] == 'divergence'
    assert "unknown key 'colour'" in lines[5]['error']


@pytest.mark.parametrize('argv, word', [
    (['--mass', '1.5:1'], 'mass position'),
    (['--mass', '0.5'], 'XI:RATIO'),
    (['--support', '0.5:soft'], 'support stiffness'),
    (['--kappa', 'nan'], '--kappa'),
    (['--kappa', '-1'], 'kappa'),
    (['--modes', '0'], '--modes'),
    (['--elements', '1'], '--elements'),
    (['--p-max', '-5'], '--p-max'),
    (['--payload-mass', '10'], '--params'),
    (['--params', '/nonexistent.yaml'], 'cannot read'),
    (['--params', str(CONFIG), '--payload-position', '99'], 'off the hull'),
])
def test_bad_arguments_exit_2_with_one_line_naming_the_problem(argv, word, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert word in err


def test_module_entry_point_runs(tmp_path):
    done = subprocess.run([sys.executable, '-m', 'beck_monitor.query', '--mass', '1:1'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'critical load p = 16.21' in done.stdout
    assert 'divergence' in done.stdout
