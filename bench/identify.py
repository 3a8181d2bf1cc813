"""Identification from vibration: speed of one 300 s record and accuracy on random vehicles.

Usage: ``python bench/identify.py [--quick] [--vehicles N] [--cache DIR]``. Random vehicles
cover the paradox region (internal damping time 1e-5 to 1e-3 s, log-uniform; external
damping 0 to 1000 N s/m^2; payload 20 to 100 kg anywhere on the hull) on the default hull;
each is
simulated at 200 Hz with three accelerometers and 5 % noise, 300 s per thrust level, at 0,
35, 50, 60 and 70 % of its true critical thrust. ``--cache DIR`` keeps the simulated
records (about ten seconds each) for a second run. The band's calibration over more records
is bench/identify_calibration.py.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import math
from pathlib import Path
import pickle
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from beck_monitor.core.params import load_params_file, vehicle_from  # noqa: E402
from beck_monitor.engine.assessment import assess  # noqa: E402
from beck_monitor.measure.identification import identify_record  # noqa: E402
from beck_monitor.measure.simulate import Level, simulate  # noqa: E402

SENSORS = (1.5, 4.0, 6.0)
FRACTIONS = (0.0, 0.35, 0.5, 0.6, 0.7)
# Modes below this damping ratio are 'lightly damped' in the frequency figure.
LIGHT = 0.05


def _speed(nominal) -> None:
    truth = replace(nominal, retardation_time=1e-4, external_damping=10.0)
    record = simulate(truth, [Level(2.0e5, 300.0)], SENSORS, seed=1)
    identify_record(nominal, record, worst_case=False)  # caches and imports
    times, worst = [], []
    for _ in range(3):
        start = time.perf_counter()
        identify_record(nominal, record, worst_case=False)
        times.append(time.perf_counter() - start)
        start = time.perf_counter()
        identify_record(nominal, record)
        worst.append(time.perf_counter() - start)
    print(
        f'identify + update, 300 s x 3 channels at 200 Hz: {min(times):.2f} s '
        f'(best of 3; with the worst case over the intervals {min(worst):.2f} s)'
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='3 vehicles')
    parser.add_argument('--vehicles', type=int, default=None, help='how many (default 12)')
    parser.add_argument('--cache', type=Path, default=None, help='keep the records here')
    args = parser.parse_args(argv)
    count = args.vehicles if args.vehicles is not None else 3 if args.quick else 12
    print('== identification from vibration (bench/identify.py)')
    with threadpool_limits(limits=1, user_api='blas'):
        nominal = vehicle_from(load_params_file(ROOT / 'config' / 'monitor.yaml'))
        _speed(nominal)
        rng = np.random.default_rng(2024)
        rows = []
        for k in range(count):
            tau = 10.0 ** rng.uniform(-5.0, -3.0)
            c = rng.uniform(0.0, 1000.0)
            truth = replace(
                nominal,
                retardation_time=tau,
                external_damping=c,
                payload_mass=rng.uniform(20.0, 100.0),
                payload_position=rng.uniform(0.0, nominal.length),
            )
            critical = assess(truth, windows=False).critical_thrust
            levels = [Level(f * critical, 300.0) for f in FRACTIONS]
            path = None if args.cache is None else args.cache / f'rec{k}.pkl'
            if path is not None and path.exists():
                with open(path, 'rb') as handle:
                    record = pickle.load(handle)
            else:
                record = simulate(truth, levels, SENSORS, seed=k)
                if path is not None:
                    with open(path, 'wb') as handle:
                        pickle.dump(record, handle)
            prior = replace(truth, retardation_time=0.0, external_damping=0.0)
            result = identify_record(prior, record)
            errors, light = [], []
            from beck_monitor.measure.hull import hull_matrices, reduced_hull

            hull = reduced_hull(hull_matrices(truth, SENSORS))
            for s in result.segments:
                model = hull.modes(s.thrust_n, tau, c)
                for j, m in enumerate(s.identified.modes):
                    error = abs(m.frequency_hz / model.natural_hz[j] - 1.0)
                    errors.append(error)
                    # A broad resonance (heavy damping) is located less sharply.
                    if model.damping_ratio[j] < LIGHT:
                        light.append(error)
            e = result.extrapolation
            high = math.inf if e.high is None else e.high
            inside = e.value is not None and e.low <= critical <= high
            rows.append(
                (
                    float(np.nanmax(errors)) if np.isfinite(errors).any() else math.nan,
                    float(np.nanmax(light)) if np.isfinite(light).any() else math.nan,
                    result.critical_thrust_n / critical - 1.0,
                    result.worst_thrust_n / critical,
                    (e.value / critical - 1.0) if e.value is not None else math.nan,
                    inside,
                )
            )
            print(
                f'  tau {tau:.2e} s, c {c:6.1f}: critical {critical / 1e3:7.1f} kN, updated '
                f'{rows[-1][2]:+.2%}, worst {rows[-1][3]:.1%} of true, extrapolated '
                + (
                    f'{e.kind} {rows[-1][4]:+.1%} (band holds truth: {inside})'
                    if e.value
                    else f'none ({e.reason[:60]})'
                )
            )
        a = np.array(rows, dtype=float)
        print(f'vehicles: {count}')
        print(
            'frequency error, worst over modes and levels: '
            f'median {np.nanmedian(a[:, 0]):.3%}, max {np.nanmax(a[:, 0]):.3%} '
            f'(modes not found left out); over modes with damping ratio below {LIGHT:g}: '
            f'median {np.nanmedian(a[:, 1]):.3%}, max {np.nanmax(a[:, 1]):.3%}'
        )
        a = a[:, [0, 2, 3, 4, 5]]
        err = np.abs(a[:, 1])
        print(f'updated critical thrust error: median {np.median(err):.2%}, max {np.max(err):.2%}')
        below = np.mean(a[:, 2] <= 1.0 + 1e-9)
        print(
            f'worst case at or below truth: {below:.0%}; median {np.median(a[:, 2]):.1%} of truth'
        )
        found = np.isfinite(a[:, 3])
        line = f'extrapolated: {found.sum()} of {count}'
        if found.any():
            line += (
                f'; median error {np.median(np.abs(a[found, 3])):.1%}, max '
                f'{np.max(np.abs(a[found, 3])):.1%}, band holds truth in '
                f'{np.mean(a[found, 4]):.0%}'
            )
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
