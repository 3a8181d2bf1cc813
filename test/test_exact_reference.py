"""Validate the exact transfer-matrix reference (test/exact_column.py) against published numbers.

The reference is what the engine's physics tests compare with, so it is checked here on its own:
closed-form frequencies and buckling loads, the classical flutter loads of Beck's column and the
numbers of shared/REFERENCE.md, exact shifts (Winkler foundation, proportional damping), and, for
attachments off the element nodes where no table exists, a small Hermite finite-element model
written below, which is a Rayleigh-Ritz method (upper bounds at p = 0) converging as h^4.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import os
import sys

# Tiny dense algebra: single-threaded OpenBLAS is ten times faster on a loaded machine (only
# effective if numpy is not imported yet).
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.linalg  # noqa: E402

from beck_monitor.engine.column import Column, PointMass, Support  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
import exact_column as ec  # noqa: E402

BARE = Column()
TIP_MASS = Column(masses=(PointMass(1.0, 1.0),))
OFF_NODE = Column(masses=(PointMass(0.37, 0.5, 0.01),), supports=(Support(0.61, 50.0),))

# Clamped-free roots beta_n of 1 + cos(beta) cosh(beta) = 0 (Blevins, Formulas for Natural
# Frequency and Mode Shape, Table 8-1); Omega_n = beta_n^2.
CANTILEVER_BETA = [1.87510407, 4.69409113, 7.85475744, 10.99554073]
# Clamped-pinned roots of tan(beta) = tanh(beta) (Blevins, Table 8-1).
CLAMPED_PINNED_BETA = [3.92660231, 7.06858275, 10.21017612]
# Clamped-pinned Euler load: first root of tan(k) = k, p = k^2 = 20.1907 = 2.046 pi^2.
CLAMPED_PINNED_K = 4.49340945790906


# -- an independent check: Hermite cubic finite elements of the same weak form --------------


def _fem_matrices(column: Column, p: float, n_el: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, M) with A q = Omega^2 M q for an undamped column, clamped dofs removed.

    Nodes: every attachment position, so point terms sit on nodes, and n_el uniform
    elements in each interval between them. The tip
    term p w'(1) dw(1) goes in the row of the tip deflection and the column of the tip slope.
    """
    stations = np.unique(
        np.concatenate(
            [[0.0, 1.0], [m.xi for m in column.masses], [s.xi for s in column.supports]]
        )
    )
    # n_el elements between consecutive stations: the meshes are nested under refinement.
    nodes = np.unique(
        np.concatenate([np.linspace(a, b, n_el + 1) for a, b in zip(stations[:-1], stations[1:])])
    )
    n_dof = 2 * len(nodes)
    stiff = np.zeros((n_dof, n_dof))
    mass = np.zeros((n_dof, n_dof))
    for e, h in enumerate(np.diff(nodes)):
        k_e = (
            np.array(
                [
                    [12, 6 * h, -12, 6 * h],
                    [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                    [-12, -6 * h, 12, -6 * h],
                    [6 * h, 2 * h * h, -6 * h, 4 * h * h],
                ]
            )
            / h**3
        )
        m_e = np.array(
            [
                [156, 22 * h, 54, -13 * h],
                [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                [54, 13 * h, 156, -22 * h],
                [-13 * h, -3 * h * h, -22 * h, 4 * h * h],
            ]
        )
        m_e = m_e * h / 420.0
        g_e = np.array(
            [
                [36, 3 * h, -36, 3 * h],
                [3 * h, 4 * h * h, -3 * h, -h * h],
                [-36, -3 * h, 36, -3 * h],
                [3 * h, -h * h, -3 * h, 4 * h * h],
            ]
        ) / (30 * h)
        idx = slice(2 * e, 2 * e + 4)
        stiff[idx, idx] += k_e - p * g_e + column.kappa * m_e
        mass[idx, idx] += m_e
    stiff[n_dof - 2, n_dof - 1] += p
    fixed = [0, 1]
    for m in column.masses:
        k = 2 * int(np.argmin(abs(nodes - m.xi)))
        mass[k, k] += m.ratio
        mass[k + 1, k + 1] += m.rotary
    for s in column.supports:
        k = 2 * int(np.argmin(abs(nodes - s.xi)))
        if s.rigid:
            fixed.append(k)
        else:
            stiff[k, k] += s.stiffness
    free = [i for i in range(n_dof) if i not in fixed]
    return stiff[np.ix_(free, free)], mass[np.ix_(free, free)]


def fem_omega_squared(column: Column, p: float, n_el: int, count: int) -> np.ndarray:
    """Return the lowest ``count`` eigenvalues Omega^2 of the FEM model (complex in general)."""
    vals = scipy.linalg.eigvals(*_fem_matrices(column, p, n_el))
    return vals[np.argsort(vals.real)][:count]


# -- closed forms -----------------------------------------------------------------------------


@pytest.mark.parametrize('n, beta', list(enumerate(CANTILEVER_BETA)))
def test_cantilever_frequencies(n: int, beta: float) -> None:
    # Omega = 3.5160, 22.0345, 61.6972, 120.9019 (Euler-Bernoulli clamped-free beam).
    omegas = ec.undamped_omegas(BARE, 0.0, 4)
    assert omegas[n] == pytest.approx(beta**2, rel=5e-8)


@pytest.mark.parametrize('n, beta', list(enumerate(CLAMPED_PINNED_BETA)))
def test_clamped_pinned_frequencies(n: int, beta: float) -> None:
    # A rigid support at the tip: the reaction is an extra unknown of the determinant.
    omegas = ec.undamped_omegas(Column(supports=(Support(1.0),)), 0.0, 3)
    assert omegas[n] == pytest.approx(beta**2, rel=5e-8)


def test_clamped_pinned_divergence() -> None:
    # With w(1) = 0 the follower term p w'(1) dw(1) drops out: the clamped-pinned Euler load.
    pinned = Column(supports=(Support(1.0),))
    d = [ec.normalised_characteristic(pinned, p, 0.0).real for p in (20.18, 20.20)]
    assert d[0] * d[1] < 0.0
    p_div = ec.divergence_load(pinned, 15.0, 25.0)
    assert p_div == pytest.approx(CLAMPED_PINNED_K**2, rel=1e-9)
    assert p_div / math.pi**2 == pytest.approx(2.046, abs=5e-4)


def test_characteristic_is_real_on_the_imaginary_axis_when_undamped() -> None:
    for lam in (3.0j, 11.0j, 60.0j, 0.5):
        d = ec.characteristic(OFF_NODE, 12.0, lam)
        assert abs(d.imag) <= 1e-12 * max(1.0, abs(d))


def test_scale_keeps_roots_and_signs() -> None:
    # D at another state scale differs by the positive factor r0^(3 n_rigid): the scalings of
    # the unknowns w''(0), w'''(0) and of the tip rows cancel, each reaction keeps r0^3.
    col = Column(
        masses=(PointMass(0.5, 1.0, 0.1),),
        supports=(Support(0.3), Support(0.8), Support(0.6, 9.0)),
    )
    for lam in (4.0j, 30.0j, 2.0 + 7.0j):
        raw = ec.characteristic(col, 5.0, lam)
        scaled = ec.characteristic(col, 5.0, lam, scale=3.0)
        assert scaled == pytest.approx(raw * 3.0**6, rel=1e-9)


# -- Beck's column and the numbers of shared/REFERENCE.md --------------------------------------


def test_beck_pair_exists_below_and_vanishes_above_flutter() -> None:
    # Two real frequencies near 11 at p = 20.0; at p = 20.1 they have merged into a complex pair.
    below = ec.undamped_omegas(BARE, 20.0, 3)
    assert 10.0 < below[0] < 11.0 < below[1] < 12.0
    above = ec.undamped_omegas(BARE, 20.1, 3)
    assert above[0] > 50.0


@pytest.mark.parametrize('kappa', [0.0, 100.0, 1000.0])
def test_beck_flutter_load(kappa: float) -> None:
    # Beck 1952: p = 20.05 (20.051), Omega about 11.0; on a Winkler foundation the load is
    # unchanged (Smith and Herrmann 1972) and Omega^2 shifts by kappa.
    omega = 11.0156
    window = math.sqrt(omega**2 + kappa)
    p_c, omega_c = ec.flutter_onset(Column(kappa=kappa), 20.0, 20.1, 0.75 * window, 1.25 * window)
    assert p_c == pytest.approx(20.051, abs=5e-4)
    assert omega_c**2 - kappa == pytest.approx(omega**2, rel=1e-3)


def test_tip_mass_windows() -> None:
    # REFERENCE.md: mu = 1 at the tip is stable up to 16.21, flutters, turns to divergence at
    # about 34.5, flutters again near 112 and diverges again near 141.
    p_flutter, _ = ec.flutter_onset(TIP_MASS, 16.0, 16.3, 4.0, 9.0)
    assert p_flutter == pytest.approx(16.21, abs=5e-3)
    p_div, _ = ec.coalescence(TIP_MASS, 34.4, 34.6, 2.0, 15.0, axis='real')
    assert p_div == pytest.approx(34.5, abs=0.1)
    p_flutter2, _ = ec.coalescence(TIP_MASS, 111.0, 113.0, 10.0, 40.0)
    assert p_flutter2 == pytest.approx(112.0, abs=0.2)
    p_div2, _ = ec.coalescence(TIP_MASS, 140.0, 142.0, 5.0, 40.0, axis='real')
    assert p_div2 == pytest.approx(141.0, abs=0.2)


@pytest.mark.parametrize('p', [-20.0, -50.0])
def test_tension_is_stable(p: float) -> None:
    # A follower tension never destabilises (REFERENCE.md); it does lower the first frequency
    # (0.915 at p = -50, confirmed by the FEM), but D(lam; p) keeps no real positive root.
    omegas = ec.undamped_omegas(BARE, p, 3)
    assert len(omegas) == 3 and omegas[0] > 0.0
    np.testing.assert_allclose(np.sqrt(fem_omega_squared(BARE, p, 32, 3).real), omegas, rtol=1e-5)
    rates = np.linspace(1e-3, 40.0, 400)
    d = np.array([ec.normalised_characteristic(BARE, p, lam).real for lam in rates])
    assert np.all(d[:-1] * d[1:] > 0.0)


@pytest.mark.parametrize(
    'column, guess, p_expected, tol, source',
    [
        (Column(internal_damping=0.01), (11.0, 5.4), 10.97, 0.01, 'Bolotin; REFERENCE.md'),
        (Column(internal_damping=0.001), (11.0, 5.4), 10.94, 0.01, 'gamma -> 0 limit 10.94'),
        (Column(external_damping=10.0), (24.3, 9.66), 24.3, 0.05, 'external damping, c = 10'),
    ],
)
def test_damped_flutter_load(
    column: Column, guess: tuple[float, float], p_expected: float, tol: float, source: str
) -> None:
    p_c, omega_c = ec.axis_crossing(column, *guess)
    assert p_c == pytest.approx(p_expected, abs=tol), source
    # The exponent crosses from the left half-plane to the right one as p grows.
    left = ec.refine_exponent(column, p_c - 0.05, 1j * omega_c)
    right = ec.refine_exponent(column, p_c + 0.05, 1j * omega_c)
    assert left.real < 0.0 < right.real


# -- exact shifts -------------------------------------------------------------------------------


@pytest.mark.parametrize('p', [0.0, 10.0])
@pytest.mark.parametrize('kappa', [100.0, 1000.0])
def test_winkler_shift(p: float, kappa: float) -> None:
    # For the bare column kappa enters only with lam^2: Omega^2(kappa) = Omega^2(0) + kappa.
    base = ec.undamped_omegas(BARE, p, 3) ** 2
    shifted = ec.undamped_omegas(Column(kappa=kappa), p, 3) ** 2
    np.testing.assert_allclose(shifted, base + kappa, rtol=1e-10)


@pytest.mark.parametrize(
    'column, shift',
    [
        (Column(external_damping=2.0), lambda om: (2.0, om**2)),
        (Column(internal_damping=0.01), lambda om: (0.01 * om**2, om**2)),
    ],
)
def test_proportional_damping_at_zero_load(
    column: Column, shift: Callable[[float], tuple[float, float]]
) -> None:
    # At p = 0 both dampings are proportional: lam^2 + b lam + Omega^2 = 0 per mode, with
    # b = c (external) or gamma Omega^2 (internal).
    for omega in ec.undamped_omegas(BARE, 0.0, 3):
        b, k = shift(omega)
        exact = -b / 2.0 + 1j * math.sqrt(k - b * b / 4.0)
        lam = ec.refine_exponent(column, 0.0, exact * 1.01)
        assert lam == pytest.approx(exact, rel=1e-10)


# -- attachments: consistency and an independent FEM check -----------------------------------


def test_attachments_at_the_clamp_do_nothing() -> None:
    col = Column(masses=(PointMass(0.0, 3.0, 1.0),), supports=(Support(0.0), Support(0.0, 7.0)))
    np.testing.assert_allclose(
        ec.undamped_omegas(col, 5.0, 3), ec.undamped_omegas(BARE, 5.0, 3), rtol=1e-12
    )


def test_stiff_spring_approaches_rigid_support() -> None:
    rigid = ec.undamped_omegas(Column(supports=(Support(0.5),)), 5.0, 3)
    stiff = ec.undamped_omegas(Column(supports=(Support(0.5, 1e9),)), 5.0, 3)
    np.testing.assert_allclose(stiff, rigid, rtol=1e-5)


@pytest.mark.parametrize(
    'column',
    [
        OFF_NODE,
        Column(masses=(PointMass(0.37, 0.5, 0.01),), supports=(Support(0.61),)),
        Column(
            kappa=30.0,
            masses=(PointMass(1.0, 0.3, 0.02), PointMass(0.5, 0.2)),
            supports=(Support(0.8, 20.0),),
        ),
    ],
    ids=['mass-0.37-spring-0.61', 'mass-0.37-rigid-0.61', 'tip-mass-foundation'],
)
def test_fem_upper_bounds_converge_at_zero_load(column: Column) -> None:
    # At p = 0 the FEM is Rayleigh-Ritz on the same quadratic forms: each Omega^2 is an upper
    # bound of the exact one and the error falls about 16 times per halving of h.
    exact = ec.undamped_omegas(column, 0.0, 3) ** 2
    errors = []
    for n_el in (2, 4, 8):
        fem = fem_omega_squared(column, 0.0, n_el, 3).real
        assert np.all(fem >= exact * (1.0 - 1e-12))
        errors.append((fem - exact) / exact)
    errors = np.array(errors)
    # Below 1e-9 both sides are at their round-off floor and the ratio means nothing.
    assert np.all((errors[1] < errors[0] / 8.0) | (errors[1] < 1e-9))
    assert np.all((errors[2] < errors[1] / 8.0) | (errors[2] < 1e-9))
    assert np.all(errors[2] < 1e-5)


@pytest.mark.parametrize('p', [10.0, 15.0])
def test_fem_converges_under_load(p: float) -> None:
    # The follower load makes the problem non-self-adjoint (no bound), but the FEM still
    # converges to the exact frequencies.
    exact = ec.undamped_omegas(OFF_NODE, p, 3) ** 2
    fem = fem_omega_squared(OFF_NODE, p, 16, 3)
    np.testing.assert_allclose(fem.real, exact, rtol=1e-6)
    assert np.all(abs(fem.imag) < 1e-8 * exact)


def test_refine_exponent_from_coarse_fem() -> None:
    # The intended use: polish a coarse FEM eigenvalue lam = i Omega into the exact root.
    p = 12.0
    exact = ec.undamped_omegas(OFF_NODE, p, 3)
    for omega2 in fem_omega_squared(OFF_NODE, p, 2, 3):
        lam_fem = 1j * np.sqrt(complex(omega2))
        lam = ec.refine_exponent(OFF_NODE, p, lam_fem)
        assert abs(lam.real) < 1e-9 * abs(lam)
        assert np.min(abs(exact - lam.imag)) < 1e-9 * abs(lam)


def test_refine_exponent_finds_flutter_pair() -> None:
    # Past the Beck flutter load the pair near 11 is complex: lam = +-sigma + i Omega.
    p = 20.5
    fem = fem_omega_squared(BARE, p, 16, 2)
    assert abs(fem[0].imag) > 1.0
    for omega2 in fem:
        lam_fem = 1j * np.sqrt(complex(omega2))
        lam = ec.refine_exponent(BARE, p, lam_fem)
        assert abs(ec.normalised_characteristic(BARE, p, lam)) < 1e-10
        assert abs(lam.real) > 0.1
        assert abs(lam - lam_fem) < 1e-2 * abs(lam)


def test_refine_exponent_refuses_far_roots() -> None:
    with pytest.raises(RuntimeError):
        ec.refine_exponent(BARE, 0.0, 8.0j, max_move=0.5)
