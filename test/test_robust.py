"""The worst first critical load over a box of uncertain parameters (beck_monitor.engine.robust).

References: the published destabilising paradox of Beck's column (shared/REFERENCE.md),
the engine's own damped search at small damping (independent of the perturbation argument
behind the limit), and brute-force grids over each box (log-spaced in damping down to 1e-6).
"""

import dataclasses
import itertools
import json
import math
import os
import sys

import numpy as np
import pytest

from beck_monitor.core import params, strict_json
from beck_monitor.core.params import physical_ranges_from, UNCERTAINTY_PARAMETERS
from beck_monitor.engine.assessment import assess, first_instability
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import build_model, trusted_model
from beck_monitor.engine.ranges import (
    NAMES,
    ParameterRanges,
    parse_interval,
    PhysicalRanges,
    ranges_from,
)
from beck_monitor.engine.robust import vanishing_damping_limit, vehicle_worst_case, worst_case
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import critical_load, State

sys.path.insert(0, os.path.dirname(__file__))
from random_columns import random_column  # noqa: E402

BARE = Column()
TIP_MASS = Column(masses=(PointMass(1.0, 1.0),))
SUPPORTED = Column(supports=(Support(0.7, 100.0),))
PAYLOAD = Column(kappa=2.36, masses=(PointMass(0.5, 0.25),), supports=(Support(0.5, 39.27),))
RIGID_TIP = Column(supports=(Support(1.0),))
# A mass with rotary inertia near the clamp on a stiff foundation: vanishing external damping
# lowers its flutter load more than vanishing internal damping does.
EXTERNAL_PARADOX = Column(kappa=92.8, masses=(PointMass(0.232, 0.94, 0.0457),))
DAMPING = ('internal_damping', 'external_damping')


def _inf(load):
    return math.inf if load is None else load


def _critical(column):
    result = critical_load(build_model(column), 150.0)
    return (math.inf if result.critical_load is None else result.critical_load), result.mode


def _answered(column):
    """``_critical``, or the full model's answer where the answering path does not trust
    the reduced model's damped one (its check on more modes moved it): the engine's answer
    for that column."""
    if not column.damped:
        return _critical(column)  # the answering path checks damped answers only
    model, result = first_instability(column)
    if model.modes is None:
        return (math.inf if result.critical_load is None else result.critical_load), result.mode
    return _critical(column)


def _apply(column, values):
    """The box's parameters set on a column, written out here independently of robust."""
    changes = {
        k: v for k, v in values.items() if k in ('internal_damping', 'external_damping', 'kappa')
    }
    if 'mass_ratio' in values:
        changes['masses'] = (
            dataclasses.replace(column.masses[0], ratio=values['mass_ratio']),
        ) + column.masses[1:]
    if 'support_stiffness' in values:
        changes['supports'] = (
            dataclasses.replace(column.supports[0], stiffness=values['support_stiffness']),
        )
    return dataclasses.replace(column, **changes)


def _brute_force(column, ranges, count=11):
    """Smallest first critical load on a grid: damping log-spaced from 1e-6 (and 0), the
    others evenly spaced."""
    axes = []
    for name, (low, high) in ranges.items():
        if name in DAMPING:
            values = list(np.geomspace(max(low, 1e-6), high, count))
            axes.append([0.0] + values if low == 0.0 else values)
        else:
            axes.append(list(np.linspace(low, high, count)))
    best = (math.inf, None, None)
    for point in itertools.product(*axes):
        values = dict(zip(ranges, point))
        load, mode = _answered(_apply(column, values))
        if load < best[0]:
            best = (load, mode, values)
    return best


def test_beck_column_with_vanishing_internal_damping_has_the_published_worst_case():
    worst = worst_case(BARE, {'internal_damping': [0.0, 0.01]})
    # REFERENCE.md: 10.94 for gamma -> 0, 20.05 undamped.
    assert worst.critical_load == pytest.approx(10.94, abs=0.005)
    assert worst.mode is State.FLUTTER
    assert worst.limit == 'internal_damping -> 0+'
    assert worst.at == {'internal_damping': 0.0}
    assert worst.nominal_critical_load == pytest.approx(20.05, abs=0.005)
    assert worst.nominal_mode is State.FLUTTER


