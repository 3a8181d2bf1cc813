"""The stability engine against published results (shared/REFERENCE.md) and an exact method."""

from __future__ import annotations

import math
import os
import sys

from hypothesis import assume, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.interpolate import BarycentricInterpolator

from beck_monitor.engine import stability
from beck_monitor.engine.assessment import all_windows
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import build_model
from beck_monitor.engine.stability import critical_load, spectrum, stability_windows, State

sys.path.insert(0, os.path.dirname(__file__))
import exact_column as ec  # noqa: E402
from random_columns import random_column, tip_payload_column  # noqa: E402

BECK = 20.051


def windows(column: Column, modes: int | None = 16, p_max: float = 150.0, elements: int = 40):
    return stability_windows(build_model(column, elements, modes), p_max)


# Published critical loads: (case, column, critical p, relative tolerance, type, source).
REFERENCE_ROWS = [
    ('beck', Column(), BECK, 5e-4, State.FLUTTER, 'Beck 1952; Bolotin 1963'),
    (
        'beck_on_foundation_100',
        Column(kappa=100.0),
        BECK,
        5e-4,
        State.FLUTTER,
        'Smith and Herrmann 1972',
    ),
    (
        'beck_on_foundation_1000',
        Column(kappa=1000.0),
        BECK,
        5e-4,
        State.FLUTTER,
        'Smith and Herrmann 1972',
    ),
    (
        'small_internal_damping',
        Column(internal_damping=0.01),
        10.97,
        5e-3,
        State.FLUTTER,
        'Bolotin: destabilising small internal damping',
    ),
    (
        'external_damping_10',
        Column(external_damping=10.0),
        24.3,
        5e-3,
        State.FLUTTER,
        "The effect of external damping on the stability of Beck's column",
    ),
    (
        'rigid_tip_support',
        Column(supports=(Support(1.0),)),
        2.046 * math.pi**2,
        5e-4,
        State.DIVERGENCE,
        'Euler, clamped-pinned',
    ),
]


@pytest.mark.parametrize('modes', [16, None], ids=['reduced', 'full'])
@pytest.mark.parametrize(
    'case, column, load, rtol, mode, source',
    REFERENCE_ROWS,
    ids=[row[0] for row in REFERENCE_ROWS],
)
def test_published_critical_loads(case, column, load, rtol, mode, source, modes):
    result = windows(column, modes)
    assert result.mode is mode, source
    assert result.critical_load == pytest.approx(load, rel=rtol), source


def test_beck_flutter_frequency_at_onset_is_about_eleven():
    result = windows(Column())
    assert result.frequency == pytest.approx(11.0, abs=0.1)


def test_winkler_foundation_leaves_flutter_load_unchanged():
    loads = [windows(Column(kappa=k)).critical_load for k in (0.0, 10.0, 100.0, 1000.0)]
    assert np.ptp(loads) < 1e-5 * loads[0]


def test_vanishing_internal_damping_tends_to_the_paradox_limit():
    load = windows(Column(internal_damping=1e-3)).critical_load
    assert load == pytest.approx(10.94, rel=2e-3)


def test_external_damping_raises_flutter_load_towards_its_limit():
    loads = [windows(Column(external_damping=c)).critical_load for c in (0.0, 2.0, 5.0, 10.0)]
    assert loads[0] == pytest.approx(BECK, rel=5e-4)
    assert all(b > a for a, b in zip(loads, loads[1:]))
    assert loads[-1] < 37.7


@pytest.mark.parametrize('load', [-1.0, -20.0, -150.0])
def test_tension_is_stable_at_every_load(load):
    # The full model: strong tension reshapes the modes far from the unloaded ones that the
    # reduced model is built on, which is meant for compression (0 <= p <= p_max).
    for column in (Column(), Column(masses=(PointMass(1.0, 1.0),)), Column(internal_damping=0.01)):
        assert spectrum(build_model(column, 40, None), load).state is State.STABLE
        assert windows(column).state_at(load) is State.STABLE


