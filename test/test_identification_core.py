"""The monitor core learning from its accelerometers (no ROS): the identification rows of the
output contract, the vibration window, and what an identification changes in the outputs."""

from dataclasses import replace
import math

import numpy as np
import pytest

from beck_monitor.core import params
from beck_monitor.core.monitor import (
    IdentificationFailure,
    Level,
    MonitorCore,
    NO_DATA_AFTER,
    WindowIdentification,
)
from beck_monitor.core.report import service_report
from beck_monitor.core.vibration import VibrationWindow, window_pieces
from beck_monitor.engine.assessment import assess
from beck_monitor.measure import margin
from beck_monitor.measure.identification import FrequencyCheck
from beck_monitor.measure.records import check_channels, RecordError
from beck_monitor.measure.simulate import Level as Stair
from beck_monitor.measure.simulate import simulate

POSITIONS = (1.5, 4.0, 6.0)
WINDOW = 60.0
PERIOD = 30.0
STAMP0 = 1.7e9  # the sensors' clock: a wall-clock epoch, unrelated to the steady clock
RATE = 200.0


def values(**changes):
    base = {
        'vibration.topics': ['accelerometer_0', 'accelerometer_1', 'accelerometer_2'],
        'vibration.positions': list(POSITIONS),
        'identification.window': WINDOW,
        'identification.period': PERIOD,
        'monitor.stale_timeout': 0.0,
    }
    base.update(changes)
    return params.validate(base)


def built(**changes) -> MonitorCore:
    core = MonitorCore(values(**changes), now=0.0)
    job = core.rebuild_job(0.0)
    core.commit(job, job.run(), 0.0)
    assert core.model_running
    return core


def run_due(core: MonitorCore, now: float, hold: float = 1.0) -> list[str]:
    done = []
    while (job := core.deferred_job(now, hold)) is not None:
        core.commit(job, job.run(), now)
        done.append(job.kind)
    return done


def feed(core: MonitorCore, record, start_now: float, stamp0: float = STAMP0) -> float:
    """Thrust at 20 Hz and every sample, the steady clock following the stamps; returns the
    steady time of the last sample. Jobs run as they fall due."""
    now = start_now
    for k, t in enumerate(record.time_s):
        now = start_now + float(t)
        if k % 10 == 0:
            core.on_thrust(float(record.thrust_n[k]), now)
        for s in range(record.accel.shape[1]):
            assert core.on_vibration(s, stamp0 + float(t), float(record.accel[k, s]), now) is None
        if k % 200 == 0:
            run_due(core, now)
    run_due(core, now)
    return now


@pytest.fixture(scope='module')
def hull():
    """The default vehicle with a real hull's damping, its critical thrust, and 120 s of its
    vibration at 300 kN."""
    core = built()
    true = replace(core.vehicle, retardation_time=1e-4, external_damping=10.0)
    truth = assess(true, core.settings, windows=False).critical_thrust
    record = simulate(true, [Stair(300e3, 2 * WINDOW)], POSITIONS, rate_hz=RATE, seed=11)
    return true, truth, record


@pytest.fixture(scope='module')
def identified_core(hull):
    _, _, record = hull
    core = built()
    end = feed(core, record, 1.0)
    assert core.identified is not None
    return core, end


def test_without_vibration_topics_nothing_changes():
    core = built(**{'vibration.topics': [], 'vibration.positions': []})
    core.on_thrust(3e5, 1.0)
    out = core.outputs(1.0)
    assert core.window is None and out.identification == 'off'
    assert math.isnan(out.critical_thrust_identified) and math.isnan(out.margin_identified)
    assert core.on_vibration(0, STAMP0, 0.1, 1.0) is None  # nothing subscribed sends here


@pytest.mark.parametrize(
    'wait, level', [(10.0, Level.OK), (700.0, Level.WARN)], ids=['at start', 'for long']
)
def test_no_vibration_data_is_said_and_warns_once_it_lasts(wait, level):
    core = built()
    core.on_thrust(3e5, wait)
    out = core.outputs(wait)
    assert out.identification == 'no vibration data'
    assert core.identification_status(wait).level is level
    assert out.level is max(Level.OK, level)
    assert math.isnan(out.critical_thrust_identified)
    if level is Level.WARN:
        assert 'No vibration data for 700 s' in out.message


