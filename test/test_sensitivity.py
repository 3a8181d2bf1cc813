"""Sensitivities of the first critical load: equal to finite differences where smooth, refused
at a flutter/divergence switch or a jump."""

from __future__ import annotations

from dataclasses import replace
import json
import math
import os
from pathlib import Path
import sys

import numpy as np
import pytest

from beck_monitor.core.params import load_params_file, ModelSettings, vehicle_from
from beck_monitor.engine.assessment import assess
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import build_model, trusted_model
from beck_monitor.engine.sensitivity import (
    attached_column,
    column_sensitivities,
    difference,
    Evaluation,
    sensitivities,
    Units,
)
from beck_monitor.engine.stability import critical_load, stability_windows, State

sys.path.insert(0, os.path.dirname(__file__))
import exact_column as ec  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'monitor.yaml'
FAST = ModelSettings(elements=40, modes=12, p_max=60.0)
# A payload sitting on its support, as the source paper models the lumped mass.
PAYLOAD = Column(masses=(PointMass(0.5, 1.0),), supports=(Support(0.5, 100.0),))


def _load(column: Column, settings: ModelSettings = FAST) -> float:
    model = trusted_model(column, settings)
    return stability_windows(model, settings.p_max).critical_load


def _carried(column: Column, xi: float) -> Column:
    """``column`` with its first mass, and the supports under it, moved to ``xi``."""
    anchor = column.masses[0].xi
    return replace(
        column,
        masses=(replace(column.masses[0], xi=xi),) + column.masses[1:],
        supports=tuple(replace(s, xi=xi) if s.xi == anchor else s for s in column.supports),
    )


def _central(function, x: float, h: float) -> float:
    return (function(x + h) - function(x - h)) / (2.0 * h)


def test_column_sensitivities_equal_finite_differences_of_the_engine():
    result = column_sensitivities(PAYLOAD, FAST)
    assert result.mode is State.FLUTTER and not result.to_dict()['reasons']
    # A step 3x the module's keeps its truncation error below 1e-4 relative on this case.
    h = 3e-3
    expected = {
        'd_critical_load_d_position': _central(lambda xi: _load(_carried(PAYLOAD, xi)), 0.5, h),
        'd_critical_load_d_mass_ratio': _central(
            lambda mu: _load(replace(PAYLOAD, masses=(PointMass(0.5, mu),))), 1.0, h
        ),
        'd_critical_load_d_support_stiffness': _central(
            lambda s: _load(replace(PAYLOAD, supports=(Support(0.5, s),))), 100.0, 100.0 * h
        ),
    }
    for key, value in expected.items():
        assert getattr(result, key).value == pytest.approx(value, rel=1e-3), key


def test_vehicle_sensitivities_equal_finite_differences_of_the_critical_thrust():
    vehicle = vehicle_from(load_params_file(CONFIG))
    result = sensitivities(vehicle, FAST)

    def thrust(**payload: float) -> float:
        return assess(vehicle.with_payload(**payload), FAST).critical_thrust

    by_mass = _central(lambda m: thrust(mass=m), vehicle.payload_mass, 1.0)
    by_position = _central(lambda x: thrust(position=x), vehicle.payload_position, 0.03)
    assert result.d_critical_thrust_d_payload_mass.value == pytest.approx(by_mass, rel=2e-3)
    assert result.d_critical_thrust_d_payload_position.value == pytest.approx(
        by_position, rel=2e-3
    )
    assert result.d_critical_thrust_d_support_stiffness.value is not None
    answer = json.loads(json.dumps(result.to_dict()))
    assert answer['d_critical_thrust_d_payload_position'] == pytest.approx(by_position, rel=2e-3)
    assert answer['critical_thrust_n'] == pytest.approx(
        assess(vehicle, FAST).critical_thrust, rel=1e-6
    )


def test_rotary_inertia_alone_still_has_a_position_sensitivity():
    vehicle = replace(
        vehicle_from(load_params_file(CONFIG)),
        payload_mass=0.0,
        payload_rotary_inertia=30.0,
        support_stiffness=0.0,
    )
    result = sensitivities(vehicle, FAST)
    by_position = _central(
        lambda x: assess(vehicle.with_payload(position=x), FAST).critical_thrust,
        vehicle.payload_position,
        0.03,
    )
    assert abs(by_position) > 100.0
    assert result.d_critical_thrust_d_payload_position.value == pytest.approx(
        by_position, rel=5e-3
    )