@pytest.mark.parametrize('modes', [16, None], ids=['reduced', 'full'])
def test_bare_cantilever_free_vibration(modes):
    omega = np.sort(np.sqrt(build_model(Column(), 40, modes).omega_squared([0.0])[0].real))
    assert omega[:3] == pytest.approx([3.516, 22.03, 61.70], abs=6e-3)


def test_tip_mass_window_sequence():
    """REFERENCE.md: mu = 1 at the tip: stable, flutter, divergence, flutter, divergence."""
    result = windows(Column(masses=(PointMass(1.0, 1.0),)))
    states = [w.state for w in result.windows]
    assert states == [
        State.STABLE,
        State.FLUTTER,
        State.DIVERGENCE,
        State.FLUTTER,
        State.DIVERGENCE,
    ]
    edges = [w.start for w in result.windows[1:]]
    assert edges == pytest.approx([16.21, 34.5, 112.0, 141.0], rel=3e-3)


def test_windows_cover_the_load_range_without_gaps():
    result = windows(Column(masses=(PointMass(1.0, 1.0),)), p_max=120.0)
    assert result.windows[0].start == 0.0
    assert result.windows[-1].end == 120.0
    for a, b in zip(result.windows, result.windows[1:]):
        assert a.end == b.start
        assert a.state is not b.state


def test_critical_load_alone_matches_the_full_window_search():
    for column in (
        Column(),
        Column(masses=(PointMass(1.0, 1.0),)),
        Column(supports=(Support(0.9),)),
        Column(internal_damping=0.01),
    ):
        model = build_model(column)
        full, first = stability_windows(model), critical_load(model)
        assert first.critical_load == pytest.approx(full.critical_load, rel=1e-6)
        assert first.mode is full.mode


# Off-node attachments, foundation and damping combined, for the exact comparison.
OFF_NODE = [
    Column(masses=(PointMass(0.37, 0.5, 0.01),), supports=(Support(0.61, 50.0),)),
    Column(kappa=30.0, masses=(PointMass(0.533, 1.3, 0.02),), supports=(Support(0.421),)),
    Column(kappa=5.0, masses=(PointMass(0.77, 0.8),), supports=(Support(0.287, 120.0),)),
]


@pytest.mark.parametrize('column', OFF_NODE)
@pytest.mark.parametrize('load', [0.0, 8.0])
def test_finite_elements_match_the_exact_characteristic_equation(column, load):
    w = build_model(column, 40, None).omega_squared([load])[0]
    w = np.sort(w.real)[:4]
    assert np.all(w > 0.0)
    for value in w:
        exact = ec.refine_exponent(column, load, 1j * math.sqrt(value))
        assert abs(exact.real) < 1e-8
        # An attachment inside an element puts a kink in the shear that cubics smooth out:
        # at N = 40 that costs a few 1e-4, against 1e-9 for attachments on nodes.
        assert math.sqrt(value) == pytest.approx(exact.imag, rel=1e-3)


@pytest.mark.parametrize('column', OFF_NODE)
def test_critical_load_matches_the_exact_instability(column):
    result = windows(column, None, p_max=150.0)
    p = result.critical_load
    if result.mode is State.DIVERGENCE:
        assert ec.divergence_load(column, p - 0.5, p + 0.5) == pytest.approx(p, rel=1e-3)
    else:
        omega = result.frequency
        p_exact, omega_exact = ec.flutter_onset(column, p - 0.5, p + 0.5, omega - 3.0, omega + 3.0)
        assert p_exact == pytest.approx(p, rel=1e-3)
        assert omega_exact == pytest.approx(omega, rel=2e-3)


def test_damped_flutter_boundary_matches_the_exact_axis_crossing():
    column = Column(
        internal_damping=0.005,
        external_damping=0.5,
        masses=(PointMass(0.66, 0.4, 0.01),),
        supports=(Support(0.35, 40.0),),
    )
    result = windows(column, None)
    assert result.mode is State.FLUTTER
    p_exact, omega_exact = ec.axis_crossing(column, result.critical_load, result.frequency)
    assert p_exact == pytest.approx(result.critical_load, rel=1e-4)
    assert omega_exact == pytest.approx(result.frequency, rel=1e-3)