def test_too_little_data_until_the_window_is_full(hull):
    _, _, record = hull
    core = built()
    head = replace(
        record,
        time_s=record.time_s[:2000],
        thrust_n=record.thrust_n[:2000],
        accel=record.accel[:2000],
    )
    now = feed(core, head, 1.0)
    out = core.outputs(now)
    assert out.identification == 'too little data'
    assert core.identification_status(now).level is Level.OK
    assert core.identification_status(now).message.startswith('Vibration for 10 s of the 60 s')
    assert core.identified is None and core.deferred_job(now, 1.0) is None
    assert math.isnan(out.critical_thrust_identified)


def test_an_identification_is_due_once_the_window_is_full_then_every_period(hull):
    _, _, record = hull
    core = built()
    ends = []
    original = core.identification_job

    def recording(settings):
        job = original(settings)
        ends.append(job.data.window.end_s - STAMP0)
        return job

    core.identification_job = recording
    feed(core, record, 1.0)
    # Stamps 0 .. 120 s: full at 60 s (the first sample at stamp 0 s), then every 30 s.
    assert ends == pytest.approx([WINDOW, WINDOW + PERIOD], abs=1e-9)
    assert core.identifications == 2


def test_identified_values_narrow_the_worst_case_toward_the_truth(hull, identified_core):
    true, truth, _ = hull
    core, end = identified_core
    core.on_thrust(3e5, end)
    out = core.outputs(end)
    assert out.identification == 'identified', core.identification_status(end).message
    # One 60 s window at one level: over seeds 11 to 18 the identified critical thrust
    # scattered from -13 % to +8 % of the truth; the worst case below carries the safety.
    assert out.critical_thrust_identified == pytest.approx(truth, rel=0.15)
    assert out.margin_identified == pytest.approx(1 - 3e5 / out.critical_thrust_identified)
    prior = core.worst_case.critical_thrust_n  # the uncertainty.* box: 290 kN
    assert prior < out.critical_thrust_worst <= out.critical_thrust_identified
    assert out.critical_thrust_worst <= truth * 1.01
    # The nominal (YAML, undamped) answer stays what it was.
    assert out.critical_thrust == pytest.approx(core.assessment.critical_thrust)
    fit = core.identified.found.result.fit
    assert fit.internal_damping_time.low <= true.retardation_time
    assert true.retardation_time <= fit.internal_damping_time.high
    assert fit.external_damping.low <= true.external_damping <= fit.external_damping.high


def test_with_identification_use_false_the_worst_case_stays_on_the_prior_box(identified_core):
    core, end = identified_core
    core.parameters['identification.use'] = False
    try:
        out = core.outputs(end)
        assert out.critical_thrust_worst == pytest.approx(
            min(core.worst_case.critical_thrust_n, out.critical_thrust)
        )
        assert not math.isnan(out.critical_thrust_identified)  # still shown
    finally:
        core.parameters['identification.use'] = True


def _with_result(core: MonitorCore, **changes) -> MonitorCore:
    """``core`` (a copy of its state) whose newest identification's result is changed."""
    found = core.identified
    result = replace(found.found.result, **changes)
    core.identified = replace(found, found=WindowIdentification(result, found.found.pieces))
    return core


@pytest.fixture
def fresh(identified_core):
    """The identified core, its newest identification restored after each test."""
    core, end = identified_core
    kept = core.identified, core.identified_worst
    yield core, end
    core.identified, core.identified_worst = kept


ROWS = {
    # row: (how to get there, level, a NaN identified output, the worst case on the prior box)
    'identification failed': Level.WARN,
    'identification stale': Level.WARN,
    'model mismatch': Level.WARN,
    'extrapolation disagrees': Level.WARN,
}


