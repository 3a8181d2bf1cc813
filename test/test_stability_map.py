"""The stability maps: their data equal the engine's, their pictures are real pictures."""

from __future__ import annotations

import csv
from dataclasses import replace
import io
import math
import os
from pathlib import Path

import numpy as np
import pytest

from beck_monitor.core.params import load_params_file, ModelSettings, vehicle_from
from beck_monitor.engine.assessment import answering_model, assess
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import trusted_model
from beck_monitor.engine.stability import stability_windows
from beck_monitor.tools.maps.sweeps import (
    critical_load_curves,
    Family,
    paradox_curves,
    progress_bar,
    rasterise,
    stability_chart,
)
from beck_monitor.tools.stability_map import main

CONFIG = Path(__file__).resolve().parent.parent / 'config' / 'monitor.yaml'
FAST = ModelSettings(elements=40, modes=12, p_max=60.0)
FAST_ARGS = ['--modes', '12', '--p-max', '60', '--quiet']


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline='') as handle:
        return list(csv.DictReader(handle))


def _first_instability(column: Column, settings: ModelSettings = FAST):
    # The window search (a search of its own) on the model the engine answers with.
    result = stability_windows(answering_model(column, settings), settings.p_max)
    return result.critical_load, result.mode


def test_curves_csv_holds_the_engines_first_critical_loads(tmp_path):
    png = tmp_path / 'curves.png'
    assert (
        main(
            [
                'curves',
                '--values',
                '100,rigid',
                '--range',
                '0.3',
                '0.9',
                '--count',
                '4',
                '--workers',
                '1',
                '--output',
                str(png),
                *FAST_ARGS,
            ]
        )
        == 0
    )
    rows = _rows(png.with_suffix('.csv'))
    assert len(rows) == 8
    for row in rows[::3]:
        stiffness = float(row['support_stiffness'])
        column = Column(supports=(Support(float(row['xi']), stiffness),))
        load, mode = _first_instability(column)
        if load is None:
            assert row['critical_load'] == '' and row['mode'] == 'stable'
        else:
            assert float(row['critical_load']) == pytest.approx(load, rel=1e-6)
            assert row['mode'] == mode.value


def test_chart_csv_holds_the_engines_states(tmp_path):
    png = tmp_path / 'chart.png'
    assert (
        main(
            [
                'chart',
                '--sweep',
                'mass',
                '--values',
                '1',
                '--range',
                '0.6',
                '1.0',
                '--count',
                '3',
                '--loads',
                '30',
                '--workers',
                '1',
                '--output',
                str(png),
                *FAST_ARGS,
            ]
        )
        == 0
    )
    rows = _rows(png.with_suffix('.csv'))
    assert len(rows) == 3 * 30
    results = {}
    for row in rows[::7]:
        xi = float(row['xi'])
        if xi not in results:
            model = trusted_model(Column(masses=(PointMass(xi, 1.0),)), ModelSettings(40, 12))
            results[xi] = stability_windows(model, 60.0)
        assert row['state'] == results[xi].state_at(float(row['load'])).value


def test_rasterise_matches_state_at_on_and_between_boundaries():
    model = trusted_model(Column(masses=(PointMass(1.0, 1.0),)), ModelSettings(40, 12))
    result = stability_windows(model, 60.0)
    edges = [w.end for w in result.windows]
    near = [e * (1.0 + d) for e in edges for d in (-1e-9, 1e-9)]
    loads = np.array(sorted(edges + near + list(np.linspace(-1.0, 70.0, 57))))
    names = ('stable', 'flutter', 'divergence')
    assert [names[c] for c in rasterise(result.windows, loads)] == [
        result.state_at(p).value for p in loads
    ]


@pytest.mark.parametrize('kind', ['curves', 'chart', 'paradox'])
def test_picture_has_the_asked_size_and_is_not_blank(tmp_path, kind):
    image = pytest.importorskip('matplotlib.image')
    png = tmp_path / f'{kind}.png'
    value = '1' if kind == 'paradox' else '200'
    args = [
        kind,
        '--values',
        value,
        '--count',
        '3',
        '--loads',
        '10',
        '--size',
        '640x420',
        '--workers',
        '1',
        '--output',
        str(png),
        *FAST_ARGS,
    ]
    assert main(args) == 0
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    pixels = image.imread(png)
    assert pixels.shape[:2] == (420, 640)
    grey = pixels[..., :3].mean(axis=2)
    assert grey.std() > 0.05
    # Ink covers a real part of the picture, not a stray line.
    assert np.mean(grey < 0.9) > 0.02


