"""The engine's fast paths against its general ones and against independent integrals.

The monitor's payload path rebuilds a reduced model (a Ritz step with closed-form integrals)
and asks for the first instability (a sequential scan that hands over to the general window
search whenever a sample pattern needs a finer look). Both must give what the slower, general
methods give, on configurations nobody tuned them for.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.integrate import quad

from beck_monitor.engine import model as model_module
from beck_monitor.engine import stability
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import build_model
from beck_monitor.engine.stability import critical_load, stability_windows, State

sys.path.insert(0, os.path.dirname(__file__))
from random_columns import random_column  # noqa: E402


def _random_column(rng: np.random.Generator, damped: bool = False) -> Column:
    return random_column(rng, damped, nearest=0.02, stiffest=400.0)


# A heavy mass near a supported tip: flutter 25.650-26.328, stable, divergence from 26.435.
FLUTTER_BEFORE_DIVERGENCE = Column(
    kappa=54.82983872770869,
    masses=(PointMass(0.9716251626480112, 50.0),),
    supports=(Support(1.0, 242.44226003397642),),
)


def _payload_column(rng: np.random.Generator) -> Column:
    """A payload with the support under it, as the monitor's default vehicle has."""
    xi = float(rng.uniform(0.05, 1.0))
    return Column(
        kappa=float(rng.uniform(0.0, 10.0)),
        masses=(PointMass(xi, float(rng.uniform(0.0, 2.0))),),
        supports=(Support(xi, float(rng.uniform(0.0, 100.0))),),
    )


@pytest.mark.parametrize('seed', range(6))
def test_sequential_first_instability_equals_the_general_search(seed):
    """The scan's first boundary, type and onset frequency are the fine-grid search's."""
    rng = np.random.default_rng(100 + seed)
    cheap = 0
    for k in range(15):
        column = _payload_column(rng) if k % 3 == 0 else _random_column(rng)
        model = build_model(column)
        general = stability_windows(model, 150.0, step=0.5)
        first = critical_load(model, 150.0)
        assert first.mode is general.mode, column
        if general.critical_load is None:
            assert first.critical_load is None
            continue
        assert first.critical_load == pytest.approx(general.critical_load, rel=3e-6), column
        assert first.frequency == pytest.approx(general.frequency, rel=1e-4, abs=1e-6)
        assert first.windows[0] == stability.Window(0.0, first.critical_load, State.STABLE)
        assert first.windows[-1].state is first.mode
        # The scan stops at the first unstable grid sample.
        assert first.windows[-1].end <= first.critical_load + stability.FIRST_STEP
        # Without refinement: the grid samples up to it (the first is free) and at most four
        # for the locator.
        cheap += first.evaluations <= first.windows[-1].end / stability.FIRST_STEP + 4
    # Most configurations are answered from the grid samples and the locator alone; refining
    # is the exception.
    assert cheap >= 10


def test_divergence_first_goes_to_the_general_search_at_the_exact_singular_load():
    model = build_model(Column(masses=(PointMass(0.6, 0.3),), supports=(Support(1.0),)))
    result = critical_load(model)
    assert result.mode is State.DIVERGENCE
    assert result.critical_load == pytest.approx(model.divergence_loads()[0], rel=1e-9)
    assert result.frequency == 0.0


def test_flutter_window_just_before_a_divergence_is_not_skipped():
    """A heavy mass near a supported tip: flutter 25.650-26.328, then divergence at 26.435,
    all between two grid samples. The search must report the flutter onset that a dense scan
    of the same model's spectrum shows, not the divergence."""
    for modes in (16, None):
        model = build_model(FLUTTER_BEFORE_DIVERGENCE, 40, modes)
        result = critical_load(model)
        assert result.mode is State.FLUTTER
        scan = np.arange(25.5, 26.5, 2e-3)
        onset = next(p for p in scan if stability.spectrum(model, p).state is not State.STABLE)
        assert stability.spectrum(model, onset).state is State.FLUTTER
        assert result.critical_load == pytest.approx(onset, abs=2e-3)
    # The full model's onset, which no reduction or BLAS kernel should move.
    assert result.critical_load == pytest.approx(25.650, abs=2e-3)


def test_heavy_mass_beside_a_supported_tip_reduces_like_the_full_model():
    """The same configuration: static shapes of a mass 50 times the hull's at 0.97 and a
    support at the tip, 0.03 apart."""
    reduced = critical_load(build_model(FLUTTER_BEFORE_DIVERGENCE, 40, 16)).critical_load
    full = critical_load(build_model(FLUTTER_BEFORE_DIVERGENCE, 40, None)).critical_load
    assert reduced == pytest.approx(full, rel=2e-4)