def test_corners_of_the_damping_box_miss_the_worst_case():
    worst = worst_case(BARE, {'internal_damping': [0.0, 0.01]})
    corners = [_critical(dataclasses.replace(BARE, internal_damping=g))[0] for g in (0.0, 0.01)]
    # 20.05 and 10.966 (REFERENCE.md: 10.97): both above the limit the box approaches.
    assert min(corners) == pytest.approx(10.966, abs=0.001)
    assert min(corners) - worst.critical_load > 0.02


@pytest.mark.parametrize(
    'column',
    [BARE, TIP_MASS, SUPPORTED, PAYLOAD, EXTERNAL_PARADOX],
    ids=['bare', 'tip-mass', 'supported', 'payload', 'external-paradox'],
)
@pytest.mark.parametrize('direction', DAMPING)
def test_vanishing_damping_limit_is_the_damped_search_at_small_damping(column, direction):
    limit = vanishing_damping_limit(column, directions=(direction,))
    damped, mode = _critical(dataclasses.replace(column, **{direction: 1e-5}))
    assert limit.critical_load == pytest.approx(damped, rel=3e-5)
    assert limit.mode is mode
    undamped, _ = _critical(column)
    assert limit.undamped_critical_load == pytest.approx(undamped, rel=1e-9)
    # A paradox lowers the load (a little, for external damping against a point mass).
    if limit.paradox:
        assert limit.direction == direction
        assert limit.critical_load < undamped * (1.0 - 1e-5)
    else:
        assert limit.critical_load == limit.undamped_critical_load


def test_external_damping_of_the_bare_column_has_no_paradox():
    # External damping is c times the mass of the bare column: every mode is damped alike.
    limit = vanishing_damping_limit(BARE, directions=('external_damping',))
    assert not limit.paradox
    assert limit.critical_load == pytest.approx(20.05, abs=0.005)


def test_limit_over_both_dampings_is_the_worse_of_the_two():
    both = vanishing_damping_limit(TIP_MASS)
    each = [vanishing_damping_limit(TIP_MASS, directions=(d,)).critical_load for d in DAMPING]
    assert both.critical_load == pytest.approx(min(each), rel=1e-12)


BOXES = [
    (
        'bare, internal x external damping',
        BARE,
        {'internal_damping': (0.0, 0.01), 'external_damping': (0.0, 2.0)},
    ),
    (
        'bare, internal damping x foundation',
        BARE,
        {'internal_damping': (0.0, 0.05), 'kappa': (0.0, 100.0)},
    ),
    (
        'tip mass, internal damping x mass',
        TIP_MASS,
        {'internal_damping': (0.0, 0.02), 'mass_ratio': (0.5, 1.5)},
    ),
    (
        'tip mass, external damping x mass',
        TIP_MASS,
        {'external_damping': (0.0, 0.5), 'mass_ratio': (0.2, 1.5)},
    ),
    (
        'supported, internal damping x support',
        SUPPORTED,
        {'internal_damping': (0.0, 0.01), 'support_stiffness': (20.0, 200.0)},
    ),
    (
        'supported, damped x support',
        Column(supports=(Support(0.8, 100.0),)),
        {'internal_damping': (1e-3, 0.05), 'support_stiffness': (50.0, 300.0)},
    ),
    (
        'tip mass damped, foundation x mass',
        dataclasses.replace(TIP_MASS, internal_damping=0.01),
        {'kappa': (0.0, 50.0), 'mass_ratio': (0.5, 1.0)},
    ),
    ('rigid tip support, internal damping', RIGID_TIP, {'internal_damping': (0.0, 0.05)}),
    (
        'fixed external damping, internal damping',
        dataclasses.replace(BARE, external_damping=0.1),
        {'internal_damping': (0.0, 0.1)},
    ),
    (
        'external paradox, internal x external damping',
        EXTERNAL_PARADOX,
        {'internal_damping': (0.0, 0.01), 'external_damping': (0.0, 1.0)},
    ),
    (
        'external paradox, internal damping beside a small external one',
        dataclasses.replace(EXTERNAL_PARADOX, external_damping=1e-4),
        {'internal_damping': (0.0, 0.01)},
    ),
]