def _switch(column_at, low: float, high: float, settings: ModelSettings) -> float:
    """A position where the first instability changes type, found by a sweep and bisection."""

    def mode(xi: float) -> State | None:
        model = trusted_model(column_at(xi), settings)
        return critical_load(model, settings.p_max).mode

    steps = 10
    points = [low + (high - low) * i / steps for i in range(steps + 1)]
    modes = [mode(x) for x in points]
    i = next(i for i in range(steps) if modes[i] != modes[i + 1])
    a, b, mode_a = points[i], points[i + 1], modes[i]
    while b - a > 1e-4:
        mid = 0.5 * (a + b)
        if mode(mid) == mode_a:
            a = mid
        else:
            b = mid
    return 0.5 * (a + b)


def test_position_sensitivity_is_refused_at_the_flutter_divergence_switch():
    settings = replace(FAST, p_max=100.0)

    def rigid(xi: float) -> Column:
        return Column(supports=(Support(xi),))

    xi = _switch(rigid, 0.4, 0.6, settings)
    result = column_sensitivities(rigid(xi), settings)
    derivative = result.d_critical_load_d_position
    assert derivative.value is None
    assert 'switches from flutter to divergence' in derivative.reason
    # Away from the switch the same sweep is smooth.
    assert column_sensitivities(rigid(xi - 0.05), settings).d_critical_load_d_position.value > 0


def test_vehicle_hint_names_the_switch_when_the_payload_sits_on_it():
    vehicle = vehicle_from(load_params_file(CONFIG))

    def at(x: float) -> Column:
        return vehicle.with_payload(position=x * vehicle.length).column()

    x = _switch(at, 5.0 / 6.0, 1.0, FAST) * vehicle.length
    result = sensitivities(vehicle.with_payload(position=x), FAST)
    assert result.d_critical_thrust_d_payload_position.value is None
    assert result.to_dict()['d_critical_thrust_d_payload_position'] is None
    reason = result.to_dict()['reasons']['d_critical_thrust_d_payload_position']
    assert 'switches' in reason
    assert 'no slope in payload position' in result.hint()
    # The interval the difference looked at, in metres about the payload (the column's is in
    # xi): 1e-3 of the hull's length on either side.
    low, high = (float(word) for word in reason.split(' = ')[1].split(' m')[0].split(' and '))
    assert low == pytest.approx(x - 0.006, abs=1e-5) and high == pytest.approx(x + 0.006, abs=1e-5)


def test_the_vehicle_derivatives_are_the_column_ones_through_the_scales():
    vehicle = vehicle_from(load_params_file(CONFIG))
    result = sensitivities(vehicle, FAST)
    column = column_sensitivities(vehicle.column(), FAST)
    L, EI, m = vehicle.length, vehicle.bending_stiffness, vehicle.mass_per_length
    load = EI / L**2
    assert result.critical_thrust == column.critical_load * load
    pairs = [
        ('payload_mass', 'mass_ratio', load / (m * L)),
        ('payload_position', 'position', load / L),
        ('support_stiffness', 'support_stiffness', load * L**3 / EI),
    ]
    for si, dimensionless, factor in pairs:
        value = getattr(column, f'd_critical_load_d_{dimensionless}').value * factor
        assert getattr(result, f'd_critical_thrust_d_{si}').value == pytest.approx(
            value, rel=1e-12
        )


def _exact_one_sided(column, change, h: float, near: Evaluation) -> float:
    """d p / d x at x = 0 from the exact column, by the second-order one-sided difference."""

    def onset(x: float) -> float:
        p, omega = near.load, near.frequency
        return ec.flutter_onset(change(column, x), p - 0.05, p + 0.05, 0.9 * omega, 1.1 * omega)[0]

    f = [onset(k * h) for k in range(3)]
    return (-3.0 * f[0] + 4.0 * f[1] - f[2]) / (2.0 * h)


