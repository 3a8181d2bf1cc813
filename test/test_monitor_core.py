"""The monitor's situation logic without ROS: one row per situation of the output contract,
then parameters, diagnostics and the engine workers.

Every row builds a ``MonitorCore`` from parameters, feeds it inputs at chosen steady times, runs
the engine jobs it asks for (here, on this thread) and checks what it would publish. Expected
numbers come from the engine itself (``assess``) for the same parameters.
"""

from __future__ import annotations

from dataclasses import fields, replace
import math
import os
import time
from typing import Any

import pytest

from beck_monitor.core import diagnostics, params
from beck_monitor.core import monitor as monitor_module
from beck_monitor.core.monitor import (
    DEFERRED,
    Escalation,
    Failure,
    Job,
    Level,
    MonitorCore,
    rebuild_preparation,
    RETRY_DELAYS,
    SEARCH_CAP,
    ThrustLoss,
    UNKNOWN,
    WorkerLost,
)
from beck_monitor.core.params import physical_ranges_from
from beck_monitor.core.report import service_report
from beck_monitor.core.worker import EngineWorker
from beck_monitor.engine.assessment import assess, Assessment, first_instability, model_description
from beck_monitor.engine.quantities import significant
from beck_monitor.engine.robust import vehicle_worst_case, VehicleWorstCase
from beck_monitor.engine.stability import State
from beck_monitor.tools import cli

RESTABILISING = {'support.stiffness': 2.0e6, 'payload.mass': 600.0, 'payload.position': 4.5}
HOLD = 1.0  # s a configuration holds before the deferred work is due


def values(**overrides: Any) -> dict[str, Any]:
    return {**params.DEFAULTS, **{name.replace('__', '.'): v for name, v in overrides.items()}}


def engine(overrides: dict[str, Any] | None = None, windows: bool = True) -> Assessment:
    checked = params.validate(overrides or {})
    return assess(
        params.vehicle_from(checked), params.model_settings_from(checked), windows=windows
    )


def settle(core: MonitorCore, now: float, deferred: bool = True) -> None:
    """Run every job the core asks for until it asks for none."""
    while True:
        job = core.rebuild_job()
        if job is None and deferred:
            job = core.deferred_job(now, HOLD)
        if job is None:
            return
        core.commit(job, job.run(), now)


def started(overrides: dict[str, Any] | None = None, **kwargs: Any) -> MonitorCore:
    """A core on these parameters with its reduced model built (a full one is left to do)."""
    core = MonitorCore({**params.DEFAULTS, **(overrides or {})}, '/v1/beck_monitor', **kwargs)
    if core.settings is not None and core.settings.modes is not None:
        settle(core, 0.0, deferred=False)
    return core


def middle(a: Assessment, state: State, after: float = 0.0) -> float:
    for window in a.windows:
        if window.state is state and window.start > after:
            return 0.5 * (window.start + window.end)
    raise AssertionError(f'no {state.value} window above {after} N')


DEFAULT = engine()
CRITICAL = DEFAULT.critical_thrust
SHORT = {'model.p_max': 10.0}  # below the first critical load (about 20): none found
SHORT_SEARCHED = engine(SHORT).searched_thrust
REST = engine(RESTABILISING)


def _no_model():
    return started({'payload.position': 9.0}), 1.0


def _rebuilding():
    core = started({'model.modes': 0})  # a full-model rebuild is for a worker
    assert not core.rebuild_job().inline
    return core, 0.0


def _reduced_rebuild_waiting():
    core = started()
    core.on_thrust(0.5 * CRITICAL, 0.0)
    core.on_payload(0.0, position=4.0)  # its rebuild not run yet
    return core, 0.1


def _no_thrust():
    return started(), 1.0


def _stale():
    core = started()
    core.on_thrust(0.5 * CRITICAL, 0.0)
    return core, 1.5


def _never_stale():
    core = started({'monitor.stale_timeout': 0.0})
    core.on_thrust(0.5 * CRITICAL, 0.0)
    return core, 1e6


def _fresh(fraction: float, deferred: bool = False, overrides: dict | None = None):
    def build():
        core = started(overrides)
        critical = core.assessment.critical_thrust
        core.on_thrust(fraction * critical, 0.0)
        if deferred:
            settle(core, 10.0)
        return core, 0.5

    return build


def _flutter(deferred: bool):
    def build():
        core = started()
        core.on_thrust(middle(DEFAULT, State.FLUTTER), 0.0)
        if deferred:
            settle(core, 0.0)
        return core, 0.1

    return build


def _restabilised():
    core = started(RESTABILISING)
    core.on_thrust(middle(REST, State.STABLE, after=REST.critical_thrust), 0.0)
    return core, 0.1


def _full_model_past_critical():
    core = started({'model.modes': 0, 'model.elements': 20})
    job = core.rebuild_job()
    core.commit(job, job.run(), 0.0)
    core.on_thrust(1.5 * core.assessment.critical_thrust, 0.0)
    return core, 0.1


def _beyond_range(settled: bool):
    def build():
        core = started(SHORT)
        core.on_thrust(middle(DEFAULT, State.FLUTTER), 0.0)
        if settled:
            settle(core, 0.0)
        return core, 0.1

    return build


def _beyond_cap():
    core = started()
    core.on_thrust(1.1 * SEARCH_CAP * core.vehicle.load_scale, 0.0)
    return core, 0.1


def _engine_failure(monkeypatch):
    core = started()
    monkeypatch.setattr(Assessment, 'state_at', _raise(ArithmeticError('no spectrum')))
    core.on_thrust(1.2 * CRITICAL, 0.0)
    return core, 0.1


def _rebuild_failure(monkeypatch):
    monkeypatch.setattr('beck_monitor.core.monitor.assess', _raise(ArithmeticError('singular')))
    return started(), 0.1


def _raise(error: Exception):
    def fail(*args: Any, **kwargs: Any) -> Any:
        raise error

    return fail


# situation -> (state, margin known, critical thrust known, level, situation key)
CONTRACT = [
    ('no model', _no_model, UNKNOWN, False, False, Level.ERROR, 'no model'),
    ('rebuild running', _rebuilding, UNKNOWN, False, False, Level.WARN, 'rebuilding'),
    (
        'reduced rebuild waiting its turn: the previous model stands in',
        _reduced_rebuild_waiting,
        'stable',
        True,
        True,
        Level.OK,
        'stable',
    ),
    ('no thrust yet', _no_thrust, UNKNOWN, False, True, Level.STALE, 'no thrust'),
    ('stale thrust', _stale, UNKNOWN, False, True, Level.STALE, 'stale'),
    ('stale_timeout 0 never stale', _never_stale, 'stable', True, True, Level.OK, 'stable'),
    ('fresh, stable', _fresh(0.5), 'stable', True, True, Level.OK, 'stable'),
    ('fresh, below warn_margin', _fresh(0.9), 'stable', True, True, Level.WARN, 'low margin'),
    ('tension', _fresh(-0.5), 'stable', True, True, Level.OK, 'stable'),
    ('flutter, windows pending', _flutter(False), 'flutter', True, True, Level.ERROR, 'unstable'),
    ('flutter, windows complete', _flutter(True), 'flutter', True, True, Level.ERROR, 'unstable'),
    ('restabilised window', _restabilised, 'stable', True, True, Level.ERROR, 'restabilised'),
    (
        'full model past critical, windows pending',
        _full_model_past_critical,
        UNKNOWN,
        True,
        True,
        Level.ERROR,
        'unstable',
    ),
    (
        'beyond the range, extension running',
        _beyond_range(False),
        UNKNOWN,
        True,
        True,
        Level.WARN,
        'beyond range',
    ),
    (
        'beyond the range, extended',
        _beyond_range(True),
        'flutter',
        True,
        True,
        Level.ERROR,
        'unstable',
    ),
    ('beyond the cap', _beyond_cap, UNKNOWN, True, True, Level.ERROR, 'beyond cap'),
]