def test_sequential_scan_hands_a_window_inside_one_step_to_the_general_search():
    """Two close rigid supports: flutter 88.74-89.52 and a stable window to 89.87. With a
    coarse step the samples show a dip; the scan must not answer from them."""
    column = Column(
        kappa=71.768,
        masses=(PointMass(0.27775, 1.27053), PointMass(0.94362, 1.4787)),
        supports=(Support(0.50856), Support(0.50028)),
    )
    model = build_model(column)
    assert critical_load(model, step=8.0).critical_load == pytest.approx(88.74, abs=0.02)


@pytest.mark.parametrize(
    'loads',
    [
        [(0.37, False)],
        [(1.0, False)],
        [(0.02, False)],
        [(0.4, False), (0.4, True)],
        [(0.2, False), (0.7, False), (0.7, True)],
    ],
)
def test_static_shape_integrals_are_exact(loads):
    mass, geometric = model_module._static_products(loads)
    breaks = sorted({xi for xi, _ in loads})
    for k, a in enumerate(loads):
        for j, b in enumerate(loads):

            def product(x, index):
                return model_module._static(x, *a)[index] * model_module._static(x, *b)[index]

            expected_m = quad(product, 0.0, 1.0, args=(0,), points=breaks)[0]
            expected_g = quad(product, 0.0, 1.0, args=(1,), points=breaks)[0]
            assert mass[k][j] == pytest.approx(expected_m, rel=1e-10)
            assert geometric[k][j] == pytest.approx(expected_g, rel=1e-10)


def test_static_shapes_are_the_cantilever_deflections():
    """Unit force or moment at xi: EI w'''' = load, w(0) = w'(0) = 0, free end; check the
    jump conditions and the end values directly."""
    xi, h = 0.37, 1e-6
    for moment in (False, True):
        points = (xi - 2 * h, xi - h, xi, xi + h, xi + 2 * h)
        w = [model_module._static(x, xi, moment)[0] for x in points]
        curvature_left = (w[0] - 2 * w[1] + w[2]) / h**2
        curvature_right = (w[2] - 2 * w[3] + w[4]) / h**2
        if moment:
            # The bending moment jumps by the applied unit moment.
            assert curvature_left - curvature_right == pytest.approx(1.0, rel=1e-3)
        else:
            assert curvature_left == pytest.approx(curvature_right, abs=1e-3)
        assert model_module._static(0.0, xi, moment) == (0.0, 0.0)


@pytest.mark.parametrize('seed', range(4))
def test_reduced_model_follows_the_full_model_on_random_configurations(seed):
    """Continuous Ritz (reduced) against the moved-node finite elements (full): 16 modes."""
    rng = np.random.default_rng(200 + seed)
    for _ in range(4):
        column = _random_column(rng, damped=seed >= 2)
        reduced = critical_load(build_model(column, 40, 16), 150.0)
        full = critical_load(build_model(column, 40, None), 150.0)
        assert reduced.mode is full.mode, column
        if full.critical_load is None:
            assert reduced.critical_load is None or reduced.critical_load > 140.0
            continue
        assert reduced.critical_load == pytest.approx(full.critical_load, rel=2e-3), column


@pytest.mark.parametrize('stiffness', [50.0, math.inf], ids=['elastic', 'rigid'])
def test_attachments_almost_on_top_of_each_other_move_the_load_smoothly(stiffness):
    """A support a hair beside the payload: nearly equal static shapes would make the Ritz
    mass singular. The critical load must follow the exact transfer-matrix solution as the
    gap opens. (The full model with 40 elements is no reference here: it puts attachments
    closer than a fraction of an element on one node, and its pinned column has a pair of
    frequencies that veer within 0.006 of each other near p = 71.8, where the exact ones
    stay 0.13 apart.)"""
    import exact_column

    def loads(gap: float) -> tuple[float, float]:
        column = Column(masses=(PointMass(0.5, 0.5),), supports=(Support(0.5 + gap, stiffness),))
        result = critical_load(build_model(column, 40, 16))
        p = result.critical_load
        if result.mode is State.DIVERGENCE:
            exact = exact_column.divergence_load(column, p - 0.05, p + 0.05)
        else:
            exact = exact_column.flutter_onset(
                column, p - 0.05, p + 0.05, 0.9 * result.frequency, 1.1 * result.frequency
            )[0]
        return p, exact

    reduced_0, exact_0 = loads(0.0)
    for gap in (1e-12, 1e-9, 1e-6, 1e-5, 1e-4, 1e-3):
        reduced, exact = loads(gap)
        change = exact / exact_0 - 1.0
        assert reduced / reduced_0 - 1.0 == pytest.approx(change, abs=2e-6 + 0.03 * abs(change))


