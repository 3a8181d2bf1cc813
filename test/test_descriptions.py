"""Column, vehicle and parameter descriptions: conversions, and errors that name the field."""

from __future__ import annotations

import math
import re

import pytest

from beck_monitor.core import params
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.vehicle import Vehicle

HULL = dict(length=6.0, bending_stiffness=1.1e6, mass_per_length=40.0)


@pytest.mark.parametrize(
    'build, field',
    [
        (lambda: PointMass(math.nan, 1.0), 'mass position'),
        (lambda: PointMass(1.2, 1.0), 'mass position'),
        (lambda: PointMass(-0.1, 1.0), 'mass position'),
        (lambda: PointMass(0.5, -1.0), 'mass ratio'),
        (lambda: PointMass(0.5, math.inf), 'mass ratio'),
        (lambda: PointMass(0.5, 1.0, -0.1), 'rotary inertia ratio'),
        (lambda: Support(0.5, -3.0), 'support stiffness'),
        (lambda: Support(0.5, math.nan), 'support stiffness'),
        (lambda: Support(0.5, 'soft'), 'support stiffness'),
        (lambda: Support(1.5), 'support position'),
        (lambda: Column(kappa=-1.0), 'kappa'),
        (lambda: Column(kappa=math.inf), 'kappa'),
        (lambda: Column(internal_damping=math.nan), 'internal_damping'),
        (lambda: Column(external_damping=-2.0), 'external_damping'),
        (lambda: Column(masses=((0.5, 1.0),)), 'masses'),
        (lambda: Column(supports=(0.5,)), 'supports'),
    ],
)
def test_invalid_column_raises_naming_the_field(build, field):
    with pytest.raises(ValueError, match=field):
        build()


def test_rigid_support_accepts_inf_or_the_word():
    assert Support(0.5, 'rigid').rigid and Support(0.5, math.inf).rigid
    assert not Support(0.5, 10.0).rigid


@pytest.mark.parametrize(
    'field, value',
    [
        ('length', 0.0),
        ('length', math.nan),
        ('bending_stiffness', -1.0),
        ('mass_per_length', math.inf),
        ('foundation_stiffness', -1.0),
        ('retardation_time', math.nan),
        ('external_damping', -1.0),
        ('payload_mass', -5.0),
        ('payload_mass', math.nan),
        ('payload_rotary_inertia', -1.0),
        ('payload_position', -0.1),
        ('payload_position', 6.5),
        ('support_position', 7.0),
        ('support_stiffness', -1.0),
        ('support_stiffness', math.nan),
    ],
)
def test_invalid_vehicle_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        Vehicle(**{**HULL, field: value})


def test_payload_off_the_hull_says_so():
    with pytest.raises(ValueError, match='off the hull'):
        Vehicle(**HULL).with_payload(position=9.0)


def test_vehicle_converts_to_the_dimensionless_column_of_eq_7():
    vehicle = Vehicle(
        **HULL,
        foundation_stiffness=2000.0,
        retardation_time=1e-3,
        external_damping=50.0,
        payload_mass=60.0,
        payload_position=4.5,
        payload_rotary_inertia=3.0,
        support_stiffness=2e5,
        support_follows_payload=True,
    )
    column = vehicle.column()
    L, EI, m = 6.0, 1.1e6, 40.0
    assert column.kappa == pytest.approx(2000.0 * L**4 / EI)
    assert column.internal_damping == pytest.approx(1e-3 / (L**2 * math.sqrt(m / EI)))
    assert column.external_damping == pytest.approx(50.0 * L**2 / math.sqrt(m * EI))
    (mass,), (support,) = column.masses, column.supports
    assert (mass.xi, mass.ratio, mass.rotary) == pytest.approx(
        (0.75, 60.0 / (m * L), 3.0 / (m * L**3))
    )
    assert (support.xi, support.stiffness) == pytest.approx((0.75, 2e5 * L**3 / EI))
    assert vehicle.load_to_thrust(20.0) == pytest.approx(20.0 * EI / L**2)
    assert vehicle.thrust_to_load(vehicle.load_to_thrust(3.0)) == pytest.approx(3.0)
    assert vehicle.frequency_to_hz(11.0) == pytest.approx(
        11.0 / (2 * math.pi * L**2 * math.sqrt(m / EI))
    )


def test_support_stays_put_unless_it_follows_the_payload():
    vehicle = Vehicle(
        **HULL,
        payload_mass=60.0,
        payload_position=4.5,
        support_stiffness=2e5,
        support_position=1.5,
    )
    assert vehicle.column().supports[0].xi == pytest.approx(0.25)
    assert Vehicle(**HULL).column().supports == ()


@pytest.mark.parametrize(
    'name, value, word',
    [
        ('vehicle.length', -1.0, 'vehicle.length must be >='),
        ('vehicle.length', math.nan, 'vehicle.length must be finite'),
        ('vehicle.length', 'long', 'vehicle.length must be a number'),
        ('model.elements', 2.5, 'model.elements must be an integer'),
        ('model.modes', 1000, 'model.modes must be <='),
        ('support.rigid', 1, 'support.rigid must be true or false'),
        ('payload.position', 7.0, 'payload.position 7.0 m is off the hull'),
        (
            {'support.follows_payload': False, 'support.position': 6.5},
            None,
            'support.position 6.5 m is off the hull',
        ),
        ('colour', 1.0, "unknown parameter 'colour'"),
    ],
)
def test_invalid_parameter_raises_naming_it(name, value, word):
    values = name if isinstance(name, dict) else {name: value}
    with pytest.raises(ValueError, match=re.escape(word)):
        params.validate(values)


def test_more_modes_than_degrees_of_freedom_are_refused():
    with pytest.raises(ValueError, match='model.modes must be <= 2 \\* model.elements = 10'):
        params.validate({'model.elements': 5, 'model.modes': 16})
    assert params.validate({'model.elements': 5, 'model.modes': 0})['model.modes'] == 0


def test_integer_for_a_double_parameter_is_taken_as_a_double():
    values = params.validate({'vehicle.length': 7})
    assert values['vehicle.length'] == 7.0 and isinstance(values['vehicle.length'], float)


def test_parameter_file_errors_are_specific(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('beck_monitor: [1, 2]\n')
    with pytest.raises(ValueError, match='ros__parameters'):
        params.load_params_file(bad)
    bad.write_text('other_node:\n  ros__parameters: {}\n')
    with pytest.raises(ValueError, match="no section for 'beck_monitor'"):
        params.load_params_file(bad)
    bad.write_text('beck_monitor: {ros__parameters: {vehicle: {length: -2.0}}}\n')
    with pytest.raises(ValueError, match='vehicle.length'):
        params.load_params_file(bad)
    bad.write_text('beck_monitor: {ros__parameters: [\n')
    with pytest.raises(ValueError, match='not valid YAML'):
        params.load_params_file(bad)