@pytest.mark.parametrize('modes', [None, 16])
def test_derivatives_from_zero_payload_and_zero_support_match_the_exact_column(modes):
    # No payload and no support: the derivatives at zero mass and zero stiffness are those
    # with a zero payload and a zero support in place, off the element nodes, each point of
    # the difference on the basis (reduced) or mesh (full) that holds them.
    vehicle = replace(
        vehicle_from(load_params_file(CONFIG)),
        payload_mass=0.0,
        payload_position=3.1,
        support_stiffness=0.0,
        support_follows_payload=False,
        support_position=4.3,
    )
    settings = replace(FAST, modes=modes)
    result = sensitivities(vehicle, settings)
    assert result.critical_thrust == pytest.approx(assess(vehicle, settings).critical_thrust)
    column = attached_column(vehicle)
    assert column.masses[0].ratio == 0.0 and column.supports[0].stiffness == 0.0
    near = result.dimensionless
    here = Evaluation(
        near.critical_load,
        near.mode,
        critical_load(trusted_model(column, settings), 60.0).frequency,
    )
    scales = vehicle.scales

    def with_mass(c: Column, mu: float) -> Column:
        return replace(c, masses=(replace(c.masses[0], ratio=mu),))

    def with_support(c: Column, s: float) -> Column:
        return replace(c, supports=(replace(c.supports[0], stiffness=s),))

    by_mass = _exact_one_sided(column, with_mass, 1e-3, here) * scales.load * scales.payload_mass
    by_stiffness = (
        _exact_one_sided(column, with_support, 1e-2, here) * scales.load * scales.support_stiffness
    )
    # The full model is the exact column to its discretisation; the reduced one to its
    # truncation, larger on the mass derivative.
    mass_tolerance, stiffness_tolerance = (1e-5, 2e-5) if modes is None else (1e-3, 1e-4)
    assert result.d_critical_thrust_d_payload_mass.value == pytest.approx(
        by_mass, rel=mass_tolerance
    )
    assert result.d_critical_thrust_d_support_stiffness.value == pytest.approx(
        by_stiffness, rel=stiffness_tolerance
    )
    # Nothing physical sits at the payload position: moving it changes nothing.
    assert result.d_critical_thrust_d_payload_position.value == 0.0


def test_a_support_that_does_not_follow_stays_when_the_payload_moves_over_it():
    vehicle = replace(
        vehicle_from(load_params_file(CONFIG)), support_follows_payload=False, support_position=3.0
    )
    assert vehicle.column() == vehicle_from(load_params_file(CONFIG)).column()
    result = sensitivities(vehicle, FAST)
    by_position = _central(
        lambda x: assess(vehicle.with_payload(position=x), FAST).critical_thrust,
        vehicle.payload_position,
        0.03,
    )
    assert result.d_critical_thrust_d_payload_position.value == pytest.approx(
        by_position, rel=2e-3
    )
    carried = sensitivities(replace(vehicle, support_follows_payload=True), FAST)
    assert abs(carried.d_critical_thrust_d_payload_position.value - by_position) > 0.1 * abs(
        by_position
    )


def test_position_sensitivity_is_refused_where_another_flutter_branch_takes_over():
    def supported(xi: float) -> Column:
        return Column(supports=(Support(xi, 500.0),))

    def onset(xi: float):
        model = trusted_model(supported(xi), FAST)
        return critical_load(model, FAST.p_max).frequency

    # The flutter frequency jumps (about 23.6 to 29) between 0.54 and 0.56; both are flutter.
    a, b = 0.54, 0.56
    low = onset(a)
    assert onset(b) > low + 3.0
    while b - a > 1e-4:
        mid = 0.5 * (a + b)
        if onset(mid) < low + 3.0:
            a = mid
        else:
            b = mid
    result = column_sensitivities(supported(0.5 * (a + b)), FAST)
    assert result.mode is State.FLUTTER
    assert result.d_critical_load_d_position.value is None
    assert result.d_critical_load_d_position.reason.startswith(('another pair', 'the first'))