@pytest.mark.parametrize(
    'column', OFF_NODE + [Column(masses=(PointMass(1.0, 1.0),)), Column(internal_damping=0.01)]
)
def test_reduced_model_agrees_with_the_full_model(column):
    full, reduced = windows(column, None), windows(column, 16)
    assert reduced.mode is full.mode
    # 16 modes: within 2e-4 even for a first instability near p = 110 (README's curve).
    assert reduced.critical_load == pytest.approx(full.critical_load, rel=5e-4)
    assert [w.state for w in reduced.windows] == [w.state for w in full.windows]
    for a, b in zip(reduced.windows, full.windows):
        assert a.end == pytest.approx(b.end, rel=2e-3)


def test_full_model_divergence_onset_is_the_exact_singular_load():
    """A divergence boundary is where K - pL is singular, whatever the mass: the full
    model's classification must not lag behind it through its largest eigenvalues."""
    tip = (Support(1.0, 39.3),)
    supported = Column(kappa=2.36, masses=(PointMass(1.0, 0.0625),), supports=tip)
    heavier = Column(kappa=2.36, masses=(PointMass(1.0, 0.25),), supports=tip)
    loads = [critical_load(build_model(c, 40, None)).critical_load for c in (supported, heavier)]
    assert loads[0] == pytest.approx(loads[1], rel=1e-7)
    assert loads[0] == pytest.approx(
        build_model(supported, 40, None).divergence_loads()[0], rel=1e-6
    )


def test_critical_load_converges_with_the_number_of_elements():
    column = OFF_NODE[0]
    loads = [windows(column, None, elements=n).critical_load for n in (5, 10, 20, 40, 80)]
    changes = np.abs(np.diff(loads))
    assert np.all(changes[1:] < changes[:-1])
    assert changes[-1] < 1e-4 * loads[-1]


def _dense_boundaries(model, p_max: float, step: float) -> np.ndarray:
    loads = np.arange(0.0, p_max, step)
    states = np.array([spectrum(model, p).state.value for p in loads])
    return loads[1:][states[1:] != states[:-1]]


@pytest.mark.parametrize('seed', range(10))
def test_window_search_finds_every_boundary_of_a_dense_scan(seed):
    """An independent brute-force scan (step 0.01) sees no boundary the search missed."""
    rng = np.random.default_rng(seed)
    column = random_column(rng, damped=seed >= 7)
    model = build_model(column)
    p_max = 150.0 if seed < 7 else 60.0
    dense = _dense_boundaries(model, p_max, 0.01)
    found = np.array([w.start for w in stability_windows(model, p_max).windows[1:]])
    assert len(found) == len(dense), (column, found, dense)
    assert np.all(np.abs(found - dense) <= 0.011)
    first = critical_load(model, p_max).critical_load
    if dense.size:
        assert abs(first - dense[0]) <= 0.011
    else:
        assert first is None


def test_narrow_window_below_the_grid_step_is_found():
    """A window much narrower than the coarse step is still reported (REFERENCE.md)."""
    model = build_model(Column(masses=(PointMass(1.0, 1.0),)))
    coarse = stability_windows(model, 150.0, step=5.0)
    fine = stability_windows(model, 150.0, step=0.5)
    assert [w.state for w in coarse.windows] == [w.state for w in fine.windows]
    for a, b in zip(coarse.windows, fine.windows):
        assert a.end == pytest.approx(b.end, rel=1e-6)