# Found by comparing the searches with a 0.25 grid on random configurations: windows 0.2 to
# 1.8 wide that the coarse grid's samples used to hide.
HIDDEN_WINDOWS = [
    # A flutter window 21.70-23.52 inside one step of the first-instability grid, seen by
    # the dip test only across two chunks of the general search.
    (
        Column(
            kappa=8.85387105918915,
            masses=(PointMass(0.9742529928161265, 0.602455106305479),),
            supports=(Support(0.9742529928161265, 58.28338577726924),),
        ),
        150.0,
        [21.696, 23.518, 27.648],
    ),
    # Pair (2, 3) merges at 25.35 and splits at 27.17 before pair (1, 2) merges at 27.42:
    # one sign change at the ends of the step, the other window foreseen only.
    (
        Column(
            masses=(PointMass(0.23233494816176803, 0.832693317456727, 0.03814068478656544),),
            supports=(Support(0.7724005183707806, 360.48353338269993),),
        ),
        150.0,
        [25.347, 27.168, 27.425],
    ),
    # Damped: stable again for 0.2 at 77.35.
    (
        Column(
            internal_damping=0.018353159083654483,
            external_damping=1.9273942353113336,
            masses=(PointMass(0.20165367145657506, 0.7591636318116524),),
            supports=(
                Support(0.8425055065939604, 98.90261805207885),
                Support(0.19244353477836915),
            ),
        ),
        150.0,
        [33.884, 77.351, 77.556],
    ),
    # Damped: a divergence window of 0.35 at 98.85 inside a flutter stretch.
    (
        Column(
            internal_damping=0.0006680257801517708,
            external_damping=1.4571368636004793,
            masses=(PointMass(0.5404244726880499, 0.6923532787409252, 0.04886848476107292),),
            supports=(Support(0.4753909586948491),),
        ),
        150.0,
        [89.343, 92.754, 98.85, 99.196],
    ),
    # Damped: an unstable pair meets on the real axis and splits (flutter turning into
    # divergence) with no growth rate crossing zero, for 1.4, 0.6 and 0.8 in p.
    (
        Column(
            internal_damping=0.004663367592597651,
            external_damping=1.720922278125394,
            masses=(PointMass(0.934092060549325, 1.858302850061049, 0.016134562954650062),),
            supports=(
                Support(0.5283327198788308, 222.63595635029446),
                Support(0.6835983738190611, 118.52182947732585),
            ),
        ),
        150.0,
        [35.137, 82.232, 83.643, 104.15, 126.848],
    ),
    (
        Column(
            kappa=94.96930822482997,
            internal_damping=0.005732401731408754,
            external_damping=0.20372584359648727,
            masses=(
                PointMass(0.6929097695562495, 0.6197243005666444),
                PointMass(0.7976194780108817, 0.9692057287813347, 0.032915702314311866),
            ),
            supports=(Support(0.5905672841319113, 325.4108161863294),),
        ),
        150.0,
        [29.765, 136.86, 137.458],
    ),
    (
        Column(
            kappa=26.62372266129436,
            internal_damping=0.014966631257958385,
            external_damping=1.793173461518359,
            masses=(PointMass(0.732778281203773, 1.552947048130493, 0.04128833908510663),),
            supports=(Support(0.3833181389297275), Support(0.762310708254558, 77.14444319238119)),
        ),
        150.0,
        [28.273, 120.181, 120.958],
    ),
    # A flutter window 0.06 wide beside two pins close together, which a grid of step 8
    # hides: the default step keeps a margin below that.
    (
        Column(
            kappa=45.7566075444973,
            masses=(
                PointMass(0.2096169746914009, 0.3760506519997959, 0.015559346975389483),
                PointMass(0.4372891880177623, 1.5993452217682673, 0.03401573914188348),
            ),
            supports=(Support(0.5217622740225007), Support(0.5303839550211673)),
        ),
        150.0,
        [89.3522, 89.4155, 89.86],
    ),
]


