"""The engine at the extremes of its input range: right, or honest about which model answers.

Inside the range where the reduced model is trusted (``engine.model.TRUSTED_*``) its first
critical load is within 0.1 % of the exact transfer-matrix solution (test/exact_column.py) on
random configurations with foundations up to 1e5, supports up to 1e9 or rigid and several
attachments; beyond it, ``trusted_model`` answers with the full model and says so, and that
answer is within 0.1 % too.
"""

from __future__ import annotations

import math
import os
import sys

from hypothesis import assume, given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from beck_monitor.engine.assessment import answered_windows, first_instability, UntrustedReduction
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import (
    build_model,
    TRUSTED_MASS_RATIO,
    trusted_model,
    TRUSTED_ROTARY_RATIO,
)
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import critical_load, spectrum, stability_windows, State
from beck_monitor.engine.vehicle import Vehicle

sys.path.insert(0, os.path.dirname(__file__))
import exact_column as ec  # noqa: E402

# The default vehicle of config/monitor.yaml: payload at mid-length on its elastic support.
VEHICLE = Vehicle(
    length=6.0,
    bending_stiffness=1.1e6,
    mass_per_length=40.0,
    foundation_stiffness=2000.0,
    payload_mass=60.0,
    payload_position=3.0,
    support_stiffness=2e5,
    support_follows_payload=True,
)


def _exact_first(
    column: Column, load: float, mode: State, frequency: float, spread: float = 2e-3
) -> float:
    """The exact critical load of the same kind within ``spread`` (relative) of ``load``:
    the exact solvers need a bracket, so an engine answer further off fails here."""
    low, high = load * (1.0 - spread), load * (1.0 + spread)
    if mode is State.DIVERGENCE:
        return ec.divergence_load(column, low, high)
    try:
        return ec.flutter_onset(column, low, high, 0.85 * frequency, 1.15 * frequency)[0]
    except ValueError:
        # A slow pair merges from further apart: a wider window of frequencies.
        return ec.flutter_onset(column, low, high, 0.05 * frequency, 5.0 * frequency)[0]


def test_heavy_rotary_payload_turns_unstable_where_the_exact_column_does():
    """1e11 kg m^2 on the default vehicle: the reduced model saw no instability up to p_max.
    The trusted model is the full one, and says why: at 1.69 MN the slow rocking pair
    merges, and splits onto the negative axis (divergence) 0.007 later."""
    column = VEHICLE.with_payload(rotary_inertia=1e11).column()
    model = trusted_model(column)
    assert model.kind == 'full' and 'rotary inertia ratio' in model.note
    result = stability_windows(model, 150.0)
    assert [w.state for w in result.windows[:3]] == [State.STABLE, State.FLUTTER, State.DIVERGENCE]
    # Exact frequencies: 0.039 and 0.322 at p = 55.38, none below 18 at 55.395.
    exact = ec.flutter_onset(column, 55.38, 55.395, 0.01, 0.5)[0]
    assert result.critical_load == pytest.approx(exact, rel=1e-3)
    assert VEHICLE.load_to_thrust(exact) == pytest.approx(1.69e6, rel=2e-3)


def test_heavy_payload_flutters_briefly_before_it_diverges():
    """A 1e7 kg payload: a slow pair merges at 2.466 MN and splits onto the negative axis
    a fraction of a step later; the reduced model put a spurious flutter at 2.19 MN."""
    column = VEHICLE.with_payload(mass=1e7).column()
    model = trusted_model(column)
    assert model.kind == 'full' and 'mass ratio' in model.note
    result = stability_windows(model, 150.0)
    assert [w.state for w in result.windows[:3]] == [State.STABLE, State.FLUTTER, State.DIVERGENCE]
    assert VEHICLE.load_to_thrust(result.critical_load) == pytest.approx(2.466e6, rel=1e-3)
    assert result.critical_load == pytest.approx(
        _exact_first(column, result.critical_load, State.FLUTTER, result.frequency), rel=1e-3
    )