@pytest.mark.parametrize('row', CONTRACT, ids=[row[0] for row in CONTRACT])
def test_output_contract(row):
    _, build, state, margin_known, critical_known, level, situation = row
    core, now = build()
    out = core.outputs(now)
    assert (out.state, out.level, out.situation) == (state, level, situation), out.message
    assert math.isnan(out.margin) != margin_known
    assert math.isnan(out.critical_thrust) != critical_known
    if margin_known:
        assert out.margin == pytest.approx(core.assessment.margin(core.thrust), rel=1e-12)


@pytest.mark.parametrize(
    'build, situation',
    [(_engine_failure, 'engine failure'), (_rebuild_failure, 'no model')],
    ids=['state at the thrust fails', 'rebuild fails'],
)
def test_engine_failures_are_errors_with_the_reason(monkeypatch, build, situation):
    core, now = build(monkeypatch)
    out = core.outputs(now)
    assert (out.state, out.level, out.situation) == (UNKNOWN, Level.ERROR, situation)
    assert 'ArithmeticError' in out.message
    assert core.engine_errors == 1


def test_the_margin_needs_only_the_first_critical_thrust_beyond_the_range():
    core, now = _beyond_cap()
    out = core.outputs(now)
    assert out.margin == pytest.approx(1.0 - core.thrust / CRITICAL, rel=1e-6)
    assert out.margin < 0.0


def test_a_thrust_beyond_the_range_extends_the_search_to_cover_it():
    core = started(SHORT)
    thrust = 2.5 * SHORT_SEARCHED  # past the first critical thrust
    core.on_thrust(thrust, 0.0)
    job = core.deferred_job(0.0, HOLD)  # at once, without waiting for the hold
    assert job.kind == 'windows'
    assert job.settings.p_max == pytest.approx(1.25 * core.vehicle.thrust_to_load(thrust))
    core.commit(job, job.run(), 0.0)
    assert core.assessment.covers(thrust)
    assert core.assessment.critical_thrust == pytest.approx(CRITICAL, rel=1e-5)


def test_a_stale_thrust_beyond_the_range_starts_no_search():
    core = started(SHORT)
    core.on_thrust(2.5 * SHORT_SEARCHED, 0.0)
    assert core.deferred_job(0.5, 60.0) is not None
    core = started(SHORT)
    core.on_thrust(2.5 * SHORT_SEARCHED, 0.0)
    assert core.deferred_job(5.0, 60.0) is None  # stale by then, and not held long enough


def test_a_deferred_result_for_an_older_configuration_is_discarded():
    core = started()
    job = core.deferred_job(HOLD, HOLD)
    assert job.kind == 'windows'
    assert core.on_payload(HOLD, position=4.0) is None
    assert not core.commit(job, job.run(), HOLD)
    settle(core, HOLD, deferred=False)
    assert not core.assessment.complete
    assert core.assessment.vehicle.payload_position == 4.0


def test_a_rebuild_for_an_older_configuration_is_discarded():
    core = started({'model.modes': 0, 'model.elements': 10})
    old = core.rebuild_job()
    assert not old.inline
    core.on_payload(0.0, position=4.0)
    new = core.rebuild_job()
    assert new.generation == old.generation + 1
    assert not core.commit(old, old.run(), 0.0)
    assert core.outputs(0.0).situation == 'rebuilding'
    assert core.commit(new, new.run(), 0.0)
    assert core.model_running and core.assessment.vehicle.payload_position == 4.0


def test_deferred_work_waits_for_the_configuration_to_hold_unless_asked():
    core = started()
    assert core.deferred_job(0.5 * HOLD, HOLD) is None
    core.request()
    kinds = []
    while (job := core.deferred_job(0.5 * HOLD, HOLD)) is not None:
        kinds.append(job.kind)
    assert kinds == [kind for kind, task in DEFERRED.items() if task.on_request]
    assert core.deferred_job(0.5 * HOLD, HOLD) is None  # each kind once while out


@pytest.fixture
def generous_budget(monkeypatch):
    """Every measured rebuild counts as cheap: the rules other than its cost, whatever the
    load of the machine running the test."""
    monkeypatch.setattr(monitor_module, 'INLINE_BUDGET', math.inf)


def test_an_undamped_rebuild_runs_inline_while_the_newest_on_the_same_settings_was_cheap():
    budget = monitor_module.INLINE_BUDGET
    core = started()
    for k, (cpu, wall, other_settings, inline) in enumerate(
        (
            (10.0 * budget, 10.0 * budget, False, False),  # too dear for the thrust thread
            (0.2 * budget, 0.2 * budget, False, True),
            (0.2 * budget, 0.2 * budget, True, False),  # other settings: not known here
            # Preempted: long in wall time, cheap in processor time; the worker's process
            # would be no sooner on the same busy machine.
            (0.2 * budget, 10.0 * budget, False, True),
            (float('nan'), 0.2 * budget, False, False),  # not measured: not known cheap
        )
    ):
        core.on_payload(1.0, position=3.5 + 0.1 * k)
        job = core.rebuild_job(1.0)
        if other_settings:
            job = replace(job, settings=replace(job.settings, modes=20))
        measured = replace(job.run(), cpu_seconds=cpu, build_seconds=wall)
        assert core.commit(job, measured, 1.0)
        core.on_payload(1.0, position=4.5 + 0.1 * k)
        assert core.rebuild_job(1.0).inline is inline, (cpu, wall, other_settings)


def test_a_rebuild_stretched_again_and_again_goes_to_the_worker_and_comes_back():
    budget, wait = monitor_module.INLINE_BUDGET, monitor_module.THRUST_WAIT
    core = started()
    core.on_payload(1.0, position=2.0)
    job = core.rebuild_job(1.0)
    moves = iter(range(1, 100))

    def rebuilt(cpu: float, wall: float, inline: bool) -> bool:
        """Commit the pending rebuild as measured, run where ``inline`` says; whether the
        next payload's rebuild runs inline."""
        nonlocal job
        done = replace(job, inline=inline)
        assert core.commit(done, replace(done.run(), cpu_seconds=cpu, build_seconds=wall), 1.0)
        core.on_payload(1.0, position=2.0 + 0.01 * next(moves))
        job = core.rebuild_job(1.0)
        return job.inline

    cheap, stretched = 0.2 * budget, 1.5 * wait
    half = monitor_module.WALL_SAMPLES // 2
    assert rebuilt(cheap, cheap, inline=True)
    for _ in range(half):  # now and then: the machine, not the rebuild
        assert rebuilt(cheap, stretched, inline=True)
    assert not rebuilt(cheap, stretched, inline=True)  # most of the newest: thrust waits
    # From the worker: what it would have held the thread unpreempted (its processor time),
    # whatever its own process's wall time; back once most of the newest are cheap.
    for _ in range(half):
        assert not rebuilt(cheap, 10.0 * stretched, inline=False)
    assert rebuilt(cheap, 10.0 * stretched, inline=False)


def test_diagnostics_say_the_newest_rebuilds_wall_and_processor_time():
    core = started()
    core.on_payload(1.0, position=4.0)
    job = core.rebuild_job(1.0)
    assert core.commit(job, replace(job.run(), build_seconds=0.012, cpu_seconds=0.002), 1.0)
    kv = dict(diagnostics.compose(core, core.outputs(1.0), 1.0, 'hull').values)
    assert (kv['last_rebuild_ms'], kv['last_rebuild_cpu_ms']) == ('12', '2')  # preempted
    core.on_payload(1.0, position=4.5)
    job = core.rebuild_job(1.0)
    assert core.commit(job, replace(job.run(), cpu_seconds=float('nan')), 1.0)
    kv = dict(diagnostics.compose(core, core.outputs(1.0), 1.0, 'hull').values)
    assert kv['last_rebuild_cpu_ms'] == 'none'  # not measured