def test_two_workers_give_the_same_data_as_one():
    family = Family('support', settings=FAST)
    positions = np.linspace(0.5, 1.0, 4)
    one = critical_load_curves(family, positions, [200.0, math.inf], workers=1)
    two = critical_load_curves(family, positions, [200.0, math.inf], workers=2)
    np.testing.assert_array_equal(one.loads, two.loads)
    np.testing.assert_array_equal(one.modes, two.modes)
    chart_one = stability_chart(family, positions, 200.0, 20, workers=1)
    chart_two = stability_chart(family, positions, 200.0, 20, workers=2)
    np.testing.assert_array_equal(chart_one.states, chart_two.states)
    assert chart_one.windows == chart_two.windows


def test_physical_curves_give_the_vehicles_critical_thrust(tmp_path):
    png = tmp_path / 'physical.png'
    assert (
        main(
            [
                'curves',
                '--params',
                str(CONFIG),
                '--values',
                '2e5',
                '--range',
                '4',
                '6',
                '--count',
                '3',
                '--workers',
                '1',
                '--output',
                str(png),
                *FAST_ARGS,
            ]
        )
        == 0
    )
    rows = _rows(png.with_suffix('.csv'))
    vehicle = vehicle_from(load_params_file(CONFIG))
    row = rows[1]
    moved = vehicle.with_payload(position=float(row['payload_position_m']))
    expected = assess(moved, FAST)
    assert float(row['critical_thrust_n']) == pytest.approx(expected.critical_thrust, rel=1e-6)
    assert row['mode'] == expected.mode.value


@pytest.mark.parametrize('sweep', ['mass', 'support'])
def test_titles_give_each_quantity_its_own_unit(sweep):
    vehicle = replace(vehicle_from(load_params_file(CONFIG)), support_stiffness=2.0e5)
    family = Family(sweep, vehicle=vehicle)
    setting = family.setting_text()
    if sweep == 'mass':
        # The vehicle's support is a stiffness, whatever is swept.
        assert 'support 200 kN/m' in setting and 'kg at' not in setting, setting
        assert family.subject(120.0) == 'payload of 120 kg moved along the hull'
    else:
        assert f'payload {vehicle.payload_mass:g} kg' in setting, setting
        assert 'support 200 kN/m' in family.subject(2.0e5)


def test_progress_bar_appears_only_for_slow_sweeps():
    stream = io.StringIO()
    with progress_bar(3, 'quick', stream, delay=10.0) as bar:
        bar.update(3)
    assert stream.getvalue() == ''
    with progress_bar(3, 'slow', stream, delay=0.0) as bar:
        bar.update(3)
    assert 'slow' in stream.getvalue()


def test_paradox_shows_the_published_jump_at_zero_internal_damping(tmp_path):
    png = tmp_path / 'paradox.png'
    assert (
        main(
            [
                'paradox',
                '--values',
                '0,10',
                '--range',
                '1e-6',
                '0.01',
                '--count',
                '3',
                '--workers',
                '1',
                '--output',
                str(png),
                '--quiet',
            ]
        )
        == 0
    )
    rows = _rows(png.with_suffix('.csv'))
    assert len(rows) == 2 * 4
    load = {
        (float(r['external_damping']), float(r['internal_damping'])): float(r['critical_load'])
        for r in rows
    }
    # REFERENCE.md: Beck's column 20.05 undamped, 10.94 as gamma -> 0+, 10.97 at 0.01; an
    # external damping of 10 alone raises it to about 24.3.
    assert load[0.0, 0.0] == pytest.approx(20.05, abs=0.01)
    assert load[0.0, 1e-6] == pytest.approx(10.94, abs=0.01)
    assert load[0.0, 0.01] == pytest.approx(10.97, abs=0.01)
    assert load[10.0, 0.0] == pytest.approx(24.3, abs=0.1)
    assert {r['mode'] for r in rows} == {'flutter'}