def test_a_jump_of_one_kind_is_refused_and_a_smooth_extremum_is_not():
    def step(x: float):
        return Evaluation(10.0 + x + (1.0 if x > 0.0 else 0.0), State.FLUTTER)

    def summit(x: float):
        return Evaluation(10.0 - 50.0 * x * x, State.FLUTTER, 11.0 + x)

    jump = difference(step, 0.0, 1e-3, name='xi')
    assert jump.value is None and 'jump' in jump.reason
    top = difference(summit, 0.0, 1e-3, name='xi')
    assert top.value == pytest.approx(0.0, abs=1e-9)


def test_a_refusal_read_in_other_units_converts_every_number_it_quotes():
    def step(x: float):
        return Evaluation(10.0 + x + (1.0 if x > 0.5 else 0.0), State.FLUTTER, 4.0)

    def branches(x: float):
        return Evaluation(10.0 + x, State.FLUTTER, 4.0 + (1.0 if x > 0.0 else 0.0))

    # Metres per xi 6, newtons per p 1000, hertz per Omega 0.5.
    metres = Units('payload position', ' m', 6.0, 1000.0, ' N/m', 0.5, ' Hz')
    jump = difference(step, 0.5, 1e-3, name='xi').in_units(metres)
    assert jump.value is None and jump.step == 0.0
    assert jump.reason == (
        'the first critical load has a kink or a jump between payload position = 2.994 and '
        '3.006 m (one-sided slopes 166.7 and 1.668e+05 N/m)'
    )
    flutter = difference(branches, 0.0, 1e-3, name='xi').in_units(metres)
    assert flutter.reason.endswith('(frequency 2 to 2.5 Hz)')
    slope = difference(lambda x: Evaluation(2.0 * x, State.DIVERGENCE), 0.5, 1e-3)
    assert slope.in_units(metres).value == pytest.approx(2.0 * 1000.0 / 6.0)
    assert slope.in_units(metres).step == pytest.approx(6e-3)


def test_one_sided_difference_at_the_end_of_the_range():
    def cubic(x: float):
        return Evaluation(1.0 + x + x * x, State.DIVERGENCE)

    assert difference(cubic, 0.0, 1e-3, lower=0.0).value == pytest.approx(1.0, abs=1e-5)
    assert difference(cubic, 1.0, 1e-3, upper=1.0).value == pytest.approx(3.0, abs=1e-5)


BESIDE_A_SUPPORT = Column(masses=(PointMass(0.78, 1.4),), supports=(Support(0.88, 200.0),))
CARRIED = (Support(0.68, 150.0), Support(0.8))


@pytest.mark.parametrize(
    'column, follow',
    [
        (BESIDE_A_SUPPORT, True),
        (Column(masses=(PointMass(0.68, 0.65),), supports=(Support(0.8),)), True),
        # What moves with the mass carries no stiffness: a support of 0 under it, or one
        # that does not follow it.
        (
            Column(masses=(PointMass(0.68, 0.65),), supports=(Support(0.68, 0.0), Support(0.8))),
            True,
        ),
        (Column(masses=(PointMass(0.68, 0.65),), supports=CARRIED), False),
        (replace(BESIDE_A_SUPPORT, masses=(PointMass(0.78, 1.4, 0.03),)), True),
        (replace(BESIDE_A_SUPPORT, internal_damping=0.005, external_damping=0.5), True),
    ],
)
def test_a_divergence_load_does_not_move_with_the_payloads_inertia(column, follow):
    # Divergence is static, det(K - p L) = 0 holds no mass: its load moves neither with a
    # point mass nor with where a mass that carries no stiffness sits, damped or not. The
    # reduced model's own differences move by about 0.15 per unit of xi (its Ritz basis
    # follows the mass); the full model's, an independent reference, are within 1e-3 of 0.
    result = column_sensitivities(column, FAST, supports_follow=follow)
    assert result.mode is State.DIVERGENCE
    assert result.d_critical_load_d_mass_ratio.value == 0.0
    assert result.d_critical_load_d_position.value == 0.0
    mass, h = column.masses[0], 1e-3

    def full(changed: PointMass) -> float:
        found = critical_load(build_model(replace(column, masses=(changed,)), 40, None), 60.0)
        assert found.mode is State.DIVERGENCE
        return found.critical_load

    for field in ('ratio', 'xi'):
        x = getattr(mass, field)
        slope = _central(lambda v: full(replace(mass, **{field: v})), x, h)
        assert abs(slope) < 1e-3, field