def test_a_rebuild_measures_its_processor_time_apart_from_its_wall_time(monkeypatch):
    from beck_monitor.engine import assessment

    found = assessment.first_instability
    pause = 0.1

    def preempted(*args: Any, **kwargs: Any) -> Any:
        time.sleep(pause)  # the thread off its core, as other processes would hold it
        return found(*args, **kwargs)

    monkeypatch.setattr(assessment, 'first_instability', preempted)
    first = assess(params.vehicle_from(params.DEFAULTS), windows=False)
    assert first.build_seconds >= pause
    assert 0.0 < first.cpu_seconds < first.build_seconds - 0.5 * pause
    completed = first.with_windows()  # the windows' search adds its own processor time
    assert completed.cpu_seconds > first.cpu_seconds
    assert completed.build_seconds - completed.cpu_seconds >= 0.5 * pause


def test_a_new_element_count_is_rebuilt_on_the_worker_and_a_known_one_here(generous_budget):
    from beck_monitor.engine import model

    count = 47  # an element count no other test here uses
    assert not model.reduction_ready(count)
    core = started()
    core.apply_parameters({'model.elements': count}, 1.0)
    job = core.rebuild_job(1.0)
    assert job is not None and not job.inline  # its bare-beam modes would cost here
    result = job.run()  # the worker's answer (run here, which caches the count)
    assert core.commit(job, result, 1.0) and result.model.kind == 'reduced'
    assert model.reduction_ready(count)
    core.on_payload(1.0, position=4.0)
    job = core.rebuild_job(1.0)
    assert job.inline  # the same count again: about a millisecond


def test_the_first_configuration_holds_from_the_start_not_from_time_zero():
    core = MonitorCore(params.DEFAULTS, now=100.0)
    settle(core, 100.0, deferred=False)
    assert core.deferred_job(100.0 + 0.5 * HOLD, HOLD) is None
    assert core.deferred_job(100.0 + HOLD, HOLD) is not None


def test_a_failed_deferred_job_is_not_retried_for_the_same_configuration():
    core = started()
    job = core.deferred_job(HOLD, HOLD)
    core.commit(job, Failure('stability windows failed: boom'), HOLD)
    assert core.engine_errors == 1
    assert all(j.kind != 'windows' for j in iter(lambda: core.deferred_job(HOLD, HOLD), None))


@pytest.mark.parametrize(
    'sequences, publishers, lost',
    [
        ([1, 2, 3, 4], 1, '0'),
        ([1, 2, 5, 6, 10], 1, '5'),
        ([7, 8, 1, 2], 1, '0'),  # a restarted publisher starts again at 1
        ([1, 3, 2, 5], 2, 'at least 0 (not counted while 2 publishers'),  # interleaved
        ([None, None], 1, 'at least 0 (messages came without'),  # the middleware gave none
    ],
)
def test_thrust_loss_is_counted_from_sequence_gaps(sequences, publishers, lost):
    loss = ThrustLoss()
    loss.set_publishers(publishers)
    for sequence in sequences:
        loss.seen(sequence)
    assert loss.describe().startswith(lost)


def test_thrust_loss_never_decreases_and_stays_a_lower_bound_once_not_counted():
    loss = ThrustLoss()
    for sequence in (1, 2, 6):
        loss.seen(sequence)
    assert loss.describe() == '3'
    loss.set_publishers(2)  # an idle second publisher joins during the stream
    for sequence in (7, 1, 20, 2):
        loss.seen(sequence)
    assert loss.describe().startswith('at least 3 (not counted while 2 publishers')
    loss.set_publishers(1)  # it leaves: counting resumes, the gap it hid is not forgotten
    for sequence in (30, 31, 35):
        loss.seen(sequence)
    assert loss.lost == 6
    assert loss.describe().startswith('at least 6 (not counted since 2 publishers')


@pytest.mark.parametrize(
    'before, after, level',
    [
        ('stable', 'flutter', Level.ERROR),
        ('flutter', 'divergence', Level.ERROR),
        ('flutter', 'stable', Level.OK),
        ('stable', UNKNOWN, Level.WARN),
        (UNKNOWN, 'stable', Level.OK),
    ],
)
def test_each_state_change_is_logged_once_with_its_level(before, after, level):
    core = started()
    core.published_state = before
    out = replace(core.outputs(0.0), state=after)
    assert core.state_change(out) == (
        level,
        pytest.approx(f'/v1/beck_monitor: stability state {before} -> {after}: {out.message}'),
    )
    assert core.state_change(out) is None


def test_the_first_unknown_is_not_a_change():
    core = started()
    assert core.state_change(core.outputs(0.0)) is None


# Parameters ---------------------------------------------------------------------------------


def test_two_related_bad_values_are_repaired_one_at_a_time():
    bad = {'payload.position': 9.0, 'support.follows_payload': False, 'support.position': 9.5}
    core = started(bad)
    assert core.vehicle is None and 'payload.position 9.0 m is off the hull' in core.problem
    assert core.check_parameters({'payload.position': 3.0}) is None
    core.apply_parameters({'payload.position': 3.0}, 1.0)
    assert core.vehicle is None and 'support.position 9.5 m' in core.problem
    refusal = core.check_parameters({'vehicle.length': -1.0})
    assert 'vehicle.length must be >= 0.001 m' in refusal.reason
    assert 'no model is running (support.position 9.5 m is off the hull' in refusal.reason
    assert core.check_parameters({'support.position': 2.0}) is None
    core.apply_parameters({'support.position': 2.0}, 1.0)
    settle(core, 1.0, deferred=False)
    assert core.model_running and core.vehicle.support_position == 2.0


def test_a_refusal_while_a_model_runs_says_it_keeps_running():
    core = started()
    refusal = core.check_parameters({'payload.position': 9.0})
    assert refusal.reason == (
        'payload.position 9.0 m is off the hull (0 to 6.0 m); the current model keeps running'
    )
    assert core.check_parameters({'use_sim_time': True}) is None  # not ours


def test_support_position_is_not_checked_while_the_support_follows_the_payload():
    core = started({'support.position': 9.0})
    assert core.model_running
    refusal = core.check_parameters({'support.follows_payload': False})
    assert 'support.position 9.0 m is off the hull' in refusal.reason


def test_a_payload_parameter_changes_only_its_field_of_the_effective_payload():
    core = started()
    assert core.on_payload(0.0, position=4.5, rotary_inertia=2.0) is None
    core.apply_parameters({'payload.mass': 120.0}, 1.0)
    v = core.vehicle
    assert (v.payload_mass, v.payload_position, v.payload_rotary_inertia) == (120.0, 4.5, 2.0)
    core.apply_parameters({'payload.position': 1.0}, 2.0)
    assert core.vehicle.payload_position == 1.0
    assert core.payload_override == {'rotary_inertia': 2.0}
    # Other parameters keep the payload received on topics.
    core.apply_parameters({'vehicle.foundation_stiffness': 0.0}, 3.0)
    assert core.vehicle.payload_rotary_inertia == 2.0


@pytest.mark.parametrize(
    'fields, complaint',
    [
        ({'mass': 1e308}, 'payload.mass must be <= 1000000000.0 kg'),
        ({'mass': math.nan}, 'payload.mass must be finite'),
        ({'position': 6.5}, 'payload position 6.5 m is off the hull'),
        ({'rotary_inertia': -1.0}, 'payload.rotary_inertia must be >= 0.0'),
    ],
)
def test_topic_payloads_obey_the_payload_parameter_ranges(fields, complaint):
    core = started()
    generation = core.generation
    assert complaint in core.on_payload(0.0, **fields)
    assert core.rejected['payload'] == 1 and core.generation == generation


def test_a_hull_too_short_for_the_payload_received_on_a_topic_is_refused_in_words():
    core = started()
    assert core.on_payload(0.0, position=5.5) is None
    settle(core, 0.0, deferred=False)
    refusal = core.check_parameters({'vehicle.length': 5.0})
    assert refusal.reason.startswith('payload position 5.5 m is off the hull (0 to 5.0 m)')