@pytest.mark.parametrize('column, ranges', [b[1:] for b in BOXES], ids=[b[0] for b in BOXES])
def test_worst_case_agrees_with_a_brute_force_grid(column, ranges):
    worst = worst_case(column, {k: list(v) for k, v in ranges.items()})
    grid_load, grid_mode, _ = _brute_force(column, ranges)
    # Never above the grid (the damped search carries about 1e-5 of round-off at damping
    # 1e-6), and not below what a finer grid could reach.
    assert worst.critical_load <= grid_load * (1.0 + 5e-5)
    assert worst.critical_load >= grid_load * (1.0 - 2e-3)
    assert worst.mode is grid_mode
    assert set(worst.at) == set(ranges)
    for name, (low, high) in ranges.items():
        assert low <= worst.at[name] <= high
    if worst.limit is None:
        # Attained: the engine's answer at that point gives the value itself.
        attained = _answered(_apply(column, worst.at))[0]
        assert attained == pytest.approx(worst.critical_load, rel=1e-6)
    else:
        # A limit: damped columns next to the point approach it from above.
        direction = worst.limit.split()[0]
        near = _critical(_apply(column, {**worst.at, direction: 1e-5}))[0]
        assert near == pytest.approx(worst.critical_load, rel=3e-5)


def test_worst_case_over_all_five_parameters_is_not_above_a_grid():
    ranges = {
        'internal_damping': (0.0, 0.005),
        'external_damping': (0.0, 0.5),
        'kappa': (0.0, 10.0),
        'support_stiffness': (20.0, 60.0),
        'mass_ratio': (0.1, 0.5),
    }
    worst = worst_case(PAYLOAD, {k: list(v) for k, v in ranges.items()})
    grid_load, grid_mode, _ = _brute_force(PAYLOAD, ranges, count=3)
    assert grid_load * (1.0 - 2e-3) <= worst.critical_load <= grid_load * (1.0 + 5e-5)
    assert worst.mode is grid_mode
    assert worst.limit is not None and worst.limit.startswith('internal_damping -> 0+')


def test_a_sharp_minimum_between_scan_points_is_found():
    # A support at xi = 0.78 tuned so that the first two frequencies nearly meet: a small
    # follower load merges them, a narrow dip of the flutter load to about 0.82 near
    # s = 262 (the full model agrees), far from every scan point.
    column = Column(supports=(Support(0.78, 200.0),))
    worst = worst_case(column, {'support_stiffness': [50.0, 400.0]})
    dense = min(
        _critical(_apply(column, {'support_stiffness': s}))[0]
        for s in np.arange(50.0, 400.0 + 1e-9, 2.5)
    )
    assert worst.critical_load <= dense * (1.0 + 1e-6)
    assert worst.critical_load == pytest.approx(0.8167, abs=5e-4)
    assert 255.0 < worst.at['support_stiffness'] < 270.0
    assert worst.mode is State.FLUTTER


def test_damping_that_cannot_vanish_gives_an_attained_interior_minimum():
    column = dataclasses.replace(BARE, external_damping=0.1)
    worst = worst_case(column, {'internal_damping': [0.0, 0.1]})
    assert worst.limit is None
    assert 0.0 < worst.at['internal_damping'] < 0.1
    # Both ends are higher: external damping alone raises the load, internal damping
    # against a fixed external one lowers it only so far.
    ends = [_critical(dataclasses.replace(column, internal_damping=g))[0] for g in (0.0, 0.1)]
    assert worst.critical_load < min(ends) - 0.01