@pytest.mark.parametrize('column, p_max, edges', HIDDEN_WINDOWS)
def test_windows_hidden_between_coarse_samples_are_found(column, p_max, edges):
    model = build_model(column)
    result = stability_windows(model, p_max)
    assert [w.start for w in result.windows[1 : len(edges) + 1]] == pytest.approx(edges, abs=2e-3)
    # An independent look: the state in the middle of each window, from the spectrum.
    for window in result.windows:
        middle = 0.5 * (window.start + window.end)
        assert stability.spectrum(model, middle).state is window.state
    first = critical_load(model, p_max)
    assert first.critical_load == pytest.approx(edges[0], abs=2e-3)
    assert first.mode is result.windows[1].state


@pytest.mark.parametrize('column, p_max, edges', HIDDEN_WINDOWS)
def test_hidden_windows_are_the_same_from_the_default_grid_and_one_eight_times_finer(
    column, p_max, edges
):
    model = build_model(column)
    coarse = stability_windows(model, p_max)
    fine = stability_windows(model, p_max, step=stability.DEFAULT_STEP / 8.0)
    assert [w.state for w in coarse.windows] == [w.state for w in fine.windows]
    assert [w.start for w in coarse.windows] == pytest.approx(
        [w.start for w in fine.windows], rel=1e-6, abs=1e-6
    )
    assert fine.evaluations > 2 * coarse.evaluations


def _same_windows(a: stability.StabilityResult, b: stability.StabilityResult) -> bool:
    return [w.state for w in a.windows] == [w.state for w in b.windows] and np.allclose(
        [w.start for w in a.windows], [w.start for w in b.windows], rtol=1e-6, atol=1e-6
    )


def test_default_grid_finds_every_window_of_a_grid_twice_as_fine():
    """Random columns, payloads near the tip (windows everywhere up to p = 150) and a
    quarter damped: the same windows from the default grid as from one twice as fine,
    windows narrower than the default step among them."""
    from random_columns import tip_payload_column

    rng = np.random.default_rng(2026)
    short = 0
    for k in range(120):
        damped = k % 4 == 3
        column = tip_payload_column(rng, damped) if k % 2 else _random_column(rng, damped)
        model = build_model(column)
        p_max = 80.0 if damped else 150.0
        coarse = stability_windows(model, p_max)
        fine = stability_windows(model, p_max, step=stability.DEFAULT_STEP / 2.0)
        assert _same_windows(coarse, fine), column
        short += sum(w.end - w.start < stability.DEFAULT_STEP for w in fine.windows[1:-1])
    assert short >= 3


@pytest.mark.parametrize('gap', [1e-9, 1e-6, 5e-5, 1.01e-4, 1e-3])
def test_two_rigid_supports_close_together_react_with_a_couple(gap):
    """Two pins a gap apart nearly clamp the column there: about 80.2 instead of one pin's
    80.75. One static shape cannot carry the couple of their reactions; the divided
    difference of the two force shapes can. The full model with 40 elements puts pins
    closer than a quarter element on one node and cannot either, so the reference is the
    exact transfer-matrix solution (its own determinant degenerates below 1e-6, where the
    load has reached its limit)."""
    import exact_column

    column = Column(supports=(Support(0.5), Support(0.5 + gap)))
    result = critical_load(build_model(column, 40, 16))
    reference = Column(supports=(Support(0.5), Support(0.5 + max(gap, 1e-6))))
    exact = exact_column.flutter_onset(
        reference,
        result.critical_load - 0.05,
        result.critical_load + 0.05,
        0.9 * result.frequency,
        1.1 * result.frequency,
    )[0]
    assert result.mode is State.FLUTTER
    assert result.critical_load == pytest.approx(exact, rel=2e-4)
    assert result.critical_load < 80.5


@pytest.mark.parametrize(
    'column',
    [c for c, _, _ in HIDDEN_WINDOWS]
    + [FLUTTER_BEFORE_DIVERGENCE]
    + [random_column(np.random.default_rng(400 + k), damped=k >= 5) for k in range(8)],
)
def test_search_decisions_do_not_flip_when_the_model_changes_in_its_last_digits(column):
    """Another BLAS kernel rounds the same model differently. The search must not hinge on
    that: with the load matrix perturbed by 1e-13 relative, the windows and the first
    instability stay the same, boundaries within the search tolerance."""
    model = build_model(column)
    windows, first = stability_windows(model), critical_load(model)
    rng = np.random.default_rng(9)
    for _ in range(2):
        noisy = dataclasses.replace(
            model, load=model.load * (1.0 + 1e-13 * rng.standard_normal(model.load.shape))
        )
        again = stability_windows(noisy)
        assert [w.state for w in again.windows] == [w.state for w in windows.windows]
        assert [w.start for w in again.windows] == pytest.approx(
            [w.start for w in windows.windows], rel=1e-5
        )
        assert critical_load(noisy).critical_load == pytest.approx(first.critical_load, rel=1e-5)