@pytest.mark.parametrize(
    'fields, complaint',
    [
        # 1e9 kg on a 240 kg hull: a mass ratio the engine is not checked on.
        (
            {'mass': 1e9},
            'dimensionless mass ratio = 4.167e+06 (with this payload) is beyond 1e+06',
        ),
        ({'rotary_inertia': 1e12}, 'dimensionless rotary inertia ratio = 1.157e+08'),
    ],
)
def test_a_payload_beyond_the_engines_range_is_rejected_and_the_model_kept(fields, complaint):
    core = started()
    generation, shown = core.generation, core.shown
    assert complaint in core.on_payload(0.0, **fields)
    assert core.rejected['payload'] == 1
    assert core.generation == generation and core.shown is shown and core.model_running
    assert core.payload_override == {}


def test_parameters_beyond_the_engines_range_are_refused_before_any_search():
    """A retardation time of 1000 s makes gamma 4606 for the default hull, beyond the range the
    engine is checked on (not far beyond it the damped search no longer settles, and a
    payload rebuild would stall the node): refused, as the tools refuse it."""
    core = started()
    refusal = core.check_parameters({'vehicle.internal_damping_time': 1000.0})
    assert refusal.reason.startswith(
        'dimensionless internal damping gamma = 4606 (of the '
        'vehicle.*, payload.* and support.* values) is beyond '
        '1000; the current model keeps running'
    )
    assert core.check_parameters({'vehicle.internal_damping_time': 0.01}) is None
    # With no model running the value is stored and says why nothing runs.
    idle = MonitorCore({**params.DEFAULTS, 'vehicle.internal_damping_time': 1000.0})
    assert idle.vehicle is None and idle.rebuild_job() is None
    assert 'internal damping gamma = 4606' in idle.problem


@pytest.mark.parametrize(
    'overrides, complaint',
    [
        (
            {'uncertainty.internal_damping_time_max': 1000.0},
            'uncertainty.internal_damping_time_max = 1000 s makes the dimensionless internal '
            'damping 4606, beyond 1000',
        ),
        (
            {'uncertainty.payload_mass_max': 1e9},
            'uncertainty.payload_mass_max = 1e+09 kg makes the dimensionless mass ratio 4.167e+06',
        ),
    ],
)
def test_uncertainty_ranges_beyond_the_engines_range_are_refused(overrides, complaint):
    """The worst case would search columns the engine is not checked on (and, for the
    damping, searches that never settle)."""
    core = started()
    refusal = core.check_parameters(overrides)
    assert refusal.reason.startswith(complaint)
    assert refusal.reason.endswith('; the current model keeps running')
    # A rigid support has no stiffness to be uncertain about: its range is not checked.
    assert started(
        {'support.rigid': True, 'uncertainty.support_stiffness_max': 1e15}
    ).model_running


def test_a_repeated_payload_is_no_new_configuration():
    core = started()
    generation = core.generation
    assert core.on_payload(0.0, mass=60.0, position=3.0) is None
    assert core.generation == generation and core.model_running


def test_non_finite_thrust_is_rejected_and_the_last_good_one_kept():
    core = started()
    core.on_thrust(1.0e5, 0.0)
    assert core.on_thrust(math.nan, 0.1) == 'thrust nan N is not finite'
    assert core.thrust == 1.0e5 and core.rejected['thrust'] == 1


# Diagnostics ----------------------------------------------------------------------------------


def test_diagnostics_carry_the_full_name_and_every_counter():
    core = started()
    core.on_thrust(1.0e5, 0.0, sequence=1)
    core.on_thrust(1.0e5, 0.0, sequence=4)
    out = core.outputs(0.1)
    report = diagnostics.compose(core, out, 0.1, 'hull')
    assert report.name == '/v1/beck_monitor: stability'
    kv = dict(report.values)
    assert kv['thrust_messages_lost'] == '2' and kv['thrust_messages'] == '2'
    assert kv['state'] == 'stable' and kv['margin'] == f'{out.margin:.6g}'
    assert kv['sensitivity_hint'].startswith('not computed yet')
    assert report.level is Level.OK


def test_diagnostics_without_a_model_say_so_everywhere():
    core, now = _no_model()
    kv = dict(diagnostics.compose(core, core.outputs(now), now, 'hull').values)
    assert kv['critical_thrust_n'] == 'nan' and kv['margin'] == 'nan'
    assert kv['sensitivity_hint'] == 'not computed: no valid model'
    assert kv['windows_complete'] == 'none'


# Engine workers --------------------------------------------------------------------------------


def _finished(worker_results: list, count: int, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while len(worker_results) < count and time.monotonic() < deadline:
        time.sleep(0.01)
    return len(worker_results) >= count


@pytest.fixture
def worker():
    """An engine worker of its own and the (job, result) pairs it hands back; stopped after
    the test, whatever it did."""
    results: list = []
    engine_worker = EngineWorker('test worker', lambda job, result: results.append((job, result)))
    yield engine_worker, results
    engine_worker.stop()


def test_a_worker_process_answers_as_the_engine_here(worker):
    worker, results = worker
    core = started()
    job = core.deferred_job(HOLD, HOLD)
    worker.submit(job)
    assert _finished(results, 1)
    [(done, result)] = results
    assert done is job
    assert result.complete
    assert result.windows == job.run().windows


def _scheduling(pid: int) -> tuple[int, int]:
    """(policy, nice value) of process ``pid``, from /proc (fields 41 and 19)."""
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return int(fields[38]), int(fields[16])


@pytest.mark.skipif(not hasattr(os, 'SCHED_BATCH'), reason='Linux scheduling policies')
def test_a_worker_process_runs_as_background_work(worker):
    from beck_monitor.core.background import NICENESS

    worker, results = worker
    worker.submit(started().deferred_job(HOLD, HOLD))
    assert _finished(results, 1)
    policy, nice = _scheduling(worker._process.pid)
    assert policy == os.SCHED_BATCH
    assert nice == min(19, os.getpriority(os.PRIO_PROCESS, 0) + NICENESS)


@pytest.mark.skipif(not hasattr(os, 'SCHED_BATCH'), reason='Linux scheduling policies')
def test_an_engine_process_leaves_the_real_time_policy_it_inherits():
    import subprocess
    import sys

    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError as error:
        pytest.skip(f'no real-time policy here: {error}')
    try:
        # Started from this thread, as the forkserver from a node under chrt -f; it imports
        # the standard library only before it leaves the policy, as the forkserver does.
        child = subprocess.run(
            [
                sys.executable,
                '-c',
                'import os; inherited = os.sched_getscheduler(0); '
                'from beck_monitor.core.background import lower; lower(); '
                'print(inherited, os.sched_getscheduler(0))',
            ],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
    finally:
        os.sched_setscheduler(0, policy, param)
    assert child.stdout.split() == [str(os.SCHED_FIFO), str(os.SCHED_BATCH)]


def test_a_worker_with_a_preparation_has_its_process_ready_before_any_job(tmp_path):
    import functools
    from pathlib import Path

    marker = tmp_path / 'prepared'
    results: list = []
    prepared = EngineWorker(
        'test prepared worker',
        lambda job, result: results.append((job, result)),
        prepare=functools.partial(Path.touch, marker),
    )
    try:
        deadline = time.monotonic() + 30.0
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert marker.exists()  # prepared with no job submitted
        process = prepared._process
        job = started().deferred_job(HOLD, HOLD)
        prepared.submit(job)
        assert _finished(results, 1)
        assert results[0][0] is job and prepared._process is process  # the prepared one ran it
        # A process killed under it: the one that takes the next job is prepared too.
        marker.unlink()
        process.kill()
        process.join(timeout=5.0)
        prepared.submit(replace(job, generation=job.generation + 1))
        assert _finished(results, 2)
        deadline = time.monotonic() + 30.0
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert marker.exists() and prepared._process is not process
    finally:
        prepared.stop()


def test_a_rebuild_workers_preparation_is_the_bare_beams_modes_of_its_settings():
    settings = started().settings
    preparation = rebuild_preparation(settings)
    assert preparation is not None and preparation.args == (settings.elements,)
    assert rebuild_preparation(replace(settings, modes=None)) is None  # the full model
    assert rebuild_preparation(None) is None  # no model


def test_a_stopped_worker_ends_its_process_in_the_middle_of_a_job(worker):
    worker, results = worker
    core = started({'model.modes': 0, 'model.elements': 100, 'model.p_max': 1000.0})
    job = core.rebuild_job()
    worker.submit(
        replace(
            job,
            kind='windows',
            assessment=engine({'model.modes': 0, 'model.elements': 100}, windows=False),
            settings=replace(job.settings, p_max=1000.0),
        )
    )
    deadline = time.monotonic() + 30.0
    while worker._process is None and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)  # inside the search
    process = worker._process
    worker.stop()
    process.join(timeout=5.0)
    assert not process.is_alive()
    time.sleep(0.2)
    assert results == []  # nothing is handed back after stop


def _started_job(worker: EngineWorker, job: Job) -> Any:
    """Submit ``job`` and return the process once it has started the job's own work."""
    submitted = time.monotonic()
    worker.submit(job)
    deadline = submitted + 30.0
    while not (worker._prepared and submitted <= worker._started < math.inf) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.001)
    return worker._process