def test_a_divergence_load_moves_with_a_support_that_moves_with_the_payload():
    # What moves there has a stiffness: the position derivative is the support's.
    column = Column(masses=(PointMass(0.68, 0.65),), supports=CARRIED)
    result = column_sensitivities(column, FAST)
    assert result.mode is State.DIVERGENCE
    assert result.d_critical_load_d_mass_ratio.value == 0.0
    expected = _central(lambda xi: _load(_carried(column, xi)), 0.68, 1e-3)
    assert abs(expected) > 50.0
    assert result.d_critical_load_d_position.value == pytest.approx(expected, rel=1e-3)


def test_the_hint_says_a_divergence_does_not_move_with_a_payload_that_carries_no_support():
    vehicle = replace(
        vehicle_from(load_params_file(CONFIG)),
        payload_position=4.08,
        support_follows_payload=False,
        support_position=4.8,
        support_stiffness=math.inf,
    )
    result = sensitivities(vehicle, FAST)
    assert result.to_dict()['d_critical_thrust_d_payload_mass'] == 0.0
    assert result.to_dict()['d_critical_thrust_d_payload_position'] == 0.0
    assert result.hint() == (
        'moving the payload does not change the critical thrust to first order; '
        'adding payload mass does not change it to first order.'
    )


def test_rigid_support_and_stable_column_have_no_derivative():
    rigid = column_sensitivities(Column(supports=(Support(0.3),)), FAST)
    assert rigid.d_critical_load_d_support_stiffness.value is None
    assert 'rigid' in rigid.d_critical_load_d_support_stiffness.reason
    assert rigid.d_critical_load_d_mass_ratio.reason == 'the column has no point mass'
    stable = column_sensitivities(PAYLOAD, replace(FAST, p_max=10.0))
    assert stable.critical_load is None
    assert all(value is None for key, value in stable.to_dict().items() if key.startswith('d_'))


def test_hint_is_one_plain_sentence_with_units():
    vehicle = vehicle_from(load_params_file(CONFIG))
    hint = sensitivities(vehicle, FAST).hint()
    assert hint.startswith('moving the payload 0.1 m ')
    assert ' kN' in hint or ' N' in hint
    assert hint.endswith('.') and hint.count('.') <= 3


def _reference_slopes(
    column: Column, settings: ModelSettings, followed: bool = False
) -> dict[str, float]:
    """Central differences of whole first-instability searches at a tight tolerance, where
    both one-sided slopes agree (the derivative exists there): an independent check. With
    ``followed``, of the first boundary followed by Newton's method onto the models rebuilt
    either side instead (no eigenvalue derivative, no derivative of the matrices), far less
    noisy than a damped search."""
    from beck_monitor.engine.assessment import first_instability
    from beck_monitor.engine.model import build_model
    from beck_monitor.engine.stability import boundary_slopes, follow_boundary

    model, first = first_instability(column, settings, tolerance=1e-10)
    boundary = boundary_slopes(model, first.critical_load, State.STABLE, first.mode, (), 1e-10)

    def load(c: Column) -> tuple[float | None, State | None]:
        if followed:
            found = follow_boundary(build_model(c, model.elements, model.modes), boundary, 1e-10)
            return (None, None) if found is None else (found[0], first.mode)
        result = first_instability(c, settings, tolerance=1e-10)[1]
        return result.critical_load, result.mode

    here = (boundary.load, first.mode) if followed else load(column)
    out = {}
    mass = column.masses[0] if column.masses else None
    support = column.supports[0] if column.supports else None
    variables = []
    if mass is not None:
        variables.append(
            (
                'd_critical_load_d_mass_ratio',
                lambda mu: replace(column, masses=(replace(mass, ratio=mu),) + column.masses[1:]),
                mass.ratio,
                max(mass.ratio, 1.0),
            )
        )
    if support is not None and not support.rigid:
        variables.append(
            (
                'd_critical_load_d_support_stiffness',
                lambda s: replace(
                    column, supports=(replace(support, stiffness=s),) + column.supports[1:]
                ),
                support.stiffness,
                max(support.stiffness, 10.0),
            )
        )
    for key, build, x, scale in variables:
        h = 1e-3 * scale
        if x - h < 0.0:
            continue
        (low, m0), (high, m1) = load(build(x - h)), load(build(x + h))
        if low is None or high is None or {m0, m1} != {here[1]}:
            continue
        left, right = (here[0] - low) / h, (high - here[0]) / h
        if abs(left - right) > 0.01 * max(abs(left), abs(right), 1e-3):
            continue
        out[key] = 0.5 * (left + right)
    return out