def test_refined_windows_fall_back_to_the_full_search_when_the_windows_differ():
    """Boundaries carried over from another model's windows are re-located only where the
    states either side agree; windows that do not exist on the richer model are not kept."""
    tip = build_model(Column(masses=(PointMass(1.0, 1.0),)), 40, None)
    wrong = stability_windows(build_model(Column()))
    refined = stability.refine_windows(wrong, tip)
    own = stability_windows(tip)
    assert [w.state for w in refined.windows] == [w.state for w in own.windows]
    assert [w.start for w in refined.windows] == pytest.approx(
        [w.start for w in own.windows], rel=1e-6
    )


def _spectrum_row(seed: int, pairs: int, width: float, scale: float) -> np.ndarray:
    """Sorted Omega^2 of one load: real values over eight decades, some conjugate pairs with
    imaginary parts around the pair test's bound (``width`` times _PAIR sqrt(top))."""
    rng = np.random.default_rng(seed)
    real = np.sort(scale * 10.0 ** rng.uniform(-4.0, 4.0, 16))
    real[0] *= rng.choice([1.0, -1e-13, -1e-11])
    w = real.astype(complex)
    top = float(np.abs(w).max())
    for k in rng.choice(8, size=pairs, replace=False):
        w[2 * k + 1] = w[2 * k]
        bound = stability._PAIR * math.sqrt(top * max(abs(w[2 * k]), 1.0))
        offset = width * bound * rng.uniform(0.5, 2.0)
        w[2 * k] += 1j * offset
        w[2 * k + 1] -= 1j * offset
    return w[np.lexsort((w.imag, w.real))]


@settings(max_examples=300, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(0, 3),
    st.sampled_from([0.0, 0.5, 1.0, 3.0, 1e3]),
    st.sampled_from([1e-3, 1.0, 1e3, 1e6]),
)
def test_one_row_state_is_the_stacked_rule(seed, pairs, width, scale):
    """The scan's state of one row (with its shortcuts on the largest imaginary part) is the
    rule the whole-array search applies, near the pair bound and the divergence bound too."""
    w = _spectrum_row(seed, pairs, width, scale)
    assert stability._undamped_state(w) == int(stability._undamped_states(w[None])[0])
    if pairs == 0:
        real = w.real.copy()
        assert stability._undamped_state(real) == int(stability._undamped_states(real[None])[0])


@pytest.mark.parametrize('seed', range(3))
def test_singular_loads_are_the_real_eigenvalues_of_the_pencil(seed):
    """``divergence_loads`` (with its shortcut for spectra without real values) keeps exactly
    the real eigenvalues of the scaled pencil that its thresholds keep."""
    rng = np.random.default_rng(300 + seed)
    found = 0
    for k in range(40):
        model = build_model(_payload_column(rng) if k % 2 else _random_column(rng))
        root = 1.0 / np.sqrt(model.stiffness.diagonal())
        mu = np.linalg.eigvals(root[:, None] * model.load * root)
        scale = float(np.abs(mu).max())
        real = mu.real[(np.abs(mu.imag) <= 1e-9 * scale) & (mu.real > 1e-12 * scale)]
        expected = np.sort(1.0 / real)
        loads = model.divergence_loads()
        found += loads.size > 0
        np.testing.assert_allclose(loads, expected, rtol=1e-9)
    assert found, 'no configuration with a real singular load was tried'


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.3, 0.9, 1.1, 3.0, 1e6]))
def test_real_singular_loads_keep_what_the_thresholds_keep(seed, width):
    """The pencil's eigenvalues are kept as singular loads where they lie within 1e-9 of the
    real axis (relative to the largest), with the shortcut for spectra far from it too."""
    rng = np.random.default_rng(seed)
    wr = rng.uniform(-1.0, 1.0, 16) * 10.0 ** rng.uniform(-3.0, 0.0, 16)
    scale = float(np.abs(wr).max())
    wi = np.zeros(16)
    wi[::2] = width * 1e-9 * scale * rng.uniform(0.9, 1.1, 8)
    wi[1::2] = -wi[::2]
    wr[1::2] = wr[::2]
    magnitude = float(np.hypot(wr, wi).max())
    expected = np.sort(1.0 / wr[(np.abs(wi) <= 1e-9 * magnitude) & (wr > 1e-12 * magnitude)])
    np.testing.assert_array_equal(model_module._real_loads(wr, wi), expected)