@pytest.mark.parametrize('step', [0.25, 1.0, 4.0])
def test_window_that_opens_and_closes_inside_one_grid_step_is_found(step):
    """Two rigid supports close together: flutter 88.74-89.52, stable to 89.87, flutter.

    Between the samples 89 and 90 one pair splits and another merges, so both ends are
    flutter; the sign changes of two coalescence functions reveal the stable window.
    """
    column = Column(
        kappa=71.768,
        masses=(PointMass(0.27775, 1.27053), PointMass(0.94362, 1.4787)),
        supports=(Support(0.50856), Support(0.50028)),
    )
    result = stability_windows(build_model(column), 150.0, step=step)
    assert [w.state for w in result.windows[:4]] == [
        State.STABLE,
        State.FLUTTER,
        State.STABLE,
        State.FLUTTER,
    ]
    assert [w.start for w in result.windows[1:4]] == pytest.approx([88.74, 89.52, 89.87], abs=0.02)
    assert critical_load(build_model(column)).critical_load == pytest.approx(
        result.critical_load, rel=1e-6
    )


@pytest.mark.parametrize('xi', [1e-9, 1e-6, 1e-4])
@pytest.mark.parametrize('modes', [16, None], ids=['reduced', 'full'])
def test_attachment_next_to_the_clamp_leaves_the_clamp_in_place(xi, modes):
    """A mass at the clamp carries no motion: Beck's load, not a moved clamp's."""
    result = windows(Column(masses=(PointMass(xi, 0.25),)), modes)
    assert result.mode is State.FLUTTER
    assert result.critical_load == pytest.approx(BECK, rel=5e-4)


@pytest.mark.parametrize('elements', [8, 10, 12])
def test_coarse_mesh_with_nearly_as_many_modes_as_dofs_stays_a_valid_model(elements):
    """16 modes of a 16 to 24 dof mesh: the Ritz basis must not outgrow the mesh."""
    column = Column(masses=(PointMass(0.5, 0.25),), supports=(Support(0.5, 39.3),))
    model = build_model(column, elements, 16)
    assert np.all(np.diag(model.stiffness) > 0.0)
    full = critical_load(build_model(column, elements, None)).critical_load
    assert critical_load(model).critical_load == pytest.approx(full, rel=1e-4)


def test_more_modes_than_degrees_of_freedom_are_refused():
    with pytest.raises(ValueError, match='modes must be <= the 4 degrees of freedom'):
        build_model(Column(), 2, 16)


def test_window_at_the_documented_resolution_is_found():
    """Moving one of two close rigid supports shrinks a stable window to 0.002 wide (about
    2e-5 of p), a thousandth of the 2.0 grid step; the default search must still report it.
    A dense scan of the spectrum (step 2e-4) confirms the window independently."""
    column = Column(
        masses=(PointMass(0.27775, 1.27053), PointMass(0.94362, 1.4787)),
        supports=(Support(0.50856), Support(0.4957)),
    )
    model = build_model(column)
    result = stability_windows(model, 150.0)
    stable = [w for w in result.windows[1:] if w.state is State.STABLE]
    assert len(stable) == 1
    narrow = stable[0]
    assert 1e-3 < narrow.end - narrow.start < 3e-3
    scan = np.arange(88.70, 88.73, 2e-4)
    dense = np.array([spectrum(model, p).state is State.STABLE for p in scan])
    inside = scan[dense]
    assert inside.min() == pytest.approx(narrow.start, abs=4e-4)
    assert inside.max() == pytest.approx(narrow.end, abs=4e-4)


def test_search_options_are_validated():
    model = build_model(Column())
    for bad in ({'p_max': 0.0}, {'p_max': math.nan}, {'step': -1.0}):
        with pytest.raises(ValueError, match=list(bad)[0]):
            stability_windows(model, **{'p_max': 150.0, **bad})


# Damped, a light mass near the clamp and a stiff support at the tip: stable, divergence,
# flutter, divergence. Converged boundaries: the full model, N = 160 (N = 80 gives the same
# to 1e-5).
LATER_BOUNDARIES = Column(
    kappa=8.0,
    internal_damping=0.006,
    external_damping=2.0,
    masses=(PointMass(0.07, 0.45),),
    supports=(Support(0.999, 650.0),),
)
CONVERGED_BOUNDARIES = [21.2309, 82.4764, 106.6552]