@pytest.mark.parametrize('damped', [False, True])
def test_eigenvalue_derivatives_equal_differences_of_whole_searches(damped):
    # Random masses and supports (seeded): flutter and divergence first, reduced models;
    # the mass ratio and support stiffness derivatives come from eigenvalue derivatives at
    # the boundary, the reference from whole searches either side.
    import numpy as np
    from random_columns import random_column

    rng = np.random.default_rng(7)
    compared = {State.FLUTTER: 0, State.DIVERGENCE: 0}
    for _ in range(12):
        column = random_column(rng, damped=damped)
        result = column_sensitivities(column, FAST)
        if result.critical_load is None:
            continue
        # A damped search's load carries noise of about 1e-6 of it (the growth rate bends
        # where a pair meets), which a step of 1e-3 turns into a few % of the slope; a damped
        # reduced model rebuilt a step away moves by as much on some BLAS kernels (a rigid
        # support's constraint with a mass), 0.5 % of the slope.
        noise = (2e-3 if damped else 1e-5) * max(1.0, result.critical_load)
        close = 1e-2 if damped else 1e-3
        floor = 1e-5 * max(1.0, result.critical_load)
        searched = _reference_slopes(column, FAST)
        for key, expected in _reference_slopes(column, FAST, followed=True).items():
            value = getattr(result, key).value
            if value is None:
                continue
            assert value == pytest.approx(expected, rel=close, abs=floor), (column, key)
            if key in searched:
                assert value == pytest.approx(searched[key], rel=2e-3, abs=noise), (column, key)
            compared[result.mode] += 1
    assert compared[State.FLUTTER] >= 3
    assert damped or compared[State.DIVERGENCE] >= 2


def test_sensitivities_from_the_windows_first_boundary_equal_their_own_search():
    from beck_monitor.engine.assessment import all_windows, answering_model

    model = answering_model(PAYLOAD, FAST)
    answered = (model, all_windows(model, FAST.p_max))
    given = column_sensitivities(PAYLOAD, FAST, answered=answered)
    own = column_sensitivities(PAYLOAD, FAST)
    assert given.critical_load == pytest.approx(own.critical_load, rel=1e-9)
    for key in type(own)._KEYS:
        assert getattr(given, key).value == pytest.approx(getattr(own, key).value, rel=1e-6)


def _position_columns(damped: bool) -> list[Column]:
    import numpy as np
    from random_columns import random_column, tip_payload_column

    rng = np.random.default_rng(11 if damped else 3)
    tips = [tip_payload_column(rng, damped) for _ in range(6)]
    # Masses anywhere, a spring under the payload or beside it, two masses (divided
    # differences of their static shapes): those without a rigid support or a rotary
    # inertia, which the eigenvalue derivative leaves to the followed difference.
    others = [
        c
        for c in (random_column(rng, damped) for _ in range(60))
        if c.masses
        and not any(s.rigid for s in c.supports)
        and all(m.rotary == 0.0 for m in c.masses)
    ]
    on_spring = [replace(c, supports=(Support(c.masses[0].xi, 40.0),)) for c in tips[:2]]
    return tips + on_spring + others[:8]