def test_zero_damping_beside_a_damping_that_stays_is_a_point_of_the_box():
    # Internal damping from zero beside a small fixed external one: at zero the column has
    # the external paradox alone, lower than any internal damping well above the external.
    column = dataclasses.replace(EXTERNAL_PARADOX, external_damping=1e-4)
    worst = worst_case(column, {'internal_damping': [0.0, 0.01]})
    assert worst.at == {'internal_damping': 0.0} and worst.limit is None
    assert worst.critical_load == pytest.approx(_critical(column)[0], rel=1e-9)
    external = vanishing_damping_limit(EXTERNAL_PARADOX, directions=('external_damping',))
    internal = vanishing_damping_limit(EXTERNAL_PARADOX, directions=('internal_damping',))
    assert worst.critical_load == pytest.approx(external.critical_load, rel=1e-3)
    assert external.critical_load < internal.critical_load - 5.0


def test_divergence_load_does_not_depend_on_damping():
    # A rigid support at the tip diverges at the clamped-pinned Euler load 20.19
    # (REFERENCE.md); K - p L is singular there whatever the damping.
    worst = worst_case(RIGID_TIP, {'internal_damping': [0.0, 0.05]})
    assert worst.mode is State.DIVERGENCE
    assert worst.critical_load == pytest.approx(20.19, abs=0.005)
    assert worst.critical_load == pytest.approx(worst.nominal_critical_load, rel=1e-9)
    assert worst.limit is None


def test_a_box_stable_up_to_p_max_reports_no_critical_load():
    worst = worst_case(BARE, {'internal_damping': [0.0, 0.01]}, ModelSettings(p_max=5.0))
    assert worst.critical_load is None and worst.mode is None
    assert worst.nominal_critical_load is None


def test_a_degenerate_interval_fixes_the_parameter():
    worst = worst_case(BARE, {'internal_damping': [0.01, 0.01], 'kappa': [0.0, 0.0]})
    assert worst.critical_load == pytest.approx(
        _critical(dataclasses.replace(BARE, internal_damping=0.01))[0], rel=1e-9
    )
    assert worst.limit is None
    assert worst.at == {'internal_damping': 0.01, 'kappa': 0.0}


def test_to_dict_has_the_documented_keys_and_is_strict_json():
    answer = worst_case(TIP_MASS, {'internal_damping': [0.0, 0.01]}).to_dict()
    assert set(answer) == {'critical_load', 'mode', 'at', 'limit', 'nominal_critical_load'}
    assert answer['mode'] == 'flutter'
    assert json.loads(strict_json.dumps(answer)) == answer


@pytest.mark.parametrize(
    'mapping, message',
    [
        ({'gamma': [0, 1]}, "unknown uncertain parameter 'gamma'"),
        ({'kappa': [True, 1.0]}, 'kappa bounds must be numbers'),
        ({'kappa': [0.0, math.nan]}, 'kappa bounds must be finite'),
        ({'kappa': [0.0, math.inf]}, 'kappa bounds must be finite'),
        ({'mass_ratio': [1.0, 0.5]}, 'mass_ratio must have lo <= hi'),
        ({'internal_damping': [-0.1, 0.1]}, 'internal_damping bounds must be >= 0'),
        ({'external_damping': '0:1'}, r'external_damping must be a pair \[lo, hi\]'),
        ({'support_stiffness': [1.0]}, r'support_stiffness must be a pair \[lo, hi\]'),
        ({'support_stiffness': ['1', 2]}, 'support_stiffness bounds must be numbers'),
        ([('kappa', [0, 1])], 'ranges must be a mapping'),
    ],
)
def test_bad_ranges_are_rejected_with_the_name(mapping, message):
    with pytest.raises(ValueError, match=message):
        ranges_from(mapping)