def test_paradox_curves_are_the_engines_critical_loads():
    settings = ModelSettings(elements=40, modes=12, p_max=60.0)
    curves = paradox_curves([1e-3, 0.05], [0.5], settings=settings)
    for j, gamma in enumerate(curves.gammas):
        column = Column(internal_damping=gamma, external_damping=0.5)
        load, mode = _first_instability(column, settings)
        # The first-instability search and the window search locate it to 1e-6 each.
        assert curves.loads[0, j] == pytest.approx(load, rel=2e-6)
        assert curves.modes[0, j] == mode.value
    load, _ = _first_instability(Column(external_damping=0.5), settings)
    assert curves.undamped_loads[0] == pytest.approx(load, rel=2e-6)


@pytest.mark.parametrize(
    'args, message',
    [
        (['chart', '--values', '1,2'], 'one value'),
        (['curves', '--sweep', 'mass', '--values', 'rigid'], 'cannot be rigid'),
        (['curves', '--range', '0.5', '1.5'], '--range'),
        (['curves', '--values', 'soft'], '--values'),
    ],
)
def test_bad_arguments_exit_with_one_line(capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        main(args + ['--quiet'])
    assert exit_info.value.code == 2
    error = capsys.readouterr().err
    assert message in error and error.count('\n') == 1


@pytest.mark.parametrize(
    'args, message',
    [
        (['curves', '--modes', '999'], '--modes must be an integer from 1 to 48'),
        (['curves', '--elements', '100000'], '--elements must be an integer from 2 to 100'),
        (['curves', '--values', '1e308'], "beyond 1e+09; use 'rigid'"),
        (['curves', '--values', ','.join(['1'] * 11)], 'at most 10 values'),
        (['curves', '--count', '400', '--values', '1,2,3,4,5,6'], 'at most 2000'),
        (['chart', '--size', '100000x100000'], '--size must be from 200x150 to 4000x4000'),
        (['chart', '--loads', '100000000'], '--loads must be an integer from 2 to 2000'),
        (['chart', '--count', '100000'], '--count must be an integer from 2 to 400'),
        (['chart', '--p-max', '1e6'], '--p-max must be <= 1000'),
        (['chart', '--modes', 'full', '--elements', '100', '--p-max', '1000'], 'case too large'),
        # 0 is the full model, as in the parameter file: refused for its size, not its count.
        (['chart', '--modes', '0', '--elements', '100', '--p-max', '1000'], 'case too large'),
        (['curves', '--modes=-1'], "--modes must be an integer from 1 to 48, or 0 or 'full'"),
        (['chart', '--kappa', 'nan'], '--kappa must be finite'),
        (['paradox', '--range', '0', '1'], '--range (internal damping)'),
        (['paradox', '--params', str(CONFIG)], 'paradox is dimensionless'),
        (['curves', '--workers', '0'], '--workers must be an integer from 1 to 256'),
    ],
)
def test_oversized_arguments_are_refused_with_one_line(capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        main(args + ['--quiet'])
    assert exit_info.value.code == 2
    error = capsys.readouterr().err
    assert message in error and error.count('\n') == 1


@pytest.mark.parametrize(
    'output, message',
    [
        ('', 'empty name'),
        ('{tmp}', 'must name a .png file'),
        ('{tmp}/dir.png', 'is a directory'),
        ('{tmp}/missing/map.png', 'does not exist'),
        ('{tmp}/locked/map.png', 'is not writable'),
    ],
)
def test_output_is_checked_before_any_computation(tmp_path, capsys, monkeypatch, output, message):
    (tmp_path / 'dir.png').mkdir()
    locked = tmp_path / 'locked'
    locked.mkdir()
    locked.chmod(0o500)
    # root may write anywhere: the directory reads as locked, as it is for anyone else.
    real_access = os.access
    monkeypatch.setattr(
        os, 'access', lambda path, mode: real_access(path, mode) and (Path(path) != locked)
    )
    computed = []
    monkeypatch.setattr(
        'beck_monitor.tools.stability_map.critical_load_curves', lambda *a, **k: computed.append(a)
    )
    with pytest.raises(SystemExit) as exit_info:
        main(['curves', '--quiet', '-o', output.format(tmp=tmp_path)])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert computed == []
