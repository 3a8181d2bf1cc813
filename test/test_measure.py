"""What is learnt from vibration: simulator, records, SSI-cov, damping fit, flutter margin.

The references are independent of the code under test: the Routh discriminant of a quartic
built from its roots, the model's complex eigenvalues (the simulator's truth), and the
engine's critical-thrust search.
"""

from __future__ import annotations

from dataclasses import replace
import math
from pathlib import Path
import subprocess
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from beck_monitor.core.params import load_params_file, SPECS, vehicle_from
from beck_monitor.measure import identification, margin
from beck_monitor.measure.hull import hull_matrices, reduced_hull
from beck_monitor.measure.identification import AGREEMENT, FrequencyCheck, identify_record
from beck_monitor.measure.records import (
    check_record,
    level_starts,
    read_bag,
    read_csv,
    read_record,
    Record,
    RecordError,
    segments,
    THRUST_BAND,
    write_bag,
    write_csv,
)
from beck_monitor.measure.simulate import Level, simulate

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'monitor.yaml'
SENSORS = (1.5, 4.0, 6.0)


@pytest.fixture(scope='module')
def vehicle():
    return replace(
        vehicle_from(load_params_file(CONFIG)), retardation_time=1e-4, external_damping=10.0
    )


@pytest.fixture(scope='module')
def record(vehicle):
    # Two 150 s levels: short enough for a test, long enough for the lowest three modes.
    return simulate(vehicle, [Level(0.0, 150.0), Level(3.0e5, 150.0)], SENSORS, seed=3)


# -- flutter margin -------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(
    st.floats(0.01, 5.0),
    st.floats(1.0, 50.0),
    st.floats(0.01, 5.0),
    st.floats(1.0, 50.0),
)
def test_flutter_margin_is_the_routh_discriminant_of_the_two_mode_quartic(b1, w1, b2, w2):
    b1, b2 = -b1, -b2
    roots = [complex(b1, w1), complex(b1, -w1), complex(b2, w2), complex(b2, -w2)]
    a4, a3, a2, a1, a0 = np.poly(roots).real
    assert a4 == pytest.approx(1.0)
    routh = (a3 * a2 * a1 - a1**2 - a0 * a3**2) / a3**2
    assert margin.flutter_margin(b1, w1, b2, w2) == pytest.approx(routh, rel=1e-8, abs=1e-9)


def test_flutter_margin_of_the_model_is_quadratic_in_thrust_and_vanishes_at_flutter(vehicle):
    from beck_monitor.engine.assessment import assess

    critical = assess(vehicle, windows=False).critical_thrust
    hull = reduced_hull(hull_matrices(vehicle, SENSORS))
    thrusts = np.linspace(0.0, 0.7, 5) * critical
    values = []
    for p in thrusts:
        m = hull.modes(p, vehicle.retardation_time, vehicle.external_damping)
        values.append(
            margin.flutter_margin(
                m.roots[0].real, m.roots[0].imag, m.roots[1].real, m.roots[1].imag
            )
        )
    fit = margin.extrapolate('flutter', thrusts, values, np.full(5, 1e-6 * values[0]))
    assert fit.value == pytest.approx(critical, rel=0.02)


def test_propagated_deviation_of_the_margin_matches_the_scatter_of_draws():
    # Two modes near coalescence with small deviations (the linear regime): the first-order
    # propagation against the scatter of the margin over normal draws of the four values.
    f, z = np.array([5.0, 11.0]), np.array([0.05, 0.03])
    sf, sz = np.array([0.005, 0.01]), np.array([0.001, 0.0006])
    rng = np.random.default_rng(1)
    draws = rng.standard_normal((4, 20000))
    values = margin.flutter_margin(
        *margin.roots_of(z[0] + sz[0] * draws[1], f[0] + sf[0] * draws[0]),
        *margin.roots_of(z[1] + sz[1] * draws[3], f[1] + sf[1] * draws[2]),
    )
    assert margin.propagated_std(f, z, sf, sz) == pytest.approx(np.std(values), rel=0.03)


def test_a_band_opens_upwards_before_the_extrapolation_is_refused():
    # Noise-free margins falling to zero at 1, measured to 0.7, with growing deviations:
    # first a closed band, then only its lower end (open upwards), then no value.
    p = np.array([0.0, 0.35, 0.5, 0.6, 0.7])
    states = []
    for sigma in np.geomspace(1e-3, 0.3, 14):
        e = margin.extrapolate('flutter', p, 1.0 - p**2, np.full(5, sigma))
        if e.value is None:
            states.append(2)
            assert e.reason and e.code in (margin.OPEN_DRAWS, margin.WIDE_BAND), e.reason
        elif e.high is None:
            states.append(1)
            assert e.low < 1.0 and 'open upwards' in e.to_dict()['high_reason']
            assert e.code == ''
        else:
            states.append(0)
            assert e.low <= 1.0 <= e.high and e.code == ''
    assert states == sorted(states) and {0, 1, 2} <= set(states)