def test_a_superseded_job_is_killed_only_once_it_has_run_abandon_after(worker, monkeypatch):
    from beck_monitor.core import worker as worker_module

    worker, results = worker
    core = started({'vehicle.internal_damping_time': 1.0e-4})
    core.on_payload(1.0, mass=70.0)
    short = core.rebuild_job(1.0)
    # Not yet run long enough: it ends on its own, and its process serves the next job.
    monkeypatch.setattr(worker_module, 'ABANDON_AFTER', 60.0)
    process = _started_job(worker, short)
    worker.abandon(short.generation + 1)
    assert _finished(results, 1)
    [(done, answer)] = results
    assert done is short and isinstance(answer, Assessment)
    assert worker._process is process and process.is_alive()
    # Run long enough: killed, and handed back as lost.
    monkeypatch.setattr(worker_module, 'ABANDON_AFTER', 0.1)
    slow = started({'model.modes': 0, 'model.elements': 100, 'model.p_max': 1000.0})
    job = slow.rebuild_job()
    long = replace(
        job,
        kind='windows',
        generation=short.generation + 1,
        assessment=engine({'model.modes': 0, 'model.elements': 100}, windows=False),
        settings=replace(job.settings, p_max=1000.0),
    )
    process = _started_job(worker, long)
    worker.abandon(long.generation + 1)
    assert _finished(results, 2)
    done, lost = results[1]
    # Killed (the reason names SIGKILL where the exit code arrived in time).
    assert done is long and isinstance(lost, WorkerLost)
    process.join(timeout=5.0)
    assert not process.is_alive()


# Jobs whose engine process died --------------------------------------------------------------

LOST = WorkerLost('the engine process of the job died (killed by SIGKILL)')
SLOW_FULL = {'model.modes': 0, 'model.elements': 20}


def _out_job(core: MonitorCore, kind: str, now: float) -> Job:
    """The core's next job of ``kind``, the others it gives run here."""
    while True:
        job = core.rebuild_job(now) or core.deferred_job(now, HOLD)
        assert job is not None, f'no {kind} job given'
        if job.kind == kind:
            return job
        core.commit(job, job.run(), now)


def _past_critical_full() -> MonitorCore:
    core = started({**SLOW_FULL, 'monitor.stale_timeout': 0.0})
    job = core.rebuild_job(0.0)
    core.commit(job, job.run(), 0.0)
    core.on_thrust(1.5 * core.assessment.critical_thrust, 0.0)
    return core


# kind -> (core, the situation while its retry waits, and what shows the job's result)
FAULT_ROWS = {
    'rebuild': (lambda: started(SLOW_FULL), 'worker retry'),
    'windows': (_past_critical_full, 'worker retry'),
    'worst_case': (started, 'no thrust'),
    'sensitivity': (started, 'no thrust'),
}


@pytest.mark.parametrize('kind', FAULT_ROWS)
def test_a_job_whose_engine_process_died_is_retried_after_a_backoff(kind):
    build, situation = FAULT_ROWS[kind]
    core = build()
    now = 2.0 * HOLD
    job = _out_job(core, kind, now)
    assert core.commit(job, LOST, now)
    assert core.engine_errors == 1 and 'killed by SIGKILL' in core.last_engine_error
    out = core.outputs(now)
    assert out.situation == situation
    assert out.state == UNKNOWN
    if situation == 'worker retry':
        assert 'killed by SIGKILL' in out.message and 'retry 1 of 3 in' in out.message
        assert 'being searched' not in out.message  # nothing runs while the retry waits
    report = dict(diagnostics.compose(core, out, now, 'hull').values)
    assert report['deferred_running'] == 'none'
    if kind in ('worst_case', 'sensitivity'):
        key = 'worst_case_at' if kind == 'worst_case' else 'sensitivity_hint'
        assert 'killed by SIGKILL' in report[key] and 'retry 1 of 3 in' in report[key]
    # Nothing of that kind before the backoff, then the same job again.
    early = [
        j.kind for j in iter(lambda: core.rebuild_job(now) or core.deferred_job(now, HOLD), None)
    ]
    assert kind not in early
    later = now + RETRY_DELAYS[0]
    retry = _out_job(core, kind, later)
    assert retry.generation == job.generation
    assert core.commit(retry, retry.run(), later)
    assert kind not in core.faults
    out = core.outputs(later)
    assert out.situation != 'worker retry' and core.engine_errors == 1
    if kind == 'rebuild':
        assert core.model_running
    elif kind == 'windows':
        assert core.assessment.complete and out.state != UNKNOWN
    else:
        assert kind in core.results and not isinstance(core.results[kind], Failure)


def test_retries_are_bounded_and_a_request_tries_again():
    core = started()
    now = 2.0 * HOLD
    for attempt, delay in enumerate(RETRY_DELAYS):
        job = _out_job(core, 'worst_case', now)
        core.commit(job, LOST, now)
        assert core.faults['worst_case'].attempts == attempt + 1
        now += delay
    job = _out_job(core, 'worst_case', now)
    core.commit(job, LOST, now)
    assert core.engine_errors == len(RETRY_DELAYS) + 1
    given_up = core.results['worst_case']
    assert isinstance(given_up, WorkerLost) and 'given up after 3 retries' in given_up.reason
    assert all(
        j.kind != 'worst_case' for j in iter(lambda: core.deferred_job(now + 60, HOLD), None)
    )
    core.request()
    job = _out_job(core, 'worst_case', now + 60)
    core.commit(job, job.run(), now + 60)
    assert core.worst_case is not None


def test_a_superseded_job_out_holds_back_no_job_of_the_new_configuration():
    core = started()
    old = _out_job(core, 'windows', HOLD)
    assert core.running == {'windows'}
    core.apply_parameters({'payload.mass': 90.0}, HOLD)
    settle(core, HOLD, deferred=False)
    assert core.running == set()  # the old job is no news for deferred_running
    new = core.deferred_job(3.0 * HOLD, HOLD)
    assert new is not None and new.kind == 'windows' and new.generation > old.generation
    assert not core.commit(old, LOST, 3.0 * HOLD)  # its abandonment is no fault
    assert core.engine_errors == 0 and core.running == {'windows'}
    assert core.commit(new, new.run(), 3.0 * HOLD)
    assert core.assessment.complete


def test_a_failed_window_search_is_an_engine_failure_not_a_search_under_way(monkeypatch):
    core = _past_critical_full()
    job = _out_job(core, 'windows', 0.0)
    core.commit(job, Failure('the stability windows failed: RuntimeError: no windows'), 0.0)
    out = core.outputs(0.1)
    assert out.situation == 'engine failure' and out.level is Level.ERROR
    assert 'no windows' in out.message and 'being searched' not in out.message


# The worst case over the uncertain parameters ----------------------------------------------