@pytest.mark.parametrize('row', list(ROWS))
def test_identification_rows_never_leave_an_old_number_standing(fresh, row):
    core, end = fresh
    now = end
    before = core.outputs(now)
    assert before.identification == 'identified'
    result = core.identified.found.result
    if row == 'identification failed':
        core.identified = replace(
            core.identified,
            found=IdentificationFailure('identification failed: no segment of the record'),
        )
    elif row == 'identification stale':
        now = end + core.parameters['identification.stale_after'] + 1.0
    elif row == 'model mismatch':
        c = result.checks[1]
        bad = replace(c, measured_hz=c.model_hz * 1.08, std_hz=0.001 * c.model_hz)
        _with_result(core, checks=(result.checks[0], bad, *result.checks[2:]))
    else:
        crit = result.critical_thrust_n
        band = replace(
            result.extrapolation,
            kind=result.mode,
            value=0.7 * crit,
            low=0.6 * crit,
            high=0.8 * crit,
        )
        _with_result(core, extrapolation=band)
    core.on_thrust(3e5, now)
    out = core.outputs(now)
    assert out.identification == row
    assert core.identification_status(now).level is ROWS[row] and out.level >= ROWS[row]
    status = core.identification_status(now)
    assert status.message in out.message
    if row == 'extrapolation disagrees':
        # Both numbers are current: the identified model is still used, with a warning.
        assert out.critical_thrust_identified == before.critical_thrust_identified
        assert 'the identified model at' in out.message
        return
    assert math.isnan(out.critical_thrust_identified) and math.isnan(out.margin_identified)
    # The worst case falls back on the uncertainty.* box (known), never the identified one.
    assert out.critical_thrust_worst == pytest.approx(
        min(core.worst_case.critical_thrust_n, out.critical_thrust)
    )
    if row == 'model mismatch':
        assert 'Model does not match the hull: mode 2 measured' in out.message
        assert f'model {c.model_hz:.3g} Hz' in out.message


def test_intervals_the_worst_case_cannot_take_fail_the_identification_not_the_core(fresh):
    # The fit refuses an unbounded interval itself; the core still never publishes from one.
    core, end = fresh
    result = core.identified.found.result
    tau = result.fit.internal_damping_time
    unbounded = replace(result.fit, internal_damping_time=replace(tau, high=math.inf))
    _with_result(core, fit=unbounded)
    core.on_thrust(3e5, end)
    out = core.outputs(end)
    assert out.identification == 'identification failed'
    assert 'cannot bound the worst case' in core.identification_status(end).message
    assert math.isnan(out.critical_thrust_identified) and math.isnan(out.margin_identified)
    assert out.critical_thrust_worst == pytest.approx(
        min(core.worst_case.critical_thrust_n, out.critical_thrust)
    )


def test_a_difference_within_the_measurement_spread_is_no_mismatch():
    check = FrequencyCheck(3e5, 0, measured_hz=4.2, std_hz=0.1, model_hz=4.0)
    assert not check.beyond(0.02)  # 5 % off, but 2 sigma
    assert check.beyond(0.02, sigmas=1.0)
    assert not FrequencyCheck(3e5, 0, 4.05, 0.001, 4.0).beyond(0.02)


def test_a_payload_change_starts_the_window_again(hull):
    _, _, record = hull
    core = built()
    end = feed(core, record, 1.0)
    assert core.outputs(end).identification == 'identified'
    assert core.on_payload(end, mass=80.0) is None
    job = core.rebuild_job(end)
    core.commit(job, job.run(), end)
    out = core.outputs(end)
    # The accelerometers were sending a moment ago: the new window is collecting.
    assert out.identification == 'too little data'
    assert 'Vibration for 0 s of the' in core.identification_status(end).message
    assert math.isnan(out.critical_thrust_identified) and core.identified is None
    assert core.window.span() == 0.0
    # Nothing since: without data once they have been silent for NO_DATA_AFTER.
    later = end + NO_DATA_AFTER + 0.5
    assert core.outputs(later).identification == 'no vibration data'
    message = core.identification_status(later).message
    assert message == 'No vibration data for 2 s on 3 accelerometer topic(s).'


def test_an_identification_of_a_superseded_hull_is_discarded(hull):
    _, _, record = hull
    core = built(**{'identification.window': 20.0})
    head = replace(
        record,
        time_s=record.time_s[:4100],
        thrust_n=record.thrust_n[:4100],
        accel=record.accel[:4100],
    )
    now = 1.0 + float(head.time_s[-1])
    for k, t in enumerate(head.time_s):
        if k % 10 == 0:
            core.on_thrust(float(head.thrust_n[k]), 1.0 + t)
        for s in range(3):
            core.on_vibration(s, STAMP0 + t, float(head.accel[k, s]), 1.0 + t)
    jobs = []
    while (job := core.deferred_job(now, 0.0)) is not None:
        jobs.append(job)
    job = next(j for j in jobs if j.kind == 'identification')
    core.on_payload(now, mass=80.0)
    assert not core.commit(job, job.run(), now)
    assert core.identified is None