def test_later_window_boundaries_are_as_accurate_as_the_first():
    """16 modes put the first boundary within 1e-5 but the later ones 0.1 to 0.4 % off (the
    truncated modes' damping); the completed windows hold every one within 0.05 %."""
    model = build_model(LATER_BOUNDARIES)
    reduced = stability_windows(model)
    assert abs(reduced.windows[-1].start / CONVERGED_BOUNDARIES[-1] - 1.0) > 1e-3
    result = all_windows(model, 150.0)
    assert [w.state for w in result.windows] == [
        State.STABLE,
        State.DIVERGENCE,
        State.FLUTTER,
        State.DIVERGENCE,
    ]
    assert [w.start for w in result.windows[1:]] == pytest.approx(CONVERGED_BOUNDARIES, rel=5e-4)
    # The first boundary is the payload path's critical load, unchanged.
    assert result.critical_load == pytest.approx(critical_load(model).critical_load, rel=2e-6)


@pytest.mark.parametrize('seed', range(6))
def test_every_completed_window_boundary_is_the_full_models(seed):
    """On random configurations, damped and undamped, each boundary of the completed windows
    is where the full model's own search puts it (the rest is the element count's error,
    which test_critical_load_converges_with_the_number_of_elements bounds)."""
    rng = np.random.default_rng(300 + seed)
    damped = seed >= 4
    column = random_column(rng, damped=damped)
    p_max = 80.0 if damped else 150.0
    result = all_windows(build_model(column), p_max)
    full = stability_windows(build_model(column, 40, None), p_max)
    assert [w.state for w in result.windows] == [w.state for w in full.windows], column
    # The first boundary is the reduced model's (within its truncation error), the later
    # ones the full model's.
    for k, (a, b) in enumerate(zip(result.windows[1:], full.windows[1:])):
        assert a.start == pytest.approx(b.start, rel=2e-4 if k == 0 else 2e-6), column


# Completed windows to 0.05 % of the full model (issue 20): every boundary, first and later.
COMPLETED_ACCURACY = 5e-4


def test_completed_tip_mass_windows_match_the_exact_column():
    """mu = 1 at the tip: stable, flutter, divergence, flutter, divergence; each boundary of
    the completed windows within 0.05 % of the exact column's (transfer matrices, no
    elements)."""
    tip = Column(masses=(PointMass(1.0, 1.0),))
    exact = [
        ec.flutter_onset(tip, 16.0, 16.3, 4.0, 9.0)[0],
        ec.coalescence(tip, 34.4, 34.6, 2.0, 15.0, axis='real')[0],
        ec.coalescence(tip, 111.0, 113.0, 10.0, 40.0)[0],
        ec.coalescence(tip, 140.0, 142.0, 5.0, 40.0, axis='real')[0],
    ]
    result = all_windows(build_model(tip), 150.0)
    assert [w.state for w in result.windows] == [
        State.STABLE,
        State.FLUTTER,
        State.DIVERGENCE,
        State.FLUTTER,
        State.DIVERGENCE,
    ]
    assert [w.start for w in result.windows[1:]] == pytest.approx(exact, rel=COMPLETED_ACCURACY)


@pytest.mark.parametrize('seed', range(8))
def test_completed_windows_of_payloads_near_the_tip_are_the_full_models(seed, monkeypatch):
    """Payloads near the tip give several windows; every boundary of the completed windows
    is within 0.05 % of the full model's own search, the later ones within a few search
    tolerances, each settled by Newton's method on the crossing eigenvalues (the locator,
    its fallback, is not called)."""
    rng = np.random.default_rng(2020 + seed)
    damped = seed >= 6
    column = tip_payload_column(rng, damped=damped)
    p_max = 80.0 if damped else 150.0
    model = build_model(column)

    def refused(*args):
        raise AssertionError('the locator was called')

    with monkeypatch.context() as patch:
        patch.setattr(stability, '_relocate', refused)
        result = all_windows(model, p_max)
    full = stability_windows(build_model(column, 40, None), p_max)
    assert len(result.windows) >= 3, column
    assert [w.state for w in result.windows] == [w.state for w in full.windows], column
    starts = [w.start for w in result.windows[1:]]
    expected = [w.start for w in full.windows[1:]]
    assert starts == pytest.approx(expected, rel=COMPLETED_ACCURACY), column
    assert starts[1:] == pytest.approx(expected[1:], rel=1e-5), column


