"""Random arguments and batch lines for the tools: query, stability_map, sweep,
reliability, identify, simulate and replay.

Whatever they are given, the tools exit 0 or 2, never with a traceback, and a batch answers
every line. The work limits are lowered here so that every case the tools accept is solved in
a fraction of a second: the checks and the engine both run, on small problems.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
from datetime import timedelta
import functools
import io
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import pytest

from beck_monitor.tools import (
    cli,
    identify,
    query,
    reliability,
    replay,
    simulate,
    stability_map,
    sweep,
)

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'monitor.yaml'
STUDY_FILES = Path(tempfile.mkdtemp(prefix='beck_fuzz_'))
atexit.register(shutil.rmtree, STUDY_FILES, ignore_errors=True)
RANGES = STUDY_FILES / 'ranges.yaml'
RANGES.write_text('ranges:\n  payload.mass: {low: 20.0, high: 100.0}\n')
DISTRIBUTIONS = STUDY_FILES / 'mass.yaml'
DISTRIBUTIONS.write_text(
    'distributions:\n  payload.mass: {distribution: uniform, low: 60.0, high: 300.0}\n'
)

FUZZ = settings(
    max_examples=50,
    deadline=timedelta(seconds=20),
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

SPECIAL_TEXT = [
    'full',
    'rigid',
    'nan',
    '-nan',
    'inf',
    '-inf',
    '1e308',
    '-1e308',
    '1e-320',
    '',
    ' ',
    '0',
    '-0',
    '1',
    '2',
    '-1',
    '-1e5',
    '40',
    '40.0',
    '1:1',
    '0.5:rigid',
    '1:1:1:1',
    '0.5:0.3:0.1',
    ':',
    'x',
    'true',
    '1_000',
    '0x10',
    '1e999',
    '100000',
    '999',
    '3e5',
    '100x100',
    '100000x100000',
    '640x420',
    ',',
    '1,2',
    '0,rigid',
    str(CONFIG),
    '/nonexistent.yaml',
    '-',
    '--json',
    '\x00',
    '\u00e9',
]
VALUE = st.one_of(
    st.sampled_from(SPECIAL_TEXT),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.text(max_size=12),
)


def _numbers(low: float, high: float) -> st.SearchStrategy[str]:
    return st.floats(low, high).map(lambda x: f'{x:.6g}')


def _integers(low: int, high: int) -> st.SearchStrategy[str]:
    return st.integers(low, high).map(str)


XI = _numbers(0.0, 1.0)
# Values that mostly make sense for each option, so that many cases pass the checks and reach
# the engine; VALUE mixes in anything else.
PLAUSIBLE = {
    '--kappa': _numbers(0.0, 1e3),
    '--internal-damping': _numbers(0.0, 0.2),
    '--external-damping': _numbers(0.0, 10.0),
    '--mass': st.tuples(XI, _numbers(0.0, 5.0), _numbers(0.0, 0.1)).map(':'.join),
    '--support': st.tuples(XI, st.one_of(_numbers(0.0, 1e3), st.just('rigid'))).map(':'.join),
    '--elements': _integers(2, 60),
    '--modes': st.one_of(_integers(1, 24), st.just('full')),
    '--p-max': _numbers(1.0, 200.0),
    '--params': st.just(str(CONFIG)),
    '--thrust': _numbers(-1e6, 1e6),
    '--payload-mass': _numbers(0.0, 200.0),
    '--payload-position': _numbers(0.0, 6.0),
    '--internal-damping-range': st.tuples(_numbers(0.0, 0.02), _numbers(0.0, 0.02)).map(':'.join),
    '--kappa-range': st.tuples(_numbers(0.0, 100.0), _numbers(0.0, 100.0)).map(':'.join),
    '--sweep': st.sampled_from(['support', 'mass']),
    '--values': st.lists(
        st.one_of(_numbers(0.0, 1e3), st.just('rigid')), min_size=1, max_size=2
    ).map(','.join),
    '--range': st.tuples(_numbers(0.0, 0.5), _numbers(0.5, 1.0)).map(' '.join),
    '--count': _integers(2, 4),
    '--loads': _integers(2, 30),
    '--size': st.tuples(_integers(200, 800), _integers(150, 600)).map('x'.join),
    '--workers': _integers(1, 2),
    '--ranges': st.sampled_from([str(RANGES), str(DISTRIBUTIONS), str(CONFIG)]),
    '--distributions': st.sampled_from([str(DISTRIBUTIONS), str(RANGES), str(CONFIG)]),
    '--grid': _integers(2, 3),
    '--samples': _integers(1, 12),
    '--design': st.sampled_from(['lhs', 'sobol']),
    '--seed': _integers(0, 5),
    '--method': st.sampled_from(['form', 'mc']),
    '--batch-size': _integers(1, 4),
    '--scheduler': st.sampled_from(['tcp://', 'host', 'tcp://127.0.0.1:99999']),
}
PAIRS = {'--range'}


def _argv(options: list[str]) -> st.SearchStrategy[list[str]]:
    def option(name: str) -> st.SearchStrategy[list[str]]:
        # Three times in four a plausible value, else anything.
        value = st.integers(0, 3).flatmap(
            lambda pick: VALUE if pick == 0 else PLAUSIBLE.get(name, VALUE)
        )
        if name in PAIRS:
            pair = st.one_of(
                value.map(lambda v: v.split(' ', 1) if ' ' in v else [v, v]),
                st.tuples(VALUE, VALUE).map(list),
            )
            return pair.map(lambda values: [name, *values])
        return st.one_of(value.map(lambda v: [name, v]), value.map(lambda v: [f'{name}={v}']))

    chosen = st.one_of(
        st.sampled_from(options).flatmap(option),
        st.sampled_from(['--json', '--quiet', '-h']).map(lambda o: [o]),
        VALUE.map(lambda v: [v]),
    )
    weighted = st.one_of(*(option(name) for name in options), chosen)
    return st.lists(weighted, max_size=5).map(
        lambda parts: [token for part in parts for token in part]
    )


QUERY_OPTIONS = [
    '--kappa',
    '--internal-damping',
    '--external-damping',
    '--mass',
    '--support',
    '--elements',
    '--modes',
    '--p-max',
    '--params',
    '--thrust',
    '--payload-mass',
    '--payload-position',
    '--internal-damping-range',
    '--kappa-range',
]
MAP_OPTIONS = [
    '--sweep',
    '--values',
    '--range',
    '--count',
    '--loads',
    '--p-max',
    '--kappa',
    '--elements',
    '--modes',
    '--params',
    '--size',
    '--workers',
]


IDENTIFY_OPTIONS = [
    '--params',
    '--record',
    '--plot',
    '--json',
    '--no-worst-case',
    '--fit-foundation',
]
SIMULATE_OPTIONS = [
    '--params',
    '--levels',
    '--sensors',
    '--output',
    '--rate',
    '--noise',
    '--seed',
    '--internal-damping-time',
    '--external-damping',
    '--rate-factor',
    '--wait-for-subscribers',
    '--wait-timeout',
]
_LEVEL = st.tuples(_numbers(-2e5, 7e5), _numbers(0.0, 3.0)).map(':'.join)
# Keys another tool's cases already give keep their values (``--seed``).
for _name, _strategy in dict(
    {
        '--levels': st.lists(_LEVEL, min_size=1, max_size=3).map(','.join),
        '--sensors': st.lists(_numbers(0.0, 7.0), min_size=1, max_size=3).map(','.join),
        '--output': st.sampled_from(['r.csv', 'bag', 'r.txt', '/nonexistent/r.csv', '.']),
        '--rate': _numbers(10.0, 300.0),
        '--noise': _numbers(0.0, 0.2),
        '--seed': _integers(0, 100),
        '--internal-damping-time': _numbers(0.0, 1e-3),
        '--rate-factor': _numbers(0.0, 100.0),
        '--wait-for-subscribers': _integers(0, 2),
        '--wait-timeout': _numbers(0.0, 10.0),
        '--plot': st.sampled_from(['p.png', 'p.jpg', '/nonexistent/p.png']),
    }
).items():
    PLAUSIBLE.setdefault(_name, _strategy)
SWEEP_OPTIONS = [
    '--params',
    '--ranges',
    '--grid',
    '--samples',
    '--design',
    '--seed',
    '--thrust',
    '--batch-size',
    '--scheduler',
]
RELIABILITY_OPTIONS = [
    '--params',
    '--distributions',
    '--thrust',
    '--method',
    '--samples',
    '--seed',
    '--scheduler',
]


@contextlib.contextmanager
def small_limits():
    """Limits that keep every accepted case small (the checks are the same)."""
    names = ('MAX_WORK', 'MAX_MAP_WORK', 'MAX_MAP_POINTS', 'MAX_LOADS')
    saved = [getattr(cli, name) for name in names]
    for name, value in zip(names, (5e6, 3e7, 20, 40)):
        setattr(cli, name, value)
    # A simulated record of a few seconds at a few hundred hertz at most.
    simulated = (simulate.MAX_DURATION, simulate.MAX_RATE)
    simulate.MAX_DURATION, simulate.MAX_RATE = 5.0, 400.0
    try:
        yield
    finally:
        for name, value in zip(names, saved):
            setattr(cli, name, value)
        simulate.MAX_DURATION, simulate.MAX_RATE = simulated


def run_in_process(main, argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), small_limits():
        try:
            code = main(argv)
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def assert_clean(code: int, err: str) -> None:
    assert code in (0, 2), err
    assert 'Traceback' not in err
    if code == 2:
        assert err.strip().count('\n') == 0, err


@FUZZ
@given(_argv(QUERY_OPTIONS))
def test_query_exits_0_or_2_without_a_traceback(argv):
    code, out, err = run_in_process(query.main, argv)
    assert_clean(code, err)
    if code == 0 and '--json' in argv and '-h' not in argv:
        json.loads(out, parse_constant=lambda token: pytest.fail(f'JSON token {token}'))


@FUZZ
@given(_argv(MAP_OPTIONS), st.sampled_from(['curves', 'chart', 'paradox', 'other']))
def test_stability_map_exits_0_or_2_without_a_traceback(argv, kind):
    with tempfile.TemporaryDirectory() as folder:
        here = os.getcwd()
        os.chdir(folder)
        try:
            code, _, err = run_in_process(
                stability_map.main, [kind, *argv, '--quiet', '--workers', '1']
            )
        finally:
            os.chdir(here)
    assert_clean(code, err)


def _in_folder(main, argv: list[str], folder: str) -> tuple[int, str, str]:
    here = os.getcwd()
    os.chdir(folder)
    try:
        return run_in_process(main, argv)
    finally:
        os.chdir(here)


@functools.cache
def _records() -> dict[str, str]:
    """Records for ``identify``: one it can use (30 s of the default vehicle, damped), one
    too short, one with a NaN, one not a record at all, and the first as a bag."""
    from beck_monitor.core.params import load_params_file, vehicle_from
    from beck_monitor.measure.records import Record, write_bag, write_csv
    from beck_monitor.measure.simulate import Level
    from beck_monitor.measure.simulate import simulate as simulated

    folder = Path(tempfile.mkdtemp(prefix='fuzz_records_'))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    vehicle = dataclasses.replace(
        vehicle_from(load_params_file(CONFIG)), retardation_time=1e-4, external_damping=10.0
    )
    good = simulated(vehicle, [Level(0.0, 30.0)], (1.5, 4.0, 6.0), rate_hz=100.0, seed=1)
    write_csv(good, folder / 'good.csv')
    write_bag(good, folder / 'good_bag')
    short = Record(good.time_s[:200], good.thrust_n[:200], good.positions_m, good.accel[:200])
    write_csv(short, folder / 'short.csv')
    accel = good.accel.copy()
    accel[7, 1] = float('nan')
    write_csv(dataclasses.replace(good, accel=accel), folder / 'nan.csv')
    (folder / 'text.csv').write_text('hello\n1,2\n')
    return {
        name: str(folder / name)
        for name in ('good.csv', 'good_bag', 'short.csv', 'nan.csv', 'text.csv')
    }


def _with_required(options: list[str], required: list[str]) -> st.SearchStrategy[list[str]]:
    """``_argv(options)`` after, three times in four, a plausible value of each required
    option, so that many cases reach the work itself."""
    joined = st.tuples(*(PLAUSIBLE[name].map(lambda v, n=name: [n, v]) for name in required)).map(
        lambda parts: [token for part in parts for token in part]
    )
    prefix = st.integers(0, 3).flatmap(lambda pick: st.just([]) if pick == 0 else joined)
    return st.tuples(prefix, _argv(options)).map(lambda pair: pair[0] + pair[1])


# Drawn only once a test asks for them: the records are simulated on first use.
PLAUSIBLE['--record'] = st.deferred(
    lambda: st.sampled_from([*_records().values(), '/nonexistent.csv'])
)


@settings(FUZZ, max_examples=30)
@given(_with_required(IDENTIFY_OPTIONS, ['--params', '--record']))
def test_identify_exits_0_or_2_without_a_traceback(argv):
    with tempfile.TemporaryDirectory() as folder:
        code, out, err = _in_folder(identify.main, argv, folder)
    assert_clean(code, err)
    if code == 0 and '--json' in argv and '-h' not in argv:
        json.loads(out, parse_constant=lambda token: pytest.fail(f'JSON token {token}'))


REPLAY_OPTIONS = ['--params', '--bag', '--out', '--plot', '--every', '--namespace', '--json']


@functools.cache
def _bags() -> dict[str, str]:
    """Bags for ``replay``: a short one of thrust and payloads (one of each bad), too short
    for any deferred work; one under the namespace /v1; one without any input topic."""
    import bags  # test/bags.py

    folder = Path(tempfile.mkdtemp(prefix='fuzz_bags_'))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    for name, prefix in (('inputs', ''), ('v1', '/v1')):
        messages = [(f'{prefix}/thrust', 0.01 * k, bags.float64(1e5 * k)) for k in range(20)]
        messages.append((f'{prefix}/thrust', 0.105, bags.float64(float('inf'))))
        messages.append((f'{prefix}/payload', 0.05, bags.inertia(70.0, 2.0)))
        messages.append((f'{prefix}/payload_position', 0.15, bags.float64(-1.0)))
        bags.write(folder / name, messages)
    bags.write(folder / 'chatter', [('/chatter', 0.0, bags.text('x'))])
    return {name: str(folder / name) for name in ('inputs', 'v1', 'chatter')}


PLAUSIBLE['--bag'] = st.deferred(
    lambda: st.sampled_from([*_bags().values(), '/nonexistent', str(CONFIG), '.'])
)
PLAUSIBLE['--every'] = st.one_of(_numbers(1e-3, 1.0), st.just('1e-9'))
PLAUSIBLE['--namespace'] = st.sampled_from(['/', '/v1', 'v1/', '', '1x', '/a//b'])
PLAUSIBLE['--out'] = st.sampled_from(['t.csv', 't.txt', '/nonexistent/t.csv', '.'])


@settings(FUZZ, max_examples=30)
@given(_with_required(REPLAY_OPTIONS, ['--params', '--bag']))
def test_replay_exits_0_or_2_without_a_traceback(argv):
    with tempfile.TemporaryDirectory() as folder:
        code, out, err = _in_folder(replay.main, argv, folder)
    assert_clean(code, err)
    if code == 0 and '--json' in argv and '-h' not in argv:
        json.loads(out, parse_constant=lambda token: pytest.fail(f'JSON token {token}'))


@settings(FUZZ, max_examples=30)
@given(_with_required(SIMULATE_OPTIONS, ['--params', '--levels', '--sensors', '--output']))
def test_simulate_exits_0_or_2_without_a_traceback(argv):
    # Publishing waits on DDS and the clock: its own test is test/test_simulate_publish.py.
    argv = [token for token in argv if not token.startswith('--pu')]
    with tempfile.TemporaryDirectory() as folder:
        code, _, err = _in_folder(simulate.main, argv, folder)
    assert_clean(code, err)


@FUZZ
@given(_argv(SWEEP_OPTIONS))
def test_sweep_exits_0_or_2_without_a_traceback(argv):
    with tempfile.TemporaryDirectory() as folder:
        out = str(Path(folder) / 'out')
        code, _, err = run_in_process(
            sweep.main, [*argv, '--out', out, '--quiet', '--no-plots', '--workers', '1']
        )
    assert_clean(code, err)


@FUZZ
@given(_argv(RELIABILITY_OPTIONS))
def test_reliability_exits_0_or_2_without_a_traceback(argv):
    # Monte Carlo's default sample (10^4 points) is beyond a fuzz case's time: a small one
    # after the others (the last --samples counts).
    small = ['--samples', '12'] if any('mc' in token for token in argv) else []
    code, out, err = run_in_process(reliability.main, [*argv, *small, '--workers', '1', '--json'])
    assert_clean(code, err)
    if code == 0 and '-h' not in argv:
        json.loads(out, parse_constant=lambda token: pytest.fail(f'JSON token {token}'))


JSON_SCALAR = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**400), 10**400),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from(['full', 'rigid', '']),
    st.text(max_size=6),
)
JSON_VALUE = st.recursive(
    JSON_SCALAR,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=12,
)
CASE = st.dictionaries(st.sampled_from(list(query.CASE_KEYS) + ['colour']), JSON_VALUE, max_size=4)
LINE = st.one_of(
    CASE.map(lambda case: json.dumps(case).encode()),
    st.binary(max_size=40),
    st.integers(1, 30000).map(lambda depth: b'[' * depth + b']' * depth),
    st.just(b''),
)


@FUZZ
@given(st.lists(LINE, min_size=1, max_size=6), st.booleans())
def test_batch_answers_every_line_in_order(lines, final_newline):
    lines = [line.replace(b'\n', b' ') for line in lines]
    data = b'\n'.join(lines) + (b'\n' if final_newline else b'')
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / 'cases.jsonl'
        path.write_bytes(data)
        code, out, err = run_in_process(query.main, ['--batch', str(path)])
    assert code == 0 and err == ''
    answers = out.splitlines()
    expected = len(lines) if final_newline or lines[-1] else len(lines) - 1
    assert len(answers) == expected
    for number, answer in enumerate(answers, start=1):
        parsed = json.loads(answer, parse_constant=lambda token: pytest.fail(token))
        assert 'error' not in parsed or parsed['error'].startswith(f'line {number}: ')


@pytest.mark.parametrize(
    'argv',
    [
        ['-m', 'beck_monitor.tools.query', '--elements', '100000'],
        ['-m', 'beck_monitor.tools.query', '--thrust', '-1e5'],
        ['-m', 'beck_monitor.tools.query', '--params', str(CONFIG), '--modes', '999'],
        ['-m', 'beck_monitor.tools.stability_map', 'chart', '--loads', '100000000'],
        ['-m', 'beck_monitor.tools.stability_map', 'curves', '-o', ''],
        ['-m', 'beck_monitor.tools.identify', '--params', str(CONFIG), '--record', str(CONFIG)],
        ['-m', 'beck_monitor.tools.replay', '--params', str(CONFIG), '--bag', '/nonexistent'],
        ['-m', 'beck_monitor.tools.simulate', '--params', str(CONFIG), '--levels', '0:1'],
        [
            '-m',
            'beck_monitor.tools.simulate',
            '--params',
            str(CONFIG),
            '--levels',
            '7e5:1',
            '--sensors',
            '6',
            '--output',
            '/nonexistent/r.csv',
        ],
        ['-m', 'beck_monitor.tools.sweep', '--params', str(CONFIG), '--grid', '2'],
        ['-m', 'beck_monitor.tools.reliability', '--params', str(CONFIG), '--thrust', 'x'],
    ],
)
def test_entry_points_refuse_with_one_line(argv):
    done = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert 'Traceback' not in done.stderr and done.stderr.count('\n') == 1


def test_entry_point_batch_from_standard_input_answers_every_line():
    lines = b'{"p_max": 30}\n\xff\n{"kappa": true}\n' + b'[' * 50000 + b']' * 50000 + b'\n'
    done = subprocess.run(
        [sys.executable, '-m', 'beck_monitor.tools.query', '--batch', '-'],
        input=lines,
        capture_output=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    answers = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(answers) == 4
    assert answers[0]['critical_load'] == pytest.approx(20.05, rel=5e-4)
    assert all('error' in answer for answer in answers[1:])