def test_samples_late_duplicated_and_with_gaps_are_counted_and_handled():
    window = VibrationWindow((1.5, 6.0))
    keep = 100.0
    rng = np.random.default_rng(0)
    stamps = STAMP0 + np.arange(6000) / RATE
    for k, t in enumerate(stamps):
        if 3000 <= k < 3100:
            continue  # a gap of 0.5 s in both sensors
        for s in range(2):
            assert window.add(s, float(t), float(rng.normal()), 3e5, k / RATE, keep) is None
    window.add(0, float(stamps[-1]), 0.5, 3e5, 20.0, keep)  # the newest again
    window.add(1, float(stamps[-10]), 0.5, 3e5, 20.0, keep)  # late (and already held)
    assert window.counts['duplicated'] == 1
    assert window.counts['late'] == 1
    assert window.counts['gaps'] == 2  # one per sensor
    data = window.data(STAMP0 - 1.0, float(stamps[-1]))
    pieces = window_pieces(data, thrust_band_n=1e3)
    # The gap cuts the window in two; the late duplicate is dropped, nothing is lost twice.
    assert len(pieces.segments) == 2
    assert [len(p.accel) for p in pieces.segments] == [3000, 2900]
    # Stamps near 1.7e9 s are rounded to 0.24 us; the rate is their mean interval.
    assert pieces.rate_hz == pytest.approx(RATE, rel=1e-7)


def test_the_node_cuts_its_window_where_identify_cuts_a_record():
    # One thrust series, jittered, stepped and ramped, through the node's window and through
    # a record: the pieces start at the same samples.
    from beck_monitor.measure.records import Record, segments

    rng = np.random.default_rng(4)
    n = 12000
    thrust = np.concatenate(
        [np.full(3000, 2.0e5), np.full(3000, 3.0e5), np.linspace(3.0e5, 3.12e5, 6000)]
    )
    thrust += rng.uniform(-1.5e3, 1.5e3, n)
    accel = rng.normal(size=(n, 2))
    stamps = STAMP0 + np.arange(n) / RATE
    window = VibrationWindow((1.5, 6.0))
    for k, t in enumerate(stamps):
        for s in range(2):
            window.add(s, float(t), float(accel[k, s]), float(thrust[k]), k / RATE, 100.0)
    band = 6.0e3
    node = window_pieces(window.data(STAMP0 - 1.0, float(stamps[-1])), band).segments
    tool = segments(Record(stamps - STAMP0, thrust, (1.5, 6.0), accel), band)
    # The node leaves out pieces too short to identify; the tool leaves them to the
    # identification, which says why.
    kept = [p for p in tool if p.duration_s >= 10.0]
    assert [p.start_s for p in kept] == pytest.approx(
        [p.start_s - STAMP0 for p in node], abs=0.5 / RATE
    )
    assert [p.thrust_n for p in kept] == [p.thrust_n for p in node]
    assert len(node) >= 3 and [len(p.accel) for p in kept] == [len(p.accel) for p in node]


@pytest.mark.parametrize(
    'value, stamp, reason',
    [
        (math.nan, STAMP0, 'acceleration nan m/s^2 is not finite'),
        (math.inf, STAMP0, 'acceleration inf m/s^2 is not finite'),
        (2e4, STAMP0, 'beyond any accelerometer'),
        (0.1, 0.0, 'header.stamp unset'),
        (0.1, math.nan, 'is not a time'),
    ],
)
def test_bad_samples_are_refused_and_counted(value, stamp, reason):
    core = built()
    refused = core.on_vibration(0, stamp, value, 1.0)
    assert refused is not None and reason in refused
    assert core.rejected['vibration'] == 1 and core.window.counts['samples'] == 0


def test_a_clock_set_back_by_less_than_the_window_is_a_restart_not_late_samples():
    window = VibrationWindow((1.5,))
    for k in range(20000):  # 100 s at 200 Hz
        window.add(0, STAMP0 + 100.0 + k / RATE, float(np.sin(0.1 * k)), 3e5, 0.0, 360.0)
    # A simulation reset: the same stamps again, 100 s back (far more than a queue holds).
    window.add(0, STAMP0 + 100.0025, 0.1, 3e5, 0.0, 360.0)
    assert window.counts['restarts'] == 1 and window.counts['late'] == 0
    assert window.span() == 0.0


def test_a_restarted_clock_starts_the_window_again():
    window = VibrationWindow((1.5,))
    for k in range(100):
        window.add(0, STAMP0 + k / RATE, 0.1 * (-1) ** k, 3e5, 0.0, 10.0)
    window.add(0, STAMP0 - 500.0, 0.1, 3e5, 1.0, 10.0)
    assert window.counts['restarts'] == 1 and window.span() == 0.0
    assert window.first_stamp == STAMP0 - 500.0