def test_newton_boundaries_agree_with_the_locator():
    """The two ways of locating the later boundaries on the full model, Newton's method
    guided by the reduced model and the bracket and locator, agree within the search's
    tolerance, damped and undamped."""
    for column in (
        Column(kappa=20.0, masses=(PointMass(1.0, 1.2),)),
        LATER_BOUNDARIES,
    ):
        model = build_model(column)
        result = stability_windows(model, 150.0)
        full = build_model(column, 40, None)
        newton = stability.refine_windows_from(result, model, full, keep=1)
        located = stability.refine_windows(result, full, keep=1)
        assert [w.state for w in newton.windows] == [w.state for w in located.windows]
        assert [w.start for w in newton.windows] == pytest.approx(
            [w.start for w in located.windows], rel=3e-6
        )


@pytest.mark.parametrize('damped', [False, True])
def test_banded_factorisations_locate_the_dense_ones_boundaries(damped):
    """Newton's steps on the full model factorise K - p L - sigma M in band storage; the
    same steps on the dense mass-normalised matrices land on the same boundaries."""
    from dataclasses import replace

    rng = np.random.default_rng(41 if damped else 40)
    compared = 0
    for k in range(10):
        column = tip_payload_column(rng, damped) if k % 2 else random_column(rng, damped)
        model = build_model(column)
        result = stability_windows(model, 80.0 if damped else 150.0)
        full = build_model(column, 40, None)
        if full.banded is None:
            assert any(s.rigid for s in column.supports), column
            continue
        banded = stability.refine_windows_from(result, model, full, keep=1)
        dense = stability.refine_windows_from(result, model, replace(full, banded=None), keep=1)
        assert [w.state for w in banded.windows] == [w.state for w in dense.windows]
        assert [w.start for w in banded.windows] == pytest.approx(
            [w.start for w in dense.windows], rel=1e-8
        )
        compared += len(banded.windows) > 2
    assert compared >= 4


@pytest.mark.parametrize('seed', range(4))
def test_newton_steps_from_the_searchs_meetings_solve_no_reduced_eigenproblem(seed, monkeypatch):
    """Undamped, the search tells where the pair meets at each boundary it located on that
    pair's slot (``meetings``): Newton's steps on the full model start from there, with no
    eigenvalue problem of the reduced model, and land where they land from its spectrum."""
    from dataclasses import replace

    rng = np.random.default_rng(60 + seed)
    column = tip_payload_column(rng)
    model = build_model(column)
    result = stability_windows(model, 150.0)
    full = build_model(column, 40, None)
    assert len(result.meetings) == len(result.windows) - 1 >= 2
    assert all(m is not None for m in result.meetings[1:]), column
    probed = stability.refine_windows_from(replace(result, meetings=()), model, full, keep=1)

    def refused(*args):
        raise AssertionError('an eigenvalue problem of the reduced model was solved')

    with monkeypatch.context() as patch:
        patch.setattr(stability._Sampler, 'one', refused)
        guided = stability.refine_windows_from(result, model, full, keep=1)
    assert [w.state for w in guided.windows] == [w.state for w in probed.windows]
    assert [w.start for w in guided.windows] == pytest.approx(
        [w.start for w in probed.windows], rel=1e-8
    )
    # The meetings belong to the search's own boundaries: refined, only the kept ones stay.
    assert guided.meetings == result.meetings[:1] + (None,) * (len(result.meetings) - 1)