def test_heavy_tip_mass_flutter_window_before_divergence():
    """mu = 1e4 at the tip: flutter from 20.113 to 20.27 (Omega^2 = 0.248 +- 0.404i at
    20.15), then divergence; relative thresholds once lost the slow pair."""
    column = Column(masses=(PointMass(1.0, 1e4),))
    windows = [
        stability_windows(build_model(column, 40, modes), 150.0).windows for modes in (16, None)
    ]
    for found in windows:
        assert [w.state for w in found[:3]] == [State.STABLE, State.FLUTTER, State.DIVERGENCE]
    assert windows[0][1].start == pytest.approx(windows[1][1].start, rel=1e-3)
    assert windows[0][1].end == pytest.approx(windows[1][1].end, rel=1e-3)
    assert windows[1][1].start == pytest.approx(20.113, abs=2e-3)
    assert windows[1][1].end == pytest.approx(20.27, abs=1e-2)
    # The exact column: two slow frequencies below the onset, the pair gone inside the window.
    assert ec.undamped_omegas(column, 20.0, 2, step=0.002)[1] < 1.6
    assert ec.undamped_omegas(column, 20.2, 1, step=0.002)[0] > 2.0


def test_trusted_model_is_the_reduced_one_asked_for_inside_its_range():
    column = VEHICLE.column()
    model = trusted_model(column, ModelSettings(elements=40, modes=16))
    assert model.kind == 'reduced' and model.modes == 16 and model.note == ''
    assert np.array_equal(model.stiffness, build_model(column, 40, 16).stiffness)
    few = trusted_model(column, ModelSettings(elements=40, modes=6))
    assert few.kind == 'reduced' and few.modes == 16 and '16 modes instead of 6' in few.note
    full = trusted_model(column, ModelSettings(elements=40, modes=None))
    assert full.kind == 'full' and full.note == ''
    with pytest.raises(ValueError, match='modes'):
        trusted_model(column, ModelSettings(elements=40, modes=0))


