"""Design studies on a real dask cluster: sweeps, reliability, and the maps on the cluster.

A scheduler and two worker processes run on 127.0.0.1 for the module; a worker is killed in the
middle of a sweep and the result compared with an undisturbed run. The reliability methods are
checked on a one-parameter case whose probability follows independently from the monotone
critical-thrust curve (located with brentq on the engine) and the parameter's distribution
function (scipy).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
from pathlib import Path
import signal

import numpy as np
import pytest

from beck_monitor.core.params import load_params_file, model_settings_from, validate
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.tools import query, reliability, sweep
from beck_monitor.tools.maps import sweeps
from beck_monitor.tools.query import physical_assessment

distributed = pytest.importorskip('distributed')
pytest.importorskip('openturns')
pytest.importorskip('pyarrow')

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'monitor.yaml'
# The default vehicle with no uncertainty box (query's worst case is not asked for here).
PARAMS = """/**:
  ros__parameters:
    uncertainty:
      internal_damping_time_max: 0.0
"""
RANGES = """ranges:
  payload.mass: {low: 20.0, high: 100.0}
  payload.position: {low: 1.0, high: 5.0}
"""
# Critical thrust rises monotonically with payload mass from about 50 kg to 300 kg at the
# default payload position (the support following it).
MASS = """distributions:
  payload.mass: {distribution: normal, mean: 150.0, std: 60.0,
                 truncate: {low: 60.0, high: 300.0}}
"""
THRUST = 6.8e5


@pytest.fixture(scope='module')
def client():
    cluster = distributed.LocalCluster(
        host='127.0.0.1',
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address='127.0.0.1:0',
        env={'OPENBLAS_NUM_THREADS': '1'},
    )
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


def test_a_studys_local_cluster_leaves_nothing_in_the_temporary_directory(tmp_path, monkeypatch):
    # dask's default scratch space, dask-scratch-space in the temporary directory, stayed
    # behind after every study.
    import tempfile

    from beck_monitor.tools.cluster import open_cluster

    monkeypatch.setattr(tempfile, 'tempdir', str(tmp_path))
    with open_cluster(workers=1) as client:
        assert client.submit(sum, [1, 2]).result() == 3
        (scratch,) = tmp_path.iterdir()
        assert scratch.name.startswith('beck_monitor_dask_')
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope='module')
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp('studies')
    (folder / 'params.yaml').write_text(PARAMS)
    (folder / 'ranges.yaml').write_text(RANGES)
    (folder / 'mass.yaml').write_text(MASS)
    return folder


def _evaluator(files: Path, *, windows: bool = False) -> sweep.Evaluator:
    values = load_params_file(files / 'params.yaml')
    ranges = sweep.read_ranges(files / 'ranges.yaml', values)
    return sweep.Evaluator(
        tuple(values.items()),
        tuple(r.name for r in ranges),
        model_settings_from(values),
        windows=windows,
        ranges=ranges,
    )


def _run(main, argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as stop:
            code = stop.code
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize('windows', [True, False])
def test_a_sweep_point_equals_query_on_the_same_configuration(files, tmp_path, windows):
    evaluator = _evaluator(files, windows=windows)
    sweep.run_sweep(evaluator, sweep.Design('grid', 2), tmp_path)
    table = sweep.read_points(tmp_path).to_pylist()
    assert [row['point'] for row in table] == [0, 1, 2, 3]
    for row in table[::3]:
        params = tmp_path / f'point{row["point"]}.yaml'
        params.write_text(
            PARAMS
            + f'    payload:\n      mass: {row["payload.mass"]!r}\n'
            + f'      position: {row["payload.position"]!r}\n'
        )
        code, out, err = _run(query.main, ['--params', str(params), '--json'])
        assert code == 0, err
        answer = json.loads(out)
        # Without windows the first instability is located alone: the same crossing, to
        # the search's tolerance (1e-6 of the load).
        rel = 0.0 if windows else 1e-6
        assert row['critical_thrust_n'] == pytest.approx(answer['critical_thrust_n'], rel=rel)
        assert row['mode'] == answer['mode']
        assert row['flutter_frequency_hz'] == pytest.approx(
            answer['flutter_frequency_hz'], rel=1e-4 if not windows else 0.0
        )
        if windows:
            assert row['windows'] == answer['windows_n']


def test_a_worker_killed_mid_sweep_loses_nothing(files, client, tmp_path):
    evaluator = _evaluator(files)
    design = sweep.Design('grid', 7)
    quiet = sweep.run_sweep(evaluator, design, tmp_path / 'here', batch=3)
    pids = list(client.run(os.getpid).values())
    assert len(pids) == 2
    killed = []

    def kill_once(number, result):
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(number)

    disturbed = sweep.run_sweep(
        evaluator, design, tmp_path / 'cluster', client=client, batch=3, on_result=kill_once
    )
    assert killed and disturbed.points == quiet.points == 49 and disturbed.files == 17
    one = sweep.read_points(tmp_path / 'here')
    two = sweep.read_points(tmp_path / 'cluster')
    assert one.column_names == two.column_names
    for name in one.column_names:
        assert one.column(name).to_pylist() == two.column(name).to_pylist(), name
    client.wait_for_workers(2, timeout=60)


def test_sweep_writes_parquet_manifest_and_pictures(files, client, tmp_path):
    out = tmp_path / 'study'
    address = client.scheduler.address
    argv = ['--params', str(files / 'params.yaml'), '--ranges', str(files / 'ranges.yaml')]
    argv += ['--samples', '12', '--design', 'sobol', '--scheduler', address, '--out', str(out)]
    code, text, err = _run(sweep.main, [*argv, '--quiet', '--thrust', '6.0e5'])
    assert code == 0, err
    manifest = json.loads((out / 'sweep.json').read_text())
    assert manifest['points'] == 12 and manifest['failed'] == 0
    table = sweep.read_points(out)
    assert table.num_rows == 12
    assert set(table.column('mode').to_pylist()) <= {'flutter', 'divergence', 'stable'}
    margins = np.array(table.column('margin').to_pylist())
    thrusts = np.array(table.column('critical_thrust_n').to_pylist())
    np.testing.assert_allclose(margins, 1.0 - 6.0e5 / thrusts, rtol=1e-12)
    assert (out / 'pairs.png').stat().st_size > 10_000
    # A second sweep into the same directory is refused before any work.
    code, _, err = _run(sweep.main, [*argv, '--quiet'])
    assert code == 2 and 'holds a sweep already' in err


def _truth(thrust: float) -> float:
    """P(critical thrust <= thrust) of MASS, from the monotone critical-thrust curve."""
    from scipy.optimize import brentq
    from scipy.stats import truncnorm

    base = load_params_file(CONFIG)

    def excess(mass: float) -> float:
        values = validate({**base, 'payload.mass': mass})
        result = physical_assessment(values, model_settings_from(values), windows=False)
        return result.critical_thrust - thrust

    mass = brentq(excess, 60.0, 300.0, xtol=1e-9)
    return float(truncnorm((60.0 - 150.0) / 60.0, (300.0 - 150.0) / 60.0, 150.0, 60.0).cdf(mass))


def _uncertain(path: Path, values: dict) -> tuple[reliability.Uncertainty, sweep.Evaluator]:
    """The distributions of ``path`` and the evaluator of their parameters on ``values``."""
    uncertainty = reliability.read_distributions(path, values)
    evaluator = sweep.Evaluator(
        tuple(values.items()), uncertainty.names, model_settings_from(values)
    )
    return uncertainty, evaluator


@pytest.fixture(scope='module')
def mass_case(files):
    values = load_params_file(CONFIG)
    uncertainty, evaluator = _uncertain(files / 'mass.yaml', values)
    return uncertainty, evaluator, _truth(THRUST)


@pytest.mark.parametrize('method', ['form', 'sorm'])
def test_form_and_sorm_give_the_one_parameter_probability(mass_case, method):
    uncertainty, evaluator, truth = mass_case
    limit = reliability.LimitState(evaluator)
    found = reliability.estimate(method, uncertainty, limit, THRUST, 0, 0)
    # One parameter and a monotone limit state: the failure set is a half-line in the
    # standard space, which FORM's hyperplane is exactly.
    assert found.probability == pytest.approx(truth, abs=1e-4)
    assert found.evaluations == limit.evaluations > 0
    assert found.importance == {'payload.mass': pytest.approx(1.0)}
    # The design point is an instability, and no point was stable up to p_max.
    assert found.censored == 0 and found.to_dict()['upper_bound'] is False
    assert evaluator.point({'payload.mass': found.design_point['payload.mass']})[
        'critical_thrust_n'
    ] == pytest.approx(THRUST, rel=1e-4)


@pytest.mark.parametrize('quantile', [0.005, 0.13, 0.8])
def test_form_takes_a_stiffness_of_millions_in_its_stride(files, tmp_path, quantile):
    # The critical thrust rises with the bending stiffness: at the thrust of the stiffness'
    # quantile q the probability is q. Finite differences of 1e-5 N m^2 on 3e6 were noise
    # (FORM refused or wandered); steps in the marginal's standard space are not.
    from scipy.stats import lognorm

    values = load_params_file(files / 'params.yaml')
    mean = values['vehicle.bending_stiffness']
    std = 0.1 * mean
    sigma = math.sqrt(math.log(1.0 + (std / mean) ** 2))
    stiffness = float(lognorm(sigma, scale=mean * math.exp(-0.5 * sigma**2)).ppf(quantile))
    at = validate({**values, 'vehicle.bending_stiffness': stiffness})
    thrust = physical_assessment(at, model_settings_from(at), windows=False).critical_thrust
    path = tmp_path / 'stiffness.yaml'
    path.write_text(
        f'distributions:\n  vehicle.bending_stiffness: {{distribution: lognormal, '
        f'mean: {mean!r}, std: {std!r}}}\n'
    )
    uncertainty, evaluator = _uncertain(path, values)
    limit = reliability.LimitState(evaluator)
    found = reliability.estimate('form', uncertainty, limit, thrust, 0, 0)
    assert found.probability == pytest.approx(quantile, rel=1e-3)
    assert found.design_point['vehicle.bending_stiffness'] == pytest.approx(stiffness, rel=1e-4)
    assert found.evaluations < reliability.DESIGN_POINT_CALLS


def test_sorm_curvature_moves_forms_answer_toward_monte_carlo(files, tmp_path):
    # Two correlated parameters whose limit state curves: Monte Carlo is the check; SORM's
    # spread of approximations must reach its interval, from FORM's side.
    path = tmp_path / 'curved.yaml'
    path.write_text(
        'distributions:\n'
        '  payload.mass: {distribution: normal, mean: 150.0, std: 60.0,\n'
        '                 truncate: {low: 60.0, high: 300.0}}\n'
        '  payload.position: {distribution: uniform, low: 2.5, high: 3.5}\n'
        'correlations:\n  - [payload.mass, payload.position, -0.4]\n'
    )
    values = load_params_file(files / 'params.yaml')
    uncertainty, evaluator = _uncertain(path, values)
    thrust = 6.3e5

    def run(method: str, samples: int = 0) -> reliability.Estimate:
        return reliability.estimate(
            method, uncertainty, reliability.LimitState(evaluator), thrust, samples, 5
        )

    form, sorm, mc = run('form'), run('sorm'), run('mc', 2000)
    low, high = mc.interval
    assert not low <= form.probability <= high  # the hyperplane misses here
    assert sorm.interval[0] <= high and sorm.interval[1] >= low
    assert abs(sorm.probability - mc.probability) < abs(form.probability - mc.probability)


def test_monte_carlo_on_the_cluster_holds_the_probability_in_its_interval(mass_case, client):
    uncertainty, evaluator, truth = mass_case
    limit = reliability.LimitState(evaluator, client)
    found = reliability.estimate('mc', uncertainty, limit, THRUST, 400, 3)
    assert found.samples == found.evaluations == 400
    low, high = found.interval
    assert low < truth < high and high - low < 0.1
    here = reliability.estimate(
        'mc', uncertainty, reliability.LimitState(evaluator), THRUST, 400, 3
    )
    assert here.probability == found.probability


def test_subset_simulation_holds_the_probability_in_its_interval(mass_case):
    uncertainty, evaluator, _ = mass_case
    # A small probability, where subset simulation earns its keep: several levels.
    thrust = 6.12e5
    truth = _truth(thrust)
    assert truth < 0.05
    limit = reliability.LimitState(evaluator)
    found = reliability.estimate('subset', uncertainty, limit, thrust, 200, 1)
    low, high = found.interval
    assert low < truth < high
    assert found.evaluations > 200


def _linear_subset(beta: float, dimensions: int, seed: int) -> tuple[float, float, float]:
    """OpenTURNS' subset simulation (1000 points a level, in blocks of 200, as the tool's) on
    the linear limit state beta - sum(u) / sqrt(d) of standard normal u, whose probability is
    Phi(-beta): its estimate, OpenTURNS' own standard deviation and the tool's interval."""
    import openturns as ot

    ot.RandomGenerator.SetSeed(seed)
    names = [f'u{i}' for i in range(dimensions)]
    limit = ot.SymbolicFunction(names, [f'{beta}-({"+".join(names)})/sqrt({dimensions})'])
    output = ot.CompositeRandomVector(limit, ot.RandomVector(ot.Normal(dimensions)))
    algorithm = ot.SubsetSampling(ot.ThresholdEvent(output, ot.LessOrEqual(), 0.0))
    algorithm.setBlockSize(reliability.SUBSET_BLOCK)
    algorithm.setMaximumOuterSampling(1000 // reliability.SUBSET_BLOCK)
    algorithm.run()
    result = algorithm.getResult()
    interval = reliability._subset_interval(
        list(algorithm.getProbabilityEstimatePerStep()), list(algorithm.getGammaPerStep()), 1000
    )
    return result.getProbabilityEstimate(), result.getStandardDeviation(), interval


@pytest.mark.parametrize(('beta', 'dimensions'), [(4.75, 1), (3.09, 2)])
def test_subset_intervals_hold_a_known_probability_as_often_as_they_say(beta, dimensions):
    # Over 40 seeds, OpenTURNS' own interval (levels taken as independent) held Phi(-beta)
    # in 24 (beta 4.75, six levels) and 36 (3.09, three): far from 95 % where the levels are
    # many. The tool's, each level's coefficient of variation summed (fully correlated
    # levels), held it in 37 and 40.
    from scipy.stats import norm

    truth = float(norm.sf(beta))
    held = own = 0
    for seed in range(1, 41):
        p, sd, (low, high) = _linear_subset(beta, dimensions, seed)
        held += low <= truth <= high
        own += p - 1.96 * sd <= truth <= p + 1.96 * sd
    assert held >= 36 and held > own


def test_subset_whose_levels_stall_on_points_stable_up_to_p_max_says_so(files, tmp_path):
    # p_max's thrust (613.9 kN) lies just above the thrust: most payload masses (the
    # critical thrust rises with mass) are stable up to p_max and tie there, so no level's
    # quantile can move below it, while the lightest masses fail. OpenTURNS then stops on
    # a variance it cannot estimate; FORM sees a flat limit state. Neither may conclude.
    params = tmp_path / 'short.yaml'
    params.write_text(
        PARAMS.replace('    uncertainty:', '    model:\n      p_max: 20.09\n    uncertainty:')
    )
    argv = ['--params', str(params), '--distributions', str(files / 'mass.yaml')]
    argv += ['--workers', '1', '--thrust', '6.1167e5']
    code, out, err = _run(reliability.main, [*argv, '--method', 'subset', '--samples', '200'])
    assert code == 2 and out == '' and err.count('\n') == 1 and 'Traceback' not in err
    assert 'its levels did not reach the failures it found' in err
    assert 'stable up to p_max' in err and 'raise model.p_max' in err
    code, out, err = _run(reliability.main, [*argv, '--method', 'form'])
    assert code == 2 and out == ''
    assert 'every configuration it tried is stable up to p_max (its thrust 6.139e+05 N)' in err
    assert 'raise model.p_max' in err and 'small or zero' not in err
    # Monte Carlo has no levels: the light masses' share, with its interval.
    code, out, _ = _run(reliability.main, [*argv, '--method', 'mc', '--samples', '400', '--json'])
    answer = json.loads(out)
    assert code == 0 and 0.0 < answer['probability'] < 0.1 and not answer['upper_bound']


@pytest.mark.parametrize('method', ['form', 'subset'])
def test_an_error_of_the_limit_state_itself_is_not_read_as_openturns_refusal(mass_case, method):
    # OpenTURNS passes an error raised in the limit state on with its own type; a
    # RuntimeError of the engine must surface as itself, not as "no design point" or as
    # subset's stop.
    uncertainty, evaluator, _ = mass_case

    class Failing(reliability.LimitState):
        def thrusts(self, points):
            if self.evaluations:
                raise RuntimeError('the engine broke')
            return super().thrusts(points)

    # Subset at a small probability, so that a second level calls the limit state again.
    thrust = THRUST if method == 'form' else 6.12e5
    with pytest.raises(RuntimeError, match='^the engine broke$'):
        reliability.estimate(method, uncertainty, Failing(evaluator), thrust, 200, 1)


def test_reliability_json_is_strict_and_complete(files):
    argv = ['--params', str(CONFIG), '--distributions', str(files / 'mass.yaml')]
    code, out, err = _run(
        reliability.main, [*argv, '--thrust', '6.8e5', '--workers', '1', '--json']
    )
    assert code == 0, err
    answer = json.loads(out, parse_constant=lambda token: pytest.fail(token))
    for key in ('probability', 'interval', 'method', 'evaluations', 'design_point', 'importance'):
        assert key in answer
    assert answer['interval'] is None and answer['interval_reason']


def test_stability_map_on_a_running_scheduler_equals_one_worker(client, tmp_path):
    family = sweeps.Family('support', settings=ModelSettings(40, 12, 60.0))
    positions = np.linspace(0.3, 0.9, 5)
    here = sweeps.critical_load_curves(family, positions, [200.0, math.inf])
    there = sweeps.critical_load_curves(
        family, positions, [200.0, math.inf], scheduler=client.scheduler.address
    )
    np.testing.assert_array_equal(here.loads, there.loads)
    np.testing.assert_array_equal(here.modes, there.modes)


# The bad inputs of test_tools_refuse_bad_input_with_one_line: a file each, named by its key.
BAD_FILES = {
    'bad_name': 'ranges:\n  model.elements: {low: 2, high: 3}\n',
    'inverted': 'ranges:\n  payload.mass: {low: 5.0, high: 1.0}\n',
    'untruncated': (
        'distributions:\n  payload.mass: {distribution: normal, mean: 60.0, std: 20.0}\n'
    ),
    'support_position': 'ranges:\n  support.position: {low: 1.0, high: 5.0}\n',
    'support_spread': (
        'distributions:\n  support.position: {distribution: uniform, low: 1.0, high: 5.0}\n'
    ),
    'correlated_twice': (
        'distributions:\n  payload.mass: {distribution: uniform, low: 50.0, high: 150.0}\n'
        '  payload.position: {distribution: uniform, low: 2.0, high: 5.0}\n'
        'correlations:\n  - [payload.mass, payload.position, 0.3]\n'
        '  - [payload.position, payload.mass, -0.3]\n'
    ),
    'uniform_negative': (
        'distributions:\n  payload.mass: {distribution: uniform, low: -10.0, high: 150.0}\n'
    ),
    'off_hull': 'ranges:\n  payload.position: {low: 1.0, high: 8.0}\n',
    'payload_position': 'ranges:\n  payload.position: {low: 1.0, high: 5.0}\n',
    'empty': (
        '/**:\n  ros__parameters:\n    payload:\n      mass: 0.0\n'
        '    support:\n      follows_payload: false\n'
    ),
}


@pytest.mark.parametrize(
    'main, argv, message',
    [
        (sweep.main, ['--ranges', '{ranges}', '--out', '{out}'], 'give --grid N or --samples N'),
        (
            sweep.main,
            ['--ranges', '{bad_name}', '--grid', '3', '--out', '{out}'],
            'not a parameter',
        ),
        (sweep.main, ['--ranges', '{inverted}', '--grid', '3', '--out', '{out}'], 'low < high'),
        (sweep.main, ['--ranges', '{ranges}', '--grid', '1', '--out', '{out}'], '--grid must be'),
        (
            sweep.main,
            ['--ranges', '{ranges}', '--grid', '3', '--out', '{out}', '--scheduler', 'nowhere'],
            '--scheduler must be an address',
        ),
        (
            reliability.main,
            ['--distributions', '{untruncated}', '--thrust', '6e5'],
            'truncate it',
        ),
        (
            reliability.main,
            [
                '--distributions',
                '{mass}',
                '--thrust',
                '6e5',
                '--method',
                'form',
                '--samples',
                '50',
            ],
            '--samples is for mc and subset',
        ),
        (reliability.main, ['--distributions', '{ranges}', '--thrust', '6e5'], 'distributions:'),
        (reliability.main, ['--distributions', '{mass}', '--thrust', '0'], '--thrust must be >'),
        # The default support follows the payload: its own position changes nothing.
        (
            sweep.main,
            ['--ranges', '{support_position}', '--grid', '3', '--out', '{out}'],
            'support.position has no effect here: support.follows_payload is true',
        ),
        (
            reliability.main,
            ['--distributions', '{support_spread}', '--thrust', '6e5'],
            'support.position has no effect here: support.follows_payload is true',
        ),
        (
            sweep.main,
            [
                '--ranges',
                '{payload_position}',
                '--grid',
                '3',
                '--out',
                '{out}',
                '--params',
                '{empty}',
            ],
            'payload.position has no effect here: the payload has no mass',
        ),
        (
            reliability.main,
            ['--distributions', '{correlated_twice}', '--thrust', '6e5'],
            'the correlation of payload.position and payload.mass is given twice '
            '(correlations 1 and 2)',
        ),
        (
            reliability.main,
            ['--distributions', '{uniform_negative}', '--thrust', '6e5'],
            'move its bounds within the range',
        ),
        (
            reliability.main,
            ['--distributions', '{mass}', '--thrust', '6e5', '--method', 'subset'],
            # --samples added below: 250 is no whole number of blocks of 200.
            '--samples of subset must be at most 200 or a multiple of it',
        ),
        (
            sweep.main,
            ['--ranges', '{ranges}', '--grid', '3', '--out', '{under_file}'],
            'is a file',
        ),
        # The hull's length is not swept: every point with a payload beyond 6 m would fail.
        (
            sweep.main,
            ['--ranges', '{off_hull}', '--samples', '4', '--out', '{out}'],
            'payload.position.high = 8 m: payload.position 8.0 m is off the hull (0 to 6.0 m); '
            'move its bounds within the range',
        ),
    ],
)
def test_tools_refuse_bad_input_with_one_line(files, tmp_path, main, argv, message):
    names = {'ranges': files / 'ranges.yaml', 'mass': files / 'mass.yaml'}
    for name, text in BAD_FILES.items():
        names[name] = tmp_path / f'{name}.yaml'
        names[name].write_text(text)
    (tmp_path / 'a_file').write_text('')
    names['under_file'] = tmp_path / 'a_file' / 'sweep'
    names['out'] = tmp_path / 'out'
    argv = [a.format(**names) for a in argv]
    if '--params' not in argv:
        argv = ['--params', str(CONFIG), *argv]
    if '--method' in argv and argv[argv.index('--method') + 1] == 'subset':
        argv += ['--samples', '250']
    code, out, err = _run(main, argv)
    assert code == 2 and out == ''
    assert err.count('\n') == 1 and 'Traceback' not in err and message in err, err


def test_swept_values_make_the_vehicle_together_point_by_point(files, tmp_path):
    """The file's own payload position (3 m) is off a hull of 1 to 3 m, but the sweep moves
    the payload too: the study runs; where the swept values make no vehicle together (a
    payload aft of a shorter hull) that point fails with the reason. Refused only when the
    centre of the box makes no vehicle (the file's payload on a hull swept shorter)."""
    both = tmp_path / 'both.yaml'
    both.write_text(
        'ranges:\n  vehicle.length: {low: 1.0, high: 3.0}\n'
        '  payload.position: {low: 0.5, high: 2.5}\n'
    )
    values = load_params_file(files / 'params.yaml')
    ranges = sweep.read_ranges(both, values)
    evaluator = sweep.Evaluator(
        tuple(values.items()),
        tuple(r.name for r in ranges),
        model_settings_from(values),
        ranges=ranges,
    )
    inside = evaluator.point({'vehicle.length': 2.0, 'payload.position': 1.5})
    assert inside['mode'] in ('flutter', 'divergence', 'stable') and inside['reason'] == ''
    aft = evaluator.point({'vehicle.length': 1.0, 'payload.position': 2.5})
    assert aft['mode'] == sweep.FAILED and 'off the hull' in aft['reason']
    shorter = tmp_path / 'shorter.yaml'
    shorter.write_text('ranges:\n  vehicle.length: {low: 1.0, high: 3.0}\n')
    with pytest.raises(ValueError, match='at the centre of the ranges .*off the hull'):
        sweep.read_ranges(shorter, values)
    negative = tmp_path / 'negative.yaml'
    negative.write_text('ranges:\n  payload.mass: {low: -5.0, high: 3.0}\n')
    with pytest.raises(ValueError, match='payload.mass must be >= 0'):
        sweep.read_ranges(negative, values)


def test_a_point_beyond_the_engines_checked_range_is_refused_with_its_reason(files):
    # A distribution's tail can reach a damping whose search would not settle; the point is
    # a failure with the reason, as the vehicle of the parameter file would be.
    evaluator = _evaluator(files)
    row = evaluator.point({'vehicle.external_damping': 1.0e11})
    assert row['mode'] == sweep.FAILED
    assert 'dimensionless external damping' in row['reason'] and 'beyond' in row['reason']
    assert math.isnan(row['critical_thrust_n'])


def test_study_files_read_yaml_1_2_floats_and_refuse_a_key_given_twice(files, tmp_path):
    # '1.0e4' and '2e5' are floats to a reader of YAML 1.2 (and to ROS in the parameter file),
    # text to YAML 1.1; a key given twice would keep its last value unseen.
    values = load_params_file(files / 'params.yaml')
    exponent = tmp_path / 'exponent.yaml'
    exponent.write_text('ranges:\n  support.stiffness: {low: 1.0e4, high: 2e5}\n')
    (stiffness,) = sweep.read_ranges(exponent, values)
    assert (stiffness.low, stiffness.high) == (1.0e4, 2.0e5)
    twice = tmp_path / 'twice.yaml'
    twice.write_text(
        'ranges:\n  payload.mass: {low: 20.0, high: 100.0}\n'
        '  payload.mass: {low: 1.0, high: 2.0}\n'
    )
    with pytest.raises(ValueError, match="key 'payload.mass' given twice \\(line 3\\)"):
        sweep.read_ranges(twice, values)
    pair = tmp_path / 'pair.yaml'
    pair.write_text(
        'distributions:\n  support.stiffness: {distribution: lognormal, mean: 2.0e5, std: 5e4}\n'
        '  payload.mass: {distribution: uniform, low: 50.0, high: 70.0, low: 55.0}\n'
    )
    with pytest.raises(ValueError, match="key 'low' given twice"):
        reliability.read_distributions(pair, values)


@pytest.mark.parametrize(
    ('entry', 'message'),
    [
        # A std that dwarfs the mean beyond floating point, a truncation below the
        # distribution's resolution: OpenTURNS' refusals, told as the file's.
        ('{distribution: lognormal, mean: 1.0, std: 1.0e200}', 'cannot be built'),
        ('{distribution: lognormal, mean: 1.0e-300, std: 1.0e-300}', 'cannot be built'),
        (
            '{distribution: normal, mean: 60.0, std: 1.0e-300, truncate: {low: 59.0, high: 61.0}}',
            'cannot be built',
        ),
    ],
)
def test_distributions_openturns_cannot_build_are_refused_with_the_entry(
    files, tmp_path, entry, message
):
    values = load_params_file(files / 'params.yaml')
    path = tmp_path / 'extreme.yaml'
    path.write_text(f'distributions:\n  payload.mass: {entry}\n')
    with pytest.raises(ValueError, match=f'payload.mass .*{message}'):
        reliability.read_distributions(path, values)


def test_form_without_a_design_point_says_what_its_points_showed(files, tmp_path):
    argv = ['--params', str(CONFIG), '--distributions', str(files / 'mass.yaml'), '--workers', '1']
    # Every payload mass is unstable far below 5 MN, and none below 1 kN.
    code, out, err = _run(reliability.main, [*argv, '--thrust', '5e6'])
    assert code == 2 and out == '' and err.count('\n') == 1
    assert 'form at 5e+06 N: every configuration it tried is unstable' in err
    assert 'close to 1' in err
    code, _, err = _run(reliability.main, [*argv, '--thrust', '1e3'])
    assert code == 2 and 'no configuration it tried is unstable at or below 1000 N' in err
    # The picture leaves out its levels without a design point; the answer at --thrust stands.
    picture = tmp_path / 'p.png'
    code, out, err = _run(
        reliability.main, [*argv, '--thrust', str(THRUST), '--plot', str(picture)]
    )
    assert code == 0 and out.startswith(f'P(critical thrust <= {THRUST:g} N) = ')
    assert '--plot leaves out form at 408000 N' in err and picture.stat().st_size > 10_000


def test_subset_simulation_stops_where_no_failure_can_be_reached(files):
    argv = ['--params', str(CONFIG), '--distributions', str(files / 'mass.yaml'), '--workers', '1']
    argv += ['--method', 'subset', '--samples', '10']
    code, out, err = _run(reliability.main, [*argv, '--thrust', '1e3'])
    assert code == 2 and out == ''
    assert 'subset at 1000 N: no failure within' in err and 'below what it can tell' in err
    # Every point failing at the first level: crude Monte Carlo's exact interval, not a
    # collapsed asymptotic one.
    code, out, err = _run(reliability.main, [*argv, '--thrust', '1e7', '--json'])
    answer = json.loads(out)
    assert code == 0 and answer['probability'] == 1.0
    assert answer['interval'] == pytest.approx(list(reliability.clopper_pearson(10, 10)))


@pytest.mark.parametrize('method', ['mc', 'subset', 'form', 'sorm'])
def test_points_stable_up_to_p_max_make_the_probability_an_upper_bound(tmp_path, method):
    # With p_max 10 every configuration is stable up to p_max (Beck's column flutters near
    # 20): each counts at p_max's thrust, which rises with the bending stiffness, so below
    # the thrust of the mean stiffness a part of them counts as failing. Every method must
    # say that its probability is only an upper bound: FORM's design point lies on p_max's
    # thrust, not on an instability.
    params = tmp_path / 'short.yaml'
    params.write_text(
        PARAMS.replace('    uncertainty:', '    model:\n      p_max: 10.0\n    uncertainty:')
    )
    spread = tmp_path / 'spread.yaml'
    spread.write_text(
        'distributions:\n  vehicle.bending_stiffness: {distribution: normal, mean: 1.1e6,\n'
        '    std: 1.0e5, truncate: {low: 5.0e5, high: 2.0e6}}\n'
    )
    argv = ['--params', str(params), '--distributions', str(spread), '--thrust', '2.7e5']
    argv += ['--method', method, '--workers', '1']
    if method in ('mc', 'subset'):
        argv += ['--samples', '100']
    code, out, _ = _run(reliability.main, [*argv, '--json'])
    answer = json.loads(out)
    assert code == 0 and 0.0 < answer['probability'] < 0.5
    assert answer['censored'] > 0 and answer['upper_bound'] is True
    if method == 'mc':
        # Every point is stable up to p_max: every failing one is censored.
        assert answer['censored'] == round(answer['probability'] * answer['samples'])
    code, out, _ = _run(reliability.main, argv)
    assert code == 0 and f'an upper bound: {answer["censored"]} of the points' in out


def test_a_sweep_that_reaches_no_scheduler_leaves_no_directory(files, tmp_path):
    out = tmp_path / 'never'
    argv = ['--params', str(CONFIG), '--ranges', str(files / 'ranges.yaml'), '--grid', '3']
    # Port 1 on loopback: nothing listens there, and nothing leaves the machine.
    argv += ['--out', str(out), '--scheduler', 'tcp://127.0.0.1:1', '--quiet']
    code, out_text, err = _run(sweep.main, argv)
    assert code == 2 and out_text == '' and err.count('\n') == 1
    assert not out.exists()
