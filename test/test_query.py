"""The ``query`` command-line tool: its JSON answers, batches and refusals."""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

import processes  # test/processes.py
import pytest

from beck_monitor.core import params
from beck_monitor.engine.assessment import assess
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import build_model
from beck_monitor.engine.stability import stability_windows, State
from beck_monitor.tools.query import main

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'monitor.yaml'


def strict_loads(text: str):
    def refuse(token: str):
        raise ValueError(f'non-standard JSON token {token}')

    return json.loads(text, parse_constant=refuse)


def run(capsys, *argv: str) -> dict:
    assert main(list(argv)) == 0
    return strict_loads(capsys.readouterr().out)


def refusal(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as stop:
        main(list(argv))
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    return err


def test_dimensionless_json_matches_the_engine(capsys):
    answer = run(
        capsys, '--kappa', '10', '--mass', '0.6:0.5:0.01', '--support', '0.8:rigid', '--json'
    )
    column = Column(kappa=10.0, masses=(PointMass(0.6, 0.5, 0.01),), supports=(Support(0.8),))
    expected = stability_windows(build_model(column), 150.0)
    assert answer['critical_load'] == pytest.approx(expected.critical_load, rel=1e-9)
    assert answer['mode'] == expected.mode.value
    if expected.mode is State.FLUTTER:
        assert answer['frequency'] == pytest.approx(expected.frequency, rel=1e-9)
    else:  # the engine's 0 for a divergence onset: no flutter frequency
        assert answer['frequency'] is None and answer['frequency_reason']
    assert [w['state'] for w in answer['windows']] == [w.state.value for w in expected.windows]
    for got, want in zip(answer['windows'], expected.windows):
        assert (got['from'], got['to']) == pytest.approx((want.start, want.end), rel=1e-9)
    assert answer['windows'][0]['from'] == 0.0
    assert answer['windows'][-1]['to'] == 150.0
    assert set(answer['sensitivity']) >= {
        'd_critical_load_d_mass_ratio',
        'd_critical_load_d_position',
    }


def test_stable_column_reports_nulls_with_the_reason(capsys):
    answer = run(capsys, '--p-max', '10', '--json')
    assert answer['critical_load'] is None
    assert answer['critical_load_reason'] == 'stable up to p_max = 10'
    assert answer['mode'] is None
    assert answer['frequency'] is None
    assert answer['frequency_reason'] == 'stable up to p_max = 10'
    assert answer['windows'] == [{'from': 0.0, 'to': 10.0, 'state': 'stable'}]


def test_full_model_and_mode_count_are_honoured(capsys):
    full = run(capsys, '--mass', '1:1', '--modes', 'full', '--json')
    reduced = run(capsys, '--mass', '1:1', '--modes', '12', '--elements', '30', '--json')
    assert full['critical_load'] == pytest.approx(16.21, rel=1e-3)
    assert reduced['critical_load'] == pytest.approx(16.21, rel=2e-3)


def test_modes_0_is_the_full_model_as_in_the_parameter_file(capsys):
    full = run(capsys, '--mass', '1:1', '--modes', 'full', '--json')
    assert run(capsys, '--mass', '1:1', '--modes', '0', '--json') == full
    assert full['model']['kind'] == 'full'


def test_physical_case_reads_the_node_parameter_file(capsys):
    answer = run(
        capsys,
        '--params',
        str(CONFIG),
        '--thrust',
        '3e5',
        '--payload-position',
        '4.5',
        '--payload-mass',
        '80',
        '--json',
    )
    values = params.load_params_file(CONFIG)
    vehicle = params.vehicle_from(values).with_payload(mass=80.0, position=4.5)
    expected = assess(vehicle, params.model_settings_from(values))
    assert answer['critical_thrust_n'] == pytest.approx(expected.critical_thrust, rel=1e-9)
    assert answer['margin'] == pytest.approx(1.0 - 3e5 / expected.critical_thrust, rel=1e-9)
    assert answer['state'] == expected.state_at(3e5).value
    assert answer['flutter_frequency_hz'] == pytest.approx(expected.flutter_frequency_hz, rel=1e-9)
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


def test_the_text_answer_says_why_a_thrust_beyond_the_searched_range_is_unknown(capsys):
    assert main(['--params', str(CONFIG), '--thrust', '5e6']) == 0
    line = next(s for s in capsys.readouterr().out.splitlines() if s.startswith('at '))
    assert line.startswith(
        'at 5e+06 N: unknown (the thrust is beyond the searched range (p_max): raise --p-max), '
        'margin -'
    ), line


def test_physical_answer_is_strict_json_with_reasons_beside_its_nulls(capsys):
    answer = run(capsys, '--params', str(CONFIG), '--p-max', '10', '--thrust=1e15', '--json')
    assert answer['critical_thrust_n'] is None
    assert answer['critical_thrust_n_reason'] == 'stable up to p_max = 10'
    assert answer['state'] == 'unknown' and 'beyond the searched range' in answer['state_reason']
    assert answer['margin'] < -1e8


@pytest.mark.parametrize(
    'argv', [['--thrust', '-1e5'], ['--thrust=-1e5'], ['--thrust', '-100000']]
)
def test_a_negative_thrust_is_a_value_in_either_spelling(argv, capsys):
    answer = run(capsys, '--params', str(CONFIG), *argv, '--json')
    assert answer['thrust_n'] == -1e5
    assert answer['state'] == 'stable'


@pytest.mark.parametrize(
    'argv, given',
    [
        (['--thrust', '1e5', '--thrust=-2e5'], "--thrust given twice ('1e5', then '-2e5')"),
        (['--json', '--json'], '--json given twice'),
    ],
)
def test_an_option_given_twice_is_refused_not_half_taken(argv, given, capsys):
    with pytest.raises(SystemExit) as stop:
        main(['--params', str(CONFIG), *argv])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert given in err and err.count('\n') == 1


def test_set_answers_as_the_parameter_file_with_those_values(capsys, tmp_path):
    # A designer's what-if: another support, unfollowed, and a rotary inertia.
    changed = tmp_path / 'changed.yaml'
    changed.write_text(
        CONFIG.read_text()
        .replace('stiffness: 200000.0', 'stiffness: 80000.0')
        .replace('follows_payload: true', 'follows_payload: false')
        .replace('rotary_inertia: 0.0', 'rotary_inertia: 1.5')
    )
    edited = run(capsys, '--params', str(changed), '--thrust', '3e5', '--json')
    assert (
        edited['critical_thrust_n']
        != run(capsys, '--params', str(CONFIG), '--json')['critical_thrust_n']
    )
    settings = (
        'support.stiffness=80000',
        'support.follows_payload=false',
        'payload.rotary_inertia=1.5',
    )
    options = [word for setting in settings for word in ('--set', setting)]
    answer = run(capsys, '--params', str(CONFIG), '--thrust', '3e5', *options, '--json')
    for key in ('critical_thrust_n', 'mode', 'margin', 'state', 'windows_n', 'robust'):
        assert answer[key] == edited[key], key


def test_text_output_keeps_numbers_short_for_a_huge_thrust(capsys):
    assert main(['--params', str(CONFIG), '--thrust', '1e15']) == 0
    out = capsys.readouterr().out
    assert 'margin -1.639e+09' in out
    assert max(len(word) for word in out.split()) < 20


def test_batch_answers_every_line_in_order_and_survives_bad_ones(tmp_path, capsys):
    cases = tmp_path / 'cases.jsonl'
    cases.write_text(
        '\n'.join(
            [
                json.dumps({'kappa': 100.0}),
                'not json',
                json.dumps({'masses': [[1.0, 1.0]], 'p_max': 40.0, 'modes': 'full'}),
                json.dumps({'supports': [[0.5, -1.0]]}),
                json.dumps({'supports': [[1.0, 'rigid']], 'elements': 20}),
                json.dumps({'colour': 'red'}),
                # The first value would be answered unseen had the last one been taken.
                '{"kappa": 1.0, "kappa": 2.0}',
            ]
        )
        + '\n'
    )
    assert main(['--batch', str(cases)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == 7
    assert lines[0]['critical_load'] == pytest.approx(20.05, rel=5e-4)
    assert 'not valid JSON' in lines[1]['error']
    assert [w['state'] for w in lines[2]['windows']] == ['stable', 'flutter', 'divergence']
    assert lines[2]['windows'][-1]['to'] == 40.0
    assert 'support stiffness' in lines[3]['error']
    assert lines[4]['mode'] == 'divergence'
    assert "unknown key 'colour'" in lines[5]['error']
    assert lines[6] == {'error': "line 7: not a case: key 'kappa' given twice"}


@pytest.mark.parametrize(
    'argv, word',
    [
        (['--mass', '1.5:1'], 'mass position'),
        (['--mass', '0.5'], 'XI:RATIO'),
        (['--support', '0.5:soft'], 'support stiffness'),
        (['--kappa', 'nan'], '--kappa'),
        (['--kappa', '-1'], 'kappa'),
        (['--modes=-1'], "--modes must be an integer from 1 to 48, or 0 or 'full'"),
        (['--modes', '2.5'], "--modes must be an integer from 1 to 48, or 0 or 'full'"),
        (['--modes', 'half'], "--modes must be an integer from 1 to 48, or 0 or 'full'"),
        (['--elements', '1'], '--elements'),
        (['--p-max', '-5'], '--p-max'),
        (['--payload-mass', '10'], '--params'),
        (['--params', '/nonexistent.yaml'], 'cannot read'),
        (
            ['--params', str(CONFIG), '--payload-position', '99'],
            'payload.position 99.0 m is off the hull',
        ),
        (['--set', 'payload.mass=50.0'], '--set needs --params FILE'),
        *(
            (['--params', str(CONFIG), '--set', setting], word)
            for setting, word in (
                ('vehicle.lenght=6.0', "--set: 'vehicle.lenght' is not a parameter a query"),
                ('vibration.window=3.0', "'vibration.window' is not a parameter a query"),
                ('support.stiffness', "--set must be NAME=VALUE, got 'support.stiffness'"),
                ('support.stiffness=-1', '--set: support.stiffness must be >= 0'),
                ('support.rigid=yes', "--set: support.rigid must be true or false, got 'yes'"),
                ('payload.position=9.0', '--set: payload.position 9.0 m is off the hull'),
                (
                    'support.position=2.0',
                    '--set: support.position has no effect here: support.follows_payload',
                ),
            )
        ),
        (
            ['--params', str(CONFIG), '--set', 'payload.mass=50.0', '--set', 'payload.mass=70'],
            '--set: payload.mass given twice (--set and --set)',
        ),
        (
            ['--params', str(CONFIG), '--payload-mass', '80', '--set', 'payload.mass=70.0'],
            '--set: payload.mass given twice (--payload-mass and --set)',
        ),
    ],
)
def test_bad_arguments_exit_2_with_one_line_naming_the_problem(argv, word, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert word in err


def test_module_entry_point_runs(tmp_path):
    done = subprocess.run(
        [sys.executable, '-m', 'beck_monitor.tools.query', '--mass', '1:1'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert 'critical load p = 16.21' in done.stdout
    assert 'divergence' in done.stdout


def test_batch_gives_exactly_one_answer_per_line_whatever_it_holds(tmp_path, capsys):
    lines = [
        b'{"kappa": 100.0, "p_max": 30}',
        b'\xff\xfe not utf-8',
        b'[' * 20000 + b']' * 20000,
        b'"' + b'x' * 300000 + b'"',
        b'{"kappa": true}',
        b'{"masses": 5}',
        b'{"elements": 100000}',
        b'{"masses": ' + json.dumps([[0.5, 0.1]] * 1000).encode() + b'}',
        b'',
        b'{"p_max": 1e308}',
        b'{"modes": "full", "elements": 100, "internal_damping": 0.01}',
        b'{"kappa": 1' + b'0' * 400 + b'}',
        b'"just a string"',
        b'{"supports": [[0.5, "soft"]]}',
        b'{"kappa": 10, "p_max": 30}',
    ]
    cases = tmp_path / 'cases.jsonl'
    cases.write_bytes(b'\n'.join(lines) + b'\n')
    assert main(['--batch', str(cases)]) == 0
    answers = [strict_loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(answers) == len(lines)
    assert answers[0]['critical_load'] == pytest.approx(20.05, rel=5e-4)
    assert answers[-1]['critical_load'] == pytest.approx(20.05, rel=5e-4)
    expected = [
        'not UTF-8',
        'nested too deeply',
        'longer than 100000',
        'kappa must be a number, got True',
        'masses must be a list',
        'elements must be an integer from 2 to 100',
        'masses: at most 8 entries',
        'empty line',
        'p_max must be <= 1000',
        'case too large',
        'kappa must be <= 1e+06',
        'a case must be a JSON object',
        'support stiffness must be a number',
    ]
    for number, (answer, word) in enumerate(zip(answers[1:-1], expected), start=2):
        assert answer['error'].startswith(f'line {number}: '), answer
        assert word in answer['error'], answer


def test_batch_takes_the_command_line_case_options_as_defaults(tmp_path, capsys):
    cases = tmp_path / 'cases.jsonl'
    cases.write_text('{}\n{"p_max": 30}\n{"masses": []}\n')
    assert main(['--batch', str(cases), '--p-max', '10', '--mass', '1:1']) == 0
    answers = [strict_loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [a['windows'][-1]['to'] for a in answers] == [10.0, 30.0, 10.0]
    # The default mass (tip mass, 16.21) applies until a line gives its own masses.
    assert answers[0]['critical_load'] is None
    assert answers[1]['critical_load'] == pytest.approx(16.21, rel=1e-3)
    assert answers[2]['critical_load'] is None


def test_a_batch_line_whose_reduced_model_misses_a_window_is_answered_by_the_full_model(
    tmp_path, capsys
):
    # A stiff spring at midspan: the exact column flutters from 71.420 to 72.166, which the
    # 16 modes miss (test_extremes); the line's windows are the full model's, and say so.
    cases = tmp_path / 'cases.jsonl'
    cases.write_text('{"supports": [[0.5, 1000000]], "p_max": 150}\n')
    assert main(['--batch', str(cases)]) == 0
    answer = strict_loads(capsys.readouterr().out)
    assert answer['model']['kind'] == 'full'
    assert 'comes close to an instability at p = 71.78' in answer['model']['note']
    assert answer['mode'] == 'flutter'
    assert answer['critical_load'] == pytest.approx(71.420, rel=5e-4)
    flutter = answer['windows'][1]
    assert flutter['state'] == 'flutter' and flutter['to'] == pytest.approx(72.166, rel=5e-4)


@pytest.mark.parametrize(
    'option',
    [
        ['--params', str(CONFIG)],
        ['--thrust', '5'],
        ['--payload-mass', '3'],
        ['--payload-position', '1'],
        ['--set', 'payload.mass=3.0'],
    ],
)
def test_batch_refuses_the_physical_options(option, tmp_path, capsys):
    cases = tmp_path / 'cases.jsonl'
    cases.write_text('{}\n')
    assert option[0] in refusal(capsys, '--batch', str(cases), *option)


def test_batch_refuses_a_bad_default_before_the_first_line(tmp_path, capsys):
    cases = tmp_path / 'cases.jsonl'
    cases.write_text('{}\n')
    assert '--modes' in refusal(capsys, '--batch', str(cases), '--modes', '999')


@pytest.mark.parametrize(
    'argv, word',
    [
        (['--elements', '100000'], '--elements must be an integer from 2 to 100'),
        (['--modes', '999'], '--modes must be an integer from 1 to 48'),
        (['--p-max', '1e6'], '--p-max must be <= 1000'),
        (['--kappa', 'true'], '--kappa must be a number'),
        (['--support', '0.5:1e308'], 'support stiffness must be <= 1e+09'),
        (['--modes', 'full', '--elements', '100', '--internal-damping', '0.01'], 'case too large'),
        (['--mass', '0.1:1'] * 9, '--mass: at most 8'),
        (['--params', str(CONFIG), '--modes', '999'], '--modes'),
        (['--params', str(CONFIG), '--kappa', '3'], '--kappa describes a dimensionless column'),
        (['--params', str(CONFIG), '--thrust', '1e300'], '--thrust must be <= 1e+15'),
        (['--elements', '40.0'], '--elements must be an integer'),
        (['--internal-damping', '1e5'], '--internal-damping must be <= 1000'),
    ],
)
def test_oversized_arguments_are_refused_at_once(argv, word, capsys):
    assert word in refusal(capsys, *argv)


def _params_file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / 'monitor.yaml'
    path.write_text(body)
    return path


ROS_VALUES = """/**:
  ros__parameters:
    vehicle:
      length: 6                         # an integer for a double
      bending_stiffness: 1.1e6          # a double to ROS, a string to YAML 1.1
      foundation_stiffness: 2.0E+3
    support:
      stiffness: 2e5
      rigid: False
    monitor:
      hardware_id: 'hull 7'
"""


def test_params_file_numbers_are_read_as_ros_reads_them(tmp_path):
    values = params.load_params_file(_params_file(tmp_path, ROS_VALUES))
    assert values['vehicle.length'] == 6.0 and isinstance(values['vehicle.length'], float)
    assert values['vehicle.bending_stiffness'] == 1.1e6
    assert values['vehicle.foundation_stiffness'] == 2000.0
    assert values['support.stiffness'] == 2e5
    assert values['support.rigid'] is False
    assert values['monitor.hardware_id'] == 'hull 7'


@pytest.mark.parametrize(
    'body, word',
    [
        ('/**:\n  ros__parameters:\n    vehicle:\n      length: "6.0"\n', 'must be a number'),
        ('/**:\n  ros__parameters:\n    model:\n      elements: 40.0\n', 'must be an integer'),
        ('/**:\n  ros__parameters:\n    vehicle:\n      length: 1e999\n', 'must be a number'),
        ('/**:\n  ros__parameters:\n    support:\n      rigid: 1\n', 'true or false'),
        ('other_node:\n  ros__parameters:\n    vehicle:\n      length: 6.0\n', 'no section'),
        ('/**:\n  ros__parameters:\n    vehicle:\n      length:\n', 'no value at line 4'),
    ],
)
def test_params_file_values_ros_would_not_take_are_refused(tmp_path, body, word):
    with pytest.raises(ValueError, match=word):
        params.load_params_file(_params_file(tmp_path, body))


def test_params_file_sections_apply_by_node_name_wildcards_in_file_order(tmp_path):
    body = (
        '/**:\n  ros__parameters:\n    payload:\n      mass: 10.0\n'
        '/**/beck_monitor:\n  ros__parameters:\n    payload:\n      mass: 20.0\n'
        '/other:\n  ros__parameters:\n    payload:\n      mass: 30.0\n'
        '/ns:\n  beck_monitor:\n    ros__parameters:\n      payload:\n        mass: 40.0\n'
    )
    assert params.load_params_file(_params_file(tmp_path, body))['payload.mass'] == 20.0


ROS_TYPED_FILE = """/**:
  ros__parameters:
    vehicle:
      length: 7                         # an integer for a double
      bending_stiffness: 1.2e6          # a double to ROS, a string to YAML 1.1
      foundation_stiffness: 2.5E+3
      mass_per_length: 4.1e+1
    payload:
      mass: 6.5e1
      position: 3
    support:
      stiffness: 1.5e5
      rigid: False
    model:
      elements: 30
      p_max: 1.2e2
    monitor:
      warn_margin: .25
      hardware_id: 'hull 7'
    vibration:
      topics: [accelerometer_0, 'aft/accel']
      positions: [1, 7]                 # an integer array for a double array
"""


def _node_parameters(path: Path) -> dict[str, Any]:
    """Every parameter of the beck_monitor node started with ``--params-file path``, over DDS."""
    import uuid

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    # The environment from conftest.py (loopback, test domain) is inherited; a namespace of
    # its own keeps any other monitor of the run from answering for this one.
    namespace = f'/params_{uuid.uuid4().hex[:8]}'
    process = processes.start(
        [
            sys.executable,
            '-m',
            'beck_monitor.ros',
            '--ros-args',
            '--params-file',
            str(path),
            '-r',
            f'__ns:={namespace}',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ),
    )
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    probe = rclpy.create_node('params_probe', context=context)
    executor.add_node(probe)
    client = AsyncParameterClient(probe, f'{namespace}/{params.NODE_NAME}')

    def spin_until(predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline and process.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        return predicate()

    try:
        assert spin_until(lambda: client.services_are_ready(), 30.0), 'no parameter services'
        names = [spec.name for spec in params.PARAMETERS]
        # A service being ready means the request reaches it; its answer can still go out
        # before the way back is matched and be lost, so the request is repeated.
        for _ in range(10):
            future = client.get_parameters(names)
            if spin_until(future.done, 3.0):
                break
        assert future.done(), 'no answer to get_parameters'
        got = {
            name: parameter_value_to_python(value)
            for name, value in zip(names, future.result().values)
        }
        # ROS answers an array as a list, the table holds it as a tuple.
        return {k: tuple(v) if isinstance(v, list) else v for k, v in got.items()}
    finally:
        executor.shutdown()
        probe.destroy_node()
        context.try_shutdown()
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            process.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            processes.stop(process)
            process.communicate()


@pytest.mark.parametrize('body', [None, ROS_TYPED_FILE], ids=['config', 'ros-typed'])
def test_params_file_reads_as_the_node_reads_it_over_dds(tmp_path, body):
    path = CONFIG if body is None else _params_file(tmp_path, body)
    expected = params.load_params_file(path)
    if body is not None:
        assert expected['vehicle.bending_stiffness'] == 1.2e6
        assert expected != params.DEFAULTS
    got = _node_parameters(path)
    assert got == expected
    assert all(type(got[name]) is type(expected[name]) for name in got)


def test_a_vehicle_beyond_the_limits_is_refused_before_any_computation(tmp_path, capsys):
    body = CONFIG.read_text().replace(
        'internal_damping_time: 0.0', 'internal_damping_time: 1000.0'
    )
    path = _params_file(tmp_path, body)
    assert params.load_params_file(path)['vehicle.internal_damping_time'] == 1000.0
    error = refusal(capsys, '--params', str(path))
    assert 'internal damping gamma = 4' in error and 'is beyond 1000' in error


# -- worst case over uncertain parameters ------------------------------------------------------


def test_internal_damping_range_gives_the_destabilising_paradox_as_a_limit(capsys):
    # REFERENCE.md: gamma -> 0+ lowers Beck's 20.05 to about 10.94 (flutter).
    answer = run(capsys, '--internal-damping-range', '0:0.01', '--json')
    robust = answer['robust']
    assert robust['critical_load'] == pytest.approx(10.94, abs=0.01)
    assert robust['mode'] == 'flutter'
    assert robust['limit'] == 'internal_damping -> 0+'
    assert robust['at'] == {'internal_damping': 0.0}
    assert robust['nominal_critical_load'] == pytest.approx(20.05, abs=0.01)
    assert answer['critical_load'] == pytest.approx(robust['nominal_critical_load'], rel=1e-5)


def test_a_batch_line_ranges_equal_the_range_options(tmp_path, capsys):
    from beck_monitor.engine.robust import worst_case

    argv = ['--mass', '1:1', '--kappa-range', '0:50', '--external-damping-range', '0.5:2']
    flag = run(capsys, *argv, '--json')['robust']
    cases = tmp_path / 'cases.jsonl'
    cases.write_text(
        json.dumps(
            {'masses': [[1.0, 1.0]], 'ranges': {'kappa': [0, 50], 'external_damping': [0.5, 2]}}
        )
        + '\n'
    )
    assert main(['--batch', str(cases)]) == 0
    line = strict_loads(capsys.readouterr().out)['robust']
    assert line == flag
    direct = worst_case(
        Column(masses=(PointMass(1.0, 1.0),)),
        {'kappa': [0.0, 50.0], 'external_damping': [0.5, 2.0]},
    )
    assert flag['critical_load'] == pytest.approx(direct.critical_load, rel=1e-9)
    assert flag['at'] == pytest.approx(direct.at)


def test_command_line_ranges_are_every_batch_lines_default(tmp_path, capsys):
    cases = tmp_path / 'cases.jsonl'
    cases.write_text('{}\n{"ranges": {"internal_damping": [0.01, 0.01]}}\n')
    assert main(['--batch', str(cases), '--internal-damping-range', '0:0.01']) == 0
    first, second = (strict_loads(line)['robust'] for line in capsys.readouterr().out.splitlines())
    assert first['limit'] == 'internal_damping -> 0+'
    # A line's own ranges win: a fixed damping of 0.01 is attained, 10.966 (REFERENCE.md).
    assert second['limit'] is None
    assert second['critical_load'] == pytest.approx(10.97, abs=0.01)


@pytest.mark.parametrize(
    'argv, word',
    [
        (['--internal-damping-range', '1:0'], 'lo <= hi'),
        (['--kappa-range', '0'], 'LO:HI'),
        (['--kappa-range', '0:1e9'], '--kappa-range'),
        (['--mass-ratio-range', '0:nan'], '--mass-ratio-range'),
        (['--params', str(CONFIG), '--kappa-range', '0:1'], 'uncertainty'),
    ],
)
def test_bad_ranges_are_refused_with_one_line(argv, word, capsys):
    assert word in refusal(capsys, *argv)


def test_bad_batch_ranges_are_answered_with_an_error(tmp_path, capsys):
    cases = tmp_path / 'cases.jsonl'
    cases.write_text(
        '\n'.join(
            json.dumps(line)
            for line in [
                {'ranges': {'internal_damping': [0, True]}},
                {'ranges': {'colour': [0, 1]}},
                {'ranges': []},
                {'ranges': {'kappa': [2, 1]}},
            ]
        )
        + '\n'
    )
    assert main(['--batch', str(cases)]) == 0
    errors = [strict_loads(line)['error'] for line in capsys.readouterr().out.splitlines()]
    assert len(errors) == 4
    assert 'must be a number' in errors[0]
    assert "unknown parameter 'colour'" in errors[1]
    assert 'parameter: [lo, hi]' in errors[2]
    assert 'lo <= hi' in errors[3]


def test_text_output_names_the_worst_case(capsys):
    assert main(['--internal-damping-range', '0:0.01']) == 0
    assert 'worst case p = 10.939 (flutter; internal_damping -> 0+)' in capsys.readouterr().out


def test_an_argument_with_a_line_break_is_refused_on_one_line(capsys):
    assert 'unrecognized arguments: \\n0' in refusal(capsys, '\n0')


def test_physical_case_adds_the_worst_case_over_the_files_uncertainty(capsys):
    from beck_monitor.core.params import physical_ranges_from
    from beck_monitor.engine.robust import vehicle_worst_case

    answer = run(capsys, '--params', str(CONFIG), '--thrust', '3e5', '--json')
    values = params.load_params_file(CONFIG)
    worst = vehicle_worst_case(
        params.vehicle_from(values),
        physical_ranges_from(values),
        params.model_settings_from(values),
    )
    robust = answer['robust']
    assert robust['critical_thrust_n'] == pytest.approx(worst.critical_thrust_n, rel=1e-9)
    assert robust['margin'] == pytest.approx(1.0 - 3e5 / worst.critical_thrust_n, rel=1e-9)
    # The default assumes vanishing internal damping may be real: about half the nominal.
    assert robust['limit'] == 'internal_damping -> 0+'
    assert robust['critical_thrust_n'] < 0.5 * answer['critical_thrust_n']


def test_physical_case_without_uncertainty_has_no_worst_case(tmp_path, capsys):
    body = CONFIG.read_text().replace(
        'internal_damping_time_max: 0.001', 'internal_damping_time_max: 0.0'
    )
    assert body != CONFIG.read_text()
    path = tmp_path / 'certain.yaml'
    path.write_text(body)
    assert 'robust' not in run(capsys, '--params', str(path), '--json')


def test_the_answer_names_the_model_that_gave_it(capsys):
    assert run(capsys, '--json')['model'] == {
        'kind': 'reduced',
        'modes': 16,
        'elements': 40,
        'note': '',
    }
    fewer = run(capsys, '--modes', '8', '--json')['model']
    assert fewer['modes'] == 16 and '16 modes instead of 8' in fewer['note']
    heavy = run(capsys, '--mass', '1:10000', '--json')
    assert heavy['model']['kind'] == 'full' and 'mass ratio' in heavy['model']['note']
    # The heavy tip mass flutters briefly before it diverges (a complex pair at p = 20.15).
    assert [w['state'] for w in heavy['windows'][:3]] == ['stable', 'flutter', 'divergence']


def test_a_damped_case_sent_to_the_full_model_beyond_the_work_limit_is_refused(capsys):
    """Sized as a reduced case it passes the work limit; its damped answer moves with more
    modes, so the full model would answer, whose search is beyond the limit: refused at
    once, saying both."""
    err = refusal(
        capsys,
        '--kappa',
        '19492.6',
        '--internal-damping',
        '0.00945',
        '--mass',
        '0.9812:0.0593',
        '--mass',
        '0.0654:0.0203',
        '--elements',
        '100',
    )
    assert (
        'from 16 to 24 modes (more than 0.03 %), so the full model would answer, '
        'and case too large' in err
    )
    assert '(full model of 100 elements, damped' in err


def test_a_damped_case_the_check_passes_is_answered_by_the_richer_model(capsys):
    answer = run(capsys, '--internal-damping', '0.01', '--json')
    assert (answer['model']['kind'], answer['model']['modes']) == ('reduced', 24)
    assert answer['critical_load'] == pytest.approx(10.97, rel=5e-3)


def test_a_divergence_first_has_no_frequency_and_says_why(capsys, tmp_path):
    answer = run(capsys, '--support', '1:rigid', '--json')
    assert answer['mode'] == 'divergence'
    assert answer['frequency'] is None
    assert answer['frequency_reason'] == 'the first instability is divergence'
    # The same for a vehicle from a parameter file: a rigid support at the tail. (At
    # mid-length one opens a flutter window 0.0008 wide first, at p = 71.794.)
    text = CONFIG.read_text().replace('follows_payload: true', 'follows_payload: false')
    text = text.replace(
        'position: 3.0                     # m from the clamped end, when not following',
        'position: 6.0                     # m from the clamped end, when not following',
    )
    path = _params_file(tmp_path, text.replace('rigid: false', 'rigid: true'))
    answer = run(capsys, '--params', str(path), '--thrust', '1e5', '--json')
    assert (answer['mode'], answer['frequency'], answer['flutter_frequency_hz']) == (
        'divergence',
        None,
        None,
    )
    assert answer['flutter_frequency_hz_reason'] == 'the first instability is divergence'


def test_a_reader_that_goes_away_stops_the_output_without_a_traceback(tmp_path):
    """``query --batch - | head -c 100``: the rest of the answers have no reader."""
    cases = tmp_path / 'cases.jsonl'
    cases.write_text('{"kappa": 1}\n' * 3000)
    err = tmp_path / 'err.txt'
    script = (
        f'{sys.executable} -m beck_monitor.tools.query --batch - < {cases} 2> {err} '
        f'| head -c 100 > /dev/null; exit ${{PIPESTATUS[0]}}'
    )
    done = subprocess.run(['bash', '-c', script], timeout=120)
    assert done.returncode == 1
    assert err.read_text() == ''


@pytest.mark.parametrize(
    'argv', [['--internal-damping=1e-12'], ['--external-damping=1.8e-60'], ['--batch', '-']]
)
def test_a_damping_too_small_to_resolve_is_refused(capsys, monkeypatch, argv):
    """Between zero and 1e-9 the damped search cannot tell a growth rate from zero (and one
    such search took 26 s): refused, with what to give instead."""
    if argv[0] == '--batch':
        monkeypatch.setattr(
            sys, 'stdin', io.TextIOWrapper(io.BytesIO(b'{"internal_damping": 1e-12}\n'))
        )
        assert main(argv) == 0
        answer = strict_loads(capsys.readouterr().out)
        assert (
            'is below 1e-09, where the damped search cannot tell it from zero' in (answer['error'])
        )
        return
    err = refusal(capsys, *argv)
    assert 'is below 1e-09, where the damped search cannot tell it from zero: give 0' in err