def test_real_singular_loads_of_a_spectrum_below_the_smallest_normal_number():
    """Where every |mu| is below the smallest normal float, the scale is that float and the
    loads are kept (or not) by it, as the thresholds say."""
    kept = model_module._real_loads(np.array([1e-308]), np.array([1.5e-317]))
    np.testing.assert_array_equal(kept, [1e308])


def _matrix_with_spectrum(
    rng: np.random.Generator, mu: np.ndarray, skew: float, jordan: float
) -> np.ndarray:
    """A real matrix with eigenvalues ``mu`` (closed under conjugation, pairs side by side),
    ``jordan`` on the superdiagonal of its first four (zero: a nilpotent block), and
    eigenvectors whose condition grows with ``skew``."""
    n = mu.size
    block = np.zeros((n, n))
    k = 0
    while k < n:
        if mu[k].imag == 0.0:
            block[k, k] = mu[k].real
            k += 1
            continue
        a, b = mu[k].real, mu[k].imag
        block[k : k + 2, k : k + 2] = [[a, b], [-b, a]]
        k += 2
    block[:4, :4] += jordan * np.diag(np.ones(3), 1)
    basis = np.eye(n) + skew * np.triu(rng.standard_normal((n, n)), 1)
    return basis @ block @ np.linalg.inv(basis)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(0, 4),
    st.sampled_from([0.0, 0.3, 3.0, 30.0]),
    st.sampled_from([1e-200, 1e-6, 1.0, 1e6, 1e200]),
    st.booleans(),
)
def test_singular_floor_lies_below_every_singular_load_of_its_pencil(
    seed, pairs, skew, scale, nilpotent
):
    """1 / |mu| >= the floor for every eigenvalue mu, however far from normal the pencil
    (and nearly nilpotent, with a Jordan block), whatever its scale."""
    rng = np.random.default_rng(seed)
    mu = (scale * rng.uniform(-1.0, 1.0, 12) * 10.0 ** rng.uniform(-6.0, 0.0, 12)).astype(complex)
    if nilpotent:
        mu[:4] = 0.0
    for k in range(2 * nilpotent, 2 * nilpotent + pairs):
        mu[2 * k] += 1j * scale * rng.uniform(0.0, 1.0)
        mu[2 * k + 1] = mu[2 * k].conjugate()
    pencil = _matrix_with_spectrum(rng, mu, skew, scale if nilpotent else 0.0)
    radius = float(np.abs(np.linalg.eigvals(pencil)).max())
    floor = model_module.singular_floor(pencil)
    assert floor > 0.0
    assert floor * radius <= 1.0 + 1e-12


@pytest.mark.parametrize('size', [2, 5, 40, 200])
@pytest.mark.parametrize('tiny', [0.0, 1e-300, 1e-60, 1e-8])
def test_singular_floor_of_a_pencil_with_a_vanishing_spectrum(size, tiny):
    """A shift matrix with ``tiny`` closing the cycle: all its eigenvalues have the
    modulus tiny^(1/n) (none for tiny = 0), while its powers up to n - 1 keep unit norms.
    The round-off added to the power's norm keeps the floor finite and below 1 / rho."""
    pencil = np.diag(np.ones(size - 1), 1)
    pencil[-1, 0] = tiny
    floor = model_module.singular_floor(pencil)
    assert 0.0 < floor < math.inf
    assert floor * tiny ** (1.0 / size) <= 1.0 + 1e-12


def test_singular_floor_of_a_pencil_it_cannot_bound():
    assert model_module.singular_floor(np.zeros((3, 3))) == math.inf
    for bad in (math.nan, math.inf):
        pencil = np.eye(3)
        pencil[1, 2] = bad
        assert model_module.singular_floor(pencil) == 0.0


@pytest.mark.parametrize('seed', range(3))
def test_singular_floor_of_columns_lies_below_their_singular_loads(seed):
    rng = np.random.default_rng(500 + seed)
    tight = []
    for k in range(30):
        column = _payload_column(rng) if k % 2 else _random_column(rng, damped=k % 3 == 0)
        for modes in (16, None) if k % 5 == 0 else (16,):
            model = build_model(column, 40, modes)
            pencil = model.singular_pencil()
            radius = float(np.abs(np.linalg.eigvals(pencil)).max())
            floor = model_module.singular_floor(pencil)
            assert floor * radius <= 1.0 + 1e-12
            loads = model.divergence_loads()
            if loads.size:
                assert floor <= loads[0] * (1.0 + 1e-12)
            tight.append(floor * radius)
    # A floor far below 1 / rho would leave the shortcut unused on most payloads.
    assert np.median(tight) > 0.3