@pytest.mark.parametrize(
    'text, message',
    [
        ('0.1', 'kappa range must be LO:HI'),
        ('0:1:2', 'kappa range must be LO:HI'),
        ('a:1', 'kappa range must be LO:HI with numbers'),
        ('nan:1', 'kappa bounds must be finite'),
        ('2:1', 'kappa must have lo <= hi'),
        ('-1:1', 'kappa bounds must be >= 0'),
    ],
)
def test_command_line_ranges_are_checked(text, message):
    with pytest.raises(ValueError, match=message):
        parse_interval('kappa', text)


def test_command_line_range_reads_two_numbers():
    assert parse_interval('internal_damping', '0:1e-2') == (0.0, 0.01)
    assert parse_interval('kappa', ' 5 : 5 ') == (5.0, 5.0)


def test_empty_box_is_the_nominal_column():
    worst = worst_case(TIP_MASS, {})
    assert worst.critical_load == worst.nominal_critical_load
    assert worst.at == {} and worst.limit is None


def test_ranges_read_every_name():
    mapping = {name: [0.0, 1.0 + i] for i, name in enumerate(NAMES)}
    ranges = ranges_from(mapping)
    assert ranges.to_dict() == mapping
    assert ParameterRanges(kappa=(1, 2)).kappa == (1.0, 2.0)


def test_ranges_need_what_they_vary():
    with pytest.raises(ValueError, match='mass_ratio range needs a point mass'):
        worst_case(BARE, {'mass_ratio': [0.0, 1.0]})
    with pytest.raises(ValueError, match='support_stiffness range needs an elastic support'):
        worst_case(RIGID_TIP, {'support_stiffness': [0.0, 1.0]})
    with pytest.raises(ValueError, match='points must be an integer >= 2'):
        worst_case(BARE, {'kappa': [0.0, 1.0]}, points=1)
    with pytest.raises(ValueError, match='column must be a Column'):
        worst_case({'kappa': 1.0}, {'kappa': [0.0, 1.0]})
    with pytest.raises(ValueError, match='settings must be ModelSettings'):
        worst_case(BARE, {'kappa': [0.0, 1.0]}, {'p_max': 10.0})
    with pytest.raises(ValueError, match='directions must be a non-empty subset'):
        vanishing_damping_limit(BARE, directions=('kappa',))


def test_support_range_scales_every_elastic_support_together():
    column = Column(supports=(Support(0.4, 20.0), Support(0.8, 40.0), Support(0.6)))
    worst = worst_case(column, {'support_stiffness': [10.0, 10.0]})
    scaled = Column(supports=(Support(0.4, 10.0), Support(0.8, 20.0), Support(0.6)))
    assert worst.critical_load == pytest.approx(_critical(scaled)[0], rel=1e-9)


VEHICLE = params.vehicle_from(params.DEFAULTS)


def test_vehicle_worst_case_is_the_column_worst_case_in_newtons():
    physical = vehicle_worst_case(VEHICLE, PhysicalRanges(internal_damping_time=(0.0, 1e-3)))
    gamma = 1e-3 / VEHICLE.time_scale
    direct = worst_case(VEHICLE.column(), {'internal_damping': [0.0, gamma]})
    assert physical.result.critical_load == pytest.approx(direct.critical_load, rel=1e-12)
    assert physical.critical_thrust_n == pytest.approx(
        VEHICLE.load_to_thrust(direct.critical_load), rel=1e-12
    )
    nominal = _critical(VEHICLE.column())[0]
    assert physical.nominal_critical_thrust_n == pytest.approx(
        VEHICLE.load_to_thrust(nominal), rel=1e-12
    )
    # The paradox on the default vehicle: about half the nominal critical thrust.
    assert physical.critical_thrust_n < 0.55 * physical.nominal_critical_thrust_n
    thrust = 2.0e5
    assert physical.margin(thrust) == pytest.approx(1.0 - thrust / physical.critical_thrust_n)
    assert math.isnan(physical.margin(math.nan))
    answer = physical.to_dict(thrust)
    assert answer['critical_thrust_n'] == physical.critical_thrust_n
    assert answer['margin'] == physical.margin(thrust)
    assert answer['at_si'] == {'internal_damping_time': 0.0}
    assert physical.to_dict()['margin'] is None