def worst_of(overrides: dict[str, Any] | None = None) -> VehicleWorstCase:
    """The engine's own worst case for the monitor's parameters with ``overrides``."""
    checked = params.validate(overrides or {})
    return vehicle_worst_case(
        params.vehicle_from(checked),
        physical_ranges_from(checked),
        params.model_settings_from(checked),
    )


WORST = worst_of()
WORST_CRITICAL = WORST.critical_thrust_n
NOTHING_UNCERTAIN = {'uncertainty.internal_damping_time_max': 0.0}


def _worst(
    fraction: float,
    known: bool = True,
    overrides: dict | None = None,
    critical: float = WORST_CRITICAL,
):
    """A fresh thrust of ``fraction`` of ``critical``, the worst case computed if ``known``."""

    def build():
        core = started(overrides)
        core.on_thrust(fraction * critical, 0.0)
        if known:
            core.request()  # all deferred work at once, with the thrust fresh
            settle(core, 0.5)
        return core, 0.5

    return build


def _worst_stale():
    core, _ = _worst(0.5)()
    return core, 1.6


def _worst_new_payload():
    core, now = _worst(0.5)()
    core.on_payload(now, position=4.0)
    settle(core, now, deferred=False)  # the payload path: the nominal rebuild only
    return core, now


def _worst_new_ranges():
    core, now = _worst(0.5)()
    core.apply_parameters({'uncertainty.internal_damping_time_min': 1e-4}, now)
    return core, now


def _worst_failed():
    core = started()
    core.on_thrust(0.5 * WORST_CRITICAL, 0.0)
    core.request('worst_case')
    job = next(
        j for j in iter(lambda: core.deferred_job(0.0, HOLD), None) if j.kind == 'worst_case'
    )
    core.commit(job, Failure('worst case failed: ArithmeticError: boom'), 0.0)
    return core, 0.1


# situation -> (critical_thrust_worst known, margin_worst known, level, situation key)
WORST_CONTRACT = [
    ('worst case known, thrust below it', _worst(0.5), True, True, Level.OK, 'stable'),
    ('worst case not computed yet', _worst(0.5, known=False), False, False, Level.OK, 'stable'),
    ('stale thrust', _worst_stale, True, False, Level.STALE, 'stale'),
    ('new payload: the nominal value first', _worst_new_payload, False, False, Level.OK, 'stable'),
    ('new uncertainty ranges', _worst_new_ranges, False, False, Level.OK, 'stable'),
    ('worst case failed', _worst_failed, False, False, Level.OK, 'stable'),
    ('no model', _no_model, False, False, Level.ERROR, 'no model'),
    (
        'stable nominally, past the worst case',
        _worst(0.5, critical=WORST_CRITICAL + CRITICAL),
        True,
        True,
        Level.WARN,
        'past worst case',
    ),
    (
        'below warn_margin and past the worst case',
        _worst(0.9, critical=CRITICAL),
        True,
        True,
        Level.WARN,
        'past worst case',
    ),
    (
        'past the nominal critical thrust',
        _worst(1.2, critical=CRITICAL),
        True,
        True,
        Level.ERROR,
        'unstable',
    ),
    (
        'nothing uncertain: the nominal value',
        _worst(0.95, overrides=NOTHING_UNCERTAIN, critical=CRITICAL),
        True,
        True,
        Level.WARN,
        'low margin',
    ),
    (
        'stable up to the searched range nominally, a worst case inside it',
        _worst(0.5, overrides=SHORT),
        True,
        True,
        Level.OK,
        'stable',
    ),
    (
        'stable nominally, past the thrust the worst case was searched to',
        _worst(0.4, overrides={'model.p_max': 5.0}, critical=CRITICAL),
        True,
        True,
        Level.WARN,
        'past worst case',
    ),
]


@pytest.mark.parametrize('row', WORST_CONTRACT, ids=[row[0] for row in WORST_CONTRACT])
def test_worst_case_output_contract(row):
    _, build, critical_known, margin_known, level, situation = row
    core, now = build()
    out = core.outputs(now)
    assert (out.level, out.situation) == (level, situation), out.message
    assert math.isnan(out.critical_thrust_worst) != critical_known
    assert math.isnan(out.margin_worst) != margin_known
    if critical_known:
        worst = worst_of(core.parameters)
        searched = worst.vehicle.load_to_thrust(worst.p_max)
        assert out.critical_thrust_worst <= out.critical_thrust
        assert out.critical_thrust_worst == pytest.approx(
            min(worst.critical_thrust_n, out.critical_thrust), rel=1e-9
        )
    if margin_known:
        bound = out.critical_thrust_worst
        assert out.margin_worst == pytest.approx(
            1.0 - core.thrust / (bound if math.isfinite(bound) else searched), rel=1e-12
        )
    kv = dict(diagnostics.compose(core, out, now, 'hull').values)
    assert kv['critical_thrust_worst_n'] == significant(out.critical_thrust_worst)
    assert kv['margin_worst'] == significant(out.margin_worst)


def test_a_failed_worst_case_gives_its_reason_in_diagnostics():
    core, now = _worst_failed()
    kv = dict(diagnostics.compose(core, core.outputs(now), now, 'hull').values)
    assert (
        kv['worst_case_at']
        == kv['worst_case_limit']
        == ('worst case failed: ArithmeticError: boom')
    )
    assert core.engine_errors == 1
    kinds = [job.kind for job in iter(lambda: core.deferred_job(10.0, HOLD), None)]
    assert 'worst_case' not in kinds  # not retried for the same configuration


def test_the_default_worst_case_is_the_paradox_limit_at_about_half_the_nominal():
    core, now = _worst(0.5)()
    out = core.outputs(now)
    assert out.critical_thrust_worst == pytest.approx(WORST_CRITICAL, rel=1e-12)
    assert 0.4 < out.critical_thrust_worst / out.critical_thrust < 0.6
    kv = dict(diagnostics.compose(core, out, now, 'hull').values)
    assert kv['worst_case_limit'] == 'internal_damping -> 0+' == WORST.result.limit
    assert kv['worst_case_at'] == 'internal_damping_time 0 s'


def test_past_the_worst_case_the_warning_says_so():
    core, now = _worst(1.2)()
    out = core.outputs(now)
    assert out.state == 'stable' and out.margin > 0.0 > out.margin_worst
    assert out.message.startswith(
        f'Thrust {significant(core.thrust / 1e3, 5)} kN is at or past the worst-case critical '
        f'thrust {significant(WORST_CRITICAL / 1e3, 5)} kN (flutter as internal_damping -> 0+)'
    )
    assert 'Stable with margin' in out.message  # the nominal sentence follows


def test_a_worst_case_searched_below_the_critical_thrust_is_not_taken_for_it():
    # p_max 5 (about 150 kN): every case of the box is stable up to it, the extension for the
    # thrust finds the nominal first critical thrust far above.
    short = {'model.p_max': 5.0}
    core = started(short)
    core.on_thrust(1.1 * CRITICAL, 0.0)  # past the first critical thrust: extend to it
    core.request()
    settle(core, 0.5)
    assert core.assessment.critical_thrust == pytest.approx(CRITICAL, rel=1e-5)
    assert worst_of(short).critical_thrust_n == math.inf
    core.on_thrust(0.5 * CRITICAL, 0.6)
    out = core.outputs(0.7)
    # The configuration is one case of the box: the worst case is never above its Tc, and
    # known only to lie above the searched 150 kN, against which its margin is taken.
    assert out.critical_thrust_worst == out.critical_thrust
    searched = worst_of(short).searched_thrust_n
    assert out.margin_worst == pytest.approx(1.0 - 0.5 * CRITICAL / searched)
    assert (out.level, out.situation) == (Level.WARN, 'past worst case')
    assert 'up to which the worst case over the uncertain parameters was searched' in (out.message)
    report = dict(diagnostics.compose(core, out, 0.7, 'hull').values)
    assert report['worst_case_at'].startswith('between ')
    answer = service_report(core, out, 0.7, core.name)
    assert answer['critical_thrust_worst_n'] <= answer['critical_thrust_n']
    assert answer['robust']['nominal_critical_load'] is None
    assert 'stable up to p_max = 5' in answer['robust']['nominal_critical_load_reason']
    _assert_every_null_has_a_reason(answer)


