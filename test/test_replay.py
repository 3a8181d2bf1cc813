"""``replay``: the monitor core over a rosbag2 file of its inputs, without DDS.

The bag is a simulated flight of the default vehicle (config/monitor.yaml) whose true damping
is not the file's: accelerometers at 1.5, 4 and 6 m, 60 s at rest and 60 s at 40 % of the
true critical thrust, sampled at 200 Hz (``simulate`` and ``write_bag``). The true critical
thrust is the engine's answer for the true vehicle, an independent computation of what the
replayed identification should find.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path

import bags  # test/bags.py
import pytest

from beck_monitor.tools import replay

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'monitor.yaml'
SENSORS = (1.5, 4.0, 6.0)
# The true hull. Its external damping is larger than the 10 N s/m^2 of the identify example:
# a 60 s window pins it away from zero only then, and an interval that reaches zero keeps the
# worst case at the paradox's value (290 kN) whatever else is known.
TRUE_DAMPING = {'retardation_time': 1e-4, 'external_damping': 30.0}
# s: the sensors' clock at the record's start (a zero stamp is an unset one).
START = 1000.0
# N: the worst case over the default uncertainty box, undamped nominal (README).
PRIOR_WORST = 290e3
WINDOW = 60.0

PARAMS = """/**:
  ros__parameters:
    vibration:
      topics: ['accelerometer_0', 'accelerometer_1', 'accelerometer_2']
      positions: [1.5, 4.0, 6.0]
    identification:
      window: {window}
      period: 20.0
"""


@dataclasses.dataclass(frozen=True)
class Flight:
    bag: Path
    params: Path
    truth: float
    record: object
    folder: Path


@pytest.fixture(scope='module')
def flight(tmp_path_factory) -> Flight:
    from beck_monitor.core.params import load_params_file, model_settings_from, vehicle_from
    from beck_monitor.engine.assessment import assess
    from beck_monitor.measure.records import write_bag
    from beck_monitor.measure.simulate import Level, simulate

    folder = tmp_path_factory.mktemp('replay')
    values = load_params_file(CONFIG)
    true = dataclasses.replace(vehicle_from(values), **TRUE_DAMPING)
    truth = assess(true, model_settings_from(values), windows=False).critical_thrust
    record = simulate(
        true, [Level(0.0, 60.0), Level(0.4 * truth, 60.0)], SENSORS, rate_hz=200.0, seed=2
    )
    record = dataclasses.replace(record, time_s=record.time_s + START)
    write_bag(record, folder / 'flight')
    params = folder / 'params.yaml'
    params.write_text(PARAMS.format(window=WINDOW))
    return Flight(folder / 'flight', params, truth, record, folder)


def run(argv: list[str]) -> tuple[int, str, str]:
    from contextlib import redirect_stderr, redirect_stdout

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = replay.main(argv)
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def read_rows(path: Path) -> list[dict[str, object]]:
    with open(path, encoding='utf-8') as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        for key, value in row.items():
            if key.endswith(('_s', '_n')) or key.startswith('margin'):
                row[key] = float(value)
    return rows


@pytest.fixture(scope='module')
def timeline(flight) -> tuple[list[dict[str, object]], dict, Path]:
    out = flight.folder / 'timeline.csv'
    code, stdout, err = run(
        ['--params', str(flight.params), '--bag', str(flight.bag), '--out', str(out), '--json']
    )
    assert code == 0, err
    return read_rows(out), json.loads(stdout, parse_constant=pytest.fail), out


def test_columns_and_a_row_every_step_of_bag_time(timeline):
    rows, summary, out = timeline
    assert tuple(out.read_text().splitlines()[0].split(',')) == replay.COLUMNS
    ticks = [r['time_s'] for r in rows if r['time_s'] == round(r['time_s'], 1)]
    # 0.0 to 119.9 s, one row each (more at changes).
    assert set(ticks) == {round(0.1 * k, 1) for k in range(1200)}
    times = [r['time_s'] for r in rows]
    assert times == sorted(times)


def test_identified_critical_thrust_appears_once_the_window_is_full_near_the_truth(
    timeline, flight
):
    rows, summary, _ = timeline
    known = [k for k, r in enumerate(rows) if not math.isnan(r['critical_thrust_identified_n'])]
    assert known, 'no identification was in use'
    identified = rows[known[0] :]
    first = identified[0]['time_s']
    # The window counts sample stamps; the bag's receive times are the same clock here.
    assert WINDOW <= first < WINDOW + 0.1
    assert all(math.isnan(r['critical_thrust_identified_n']) for r in rows[: known[0]])
    assert all(r['identification'] == 'identified' for r in identified)
    assert summary['first_identified_s'] == pytest.approx(first)
    # One identification every period of stamps from the first: at 60, 80 and 100 s.
    assert summary['identifications'] == 3
    last = rows[-1]['critical_thrust_identified_n']
    assert last == pytest.approx(flight.truth, rel=0.03)
    assert all(
        r['critical_thrust_identified_n'] == pytest.approx(flight.truth, rel=0.1)
        for r in identified
    )


def test_worst_case_rises_from_the_prior_box_toward_the_truth_never_above_the_identified(
    timeline, flight
):
    rows, _, _ = timeline
    before = [
        r['critical_thrust_worst_n']
        for r in rows
        if math.isnan(r['critical_thrust_identified_n'])
        and not math.isnan(r['critical_thrust_worst_n'])
    ]
    assert before and all(w == pytest.approx(PRIOR_WORST, rel=0.01) for w in before)
    identified = [r for r in rows if not math.isnan(r['critical_thrust_identified_n'])]
    for r in identified:
        assert r['critical_thrust_worst_n'] <= r['critical_thrust_identified_n']
    last = rows[-1]['critical_thrust_worst_n']
    assert 1.5 * PRIOR_WORST < last <= flight.truth * 1.03


def test_summary_counts_every_message_of_the_bag(timeline, flight):
    from beck_monitor.measure.records import thrust_messages

    _, summary, _ = timeline
    samples = len(flight.record.time_s)
    assert summary['messages'] == {
        'thrust': len(thrust_messages(flight.record)),
        'payload': 0,
        'payload_mass': 0,
        'payload_position': 0,
        **{f'accelerometer_{i}': samples for i in range(3)},
    }
    assert summary['rejected'] == {}
    assert summary['vibration']['samples'] == 3 * samples
    assert summary['last']['state'] == 'stable'
    assert summary['last']['identification'] == 'identified'


def test_replaying_a_bag_twice_gives_the_same_timeline(timeline, flight):
    again = flight.folder / 'again.csv'
    code, _, err = run(
        ['--params', str(flight.params), '--bag', str(flight.bag), '--out', str(again)]
    )
    assert code == 0, err
    assert again.read_bytes() == timeline[2].read_bytes()


def test_a_payload_message_starts_the_identification_again(flight):
    # A shorter window, so that a second one fills after the payload: identified from 30 s,
    # the payload at 45 s, a new window from there.
    params = flight.folder / 'params30.yaml'
    params.write_text(PARAMS.format(window=30.0))
    bag = flight.folder / 'payload'
    payload_at = START + 45.0
    bags.write(bag, [('/payload', payload_at, bags.inertia(61.0, 3.0))], source=flight.bag)
    out, plot = flight.folder / 'payload.csv', flight.folder / 'payload.png'
    code, stdout, err = run(
        ['--params', str(params), '--bag', str(bag), '--out', str(out), '--plot', str(plot)]
    )
    assert code == 0, err
    assert plot.stat().st_size > 0
    rows = read_rows(out)
    known = [r['time_s'] for r in rows if not math.isnan(r['critical_thrust_identified_n'])]
    assert known[0] == pytest.approx(30.0, abs=0.1)
    # From the payload's row on (a tick at 45 s precedes it), nothing identified.
    after = [r for r in rows if r['time_s'] == 45.0][-1]
    assert math.isnan(after['critical_thrust_identified_n'])
    assert after['identification'] in ('no vibration data', 'too little data')
    assert not [t for t in known if 45.0 < t < 45.0 + 30.0]
    # The first identification after it waits for a full window of the new configuration.
    later = [t for t in known if t > 45.0]
    assert later and later[0] >= 45.0 + 30.0
    assert 'payload 1' in stdout


def test_plot_labels_a_state_and_an_identification_changing_together_apart(tmp_path, monkeypatch):
    """The first thrust makes the state stable and the first sample makes the identification
    row 'too little data', both at t = 0: their labels must not cover each other, nor the
    legend."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    params = tmp_path / 'params.yaml'
    params.write_text(PARAMS.format(window=WINDOW))
    messages = [('/thrust', 0.0, bags.float64(1e5))]
    messages += [
        (f'/accelerometer_{i}', 0.005 * k, bags.imu(START + 0.005 * k, math.sin(k), f'accel_{x}'))
        for k in range(100)
        for i, x in enumerate(SENSORS)
    ]
    bag = tmp_path / 'first'
    bags.write(bag, messages)
    out, png = tmp_path / 'first.csv', tmp_path / 'first.png'
    # plot closes its figure once written; kept open here to measure what it drew.
    figures = []
    monkeypatch.setattr(plt, 'close', figures.append)
    code, _, err = run(
        ['--params', str(params), '--bag', str(bag), '--out', str(out), '--plot', str(png)]
    )
    monkeypatch.undo()
    assert code == 0, err
    assert png.stat().st_size > 0
    rows = read_rows(out)
    assert [(r['state'], r['identification']) for r in rows if r['time_s'] == 0.0] == [
        ('unknown', 'no vibration data'),
        ('stable', 'no vibration data'),
        ('stable', 'too little data'),
    ]
    (figure,) = figures
    try:
        figure.canvas.draw()
        (axes,) = figure.axes
        renderer = figure.canvas.get_renderer()
        labels = {text.get_text(): text.get_window_extent(renderer) for text in axes.texts}
        assert set(labels) == {'stable', 'too little data'}
        assert not labels['stable'].overlaps(labels['too little data'])
        frame = axes.get_legend().get_window_extent(renderer)
        assert not any(extent.overlaps(frame) for extent in labels.values())
    finally:
        plt.close(figure)


# -- bad input --------------------------------------------------------------------------------


def _small_bag(path: Path, prefix: str = '') -> Path:
    """Half a second of thrust (one not finite) and two payloads (one off the hull): no
    deferred work falls due (it waits for the configuration to hold a diagnostics period)."""
    messages = [(f'{prefix}/thrust', 0.01 * k, bags.float64(1e5)) for k in range(50)]
    messages.append((f'{prefix}/thrust', 0.205, bags.float64(math.nan)))
    messages.append((f'{prefix}/payload_mass', 0.1, bags.float64(80.0)))
    messages.append((f'{prefix}/payload_position', 0.3, bags.float64(10.0)))
    messages.append(('/chatter', 0.2, bags.text('hello')))
    bags.write(path, messages)
    return path


def test_inputs_under_a_namespace_rejections_and_ignored_topics(tmp_path):
    bag = _small_bag(tmp_path / 'v1', '/v1')
    code, _, err = run(['--params', str(CONFIG), '--bag', str(bag)])
    assert code == 2 and err.count('\n') == 1
    assert "holds none of the monitor's inputs under the namespace /" in err
    assert '/v1/thrust' in err
    code, stdout, err = run(
        ['--params', str(CONFIG), '--bag', str(bag), '--namespace', '/v1', '--json']
    )
    assert code == 0, err
    summary = json.loads(stdout, parse_constant=pytest.fail)
    assert summary['messages']['thrust'] == 51
    assert summary['rejected']['thrust']['count'] == 1
    assert 'not finite' in summary['rejected']['thrust']['reasons'][0]
    assert summary['rejected']['payload_position']['count'] == 1
    assert summary['ignored_topics'] == {
        '/chatter': {'type': 'std_msgs/msg/String', 'messages': 1}
    }
    assert summary['last']['thrust_n'] == 1e5
    assert summary['last']['state'] == 'stable'
    assert summary['last']['identification'] == 'off'


@pytest.mark.parametrize(
    'case, message',
    [
        ('missing bag', 'cannot read --bag'),
        ('file as bag', 'cannot read --bag'),
        ('not a bag', 'cannot read the bag'),
        ('not a bag', 'no metadata.yaml in it'),
        ('no inputs', "holds none of the monitor's inputs"),
        ('missing params', 'cannot read parameter file'),
        ('bad params', 'vibration.positions must give one position per vibration.topics'),
        ('bad every', '--every must be > 0'),
        ('bad out', '--out must name a .csv file'),
        ('bad plot', '--plot directory'),
        ('bad namespace', '--namespace must be a ROS namespace'),
        ('params twice', '--params given twice ('),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, case, message):
    good_bag = _small_bag(tmp_path / 'small')
    chatter = tmp_path / 'chatter'
    bags.write(chatter, [('/chatter', 0.0, bags.text('x'))])
    (tmp_path / 'empty_dir').mkdir()
    bad_params = tmp_path / 'bad.yaml'
    bad_params.write_text(
        '/**:\n  ros__parameters:\n    vibration:\n      topics: [a, b]\n      positions: [1.0]\n'
    )
    argv = {
        'missing bag': ['--params', str(CONFIG), '--bag', str(tmp_path / 'nothing')],
        'file as bag': ['--params', str(CONFIG), '--bag', str(CONFIG)],
        'not a bag': ['--params', str(CONFIG), '--bag', str(tmp_path / 'empty_dir')],
        'no inputs': ['--params', str(CONFIG), '--bag', str(chatter)],
        'missing params': ['--params', str(tmp_path / 'no.yaml'), '--bag', str(good_bag)],
        'bad params': ['--params', str(bad_params), '--bag', str(good_bag)],
        'bad every': ['--params', str(CONFIG), '--bag', str(good_bag), '--every', '0'],
        'bad out': ['--params', str(CONFIG), '--bag', str(good_bag), '--out', 'x.txt'],
        'bad plot': ['--params', str(CONFIG), '--bag', str(good_bag), '--plot', '/no/p.png'],
        'bad namespace': ['--params', str(CONFIG), '--bag', str(good_bag), '--namespace', '1x'],
        'params twice': ['--params', str(CONFIG), '--bag', str(good_bag), '--params', 'b.yaml'],
    }[case]
    code, stdout, err = run(argv)
    assert code == 2
    assert err.startswith('replay: error: ') and err.count('\n') == 1, err
    assert message in err
    assert 'Traceback' not in err