def test_search_samples_below_the_first_boundary_are_its_own():
    column = Column(masses=(PointMass(1.0, 1.0),))
    model = build_model(column)
    result = stability_windows(model, 150.0)
    samples = result.samples
    assert samples is not None and samples.loads[0] == 0.0
    assert max(samples.loads) < result.critical_load <= samples.loads[-1] + stability.DEFAULT_STEP
    assert list(samples.loads) == sorted(samples.loads)
    _, slots, values = stability._Sampler(model).sample(np.array(samples.loads))
    assert np.array(samples.slots) == pytest.approx(slots, rel=1e-12)
    assert samples.lowest == pytest.approx(values[:, 0].real, rel=1e-12)
    # The first critical load alone keeps the same samples; a damped search no lowest.
    assert critical_load(model).samples.loads == samples.loads
    damped = stability_windows(build_model(Column(internal_damping=0.01)), 80.0).samples
    assert damped is not None and damped.lowest == () and len(damped.slots) == len(damped.loads)
    # Stable up to p_max: every sample below it.
    stable = stability_windows(model, 10.0).samples
    assert stable is not None and stable.loads[0] == 0.0 and 0.0 < max(stable.loads) < 10.0


def test_unloaded_reduced_model_is_sampled_without_an_eigenproblem():
    model = build_model(Column(kappa=20.0, masses=(PointMass(0.95, 1.0),)))
    loads = np.array(stability._grid(150.0, stability.DEFAULT_STEP))
    sampler = stability._Sampler(model)
    states, slots, values = sampler.sample(loads)
    assert sampler.count == loads.size - 1
    every, codes = stability._eigen_states(model, loads)
    every.sort(axis=1)
    assert np.array_equal(values, every) and np.array_equal(states, codes)
    assert np.array_equal(slots, stability._squared_gaps(every))