def test_extrapolation_refuses_too_few_levels_and_levels_far_from_critical():
    few = margin.extrapolate('flutter', [0.0, 1.0], [2.0, 1.0], [0.1, 0.1])
    assert few.value is None and 'at least 3' in few.reason
    assert few.code == margin.FEW_LEVELS
    # A parabola with its zero at 10, measured up to 1 only.
    p = np.array([0.0, 0.5, 1.0])
    far = margin.extrapolate('flutter', p, 100.0 - p**2, np.full(3, 1e-6))
    assert far.value is None and 'too far from critical' in far.reason
    assert far.code == margin.FAR_FROM_CRITICAL
    below = margin.extrapolate('flutter', p, 0.5 - p**2, np.full(3, 1e-3))
    assert below.value is None and 'at or below zero' in below.reason
    assert below.code == margin.AT_ZERO


def test_a_trend_that_does_not_reach_zero_says_whether_its_uncertainty_would():
    # Falling towards zero, then bending up before it: within a scatter of a tenth of the
    # first value the fit reaches zero in many draws; within a thousandth, in none.
    p = np.array([0.0, 0.6, 0.8, 0.9])
    values = 1.0 - 1.2 * p + 0.8 * p**2
    unsure = margin.extrapolate('flutter', p, values, np.full(4, 0.1))
    assert unsure.value is None
    assert 'falls to 57%' in unsure.reason and 'too uncertain to extrapolate' in unsure.reason
    assert unsure.code == margin.UNCERTAIN_TREND
    sure = margin.extrapolate('flutter', p, values, np.full(4, 1e-3))
    assert sure.value is None
    assert 'in 0 of 2000 draws: no instability foreseen' in sure.reason
    assert sure.code == margin.NOT_FORESEEN


def test_the_verdict_on_an_unclosed_trend_turns_at_a_twentieth_of_the_draws_exactly():
    p = np.array([0.0, 0.6, 0.8, 0.9])
    values = 1.0 - 1.2 * p + 0.8 * p**2
    verdicts = {}
    for std in np.linspace(0.060, 0.066, 25):
        found = margin.extrapolate('flutter', p, values, np.full(4, std))
        closed = int(found.reason.split('it does in ')[1].split(' of ')[0])
        verdicts[closed] = 'too uncertain' in found.reason
        assert found.code == (margin.UNCERTAIN_TREND if closed >= 100 else margin.NOT_FORESEEN)
    assert verdicts and all(uncertain == (closed >= 100) for closed, uncertain in verdicts.items())
    assert {*verdicts.values()} == {True, False}
    # Exactly a twentieth (100 of 2000): 1 - 0.95 in floats once put it on the other side.
    exact = margin.extrapolate('flutter', p, values, np.full(4, 0.0624625)).reason
    assert 'it does in 100 of 2000 draws: too uncertain to extrapolate' in exact


def test_a_rising_indicator_is_said_to_rise():
    p = np.array([0.0, 1.0, 2.0, 3.0])
    found = margin.extrapolate('flutter', p, 1.0 + 0.2 * p + 0.3 * p**2, np.full(4, 0.01))
    assert found.value is None and 'it rises to' in found.reason


def test_an_extrapolation_not_tried_says_why_in_its_code():
    # Without an instability in the updated model, or with its coalescing modes unidentified,
    # there is nothing to follow: no segment is looked at.
    def unused(thrust: float):
        raise AssertionError('no model is asked for')

    stable = identification._extrapolate([], None, None, unused, math.inf)
    assert stable.value is None and stable.code == identification.NO_INSTABILITY
    unpaired = identification._extrapolate([], 'flutter', None, unused, 5.0e5)
    assert unpaired.value is None and unpaired.code == identification.NOT_IDENTIFIED
    assert 'not among those identified' in unpaired.reason


# -- records ---------------------------------------------------------------------------------


def test_csv_and_bag_round_trips_keep_the_record(record, tmp_path):
    short = Record(
        record.time_s[:400], record.thrust_n[:400], record.positions_m, record.accel[:400]
    )
    write_csv(short, tmp_path / 'r.csv', 'a comment')
    back = read_csv(tmp_path / 'r.csv')
    assert back.positions_m == SENSORS
    np.testing.assert_allclose(back.accel, short.accel, rtol=1e-8)
    write_bag(short, tmp_path / 'bag')
    bag = read_record(tmp_path / 'bag')
    assert bag.positions_m == SENSORS
    np.testing.assert_allclose(bag.accel, short.accel)
    np.testing.assert_allclose(bag.time_s, short.time_s + 1.0, atol=1e-9)  # origin_s
    np.testing.assert_array_equal(bag.thrust_n, short.thrust_n)
    assert read_bag(tmp_path / 'bag').accel.shape == short.accel.shape
    # Stamps from the epoch keep their sampling interval (5 ms at 1.7e9 s).
    epoch = replace(short, time_s=short.time_s + 1.7e9)
    write_csv(epoch, tmp_path / 'epoch.csv')
    np.testing.assert_array_equal(read_csv(tmp_path / 'epoch.csv').time_s, epoch.time_s)