def _without_floor(monkeypatch) -> None:
    monkeypatch.setattr(stability, 'singular_floor', lambda pencil: 0.0)


@pytest.mark.parametrize('seed', range(4))
def test_first_instability_is_the_same_with_and_without_the_singular_floor(seed, monkeypatch):
    """Where the floor rules out a singular load below the first unstable sample the exact
    loads are not computed: the answer, the samples and their count stay what the exact
    loads give."""
    rng = np.random.default_rng(600 + seed)
    models = []
    for k in range(40):
        column = _payload_column(rng) if k % 2 else _random_column(rng, damped=k % 4 == 0)
        models.append(build_model(column, 40, None if k % 10 == 0 else 16))
    models.append(build_model(FLUTTER_BEFORE_DIVERGENCE))
    fast = [critical_load(m, p_max) for m in models for p_max in (3.0, 30.0, 150.0)]
    _without_floor(monkeypatch)
    exact = [critical_load(m, p_max) for m in models for p_max in (3.0, 30.0, 150.0)]
    for a, b in zip(fast, exact):
        assert a == b
        assert a.evaluations == b.evaluations


def test_scan_stops_short_of_a_floor_that_touches_the_singular_load(monkeypatch):
    """A floor within round-off of the singular load 30 (its pencil is normal, one real
    eigenvalue dominant) and flutter from 28.98: with p_max chosen so that a grid sample lies
    between 30 (1 - eps) and the floor, the scan must stop short of the floor, take the
    exact loads and their sample 30 (1 - eps), as the exact loads alone would."""
    eps = 0.25 * stability.DEFAULT_TOLERANCE
    stiffness = np.array([5.0, 1.0, 1.2128])
    pencil = np.array([[1.0 / 30.0, 0.0, 0.0], [0.0, 0.0, 1.0 / 300.0], [0.0, -1.0 / 300.0, 0.0]])
    load = np.sqrt(stiffness)[:, None] * pencil * np.sqrt(stiffness)
    model = model_module.StructuralModel(
        np.diag(stiffness), load, np.zeros((3, 3)), Column(), 40, 3
    )
    singular = model.divergence_loads()[0]
    floor = model_module.singular_floor(model.singular_pencil())
    assert singular == pytest.approx(30.0, rel=1e-14)
    assert singular * (1.0 - eps) < floor <= singular
    p_max = 15.0 / 8.0 * singular * (1.0 - 0.5 * eps)
    assert singular * (1.0 - eps) < stability._grid(p_max, stability.FIRST_STEP)[8] < floor
    fast = critical_load(model, p_max)
    _without_floor(monkeypatch)
    exact = critical_load(model, p_max)
    assert fast.mode is State.FLUTTER
    assert fast == exact
    assert fast.evaluations == exact.evaluations


def test_divergence_window_between_two_stable_samples_below_a_later_flutter(monkeypatch):
    """det(K - p L) dips below zero on 26.509-26.827 between the scan's samples at 23.7 and
    27.6, both stable, and flutter begins at 37.35: no sample shows the window, and the
    pencil's floor (17.7) lies below it, so the scan takes the exact singular loads."""
    pair = 78.125 - 1e-3
    model = model_module.StructuralModel(
        np.diag([100.0, 200.0]),
        np.array([[10.0, pair / 10.0], [-10.0, -5.0]]),
        np.zeros((2, 2)),
        Column(),
        40,
        2,
    )
    loads = model.divergence_loads()
    assert loads == pytest.approx([26.5086, 26.8266], abs=1e-4)
    assert model_module.singular_floor(model.singular_pencil()) < loads[0]
    windows = stability_windows(model)
    assert [w.state for w in windows.windows] == [
        State.STABLE,
        State.DIVERGENCE,
        State.STABLE,
        State.FLUTTER,
    ]
    result = critical_load(model)
    assert result.mode is State.DIVERGENCE
    assert result.critical_load == pytest.approx(loads[0], rel=1e-9)
    # Without the exact loads the scan would miss the window.
    monkeypatch.setattr(stability, 'singular_loads', lambda pencil: np.empty(0))
    assert critical_load(model).mode is State.FLUTTER