def test_a_reduced_model_moved_off_its_modes_solves_its_unloaded_eigenproblem():
    """Moved along a derivative (``model.perturbed``), a reduced model's K is no longer
    diagonal: its unloaded Omega^2 are the eigenvalues of K, not K's diagonal, one load at a
    time and in a grid from p = 0 alike."""
    from beck_monitor.engine.model import perturbed

    model = build_model(Column(masses=(PointMass(0.9, 1.0),), supports=(Support(0.7, 30.0),)))
    moved = perturbed(model, model.ritz.derivative(0.7, False), 0.5)
    expected = np.sort(np.linalg.eigvals(moved.stiffness).real)
    assert not np.allclose(np.sort(moved.stiffness.diagonal()), expected, rtol=1e-6)
    sampler = stability._Sampler(moved)
    _, _, one = sampler.one(0.0)
    _, _, grid = sampler.sample(np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(one.real, expected, rtol=1e-10)
    np.testing.assert_allclose(grid[0].real, expected, rtol=1e-10)


@pytest.mark.parametrize('kind', [float, complex])
def test_newton_subspaces_are_orthonormal_however_close_their_columns_turn(kind):
    """Inverse iteration turns both columns towards the dominant direction; their
    orthonormal basis keeps the second one orthogonal to round-off and spans the same."""
    rng = np.random.default_rng(3)
    first = rng.standard_normal(80) + (1j * rng.standard_normal(80) if kind is complex else 0)
    for turn in (1e-2, 1e-8, 1e-13):
        block = np.stack([first, first + turn * rng.standard_normal(80)], axis=1)
        q = stability._orthonormal(np.asfortranarray(block))
        np.testing.assert_allclose(q.conj().T @ q, np.eye(2), atol=1e-13)
        np.testing.assert_allclose(q @ (q.conj().T @ block), block, atol=1e-13 * 80)


def test_full_model_is_the_finite_elements_mass_normalised_by_the_cholesky_factor():
    from scipy.linalg import cholesky, solve_triangular

    from beck_monitor.engine.fem import assemble

    column = Column(
        kappa=5.0,
        internal_damping=0.01,
        masses=(PointMass(0.7, 1.0),),
        supports=(Support(0.4, 30.0),),
    )
    fem = assemble(column, 40)
    factor = cholesky(fem.mass, lower=True)
    model = build_model(column, 40, None)
    for matrix, normalised in (
        (fem.stiffness, model.stiffness),
        (fem.load, model.load),
        (fem.damping, model.damping),
    ):
        half = solve_triangular(factor, matrix, lower=True)
        expected = solve_triangular(factor, half.T, lower=True).T
        np.testing.assert_allclose(normalised, expected, rtol=0, atol=1e-13 * abs(expected).max())
    np.testing.assert_array_equal(model.banded.factor, factor)


def test_rigid_supports_leave_the_full_model_dense():
    pinned = build_model(Column(supports=(Support(0.5),)), 40, None)
    assert pinned.banded is None
    sprung = build_model(Column(supports=(Support(0.5, 10.0),)), 40, None)
    assert sprung.banded is not None
    assert sprung.banded.stiffness.shape == (10, 80)


def test_guided_windows_fall_back_to_the_full_search_when_the_windows_differ():
    """A result whose boundaries the full model does not have near them (another column's)
    is searched again on the full model: no Newton step or bracket reaches them."""
    tip = build_model(Column(masses=(PointMass(1.0, 1.0),)), 40, None)
    bare = build_model(Column())
    wrong = stability_windows(bare)
    refined = stability.refine_windows_from(wrong, bare, tip)
    own = stability_windows(tip)
    assert [w.state for w in refined.windows] == [w.state for w in own.windows]
    assert [w.start for w in refined.windows] == pytest.approx(
        [w.start for w in own.windows], rel=1e-6
    )


@pytest.mark.parametrize(
    'column',
    [
        Column(external_damping=1e-5),
        Column(
            kappa=2.36,
            external_damping=1e-5,
            masses=(PointMass(0.5, 0.25),),
            supports=(Support(0.5, 39.27),),
        ),
        Column(internal_damping=1e-6, masses=(PointMass(1.0, 1.0),)),
    ],
    ids=['bare', 'payload', 'tip-mass-internal'],
)
def test_a_vanishing_damping_boundary_is_located_where_the_growth_rate_crosses_zero(column):
    # With a tiny damping the growth rate is flat on the stable side and bends up like a
    # square root at the onset: a locator that stops on a small step stalls short of it.
    model = build_model(column)
    first = critical_load(model, 150.0)
    windows = stability_windows(model, 150.0)
    assert first.critical_load == pytest.approx(windows.critical_load, rel=2e-6)
    load = first.critical_load
    below, above = (
        model.exponents(np.array([p]))[0].real.max()
        for p in (load * (1 - 1e-5), load * (1 + 1e-5))
    )
    assert below < 0.0 < above


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=6),
    st.floats(1e-3, 1e2),
    st.floats(-1e3, 1e3),
)
def test_locator_polynomial_root_is_a_root_of_the_interpolant(coefficients, width, shift):
    """The locator's polynomial step: a root in the bracket of the polynomial through the
    samples, where an independent evaluation of that polynomial (barycentric) changes sign,
    or NaN without a sign change there."""
    x = [shift + width * k / (len(coefficients) - 1) for k in range(len(coefficients))]
    f = np.polynomial.Polynomial(coefficients)
    values = [float(f(t)) for t in x]
    a, b = x[-2], x[-1]
    root = stability._polynomial_root(x, values, a, b)
    if not values[-2] * values[-1] < 0.0:
        assert math.isnan(root)
        return
    assert a <= root <= b
    interpolant = BarycentricInterpolator(x, values)
    delta = 1e-9 * max(1.0, abs(root)) + 1e-12 * (b - a)
    low, high = (
        float(interpolant(max(a, root - delta))),
        float(interpolant(min(b, root + delta))),
    )
    assume(max(abs(low), abs(high)) > 1e-9 * max(abs(v) for v in values))  # not flat
    assert low * high <= 0.0, (root, low, high)