def test_sensors_sampled_apart_or_without_thrust_cannot_be_cut():
    window = VibrationWindow((1.5, 6.0))
    for k in range(1000):
        window.add(0, STAMP0 + k / RATE, float(np.sin(k)), 3e5, 0.0, 100.0)
        window.add(1, STAMP0 + (k + 0.5) / RATE, float(np.cos(k)), 3e5, 0.0, 100.0)
    with pytest.raises(RecordError, match='no instant of the window has a sample of every'):
        window_pieces(window.data(0.0, math.inf), 1e3)
    window = VibrationWindow((1.5,))
    for k in range(1000):
        window.add(0, STAMP0 + k / RATE, float(np.sin(k)), math.nan, 0.0, 100.0)
    with pytest.raises(RecordError, match='no instant'):
        window_pieces(window.data(0.0, math.inf), 1e3)


def test_a_dead_sensor_fails_the_identification_with_its_name():
    window = VibrationWindow((1.5, 6.0))
    for k in range(4000):
        window.add(0, STAMP0 + k / RATE, float(np.sin(0.3 * k)), 3e5, 0.0, 100.0)
        window.add(1, STAMP0 + k / RATE, 0.25, 3e5, 0.0, 100.0)
    with pytest.raises(RecordError, match='accel_6 is constant'):
        window_pieces(window.data(0.0, math.inf), 1e3)


def test_memory_stays_bounded_by_the_window():
    window = VibrationWindow((1.5,))
    for k in range(200_000):
        window.add(0, STAMP0 + k / RATE, 0.1, 3e5, 0.0, 60.0)
    channel = window._channels[0]
    # What the window reaches back to is held; the buffer is at most a few times that.
    held = channel.data[: channel.size, 0]
    assert held.min() <= STAMP0 + (200_000 - 1) / RATE - 60.0
    assert len(channel.data) <= 4 * 60.0 * RATE


def test_new_uncertainty_ranges_recompute_the_identified_worst_case(identified_core):
    core, end = identified_core
    kept = dict(core.parameters), core.identified_worst
    try:
        before = core.outputs(end).critical_thrust_worst
        # A payload mass range joins the box: the identified worst case over the old box no
        # longer answers; until the new one is computed only a box holding it may stand in.
        core.apply_parameters(
            {'uncertainty.payload_mass_min': 40.0, 'uncertainty.payload_mass_max': 80.0}, end
        )
        out = core.outputs(end)
        assert out.identification == 'identified'
        assert math.isnan(out.critical_thrust_worst)
        assert 'worst_identified' in run_due(core, end, hold=0.0)
        after = core.outputs(end).critical_thrust_worst
        assert math.isfinite(after) and after <= before
    finally:
        core.apply_parameters(
            {
                name: kept[0][name]
                for name in ('uncertainty.payload_mass_min', 'uncertainty.payload_mass_max')
            },
            end,
        )
        core.identified_worst = kept[1]
        run_due(core, end, hold=0.0)


def test_a_silent_accelerometer_is_named_and_warns_once_it_lasts():
    core = built()
    for k in range(400):
        for s in (0, 2):  # accelerometer_1 never sends
            core.on_vibration(s, STAMP0 + k / RATE, 0.1 * (-1) ** k, 1.0 + k / RATE)
    early = core.identification_status(3.0)
    assert early.situation == 'too little data' and early.level is Level.OK
    assert 'from accelerometer_1' in early.message
    # The others could have filled the window meanwhile: a dead sensor, not a late one.
    assert core.identification_status(40.0).level is Level.OK
    assert core.identification_status(1.0 + WINDOW + 1.0).level is Level.WARN


def test_a_restarted_sensor_clock_identifies_again(hull):
    _, _, record = hull
    core = built()
    end = feed(core, record, 1.0)
    assert core.identifications == 2
    # The same record again with stamps from an earlier origin (a bag played again).
    feed(core, record, end + 1.0, stamp0=STAMP0 - 1000.0)
    assert core.window.counts['restarts'] == 1
    assert core.identifications == 4