def test_vehicle_ranges_in_si_map_onto_the_dimensionless_point():
    ranges = PhysicalRanges(support_stiffness=(1e5, 3e5), payload_mass=(30.0, 120.0))
    physical = vehicle_worst_case(VEHICLE, ranges)
    L, EI, m = VEHICLE.length, VEHICLE.bending_stiffness, VEHICLE.mass_per_length
    at, si = physical.result.at, physical.at_si
    assert at['support_stiffness'] == pytest.approx(si['support_stiffness'] * L**3 / EI)
    assert at['mass_ratio'] == pytest.approx(si['payload_mass'] / (m * L))
    assert 1e5 <= si['support_stiffness'] <= 3e5 and 30.0 <= si['payload_mass'] <= 120.0
    again = VEHICLE.with_payload(mass=si['payload_mass'])
    again = dataclasses.replace(again, support_stiffness=si['support_stiffness'])
    assert VEHICLE.load_to_thrust(_critical(again.column())[0]) == pytest.approx(
        physical.critical_thrust_n, rel=1e-5
    )


def test_vehicle_without_payload_or_support_takes_ranges_for_them():
    bare = dataclasses.replace(VEHICLE, payload_mass=0.0, support_stiffness=0.0)
    physical = vehicle_worst_case(
        bare, PhysicalRanges(payload_mass=(0.0, 60.0), support_stiffness=(0.0, 2e5))
    )
    assert physical.nominal_critical_thrust_n == pytest.approx(
        bare.load_to_thrust(_critical(bare.column())[0]), rel=1e-12
    )
    assert physical.critical_thrust_n <= physical.nominal_critical_thrust_n * (1.0 + 1e-4)
    rigid = dataclasses.replace(VEHICLE, support_stiffness=math.inf)
    with pytest.raises(ValueError, match='rigid'):
        vehicle_worst_case(rigid, PhysicalRanges(support_stiffness=(0.0, 1.0)))
    with pytest.raises(ValueError, match=r'payload_mass \(kg\) bounds must be >= 0'):
        PhysicalRanges(payload_mass=(-1.0, 1.0))


def test_uncertainty_parameters_come_in_si_min_max_pairs():
    names = [spec.name for spec in UNCERTAINTY_PARAMETERS]
    assert len(set(names)) == len(names) == 10
    # In the one parameter table, and no other parameter there has one of their names.
    assert set(names) <= set(params.SPECS)
    assert len(params.SPECS) == len(params.PARAMETERS)
    for low, high in zip(UNCERTAINTY_PARAMETERS[::2], UNCERTAINTY_PARAMETERS[1::2]):
        assert low.name.startswith('uncertainty.') and low.name.endswith('_min')
        assert high.name == low.name[:-4] + '_max'
        assert low.unit == high.unit and low.unit
        assert low.check(low.default) <= high.check(high.default)
        assert low.kind is float and high.kind is float


def test_uncertainty_parameters_turn_into_si_ranges():
    defaults = {spec.name: spec.default for spec in UNCERTAINTY_PARAMETERS}
    assert physical_ranges_from(defaults) == PhysicalRanges(internal_damping_time=(0.0, 1e-3))
    values = {
        **defaults,
        'uncertainty.payload_mass_min': 10.0,
        'uncertainty.payload_mass_max': 90.0,
        'uncertainty.internal_damping_time_max': 0.0,
    }
    assert physical_ranges_from(values) == PhysicalRanges(payload_mass=(10.0, 90.0))
    with pytest.raises(
        ValueError,
        match='uncertainty.external_damping_min = 5.0 N s/m\\^2 '
        'exceeds uncertainty.external_damping_max',
    ):
        physical_ranges_from({**defaults, 'uncertainty.external_damping_min': 5.0})
    with pytest.raises(ValueError, match='uncertainty.payload_mass_max must be a number'):
        physical_ranges_from({**defaults, 'uncertainty.payload_mass_max': True})