@pytest.mark.parametrize('damped', [False, True])
def test_position_eigenvalue_derivative_equals_the_difference_of_rebuilt_models(damped):
    # The reduced model's basis moves with the payload (its static shape sits under it):
    # the derivative of the matrices on the moving basis is the rebuilt models' slope,
    # to the difference's own error (1e-6, and O(h) times the jump of curvature where the
    # payload crosses an element node).
    from beck_monitor.engine.assessment import first_instability
    from beck_monitor.engine.model import build_model, position_derivative
    from beck_monitor.engine.stability import boundary_slopes, follow_boundary

    settings = replace(FAST, modes=16, p_max=150.0)
    compared = 0
    for column in _position_columns(damped):
        model, first = first_instability(column, settings, tolerance=1e-10)
        if first.critical_load is None or model.modes is None:
            # Stable, or a damped reduction that the full model answers for.
            continue
        xi = column.masses[0].xi
        moving = position_derivative(model, xi)
        assert moving is not None, column
        boundary = boundary_slopes(
            model, first.critical_load, State.STABLE, first.mode, (moving.derivative,), 1e-10
        )
        if boundary is None:
            continue

        def moved(x: float) -> float | None:
            c = replace(
                column,
                masses=tuple(replace(m, xi=x) if m.xi == xi else m for m in column.masses),
                supports=tuple(replace(s, xi=x) if s.xi == xi else s for s in column.supports),
            )
            found = follow_boundary(build_model(c, model.elements, model.modes), boundary, 1e-10)
            return None if found is None else found[0]

        h = 1e-3
        if xi + h > 1.0:
            loads = [moved(xi - 2.0 * h), moved(xi - h), boundary.load]
            if None in loads:
                continue
            expected = (loads[0] - 4.0 * loads[1] + 3.0 * loads[2]) / (2.0 * h)
        else:
            low, high = moved(xi - h), moved(xi + h)
            if low is None or high is None:
                continue
            expected = (high - low) / (2.0 * h)
        floor = 1e-4 * max(1.0, boundary.load)
        assert boundary.slopes[0] == pytest.approx(expected, rel=3e-4, abs=floor), column
        compared += 1
    assert compared >= 10


def test_model_on_the_moved_basis_has_the_rebuilt_models_boundary():
    from beck_monitor.engine.model import build_model, position_derivative

    column = Column(masses=(PointMass(0.93, 1.1),), supports=(Support(0.4, 30.0),))
    model = build_model(column, 40, 16)
    moving = position_derivative(model, 0.93)
    for step in (-2e-3, 1e-3, 4e-3):
        rebuilt = build_model(replace(column, masses=(PointMass(0.93 + step, 1.1),)), 40, 16)
        expected = critical_load(rebuilt, tolerance=1e-10).critical_load
        on_moved = critical_load(moving.model_at(step), tolerance=1e-10).critical_load
        # Both are Ritz models of the moved column, on bases that differ to second order.
        assert on_moved == pytest.approx(expected, rel=2e-5)
        assert abs(on_moved - expected) < 0.1 * abs(expected - critical_load(model).critical_load)


def test_position_derivative_needs_no_rebuilt_model_where_it_is_written_out(monkeypatch):
    from beck_monitor.engine import sensitivity

    column = Column(masses=(PointMass(0.97, 0.9),), supports=(Support(0.6, 20.0),))
    settings = replace(FAST, modes=16, p_max=150.0)
    expected = column_sensitivities(column, settings).d_critical_load_d_position.value

    def refused(*args, **kwargs):
        raise AssertionError('a model was rebuilt')

    monkeypatch.setattr(sensitivity, 'build_model', refused)
    value = column_sensitivities(column, settings).d_critical_load_d_position.value
    assert value == expected and value < 0.0


@pytest.mark.parametrize(
    'column',
    [
        Column(masses=(PointMass(0.7, 1.0, 0.02),)),
        Column(masses=(PointMass(0.7, 1.0),), supports=(Support(0.3),)),
        Column(masses=(PointMass(0.7, 1.0),), supports=(Support(0.7),)),
    ],
    ids=['rotary inertia', 'rigid support elsewhere', 'rigid support under it'],
)
def test_position_derivative_is_left_to_the_difference_where_not_written_out(column):
    from beck_monitor.engine.model import build_model, position_derivative

    assert position_derivative(build_model(column, 40, 16), 0.7) is None
    assert position_derivative(build_model(column, 40, None), 0.7) is None
    # The followed difference still answers.
    assert column_sensitivities(column, FAST).d_critical_load_d_position.value is not None