def test_a_bag_whose_recorder_started_before_the_thrust_leaves_those_samples_out():
    from beck_monitor.measure.records import _record_of

    # Two sensors at 100 Hz, received 1 ms after their stamps; thrust first heard at 30 ms.
    stamps = [10_000_000 * k for k in range(1, 11)]
    samples = {
        name: {t: (float(k), t + 1_000_000) for k, t in enumerate(stamps)}
        for name in ('accel_1.5', 'accel_4.0')
    }
    record = _record_of('bag', [30_500_000, 70_500_000], [2.0e5, 3.0e5], samples)
    np.testing.assert_allclose(record.time_s, np.array(stamps[2:]) * 1e-9)
    np.testing.assert_array_equal(record.accel[:, 0], np.arange(2.0, 10.0))
    assert record.thrust_n.tolist() == [2.0e5] * 4 + [3.0e5] * 4
    with pytest.raises(RecordError, match='every acceleration came before the first thrust'):
        _record_of('bag', [200_000_000], [2.0e5], samples)


def test_a_staircase_is_cut_into_its_levels(record):
    pieces = segments(record, 6.0e3)
    assert [p.thrust_n for p in pieces] == [0.0, 3.0e5]
    assert [round(p.duration_s) for p in pieces] == [150, 150]


def test_levels_are_cut_where_the_thrust_leaves_its_band_not_at_its_jitter(record):
    band = 0.01 * 6.0e5  # the node's band, 1 % of a critical thrust of 600 kN
    rng = np.random.default_rng(1)
    n = len(record.thrust_n)
    # A thrust controller's jitter of +-1.5 kN: each step between samples is far larger
    # than a thousandth of the thrust, and the levels are still two.
    jittered = replace(record, thrust_n=record.thrust_n + rng.uniform(-1.5e3, 1.5e3, n))
    pieces = segments(jittered, band)
    assert len(pieces) == 2
    assert [p.thrust_n for p in pieces] == [pytest.approx(t, abs=1.5e3) for t in (0.0, 3.0e5)]
    # A level that starts on the jitter's edge: a band around that first sample alone would
    # be left by the next sample at the other edge, and so on (thousands of pieces).
    edge = record.thrust_n + rng.uniform(-4.0e3, 4.0e3, n)
    edge[0], edge[n // 2] = 4.0e3, 3.0e5 + 4.0e3
    assert len(level_starts(edge, band)) > 1000  # the band around single samples
    assert len(segments(replace(record, thrust_n=edge), band)) == 2
    # A single wrong reading (0 N for one sample) cuts nothing.
    glitch = record.thrust_n.copy()
    glitch[3 * n // 4] = 0.0
    assert len(segments(replace(record, thrust_n=glitch), band)) == 2
    # A slow ramp changes by 5 N a sample: it is no level, and no piece spans more than
    # the band.
    ramp = replace(record, thrust_n=np.linspace(0.0, 3.0e5, n))
    starts = level_starts(ramp.thrust_n, band)
    assert len(starts) == pytest.approx(3.0e5 / band, abs=1)
    spans = [np.ptp(p) for p in np.split(ramp.thrust_n, starts[1:])]
    assert max(spans) <= band


def _good(n: int = 200) -> Record:
    rng = np.random.default_rng(0)
    return Record(np.arange(n) / 100.0, np.zeros(n), (1.0, 2.0), rng.standard_normal((n, 2)))


@pytest.mark.parametrize(
    'change, words',
    [
        (
            lambda r: replace(r, accel=np.where(np.arange(200)[:, None] == 5, np.nan, r.accel)),
            'accel_1 is not a finite number at sample 6',
        ),
        (
            lambda r: replace(r, time_s=np.concatenate([r.time_s[:50], r.time_s[50:] + 1.0])),
            'uneven',
        ),
        (lambda r: replace(r, time_s=r.time_s[::-1]), 'time goes backwards'),
        (
            lambda r: Record(r.time_s[:10], r.thrust_n[:10], r.positions_m, r.accel[:10]),
            'too short',
        ),
        (
            lambda r: replace(r, accel=np.column_stack([r.accel[:, 0], np.ones(200)])),
            'accel_2 is constant',
        ),
        (lambda r: replace(r, accel=np.clip(r.accel, -1.0, 1.0)), 'clipped'),
    ],
)
def test_a_bad_record_is_refused_with_its_reason(change, words):
    check_record(_good())
    with pytest.raises(RecordError, match=words):
        check_record(change(_good()))


@pytest.mark.parametrize(
    'text, words',
    [
        ('time_s,thrust_n\n0,0\n', 'no accelerometer'),
        ('time_s,accel_1\n0,0\n', 'one thrust_n column'),
        ('time_s,thrust_n,speed\n0,0,0\n', "unknown column 'speed'"),
        ('# only a comment\n', 'no header'),
        ('time_s,thrust_n,accel_1\n0,0,x\n', 'accel|could not convert|x'),
    ],
)
def test_a_bad_csv_is_refused_with_its_reason(tmp_path, text, words):
    path = tmp_path / 'bad.csv'
    path.write_text(text)
    with pytest.raises(RecordError, match=words):
        read_csv(path)


# -- simulation and identification -----------------------------------------------------------


def test_simulator_refuses_a_thrust_above_critical(vehicle):
    with pytest.raises(ValueError, match='unstable at 700000 N'):
        simulate(vehicle, [Level(7.0e5, 10.0)], SENSORS)


def _simulate_cli(output: Path, rate: str, capsys, damping: str = '1e-4') -> tuple[int, str]:
    from beck_monitor.tools import simulate as tool

    argv = ['--params', str(CONFIG), '--levels', '0:5,3.5e5:5', '--sensors', '1.5,4,6']
    argv += ['--internal-damping-time', damping, '--external-damping', '10', '--rate', rate]
    argv += ['--output', str(output)]
    try:
        code = tool.main(argv)
    except SystemExit as stop:
        code = stop.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize('seed', [2, 3])
def test_a_hull_whose_high_modes_ring_keeps_its_first_mode_in_the_record(seed):
    """Without internal damping a stiff hull's high modes ring, and their accelerations (a
    mode weighs as its frequency squared) outweigh the first mode's: what folds into the
    band, at the fine rate or at the output rate, must stay far below it. With the
    simulator's former 4 x oversampling and 53 dB filter, mode 1 was not found in these
    records (nor at 35 % of the critical thrust with seed 2 or 3)."""
    stiff = replace(
        vehicle_from(load_params_file(CONFIG)),
        bending_stiffness=1.5e6,
        payload_mass=40.0,
        payload_position=5.5,
        support_stiffness=1.0e6,
        support_follows_payload=False,
        support_position=4.0,
        retardation_time=0.0,
        external_damping=50.0,
    )
    record = simulate(stiff, [Level(0.0, 300.0)], SENSORS, rate_hz=200.0, seed=seed)
    found = identify_record(stiff, record)
    assert sorted(c.mode for c in found.checks) == [0, 1, 2]
    # The identification's own figure for lightly damped modes (doc/identification.md).
    assert all(c.error < 0.005 for c in found.checks), [(c.mode, c.error) for c in found.checks]
    assert found.agrees() is True


def test_the_decimating_filter_keeps_the_band_identify_looks_in_and_stops_what_folds_into_it():
    from scipy.signal import freqz

    from beck_monitor.measure import simulate as simulator
    from beck_monitor.measure.identification import BAND

    assert simulator.PASSBAND >= BAND
    factor = simulator.OVERSAMPLING
    frequency, response = freqz(simulator._anti_alias(factor), worN=1 << 16)
    rate = frequency / np.pi * factor / 2.0  # in output rates
    decibels = 20.0 * np.log10(np.maximum(np.abs(response), 1e-300))
    assert np.ptp(decibels[rate <= simulator.PASSBAND]) < 1e-3
    assert decibels[rate >= 1.0 - simulator.PASSBAND].max() < -115.0


@pytest.mark.parametrize('rate', ['3', '7.7'])
def test_simulate_refuses_a_rate_whose_nyquist_frequency_lies_below_the_first_mode(
    tmp_path, capsys, rate
):
    # The default hull's first mode is 3.86 Hz unloaded, higher under the 350 kN level.
    code, err = _simulate_cli(tmp_path / 'r.csv', rate, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f'--rate {rate} Hz samples up to {float(rate) / 2:g} Hz' in err
    assert 'below the first mode (3.86 Hz): the record would hold no mode' in err
    assert not (tmp_path / 'r.csv').exists()


def test_a_refused_simulation_says_only_why_not_what_its_record_would_have_missed(
    tmp_path, capsys
):
    from beck_monitor.tools import simulate as tool

    # 20 Hz alone would earn a note; the file's hull has no damping, which is refused.
    argv = ['--params', str(CONFIG), '--levels', '0:1', '--sensors', '1', '--rate', '20']
    try:
        code = tool.main([*argv, '--output', str(tmp_path / 'u.csv')])
    except SystemExit as stop:
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and 'has no damping' in err


def test_simulate_keeps_a_rate_with_some_modes_below_its_nyquist_frequency(tmp_path, capsys):
    # 10 Hz keeps the first mode (3.86 Hz unloaded) and filters out the second (14.3 Hz).
    code, err = _simulate_cli(tmp_path / 'r.csv', '20', capsys)
    assert code == 0 and (tmp_path / 'r.csv').exists()
    assert err == (
        'simulate: note: --rate 20 Hz samples up to 10 Hz: at 0 N only 1 of the 3 modes '
        'identify looks for lies below 9 Hz, where it looks\n'
    )
    # The third mode (45.2 Hz unloaded) lies below the Nyquist frequency of 100 Hz but above
    # the band identify looks in (45 Hz).
    code, err = _simulate_cli(tmp_path / 'edge.csv', '100', capsys)
    assert code == 0 and 'at 0 N only 2 of the 3 modes identify looks for lie below 45 Hz' in err
    code, err = _simulate_cli(tmp_path / 'fast.csv', '200', capsys)
    assert code == 0 and err == ''
    # Modes lost to damping are not lost to the rate: only the first still oscillates.
    code, err = _simulate_cli(tmp_path / 'damped.csv', '200', capsys, damping='0.1')
    assert code == 0 and err == ''
    code, err = _simulate_cli(tmp_path / 'overdamped.csv', '200', capsys, damping='1')
    assert code == 0 and 'overdamped in every mode at every level' in err


def test_identified_modes_and_damping_match_the_simulated_hull(vehicle, record):
    from beck_monitor.engine.assessment import assess

    prior = replace(vehicle, retardation_time=0.0, external_damping=0.0)
    result = identify_record(prior, record, worst_case=False)
    hull = reduced_hull(hull_matrices(vehicle, SENSORS))
    for segment in result.segments:
        truth = hull.modes(segment.thrust_n, vehicle.retardation_time, vehicle.external_damping)
        for k, mode in enumerate(segment.identified.modes):
            # SSI gives the natural frequency |s| / (2 pi), not the damped one.
            assert mode.frequency_hz == pytest.approx(truth.natural_hz[k], rel=5e-3)
            assert mode.mac > 0.95
    fit = result.fit
    assert fit.internal_damping_time.low <= 1e-4 <= fit.internal_damping_time.high
    assert fit.external_damping.low <= 10.0 <= fit.external_damping.high
    true_critical = assess(vehicle, windows=False).critical_thrust
    assert result.critical_thrust_n == pytest.approx(true_critical, rel=0.05)
    assert result.agrees() is True


def test_the_model_agreement_allows_a_heavily_damped_modes_spread_as_the_node_does(
    vehicle, record
):
    prior = replace(vehicle, retardation_time=0.0, external_damping=0.0)
    result = identify_record(prior, record, worst_case=False)
    # 3 % off the model: within 3 standard deviations of 1.5 %, not of 0.1 %.
    spread = FrequencyCheck(3.0e5, 1, 10.3, 0.15, 10.0)
    sharp = FrequencyCheck(3.0e5, 1, 10.3, 0.01, 10.0)
    assert replace(result, checks=(spread,)).agrees() is True
    judged = replace(result, checks=(sharp,))
    assert judged.agrees() is False
    assert judged.mismatch(AGREEMENT) == sharp  # the node's row names this mode
    agreement = judged.to_dict(AGREEMENT)['model_agreement']
    assert agreement['mismatch'] == {
        'mode': 2,
        'thrust_n': 3.0e5,
        'measured_hz': 10.3,
        'std_hz': 0.01,
        'model_hz': 10.0,
    }
    # A looser tolerance of the parameter file is taken as given.
    assert judged.agrees(0.05) is True
    assert judged.to_dict(0.05)['model_agreement']['agrees'] is True
    # No damping identified: no updated model, nothing judged.
    unfitted = replace(result, updated=None, checks=(sharp,))
    assert unfitted.agrees() is None
    nothing = unfitted.to_dict()['model_agreement']
    assert nothing['mismatch'] is None and 'no updated model' in nothing['agrees_reason']


def test_a_measurement_of_unknown_deviation_proves_no_disagreement(vehicle, record):
    prior = replace(vehicle, retardation_time=0.0, external_damping=0.0)
    result = identify_record(prior, record, worst_case=False)
    unknown = FrequencyCheck(3.0e5, 1, 11.4, math.inf, 10.0)
    assert not unknown.beyond(AGREEMENT)
    assert replace(result, checks=(unknown,)).agrees() is True


def test_a_record_of_noise_alone_identifies_no_damping(vehicle):
    # No hull in the record: a pole of the noise may match a model mode on the whole record,
    # but the sub-records of the jackknife lose it; nothing is identified, nothing updated.
    rate, n = 200.0, 60000
    t = np.arange(n) / rate
    thrust = np.repeat([0.0, 2.0e5, 3.5e5], n // 3)
    for seed in range(4):
        noise = np.random.default_rng(seed).standard_normal((n, len(SENSORS)))
        result = identify_record(vehicle, Record(t, thrust, SENSORS, noise), worst_case=False)
        for segment in result.segments:
            for mode in segment.identified.modes:
                assert mode.found == math.isfinite(mode.frequency_std), mode
        assert result.fit is None and result.updated is None
        assert math.isinf(result.critical_thrust_n) and result.agrees() is None


def test_damping_ratios_that_leave_a_damping_unbounded_are_refused():
    from beck_monitor.measure.updating import fit_damping, Observation

    hull = reduced_hull(hull_matrices(vehicle_from(load_params_file(CONFIG)), SENSORS))
    # Damping ratios of unknown deviation weigh nothing: the fit's curvature is zero.
    weightless = [Observation(0.0, k, 0.01, math.inf, 9.0, 0.01) for k in (0, 1)]
    with pytest.raises(ValueError, match='do not bound the internal damping time'):
        fit_damping(hull, weightless)


def test_a_record_sampled_below_the_coalescing_pair_says_it_is_not_identified(vehicle):
    # At 20 Hz only the lowest mode lies below 45 % of the rate: the updated model flutters
    # in the pair of the lowest two modes, which no segment holds.
    levels = [Level(0.0, 100.0), Level(2.0e5, 100.0), Level(3.5e5, 100.0)]
    slow = simulate(replace(vehicle, external_damping=30.0), levels, SENSORS, rate_hz=20.0, seed=9)
    result = identify_record(vehicle, slow, worst_case=False)
    assert all(len(s.identified.modes) == 1 for s in result.segments)
    assert result.mode == 'flutter'
    assert result.extrapolation.code == identification.NOT_IDENTIFIED
    assert result.extrapolation.value is None


def test_levels_where_the_prior_flutters_are_identified_with_the_updated_model(vehicle):
    # The hull (heavily damped) is stable at 630 kN, where the undamped prior has flutter
    # (610 kN): the prior's coalesced pair gives its two modes no window. The levels below
    # update the model, which then tells where they are.
    from beck_monitor.engine.assessment import assess

    hull = replace(vehicle, retardation_time=1e-3, external_damping=1000.0)
    levels = [Level(thrust, 150.0) for thrust in (0.0, 2.6e5, 4.0e5, 5.3e5, 6.3e5)]
    record = simulate(hull, levels, SENSORS, seed=11)
    prior = replace(vehicle, retardation_time=0.0, external_damping=0.0)
    assert identification._coalesced(
        reduced_hull(hull_matrices(prior, SENSORS)).modes(6.3e5, 0.0, 0.0), 2
    )
    result = identify_record(prior, record, worst_case=False)
    top = max(result.segments, key=lambda r: r.thrust_n)
    assert top.thrust_n == 6.3e5 and all(m.found for m in top.identified.modes[:2])
    guided = identify_record(hull, record, worst_case=False)
    assert result.extrapolation.value == pytest.approx(guided.extrapolation.value, rel=1e-3)
    truth = assess(hull, windows=False).critical_thrust
    assert result.extrapolation.low <= truth <= result.extrapolation.high


def test_the_tools_agreement_tolerance_and_thrust_band_are_the_nodes_defaults():
    assert SPECS['identification.frequency_tolerance'].default == AGREEMENT
    assert SPECS['identification.thrust_band'].default == THRUST_BAND


def test_the_foundation_stiffness_is_fitted_to_the_frequencies_when_asked(vehicle, record):
    from beck_monitor.engine.assessment import assess

    # The record's hull has the file's foundation (2000 N/m^2); the prior says 6000.
    prior = replace(
        vehicle, retardation_time=0.0, external_damping=0.0, foundation_stiffness=6000.0
    )
    held = identify_record(prior, record, worst_case=False)
    fitted = identify_record(prior, record, worst_case=False, fit_foundation=True)
    k = fitted.fit.foundation_stiffness
    assert held.fit.foundation_stiffness is None
    assert k.low <= vehicle.foundation_stiffness <= k.high
    assert abs(k.value - 2000.0) < 0.25 * 4000.0
    assert fitted.worst_frequency_error < held.worst_frequency_error
    assert fitted.agrees() is True
    true_critical = assess(vehicle, windows=False).critical_thrust
    assert fitted.critical_thrust_n == pytest.approx(true_critical, rel=0.05)
    assert fitted.to_dict()['identified']['foundation_stiffness']['value'] == k.value


def test_a_hull_that_diverges_first_has_its_divergence_extrapolated_with_a_band(vehicle):
    from beck_monitor.engine.assessment import assess

    # A stiff support near the tip turns the first instability into divergence (the source
    # paper's conclusion; `query` gives 696 kN, divergence, for these values).
    stiff = replace(
        vehicle,
        support_stiffness=2.0e6,
        support_position=5.75,
        support_follows_payload=False,
        external_damping=50.0,
    )
    truth = assess(stiff, windows=False)
    assert truth.mode.value == 'divergence'
    levels = [Level(f * truth.critical_thrust, 40.0) for f in (0.0, 0.4, 0.55, 0.7)]
    record = simulate(stiff, levels, SENSORS, seed=1)
    prior = replace(stiff, retardation_time=0.0, external_damping=0.0)
    result = identify_record(prior, record, worst_case=False)
    assert result.mode == 'divergence'
    e = result.extrapolation
    assert e.kind == 'divergence'
    assert e.value == pytest.approx(truth.critical_thrust, rel=0.02)
    assert e.low <= truth.critical_thrust <= e.high
    answer = result.to_dict()
    assert answer['extrapolated_kind'] == 'divergence'
    assert answer['extrapolated_critical_thrust_n']['value'] == e.value


def test_model_modes_come_in_order_of_natural_frequency_under_strong_internal_damping(vehicle):
    from scipy.linalg import eigh

    # Kelvin-Voigt damping grows as omega^2: at tau = 1e-3 s a mode near 300 Hz is close to
    # critical damping, its damped frequency |Im s| small. Modes are paired by index, so
    # they must come by natural frequency, which stays near the undamped one (eigenvalues of
    # the unit-mass reduced model's stiffness).
    strong = replace(vehicle, retardation_time=1e-3, external_damping=0.0)
    hull = reduced_hull(hull_matrices(strong, SENSORS))
    modes = hull.modes(0.0, strong.retardation_time, strong.external_damping)
    undamped = np.sqrt(eigh(hull.stiffness, eigvals_only=True)) / strong.time_scale
    assert np.all(np.diff(modes.natural_hz) > 0.0)
    np.testing.assert_allclose(modes.natural_hz[:5], undamped[:5] / (2.0 * math.pi), rtol=0.01)


def test_the_band_takes_in_the_quadratics_own_error():
    from beck_monitor.engine.assessment import assess

    # A light payload near the tip (a calibration vehicle of doc/identification.md): the
    # lowest mode is not the buckling mode, so the quadratic in thrust through its exact
    # frequency squared at 0-70 % misses the engine's divergence thrust by more than the
    # band of precise levels is wide.
    tip = replace(
        vehicle_from(load_params_file(CONFIG)),
        retardation_time=3.68e-5,
        external_damping=302.0,
        payload_mass=29.7,
        payload_position=5.81,
    )
    truth = assess(tip, windows=False)
    assert truth.mode.value == 'divergence'
    hull = reduced_hull(hull_matrices(tip, SENSORS))
    p = np.array([0.0, 0.35, 0.5, 0.6, 0.7]) * truth.critical_thrust
    exact = np.array(
        [hull.modes(x, tip.retardation_time, tip.external_damping).natural_hz[0] ** 2 for x in p]
    )
    sigma = 2e-3 * exact
    form = margin.model_form_error(p, exact, sigma, truth.critical_thrust)
    assert abs(form) > 0.01
    bare = margin.extrapolate('divergence', p, exact, sigma)
    assert not bare.low <= truth.critical_thrust <= bare.high
    held = margin.extrapolate('divergence', p, exact, sigma, form_error=form)
    assert held.value == bare.value
    assert held.low <= truth.critical_thrust <= held.high


def test_canonical_weighting_finds_modes_of_a_heavily_damped_hull_to_their_information_limit():
    from beck_monitor.measure.identification import _targets
    from beck_monitor.measure.ssi import identify_modes

    # Flow damping near the top of the paradox region: damping ratios 0.43, 0.09, 0.05 of
    # the lowest three modes. A natural frequency cannot be known better from a record of
    # T seconds than about sqrt(zeta / (2 pi f T)) (the Whittle bound of one mode under
    # white load); the modes 2 and 3 must come within three of it.
    heavy = replace(
        vehicle_from(load_params_file(CONFIG)),
        retardation_time=1e-4,
        external_damping=900.0,
        payload_mass=60.0,
        payload_position=3.0,
    )
    duration = 300.0
    record = simulate(heavy, [Level(0.0, duration)], SENSORS, seed=101)
    hull = reduced_hull(hull_matrices(heavy, SENSORS))
    truth = hull.modes(0.0, heavy.retardation_time, heavy.external_damping)
    targets = _targets(hull.modes(0.0, 0.0, 0.0), 200.0, 3)
    found = identify_modes(record.accel, 200.0, targets)
    for k in (1, 2):
        f, zeta = truth.natural_hz[k], truth.damping_ratio[k]
        bound = math.sqrt(zeta / (2.0 * math.pi * f * duration))
        assert found.modes[k].frequency_hz == pytest.approx(f, rel=3.0 * bound)
        assert found.modes[k].damping_ratio == pytest.approx(zeta, rel=0.25)


def test_the_band_widens_with_the_scatter_the_fit_leaves():
    # Exactly quadratic margins with alternating offsets of 3 standard deviations: the fit
    # leaves residuals far beyond what the deviations explain.
    p = np.linspace(0.0, 0.7, 6)
    exact = 1.0 - p**2
    sigma = np.full(6, 0.004)
    offset = 3.0 * sigma * np.array([1, -1, 1, -1, 1, -1])
    consistent = margin.extrapolate('flutter', p, exact + offset / 10.0, sigma)
    scattered = margin.extrapolate('flutter', p, exact + offset, sigma)
    assert consistent.birge_ratio < 1.0 < scattered.birge_ratio
    width = scattered.high - scattered.low
    # The same offsets, with deviations as large as the scatter: the same band.
    honest = margin.extrapolate('flutter', p, exact + offset, sigma * scattered.birge_ratio)
    assert width == pytest.approx(honest.high - honest.low, rel=0.1)
    assert width > 2.0 * (consistent.high - consistent.low)


# -- the tools -------------------------------------------------------------------------------


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'beck_monitor.tools.identify', *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_identify_prints_strict_json_with_the_contract_keys(record, tmp_path):
    import json

    write_csv(record, tmp_path / 'r.csv')
    done = _run(
        '--params',
        str(CONFIG),
        '--record',
        str(tmp_path / 'r.csv'),
        '--json',
        '--plot',
        str(tmp_path / 'p.png'),
    )
    assert done.returncode == 0, done.stderr
    answer = json.loads(done.stdout, parse_constant=lambda c: pytest.fail(c))
    assert {
        'segments',
        'identified',
        'critical_thrust_n',
        'mode',
        'critical_thrust_worst_n',
        'extrapolated_critical_thrust_n',
        'model_agreement',
    } <= set(answer)
    assert answer['segments'][0]['modes'][0].keys() >= {'frequency_hz', 'damping_ratio', 'mac'}
    if answer['extrapolated_critical_thrust_n'] is None:
        assert answer['extrapolated_reason'] and answer['extrapolated_code']
    assert answer['critical_thrust_worst_n'] <= answer['critical_thrust_n'] * (1 + 1e-9)
    assert (tmp_path / 'p.png').stat().st_size > 0


def test_identify_cuts_a_jittered_record_into_its_levels_as_the_node_does(record, tmp_path):
    import json

    rng = np.random.default_rng(2)
    jitter = rng.uniform(-1.5e3, 1.5e3, len(record.thrust_n))
    write_csv(replace(record, thrust_n=record.thrust_n + jitter), tmp_path / 'r.csv')
    done = _run('--params', str(CONFIG), '--record', str(tmp_path / 'r.csv'), '--json')
    assert done.returncode == 0, done.stderr
    answer = json.loads(done.stdout)
    # The file's identification.thrust_band (1 % of the critical thrust) holds the jitter.
    assert [round(s['duration_s']) for s in answer['segments']] == [150, 150]
    assert all(s['modes'] for s in answer['segments'])


def _params_with(tmp_path: Path, key: str, value: str) -> Path:
    """config/monitor.yaml with one identification parameter changed."""
    lines = CONFIG.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if line.strip().startswith('identification:'))
    k = next(i for i in range(at, len(lines)) if lines[i].strip().startswith(f'{key}:'))
    indent = lines[k][: len(lines[k]) - len(lines[k].lstrip())]
    lines[k] = f'{indent}{key}: {value}'
    path = tmp_path / f'{key}.yaml'
    path.write_text('\n'.join(lines) + '\n')
    return path


def test_identify_takes_the_files_band_and_modes_and_counts_what_it_leaves_out(record, tmp_path):
    import json

    rng = np.random.default_rng(3)
    jitter = rng.uniform(-1.5e3, 1.5e3, len(record.thrust_n))
    write_csv(replace(record, thrust_n=record.thrust_n + jitter), tmp_path / 'r.csv')
    # A band of zero cuts at every change of the thrust: every piece is too short, and the
    # refusal names a few of them in one short line, not every one.
    done = _run(
        '--params',
        str(_params_with(tmp_path, 'thrust_band', '0.0')),
        '--record',
        str(tmp_path / 'r.csv'),
    )
    assert done.returncode == 2 and done.stdout == ''
    assert 'no segment of the record can be identified' in done.stderr
    assert 'more segments' in done.stderr and len(done.stderr) < 1000
    # The same band with the lower level held exactly: that level is one segment, the
    # upper one falls apart, and the text counts the pieces it leaves out instead of
    # listing thousands of them.
    upper = np.where(record.thrust_n > 0.0, record.thrust_n + jitter, record.thrust_n)
    write_csv(replace(record, thrust_n=upper), tmp_path / 'upper.csv')
    done = _run(
        '--params',
        str(_params_with(tmp_path, 'thrust_band', '0.0')),
        '--record',
        str(tmp_path / 'upper.csv'),
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith('segment at 0 N, 0 s into the record, for 150 s')
    assert len(lines) < 40 and sum('segments left out' in line for line in lines) == 1
    # The file's modes: two identified per segment, not the default three.
    write_csv(record, tmp_path / 'clean.csv')
    done = _run(
        '--params',
        str(_params_with(tmp_path, 'modes', '2')),
        '--record',
        str(tmp_path / 'clean.csv'),
        '--json',
    )
    assert done.returncode == 0, done.stderr
    assert [len(s['modes']) for s in json.loads(done.stdout)['segments']] == [2, 2]


@pytest.mark.parametrize(
    'content, words',
    [
        (
            'time_s,thrust_n,accel_1.5\n' + ''.join(f'{k / 200},0,nan\n' for k in range(100)),
            'not a finite number',
        ),
        (
            'time_s,thrust_n,accel_99\n'
            + ''.join(f'{k / 200},0,{math.sin(k)}\n' for k in range(100)),
            'off the hull',
        ),
        (
            'time_s,thrust_n,accel_3\n'
            + ''.join(f'{k / 200},0,{math.sin(k)}\n' for k in range(100)),
            'at least',
        ),
    ],
)
def test_identify_refuses_a_bad_record_in_one_line(tmp_path, content, words):
    path = tmp_path / 'bad.csv'
    path.write_text(content)
    done = _run('--params', str(CONFIG), '--record', str(path))
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and 'Traceback' not in done.stderr
    assert words in done.stderr


def test_identify_names_what_a_record_lacks_in_its_own_words(tmp_path):
    """A truncated last line is a change in the number of columns, without numpy's advice to
    its own callers; a directory without metadata.yaml is not a bag, and says so."""
    cut = tmp_path / 'cut.csv'
    cut.write_text(
        'time_s,thrust_n,accel_1.5\n'
        + ''.join(f'{k / 200},0,{math.sin(k)}\n' for k in range(100))
        + '0.5,0\n'
    )
    done = _run('--params', str(CONFIG), '--record', str(cut))
    assert done.returncode == 2 and 'number of columns changed' in done.stderr
    assert 'usecols' not in done.stderr
    (tmp_path / 'folder').mkdir()
    done = _run('--params', str(CONFIG), '--record', str(tmp_path / 'folder'))
    assert done.returncode == 2 and 'no metadata.yaml in it' in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.sampled_from(
            [
                '--params',
                '--record',
                '--json',
                '--plot',
                str(CONFIG),
                '/nonexistent',
                'x.png',
                '',
                'nan',
                '-1',
                str(ROOT),
            ]
        ),
        max_size=6,
    )
)
def test_identify_exits_0_or_2_whatever_it_is_given(arguments):
    from beck_monitor.tools import identify

    try:
        code = identify.main(arguments)
    except SystemExit as exit:
        code = exit.code
    assert code in (0, 2)