def test_worst_case_is_not_above_random_points_of_random_boxes():
    rng = np.random.default_rng(10)
    for case in range(16):
        # Every other column keeps its external damping beside the internal damping's range.
        column = random_column(rng, damped=bool(case % 2))
        kappa = (column.kappa, column.kappa + 20.0)
        ranges = {'internal_damping': (0.0, 0.01), 'kappa': kappa}
        worst = worst_case(column, {k: list(v) for k, v in ranges.items()})
        worst_load = math.inf if worst.critical_load is None else worst.critical_load
        # The nominal column (at the lower foundation) is a point of the box when undamped.
        if not column.damped:
            assert worst_load <= _inf(worst.nominal_critical_load) * (1.0 + 1e-9)
        for _ in range(5):
            point = {
                'internal_damping': 10.0 ** rng.uniform(-6.0, -2.0),
                'kappa': rng.uniform(*kappa),
            }
            load, _ = _critical(_apply(column, point))
            assert worst_load <= load * (1.0 + 5e-5), (column, point)


def test_the_nominal_of_a_damped_vehicle_is_its_answered_critical_thrust():
    # The answering path locates a damped column's answer again on more modes; the nominal
    # beside the worst case is that published answer, not the trusted model's own.
    damped = dataclasses.replace(VEHICLE, retardation_time=1e-4)
    physical = vehicle_worst_case(damped, PhysicalRanges(foundation_stiffness=(0.0, 4000.0)))
    answered = assess(damped, windows=False)
    assert answered.model.modes == 24
    assert physical.nominal_critical_thrust_n == pytest.approx(answered.critical_thrust, rel=1e-9)
    trusted = damped.load_to_thrust(_critical(damped.column())[0])
    assert abs(trusted - answered.critical_thrust) > 1e-7 * answered.critical_thrust


def test_a_winning_column_whose_damped_reduced_answer_is_not_trusted_is_answered_in_full():
    # A stiff foundation, internal damping and the payload near the tail: at every payload
    # mass of the box the damped answer of 16 modes moves beyond the agreement with 24, so
    # the answering path answers with the full model, 0.03 % below the reduced one. The
    # worst case ranks on one model but publishes the winning column's answer.
    overrides = {
        'vehicle.foundation_stiffness': 1.0e6,
        'vehicle.internal_damping_time': 5.0e-4,
        'payload.position': 5.4,
    }
    values = params.validate(overrides)
    vehicle, settings = params.vehicle_from(values), params.model_settings_from(values)
    worst = vehicle_worst_case(vehicle, PhysicalRanges(payload_mass=(59.0, 61.0)), settings)
    assert worst.at_si == {'payload_mass': 59.0}
    column = dataclasses.replace(vehicle, payload_mass=59.0).column()
    model, answer = first_instability(column, settings)
    assert model.modes is None  # the full model answers this column
    assert worst.result.critical_load == pytest.approx(answer.critical_load, rel=1e-9)
    reduced = critical_load(trusted_model(column, settings), settings.p_max)
    assert reduced.critical_load > answer.critical_load * (1.0 + 1e-4)


@pytest.mark.parametrize('retardation_time', [1e-4, 1e-3, 1e-2])
def test_a_box_holding_the_column_as_given_is_never_above_its_answer(retardation_time):
    # The answering path answers the damped column on 24 modes, the candidates are ranked on
    # 16: without the cap the worst case came out 2e-6 above the nominal answer.
    values = params.validate({'vehicle.internal_damping_time': retardation_time})
    vehicle, settings = params.vehicle_from(values), params.model_settings_from(values)
    worst = vehicle_worst_case(vehicle, PhysicalRanges(payload_mass=(60.0, 60.006)), settings)
    assert worst.result.critical_load <= worst.result.nominal_critical_load