def _assert_every_null_has_a_reason(answer: dict, where: str = '') -> None:
    for key, value in answer.items():
        if isinstance(value, dict):
            _assert_every_null_has_a_reason(value, f'{where}{key}.')
        elif value is None:
            # Beside it, or (the derivatives) in the section's ``reasons``.
            reason = answer.get(f'{key}_reason') or answer.get('reasons', {}).get(key)
            assert reason, f'{where}{key} is null without a reason'


@pytest.mark.parametrize(
    'build, now',
    [
        (lambda: started(), 1.0),  # no thrust yet
        (_stale, None),
        (_fresh(0.5, deferred=True), None),
        (_beyond_range(settled=False), None),
    ],
)
def test_every_null_of_the_service_answer_carries_a_reason(build, now):
    built = build()
    core, at = built if isinstance(built, tuple) else (built, now)
    answer = service_report(core, core.outputs(at), at, core.name)
    _assert_every_null_has_a_reason(answer)


def test_at_exactly_the_first_critical_thrust_the_state_is_the_instability():
    for deferred in (False, True):
        core = started()
        core.on_thrust(0.5 * CRITICAL, 0.0)
        if deferred:
            core.request()
            settle(core, 0.0)
        tc = core.assessment.critical_thrust
        core.on_thrust(tc, 0.0)
        out = core.outputs(0.1)
        assert out.state == core.assessment.mode.value == 'flutter', deferred
        assert out.situation == 'unstable' and out.level is Level.ERROR
        assert 'restabilises' not in out.message


def test_a_thrust_beyond_the_tools_limit_is_rejected_in_few_digits():
    core = started()
    assert cli.MAX_THRUST == 1e15
    assert core.on_thrust(cli.MAX_THRUST, 0.0) is None
    assert core.on_thrust(-cli.MAX_THRUST, 0.0) is None
    why = core.on_thrust(1e16, 0.0)
    assert why is not None and '1e+16' in why and '1e+15' in why
    why = core.on_thrust(1e300, 0.0)
    assert '1e+300' in why and len(why) < 120
    assert core.rejected['thrust'] == 2 and core.thrust == -cli.MAX_THRUST
    core.on_thrust(0.5 * CRITICAL, 0.0)
    assert '305.02 kN' in core.outputs(0.0).message  # significant digits, not decimals


def test_the_worst_case_is_deferred_and_never_computed_on_the_thrust_path():
    core = started()
    assert 'worst_case' in DEFERRED
    core.on_thrust(1.2 * WORST_CRITICAL, 0.0)
    assert core.rebuild_job() is None  # the reduced rebuild ran, the worst case did not
    assert core.deferred_job(0.5 * HOLD, HOLD) is None  # waits for the configuration to hold
    kinds = [job.kind for job in iter(lambda: core.deferred_job(HOLD, HOLD), None)]
    assert 'worst_case' in kinds
    assert core.outputs(HOLD).situation == 'stable'  # not WARN before it is known


def test_a_worst_case_for_older_ranges_is_discarded():
    core = started()
    core.request('worst_case')
    job = core.deferred_job(0.0, HOLD)
    assert job.kind == 'worst_case'
    core.apply_parameters({'uncertainty.internal_damping_time_min': 1e-4}, 0.0)
    assert core.model_running and core.rebuild_job() is None  # the same model keeps running
    assert not core.commit(job, job.run(), 0.0)
    assert core.worst_case is None
    core.request('worst_case')
    job = core.deferred_job(0.0, HOLD)
    assert job.ranges.internal_damping_time == (1e-4, 1e-3)
    assert core.commit(job, job.run(), 0.0)
    assert core.worst_case.critical_thrust_n == pytest.approx(
        worst_of({'uncertainty.internal_damping_time_min': 1e-4}).critical_thrust_n, rel=1e-9
    )


def test_a_support_stiffness_range_is_ignored_while_the_support_is_rigid():
    rigid = {'support.rigid': True, 'uncertainty.support_stiffness_max': 1e5}
    core, now = _worst(0.1, overrides=rigid, critical=CRITICAL)()
    assert core.engine_errors == 0
    expected = worst_of({**rigid, 'uncertainty.support_stiffness_max': 0.0})
    assert core.outputs(now).critical_thrust_worst == pytest.approx(
        min(expected.critical_thrust_n, core.assessment.critical_thrust), rel=1e-9
    )


def test_an_uncertainty_minimum_above_its_maximum_is_refused_with_both_names():
    core = started()
    refusal = core.check_parameters({'uncertainty.payload_mass_min': 50.0})
    assert refusal.reason == (
        'uncertainty.payload_mass_min = 50.0 kg exceeds '
        'uncertainty.payload_mass_max = 0.0 kg; the current model '
        'keeps running'
    )
    assert (
        core.check_parameters(
            {'uncertainty.payload_mass_min': 50.0, 'uncertainty.payload_mass_max': 70.0}
        )
        is None
    )


def test_an_uncertainty_range_bad_at_startup_is_repaired_like_any_parameter():
    core = started({'uncertainty.external_damping_min': 10.0})
    assert core.vehicle is None
    assert 'uncertainty.external_damping_min = 10.0 N s/m^2 exceeds' in core.problem
    assert core.check_parameters({'uncertainty.external_damping_max': 20.0}) is None
    core.apply_parameters({'uncertainty.external_damping_max': 20.0}, 1.0)
    settle(core, 1.0, deferred=False)
    assert core.model_running and core.ranges.external_damping == (10.0, 20.0)


def test_diagnostics_name_the_model_that_answers():
    kv = dict(diagnostics.compose(started(), started().outputs(0.1), 0.1, 'hull').values)
    assert kv['model'] == 'reduced (16 modes, 40 elements)' and kv['model_note'] == 'none'
    core = started()
    answer = service_report(core, core.outputs(0.1), 0.1, core.name)
    assert answer['model'] == {'kind': 'reduced', 'modes': 16, 'elements': 40, 'note': ''}


def test_a_payload_beyond_the_reduced_models_range_is_rebuilt_on_the_full_model_off_thread():
    # 1e7 kg on the default hull is a mass ratio of about 4e4: the reduced model is not
    # checked there, the full model answers, and its rebuild is for a worker.
    core = started()
    core.on_payload(0.0, mass=1.0e7)
    job = core.rebuild_job()
    assert not job.inline
    core.commit(job, job.run(), 0.0)
    kv = dict(diagnostics.compose(core, core.outputs(0.1), 0.1, 'hull').values)
    assert kv['model'] == 'full (40 elements)'
    assert 'mass ratio' in kv['model_note']
    # The service names it as query does, with the reason beside the null of its modes.
    answer = service_report(core, core.outputs(0.1), 0.1, core.name)
    assert answer['model'] == model_description(core.assessment.model)
    assert (answer['model']['kind'], answer['model']['modes']) == ('full', None)
    _assert_every_null_has_a_reason(answer)
    # Flutter at 2.466 MN on the full model (the reduced one said 2.19 MN).
    assert core.assessment.critical_thrust == pytest.approx(2.466e6, rel=1e-3)
    assert core.assessment.mode is State.FLUTTER


def test_while_the_full_model_rebuilds_for_a_heavy_payload_nothing_old_is_shown():
    core = started()
    core.on_thrust(0.5 * CRITICAL, 0.0)
    core.on_payload(0.0, mass=3.0e4)  # beyond the reduced model's checked range
    out = core.outputs(0.1)
    assert out.situation == 'rebuilding' and out.state == 'unknown'
    assert math.isnan(out.margin) and math.isnan(out.critical_thrust)
    assert not core.rebuild_job().inline