def test_a_piece_too_short_to_identify_is_left_out_not_called_clipped():
    window = VibrationWindow((1.5,))
    rng = np.random.default_rng(1)
    for k in range(3000):
        if k == 2930:
            continue  # a gap leaves a last piece of 69 samples, one of them its largest
        window.add(0, STAMP0 + k / RATE, float(rng.normal()), 3e5, 0.0, 100.0)
    pieces = window_pieces(window.data(0.0, math.inf), 1e3)
    assert [len(p.accel) for p in pieces.segments] == [2930]
    assert '1 piece(s) too short left out' in pieces.note
    check_channels(rng.normal(size=(70, 1)), (1.5,))  # one sample at the top is no clip


@pytest.mark.parametrize(
    'changes, refusal',
    [
        ({'vibration.topics': ['a b', 'x', 'y']}, 'is not a relative ROS topic name'),
        ({'vibration.positions': [1.5, 4.0, 9.0]}, 'is off the hull'),
        ({'vibration.positions': [1.5]}, 'one position per vibration.topics entry'),
    ],
)
def test_bad_accelerometer_parameters_turn_the_vibration_input_off_not_the_monitor(
    changes, refusal
):
    base = {
        'vibration.topics': ['accelerometer_0', 'accelerometer_1', 'accelerometer_2'],
        'vibration.positions': list(POSITIONS),
        **changes,
    }
    with pytest.raises(ValueError, match=refusal):
        params.validate(base)  # as the tools read a parameter file
    spec_checked = {name: params.SPECS[name].check(value) for name, value in base.items()}
    core = MonitorCore({**params.DEFAULTS, **spec_checked}, now=0.0)
    assert core.vehicle is not None and core.problem is None  # the stability monitor runs
    out = core.outputs(1.0)
    assert core.window is None and out.identification == 'vibration refused'
    assert out.level is Level.WARN and refusal in out.message and 'restart' in out.message
    assert math.isnan(out.critical_thrust_identified)


def test_valid_accelerometers_survive_a_start_whose_vehicle_is_repaired_later():
    values = {**params.DEFAULTS, **values_of_vibration(), 'payload.position': 9.0}
    core = MonitorCore(values, now=0.0)
    assert core.vehicle is None and core.window is not None
    core.apply_parameters({'payload.position': 3.0}, 1.0)
    assert core.vehicle is not None and core.window is not None


def values_of_vibration():
    return {
        'vibration.topics': ('accelerometer_0', 'accelerometer_1', 'accelerometer_2'),
        'vibration.positions': POSITIONS,
    }


def test_a_longer_window_set_at_runtime_waits_for_its_samples(hull):
    _, _, record = hull
    core = built()
    end = feed(core, record, 1.0)  # 120 s of stamps, 60 s window, 30 s period: 2 done
    assert core.identifications == 2
    core.apply_parameters({'identification.window': 200.0}, end)
    # 120 s held: a 200 s window is not full, whatever the window's start was.
    assert core.window.span() < 200.0
    assert core.identification_due() is None
    core.apply_parameters({'identification.window': 100.0}, end)
    due = core.identification_due()
    assert due is not None and core.window.oldest + 100.0 <= due


def test_other_model_settings_identify_the_samples_again(identified_core):
    core, end = identified_core
    kept = dict(core.parameters), core.identified, core.identified_worst
    try:
        core.apply_parameters({'model.elements': 30}, end)
        job = core.rebuild_job(end)
        core.commit(job, job.run(), end)
        out = core.outputs(end)
        assert core.identified is None and math.isnan(out.critical_thrust_identified)
        assert 'identification' in run_due(core, end, hold=0.0)
        assert core.outputs(end).identification == 'identified'
        assert core.identified.found.result.critical_thrust_n > 0
    finally:
        core.apply_parameters({'model.elements': kept[0]['model.elements']}, end)
        job = core.rebuild_job(end)
        core.commit(job, job.run(), end)
        core.identified, core.identified_worst = kept[1], kept[2]


def test_the_service_answer_keys_a_missing_extrapolation_by_its_code(fresh):
    core, end = fresh
    refused = margin.no_extrapolation(
        'flutter', '2 thrust level(s) with the modes identified', margin.FEW_LEVELS
    )
    _with_result(core, extrapolation=refused)
    answer = service_report(core, core.outputs(end), end, core.name)
    newest = answer['identification']['newest']
    assert newest['extrapolated_critical_thrust_n'] is None
    assert newest['extrapolated_code'] == margin.FEW_LEVELS
    assert newest['extrapolated_reason'].startswith('2 thrust level(s)')