def _log(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(math.log10(low), math.log10(high)).map(lambda e: 10.0**e)


def _columns(mass_high: float, rotary_high: float) -> st.SearchStrategy[Column]:
    position = st.floats(0.05, 1.0)
    mass = st.builds(
        PointMass,
        position,
        _log(1e-2, mass_high),
        st.one_of(st.just(0.0), _log(1e-4, rotary_high)),
    )
    support = st.builds(Support, position, st.one_of(st.just(math.inf), _log(1e-1, 1e9)))
    return st.builds(
        Column,
        kappa=st.one_of(st.just(0.0), _log(1e-1, 1e5)),
        masses=st.lists(mass, min_size=1, max_size=2).map(tuple),
        supports=st.lists(support, max_size=2).map(tuple),
    )


def _check_against_exact(column: Column) -> None:
    model = trusted_model(column)
    result = critical_load(model, 150.0)
    if result.critical_load is None:
        # Stable up to p_max: the full model, a different method, agrees.
        assert critical_load(build_model(column, 40, None), 150.0).critical_load is None
        return
    try:
        exact = _exact_first(column, result.critical_load, result.mode, result.frequency)
    except ValueError:
        # No bracket: either the answer is more than 0.2 % off, or the exact solver's
        # frequency grid misses a heavy payload's slow pair. Only the reduced model's
        # range is held to the first; beyond it the example is not counted.
        assume(model.kind == 'reduced')
        raise
    assert result.critical_load == pytest.approx(exact, rel=1e-3), (model.kind, column)


@settings(
    max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_columns(TRUSTED_MASS_RATIO, TRUSTED_ROTARY_RATIO))
def test_reduced_model_inside_its_range_is_within_a_tenth_of_a_percent(column):
    assert trusted_model(column).kind == 'reduced'
    _check_against_exact(column)


@settings(
    max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    _columns(1e6, 1e4).filter(
        lambda c: any(
            m.ratio > TRUSTED_MASS_RATIO or m.rotary > TRUSTED_ROTARY_RATIO for m in c.masses
        )
    )
)
def test_beyond_the_range_the_full_model_answers_within_a_tenth_of_a_percent(column):
    model = trusted_model(column)
    assert model.kind == 'full'
    assert not _stable_but_growing(model), column
    _check_against_exact(column)


def _stable_but_growing(model) -> bool:
    result = critical_load(model, 150.0)
    if result.critical_load is None:
        return False
    below = spectrum(model, result.critical_load * (1.0 - 1e-3))
    slowest = float(np.min(np.abs(below.exponents)))
    return below.state is State.STABLE and float(below.exponents.real.max()) > 1e-3 * slowest


# Found on a heavy payload (mass ratio 3.2e4, 1e6 allowed) beside a rotary inertia: a pair at
# Omega about 81 flutters from p = 102.563 (the exact column), four decades of Omega^2 above
# the slowest mode (Omega about 0.158), whose 1 / Omega^2 is the largest value of the inverse
# form the full model is classified in. A pair test whose coupling scale had a floor of 1 in
# those units gave every value but the slowest the slowest one's bound, and called the state
# stable until 102.669 while the exponents already grew.
SLOW_PAIR_COLUMN = Column(
    kappa=10.0**3.625,
    masses=(PointMass(0.5, 10.0**4.5, 0.0), PointMass(0.568359375, 10.0, 1.0)),
)


def test_a_pair_far_above_the_slowest_mode_flutters_where_the_exact_column_does():
    model = trusted_model(SLOW_PAIR_COLUMN)
    assert model.kind == 'full'
    assert not _stable_but_growing(model)
    result = critical_load(model, 150.0)
    exact = _exact_first(SLOW_PAIR_COLUMN, result.critical_load, result.mode, result.frequency)
    # 40 elements are 7e-6 off the exact onset; the slowest mode's bound put it 1e-3 off.
    assert result.critical_load == pytest.approx(exact, rel=1e-5)
    assert result.frequency == pytest.approx(81.261, rel=1e-4)


@pytest.mark.parametrize('elements', [40, 80])
def test_the_full_model_state_turns_where_its_own_spectrum_grows(elements):
    """Past the exact onset the full model's exponents grow: within 1e-3 of it the pair's
    imaginary part is past its own bound (8e-5 of its value), though not the slowest mode's
    (6e-3 of it), and the state says flutter; below the onset every exponent is on the axis
    and the state says stable."""
    model = build_model(SLOW_PAIR_COLUMN, elements, None)
    exact = ec.flutter_onset(SLOW_PAIR_COLUMN, 102.4, 102.7, 70.0, 90.0)[0]
    for load in exact + np.array([1e-3, 5e-3, 0.03, 0.1]):
        found = spectrum(model, load)
        assert found.state is State.FLUTTER, load
        assert found.exponents.real.max() > 1e-3, load
    for load in exact - np.array([1e-3, 0.03, 1.0]):
        found = spectrum(model, load)
        assert found.state is State.STABLE, load
        assert abs(found.exponents.real).max() < 1e-6, load


def _damped(columns: st.SearchStrategy[Column]) -> st.SearchStrategy[Column]:
    """The same columns with internal damping up to 1e-2 and external damping up to 2."""
    return st.builds(
        lambda c, gamma, c_ext: Column(
            kappa=c.kappa,
            internal_damping=gamma,
            external_damping=c_ext,
            masses=c.masses,
            supports=c.supports,
        ),
        columns,
        _log(1e-4, 1e-2),
        st.one_of(st.just(0.0), _log(1e-2, 2.0)),
    )


@settings(
    max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(_damped(_columns(TRUSTED_MASS_RATIO, TRUSTED_ROTARY_RATIO)))
def test_damped_answer_inside_the_range_is_within_a_tenth_of_a_percent(column):
    """Damped, the reduced model's first critical load converges more slowly with the modes
    (README: how far 16 modes can be off): the engine's answer, checked against more modes
    or given by the full model, is within 0.1 % of the full model, and of the exact column's
    axis crossing where the exact solver converges from it."""
    model, result = first_instability(column)
    reference = critical_load(build_model(column, 40, None), 150.0)
    if reference.critical_load is None:
        assert result.critical_load is None
        return
    assert result.mode is reference.mode, column
    assert result.critical_load == pytest.approx(reference.critical_load, rel=1e-3), (
        model.kind,
        model.modes,
        column,
    )
    if result.mode is State.FLUTTER:
        try:
            exact, _ = ec.axis_crossing(column, result.critical_load, result.frequency)
        except RuntimeError:  # near-vanishing damping: the crossing is nearly tangent
            return
        assert result.critical_load == pytest.approx(exact, rel=1e-3), (model.kind, column)


def test_a_damped_reduced_answer_that_moves_with_more_modes_gives_way_to_the_full_model():
    """A stiff foundation and internal damping 0.009: 16 and 24 modes both put the flutter
    boundary low, by different amounts; the check sees them disagree and the full model
    answers, saying why; inline (``full=False``) the disagreement is raised for the caller
    to move the work."""
    column = Column(
        kappa=19492.6,
        internal_damping=0.00945,
        masses=(PointMass(0.9812, 0.0593), PointMass(0.0654, 0.0203)),
    )
    model, result = first_instability(column)
    assert (
        model.kind == 'full'
        and 'moved 0.12 % from 16 to 24 modes (more than 0.03 %)' in model.note
    )
    full = critical_load(build_model(column, 80, None), 150.0)
    assert result.critical_load == pytest.approx(full.critical_load, rel=1e-5)
    with pytest.raises(UntrustedReduction, match='from 16 to 24 modes'):
        first_instability(column, full=False)
    # Beck's column with internal damping 0.01: the two agree, the richer model answers.
    model, result = first_instability(Column(internal_damping=0.01))
    assert (model.kind, model.modes) == ('reduced', 24)
    assert result.critical_load == pytest.approx(10.97, rel=5e-3)


def test_a_reduced_model_holding_every_mode_of_its_basis_answers_damped_without_a_check():
    """Eight elements and 16 modes: no richer reduced model exists, and the answer is the
    reduced one (not the full model for want of a check)."""
    model, result = first_instability(
        Column(internal_damping=0.01), ModelSettings(elements=8, modes=16)
    )
    assert (model.kind, model.modes) == ('reduced', 16)
    assert result.critical_load == pytest.approx(10.97, rel=1e-2)


def test_a_damped_answer_stable_up_to_p_max_is_checked_at_p_max():
    """16 modes put this column's damped flutter boundary above 36.16, 24 modes and the full
    model below it: with p_max = 36.16 the 16-mode answer 'stable up to p_max' is refused by
    the richer model at p_max, and the full model answers with the instability."""
    column = Column(
        internal_damping=0.01, masses=(PointMass(0.625, 1.0),), supports=(Support(0.75, 1000.0),)
    )
    settings = ModelSettings(p_max=36.16)
    assert critical_load(build_model(column), 36.16).critical_load is None
    model, result = first_instability(column, settings)
    assert model.kind == 'full' and 'stable up to p_max with 16 modes' in model.note
    assert result.critical_load == pytest.approx(36.1228, rel=1e-4)


@pytest.mark.parametrize('stiffness', [1.0e10, math.inf])
def test_a_narrower_window_beside_a_stiffer_support_is_the_full_models_too(stiffness):
    # Stiffer, the window narrows (71.790 to 71.798 at 1e10, 71.7936 to 71.7944 rigid) and
    # lies beside the reduced model's closest approach (71.787), where the full model is
    # stable: the near miss alone hands the answer on.
    column = Column(supports=(Support(0.5, stiffness),))
    model, result = first_instability(column)
    assert model.kind == 'full' and 'comes close to an instability at p = 71.78' in model.note
    assert result.mode is State.FLUTTER and 71.79 < result.critical_load < 71.794


def test_a_flutter_window_the_reduced_model_misses_beside_a_stiff_support_is_the_full_models():
    """A stiff spring at midspan: just below xi = 0.5 a flutter window opens near p = 71.8
    (the exact column's: 71.420 to 72.166), whose pair the 16 modes bring close without
    meeting; their first critical load is divergence near 80.8, 13 % above the exact one.
    That near miss, flutter on the full model, hands the answer to the full model: on the
    answering path (raised where the full model must run elsewhere) and for the windows."""
    column = Column(supports=(Support(0.5, 1.0e6),))
    start, _ = ec.flutter_onset(column, 70.0, 71.9, 15.0, 30.0)
    end, _ = ec.coalescence(column, 71.9, 73.0, 15.0, 30.0)
    reduced = critical_load(trusted_model(column, ModelSettings()), 150.0)
    assert reduced.mode is State.DIVERGENCE and reduced.critical_load > 1.1 * end
    model, result = first_instability(column)
    assert model.kind == 'full' and 'comes close to an instability at p = 71.78' in model.note
    assert result.mode is State.FLUTTER
    assert result.critical_load == pytest.approx(start, rel=5e-4)
    with pytest.raises(UntrustedReduction, match='comes close to an instability at p = 71.78'):
        first_instability(column, full=False)
    model, windows = answered_windows(column)
    flutter = windows.windows[1]
    assert model.kind == 'full' and flutter.state is State.FLUTTER
    assert (flutter.start, flutter.end) == pytest.approx((start, end), rel=5e-4)