# Columns whose first instability comes close to another below it (seeded random ones).
NEAR_MISSES = [
    (
        Column(
            masses=(PointMass(0.87363, 1.53248, 0.02181),), supports=(Support(0.75060, 291.25),)
        ),
        (31.6, 31.9),
    ),
    (
        Column(
            kappa=32.083,
            masses=(PointMass(0.68660, 1.95043, 0.02558), PointMass(0.18326, 1.79108, 0.02182)),
        ),
        (1.06,),
    ),
    (
        Column(
            kappa=45.252,
            masses=(PointMass(0.36389, 0.93023, 0.00858), PointMass(0.45348, 1.85519)),
            supports=(Support(0.55918, 190.88),),
        ),
        (2.97,),
    ),
]


@pytest.mark.parametrize('column, expected', NEAR_MISSES)
def test_near_misses_come_from_the_searchs_own_samples(column, expected, monkeypatch):
    """Below the first boundary the search has sampled the first instability's grid: the
    near misses come from those samples and one eigenvalue problem of their own (the end
    sample just below the boundary, as on their own grid), where a grid of their own finds
    them too (each within a step's tenth)."""
    from beck_monitor.engine import stability
    from beck_monitor.engine.model import build_model
    from beck_monitor.engine.stability import near_misses

    model = build_model(column)
    result = critical_load(model, 150.0)
    own = near_misses(model, result.critical_load)
    calls = []
    sample = stability._Sampler.sample

    def counted(self, loads):
        calls.append(np.asarray(loads).tolist())
        return sample(self, loads)

    with monkeypatch.context() as patch:
        patch.setattr(stability._Sampler, 'sample', counted)
        found = near_misses(model, result.critical_load, samples=result.samples)
    assert calls == [[result.critical_load * (1.0 - 1e-4)]]
    assert sorted(own) == pytest.approx(expected, abs=0.4)
    assert sorted(found) == pytest.approx(expected, abs=0.4)


def test_near_misses_do_not_depend_on_where_the_searchs_samples_fell():
    """The dips are scaled by each slot's largest magnitude below the boundary, where the
    slots grow: from the search's samples (which stop up to a step short of the boundary)
    and from a grid of their own, which ends just below it, the same near misses are found
    on most random columns (each within a step of one of the other's). Without the end
    sample, the samples' smaller scale let most dips pass unseen."""
    from beck_monitor.engine.model import reduced_model
    from beck_monitor.engine.stability import near_misses

    rng = np.random.default_rng(2)
    with_any = agree = 0
    for _ in range(300):
        masses = tuple(
            PointMass(float(rng.uniform(0.1, 1.0)), float(10 ** rng.uniform(-1, 2)))
            for _ in range(rng.integers(0, 3))
        )
        supports = tuple(
            Support(float(rng.uniform(0.1, 1.0)), float(10 ** rng.uniform(0, 3.5)))
            for _ in range(rng.integers(0, 3))
        )
        column = Column(kappa=float(rng.uniform(0, 60)), masses=masses, supports=supports)
        model = reduced_model(column, 20, 16)
        result = critical_load(model, 150.0)
        if result.critical_load is None or result.samples is None:
            continue
        own = near_misses(model, result.critical_load)
        found = near_misses(model, result.critical_load, samples=result.samples)
        if not (own or found):
            continue
        with_any += 1
        step = result.critical_load / max(4, math.ceil(result.critical_load / 4.0))
        agree += all(any(abs(x - y) <= step for y in found) for x in own) and all(
            any(abs(x - y) <= step for x in own) for y in found
        )
    assert with_any >= 30
    assert agree >= 0.7 * with_any


def test_near_misses_sample_their_own_grid_below_a_low_first_boundary():
    """A first boundary within a few grid steps of p = 0 leaves fewer samples below it than
    the near misses' grid of at least four steps: that grid is sampled then."""
    from beck_monitor.engine.model import build_model
    from beck_monitor.engine.stability import _Sampler, near_misses

    # Bolotin's destabilising internal damping: the first flutter near p = 11.
    model = build_model(Column(internal_damping=0.01))
    result = critical_load(model, 150.0)
    assert result.critical_load < 12.0 and len(result.samples.loads) < 4
    calls = []
    sample = _Sampler.sample

    def counted(self, loads):
        calls.append(len(loads))
        return sample(self, loads)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(_Sampler, 'sample', counted)
        near_misses(model, result.critical_load, samples=result.samples)
    assert calls == [5]