def test_payload_path_of_the_default_vehicle_needs_no_singular_loads(monkeypatch):
    """The floor of the default vehicle's pencils lies above their first unstable samples,
    on a sweep of payloads like the benchmark's: the payload path solves no eigenproblem
    for the singular loads. (A payload on the supported tip makes divergence come first:
    that one needs them.)"""
    from beck_monitor.core import params

    def refuse(pencil):
        raise AssertionError('exact singular loads computed')

    monkeypatch.setattr(stability, 'singular_loads', refuse)
    vehicle = params.vehicle_from(params.DEFAULTS)
    for mass in (15.0, 120.0, 480.0):
        for position in (0.6, 1.8, 3.0, 4.2, 4.8, 5.4):
            column = vehicle.with_payload(mass=mass, position=position).column()
            assert critical_load(build_model(column)).mode is State.FLUTTER


def test_locator_keeps_to_a_bracket_narrower_than_its_tolerance():
    """With p_max chosen so that a grid sample falls on a singular load, the first boundary
    is bracketed by that sample and the singular load's lower sample, 5e-6 apart, a quarter
    of the tolerance: the locator answers inside the bracket without sampling again (a step
    kept a quarter tolerance inside it would land outside, on a load sampled already, and
    divide zero by zero)."""
    import warnings

    column = Column(
        kappa=6.599744150528453,
        masses=(
            PointMass(0.7508950742098658, 1.3831141026393077),
            PointMass(0.5346650469537065, 1.3787196070505137),
        ),
        supports=(Support(0.9764136083952661),),
    )
    model = build_model(column, 40, None)
    singular = model.divergence_loads()[0]
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        result = critical_load(model, 36.161637814176935)
    assert result.mode is State.DIVERGENCE
    assert result.critical_load == pytest.approx(singular, rel=stability.DEFAULT_TOLERANCE)
    assert result.windows[0].end < result.windows[1].end


def test_inverse_form_pair_bound_is_set_by_each_value_not_by_the_slowest():
    """The full model is classified on 1 / Omega^2, whose largest value is the slowest mode.
    A pair four decades below it is complex once its imaginary part passes its own round-off
    (of order sqrt(eps |A| |w|)), not the slowest mode's; values near the absolute round-off
    eps |A| keep a bound far above it."""
    top, pair = 40.0, 1.5e-4
    own = stability._PAIR * math.sqrt(top * pair)
    stiff = 1e-10 * np.arange(1.0, 9.0)
    for width, state in ((3.0, stability._FLUTTER), (0.3, stability._STABLE)):
        w = np.concatenate([stiff, [pair - 1j * width * own, pair + 1j * width * own, top]])
        assert int(stability._undamped_states(w[None], inverse=True)[0]) == state
    # A pair of values at the absolute round-off, split by a few times that round-off.
    eps = np.finfo(float).eps
    noise = np.array([1e-16 - 30j * eps * top, 1e-16 + 30j * eps * top])
    w = np.concatenate([noise, stiff, [top]])
    assert int(stability._undamped_states(w[None], inverse=True)[0]) == stability._STABLE


@pytest.mark.parametrize(
    'column',
    [
        Column(
            kappa=10.0**3.625,
            masses=(PointMass(0.5, 10.0**4.5, 0.0), PointMass(0.568359375, 10.0, 1.0)),
        ),
        Column(masses=(PointMass(1.0, 1e4),)),
        Column(masses=(PointMass(1.0, 1.0),)),
        Column(masses=(PointMass(0.5, 1e6, 1e4),), supports=(Support(0.7, 1e9),)),
        Column(kappa=1e5, masses=(PointMass(0.3, 1e5),), supports=(Support(1.0),)),
    ],
    ids=['slow-pair', 'heavy-tip', 'tip', 'heaviest', 'stiff-foundation'],
)
def test_full_model_states_do_not_flip_when_the_model_changes_in_its_last_digits(column):
    """The full model's pair test is set by each value's own scale: with the load matrix
    perturbed by 1e-13 relative, every window and the first instability stay the same,
    boundaries within the search tolerance: flutter that starts and ends, divergence after
    flutter and first, and stable up to p_max, on the widest spreads of scale (the slowest and
    stiffest Omega^2 2e14 apart with a payload of mass ratio 1e6 and a support of 1e9, 4e10
    with a payload of 1e5 on a foundation of 1e5)."""
    model = build_model(column, 40, None)
    windows = stability_windows(model, 150.0)
    rng = np.random.default_rng(11)
    for _ in range(2):
        noisy = dataclasses.replace(
            model, load=model.load * (1.0 + 1e-13 * rng.standard_normal(model.load.shape))
        )
        again = stability_windows(noisy, 150.0)
        assert [w.state for w in again.windows] == [w.state for w in windows.windows]
        assert [w.start for w in again.windows] == pytest.approx(
            [w.start for w in windows.windows], rel=1e-5
        )
