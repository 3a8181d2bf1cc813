"""Answers that do not hang on round-off: attachments a hair apart, on any BLAS kernel.

Two attachments closing in make nearly equal static shapes in the Ritz basis and nearly
parallel rigid-support conditions. The engine writes both as divided differences, which have
a limit when the gap closes, so the critical load must follow the exact transfer-matrix
solution (test/exact_column.py) step by step from 1e-12 apart to 1e-2 apart, with no jump
anywhere. CI runs this file under several OpenBLAS kernels (``make test``).
"""

from __future__ import annotations

from dataclasses import replace
import math
import os
import sys

import numpy as np
import pytest

from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.fem import mesh, SHARED_NODE
from beck_monitor.engine.model import build_model
from beck_monitor.engine.stability import critical_load, State

sys.path.insert(0, os.path.dirname(__file__))
import exact_column as ec  # noqa: E402

GAPS = 10.0 ** np.arange(-12.0, -1.99, 0.5)


def _exact_first(column: Column, load: float, mode: State, frequency: float) -> float:
    """The exact critical load near the engine's, of the same kind."""
    if mode is State.DIVERGENCE:
        return ec.divergence_load(column, load - 0.05, load + 0.05)
    return ec.flutter_onset(column, load - 0.05, load + 0.05, 0.9 * frequency, 1.1 * frequency)[0]


@pytest.mark.parametrize(
    'stiffness, rotary',
    [(50.0, 0.0), (math.inf, 0.0), (300.0, 0.01)],
    ids=['elastic', 'rigid', 'rotary'],
)
def test_support_moving_away_from_the_payload_moves_the_critical_load_continuously(
    stiffness, rotary
):
    """No step of the engine's critical load is larger than the exact one's, beyond the
    boundary tolerance: the error of the reduced model changes smoothly with the gap."""
    engine, exact = [], []
    for gap in GAPS:
        column = Column(
            masses=(PointMass(0.5, 0.5, rotary),), supports=(Support(0.5 + gap, stiffness),)
        )
        result = critical_load(build_model(column))
        engine.append(result.critical_load)
        exact.append(_exact_first(column, result.critical_load, result.mode, result.frequency))
    engine, exact = np.array(engine), np.array(exact)
    # The critical load does move (by 1 % over the range), and the model stays close.
    assert abs(exact[-1] - exact[0]) > 1e-3 * exact[0]
    np.testing.assert_allclose(engine, exact, rtol=1e-3)
    steps, exact_steps = np.diff(engine), np.diff(exact)
    assert np.all(np.abs(steps - exact_steps) <= 4e-6 * engine[1:] + 0.01 * np.abs(exact_steps))


@pytest.mark.parametrize('gap', [1e-12, 1e-9, 1e-6, 1e-4, 1.01e-4, 1e-3, 1e-2])
def test_two_pins_close_together_clamp_the_column_like_the_exact_solution(gap):
    """Two rigid supports a gap apart: their conditions as a value and a divided difference
    keep the couple of their reactions down to any gap (80.20 against one pin's 80.75)."""
    column = Column(supports=(Support(0.5), Support(0.5 + gap)))
    result = critical_load(build_model(column))
    # Below 1e-6 the exact determinant itself has two nearly equal reaction columns; the
    # load has converged to its limit there (the clamp) to far below the tolerance.
    reference = column if gap >= 1e-6 else Column(supports=(Support(0.5), Support(0.5 + 1e-6)))
    exact = _exact_first(reference, result.critical_load, result.mode, result.frequency)
    assert result.critical_load == pytest.approx(exact, rel=5e-5)
    assert critical_load(build_model(Column(supports=(Support(0.5),)))).critical_load > 80.7


@pytest.mark.parametrize('elements', [5, 40, 160])
def test_mesh_never_makes_an_element_shorter_than_a_fraction_of_one(elements):
    rng = np.random.default_rng(elements)
    for _ in range(300):
        count = int(rng.integers(1, 6))
        centre = rng.uniform(0.0, 1.0)
        positions = tuple(
            np.clip(
                centre
                + rng.choice([1e-12, 1e-6, 1e-3, 0.05], count) * rng.uniform(-1.0, 1.0, count),
                0.0,
                1.0,
            ).tolist()
        )
        nodes = mesh(elements, positions)
        assert min(np.diff(nodes)) >= SHARED_NODE / elements * (1.0 - 1e-12)
        assert nodes[0] == 0.0 and nodes[-1] == 1.0
        # Every attachment is a node or within the shared fraction of one.
        for x in positions:
            assert min(abs(np.array(nodes) - x)) < SHARED_NODE / elements


def _long_double_derivative(ritz, at: float, mass: bool) -> list[np.ndarray]:
    """``RitzModes.derivative`` in long double: the change w w^T of the form on every mode,
    the kept modes' turn towards the others, and the load form carried with them."""
    wide = np.longdouble
    omega2 = 1.0 / ritz.inverse[::-1].astype(wide)
    shapes = ritz.vectors[:, ::-1].astype(wide) * np.sqrt(omega2)
    w = ritz.deflections[at].astype(wide)
    change = shapes.T @ np.outer(w, w) @ shapes
    zero = np.zeros_like(change)
    d_stiffness, d_mass = (zero, change) if mass else (change, zero)
    kept = ritz.kept
    gap = omega2[None, :kept] - omega2[kept:, None]
    turn = (d_stiffness[kept:, :kept] - omega2[None, :kept] * d_mass[kept:, :kept]) / gap
    moved = shapes[:, kept:] @ turn
    inside = shapes[:, :kept]
    load = ritz.load.astype(wide)
    d_load = inside.T @ load @ moved + moved.T @ load @ inside
    return [d_stiffness[:kept, :kept], d_load, d_mass[:kept, :kept]]


@pytest.mark.parametrize('seed', range(3))
def test_mass_and_spring_derivatives_hold_to_round_off_on_the_stiffest_modes(seed):
    """The change of a point mass or spring, w w^T, enters the modes as (Phi^T w)(Phi^T w)^T:
    the stiffest Ritz modes have coefficients of size Omega over a nearly dependent basis,
    and Phi^T (w w^T) Phi lets them cancel (errors of percents in some entries), where the
    rank-one form keeps each mode's own round-off."""
    from random_columns import tip_payload_column

    rng = np.random.default_rng(90 + seed)
    for _ in range(6):
        column = tip_payload_column(rng)
        if not column.supports:
            column = replace(column, supports=(Support(0.6, 40.0),))
        ritz = build_model(column).ritz
        for at, mass in ((column.masses[0].xi, True), (column.supports[0].xi, False)):
            derivative = ritz.derivative(at, mass)
            expected = _long_double_derivative(ritz, at, mass)
            for value, reference in zip(
                (derivative.stiffness, derivative.load, derivative.mass), expected
            ):
                scale = float(np.abs(reference).max())
                assert np.abs(value - reference).max() <= 1e-4 * scale, column