def test_a_reduced_rebuild_raised_to_the_trusted_modes_keeps_the_last_answer_meanwhile(
    generous_budget,
):
    core = started({'model.modes': 8})  # the engine answers with 16 modes
    core.on_thrust(0.5 * CRITICAL, 0.0)
    core.on_payload(0.0, position=3.5)
    out = core.outputs(0.1)
    assert out.state == 'stable' and out.critical_thrust == pytest.approx(CRITICAL, rel=1e-6)
    assert core.rebuild_job().inline


def test_a_killed_engine_process_is_replaced_and_its_pipe_closed(worker):
    worker, results = worker
    core = started()
    job = core.deferred_job(HOLD, HOLD)
    worker.submit(job)
    assert _finished(results, 1) and results[0][1].complete
    dead, pipe = worker._process, worker._connection
    dead.kill()
    dead.join(5.0)
    worker.submit(job)
    assert _finished(results, 2) and results[1][1].complete
    assert worker._process is not dead and pipe.closed


class _BlasThreads(Job):
    """A job that answers with the BLAS thread counts of the process running it."""

    def run(self) -> Any:
        from threadpoolctl import threadpool_info

        return [pool['num_threads'] for pool in threadpool_info() if pool['user_api'] == 'blas']


def test_the_engine_process_takes_one_blas_thread_and_leaves_the_callers_alone(worker):
    """Whatever BLAS threads the node's process has, its engine child uses one: the other core
    stays with the thread that answers thrust. The node's own environment is not changed."""
    worker, results = worker
    before = {name: os.environ.get(name) for name in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS')}
    core = started()
    job = core.rebuild_job() or core.deferred_job(HOLD, HOLD)
    worker.submit(_BlasThreads(**{f.name: getattr(job, f.name) for f in fields(job)}))
    assert _finished(results, 1)
    [(_, threads)] = results
    assert threads and set(threads) == {1}
    assert {name: os.environ.get(name) for name in before} == before


# A stiff foundation with a little internal damping and the payload near the tail: the damped
# first critical load of 16 modes moves by more than the agreement allowed with 24.
ESCALATING = {
    'vehicle.foundation_stiffness': 1.0e6,
    'vehicle.internal_damping_time': 5.0e-4,
    'payload.position': 5.4,
}


def _escalated(core: MonitorCore, why: str) -> Assessment:
    """The core's first rebuild, inline, hands the model to the full one (``why`` in its
    reason); nothing is shown meanwhile; the worker's full model answers, saying why."""
    job = core.rebuild_job()
    assert job.inline
    escalation = job.run()
    assert isinstance(escalation, Escalation)
    assert why in escalation.reason
    assert core.commit(job, escalation, 0.0)
    core.on_thrust(1.0e5, 0.0)
    out = core.outputs(0.0)
    assert math.isnan(out.margin) and out.state == UNKNOWN and out.situation == 'rebuilding'
    job = core.rebuild_job()
    assert not job.inline
    core.commit(job, job.run(), 0.1)
    a = core.assessment
    assert a.model.kind == 'full' and escalation.reason in a.model.note
    assert core.outputs(0.1).situation == 'stable'
    return a


def test_a_damped_answer_failing_its_check_is_rebuilt_on_the_full_model_on_the_worker():
    core = MonitorCore({**params.DEFAULTS, **ESCALATING})
    a = _escalated(core, 'from 16 to 24 modes')
    _, expected = first_instability(core.vehicle.column())
    assert a.critical_load == pytest.approx(expected.critical_load, rel=1e-12)
    # The next payload is tried on the reduced model again, on the worker (a damped column).
    core.on_payload(0.2, mass=61.0)
    assert core._reduced_rebuild()
    assert not core.rebuild_job().inline


def test_a_window_the_reduced_model_misses_is_rebuilt_on_the_full_model_on_the_worker():
    # A support of 1e6 EI / L^3 under an empty payload at midspan: the 16 modes miss the
    # flutter window from p = 71.42 and put the first critical load at divergence, 13 %
    # higher (test_extremes). The inline rebuild sees the near miss and hands it on; nothing
    # is shown until the full model answers, at the window's flutter.
    length, stiffness = (
        params.DEFAULTS['vehicle.length'],
        params.DEFAULTS['vehicle.bending_stiffness'],
    )
    core = MonitorCore(
        {
            **params.DEFAULTS,
            'payload.mass': 0.0,
            'payload.position': 0.5 * length,
            'support.stiffness': 1.0e6 * stiffness / length**3,
        }
    )
    a = _escalated(core, 'comes close to an instability at p = 71.78')
    assert a.result.mode is State.FLUTTER
    assert a.critical_load == pytest.approx(71.42, rel=1e-3)


def test_a_damped_reduced_rebuild_runs_on_the_worker_and_an_undamped_one_inline(
    generous_budget,
):
    # A damped search solves many state-space eigenproblems: tens of milliseconds, too long
    # for the thread answering thrust; the undamped one, about a millisecond, stays there.
    for damping, inline in ((0.0, True), (1.0e-4, False)):
        core = started({'vehicle.internal_damping_time': damping})
        core.on_payload(1.0, mass=70.0)
        job = core.rebuild_job(1.0)
        assert job.inline is inline
        assert core.commit(job, job.run(), 1.0)
        assert core.model_running and core.assessment.model.kind == 'reduced'


def test_a_lost_reduced_rebuild_shows_nothing_old_while_it_waits_for_its_retry():
    # A damped column's reduced rebuild runs on the worker: its engine process dying leaves
    # no answer for the new payload, and the retry may be seconds away.
    core = started({'vehicle.internal_damping_time': 1.0e-4})
    core.on_thrust(1.0e5, 1.0)
    core.on_payload(1.0, mass=2000.0)
    job = core.rebuild_job(1.0)
    assert not job.inline
    assert core.commit(job, LOST, 1.0)
    out = core.outputs(1.05)
    assert out.situation == 'worker retry' and out.state == UNKNOWN
    assert math.isnan(out.margin) and math.isnan(out.critical_thrust)


def test_a_superseded_reduced_answer_is_shown_until_the_current_one_arrives():
    # Under a payload streaming faster than the worker rebuilds, every answer arrives
    # superseded: the outputs follow the newest one rather than freeze at the first.
    core = started({'vehicle.internal_damping_time': 1.0e-4})
    first = core.assessment
    core.on_thrust(1.0e5, 1.0)
    core.on_payload(1.0, mass=70.0)
    old = core.rebuild_job(1.0)
    core.on_payload(1.1, mass=80.0)
    current = core.rebuild_job(1.1)
    answer = old.run()
    assert not core.commit(old, answer, 1.2)  # not the current configuration's
    assert core.shown is answer and core.shown is not first
    assert core.outputs(1.2).critical_thrust == answer.critical_thrust
    # An older answer arriving later does not replace a newer one.
    assert not core.commit(replace(old, generation=old.generation - 1), first, 1.25)
    assert core.shown is answer
    assert core.commit(current, current.run(), 1.3)
    assert core.model_running and core.shown.vehicle.payload_mass == 80.0
    # A full model's superseded answer is not one the reduced rebuild can stand in for.
    core.on_payload(1.4, mass=90.0)
    stale = core.rebuild_job(1.4)
    core.on_payload(1.5, mass=95.0)
    full = assess(stale.vehicle, replace(stale.settings, modes=None), windows=False)
    assert not core.commit(stale, full, 1.6)
    assert core.shown.vehicle.payload_mass == 80.0


def test_a_damped_answer_passing_its_check_comes_from_the_richer_model_inline():
    core = started({'vehicle.internal_damping_time': 5.0e-4})
    a = core.assessment
    assert (a.model.kind, a.model.modes) == ('reduced', 24)
    assert a.critical_thrust == pytest.approx(
        engine({'vehicle.internal_damping_time': 5.0e-4}, windows=False).critical_thrust, rel=1e-12
    )


def test_a_damping_too_small_to_resolve_is_refused_like_one_too_large():
    core = started()
    refusal = core.check_parameters({'vehicle.internal_damping_time': 1e-14})
    assert 'is below 1e-09, where the damped search cannot tell it from zero' in refusal.reason
    assert refusal.reason.endswith('; the current model keeps running')
