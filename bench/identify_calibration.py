"""Is the extrapolated critical thrust's band honest? Coverage on many simulated records.

Usage: ``python bench/identify_calibration.py [--vehicles N] [--seed S] [--noise X]
[--cache DIR] [--spread]``.

Calibration: N random vehicles (default 40, seed 77) over the paradox region (internal
damping time 1e-5 to 1e-3 s log-uniform, external damping 0 to 1000 N s/m^2, payload 20 to
100 kg anywhere on the default hull; drawn with seed S, default 77), each simulated once
(200 Hz, accelerometers at 1.5, 4 and 6 m, noise X of each channel's RMS, default 0.05, 300 s
at 0, 35, 50, 60 and 70 % of its true critical thrust) and identified from zero prior
damping. It prints the identified natural frequencies' errors against the true vehicle's
(lightly and heavily damped modes apart), how often an extrapolation is given, its error,
and how often its nominal 90 % band (5-95 %) holds the true critical thrust.

``--spread``: the scatter of each level's flutter margin over eight independent records
(seeds) of one vehicle against the jackknife's deviation within one record (a ratio near 1:
the jackknife neither under- nor overstates it).

Simulating a record costs about ten seconds; ``--cache DIR`` keeps them (noise-free; the
noise is added at each run) for a second run.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import math
from pathlib import Path
import pickle
import sys

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from beck_monitor.core.params import load_params_file, vehicle_from  # noqa: E402
from beck_monitor.engine.assessment import assess  # noqa: E402
from beck_monitor.measure import margin  # noqa: E402
from beck_monitor.measure.hull import hull_matrices, reduced_hull  # noqa: E402
from beck_monitor.measure.identification import identify_record  # noqa: E402
from beck_monitor.measure.simulate import Level, simulate  # noqa: E402

SENSORS = (1.5, 4.0, 6.0)
FRACTIONS = (0.0, 0.35, 0.5, 0.6, 0.7)
# Classes of true damping ratio in the frequency figures.
DAMPING_CLASSES = ((-1.0, 0.05), (0.05, 0.3), (0.3, 1.0))
# A frequency error above this is listed with the mode (a wrong pole, not a scatter).
GROSS = 0.2


def _vehicles(seed: int, count: int) -> list:
    nominal = vehicle_from(load_params_file(ROOT / 'config' / 'monitor.yaml'))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        tau = 10.0 ** rng.uniform(-5.0, -3.0)
        c = rng.uniform(0.0, 1000.0)
        out.append(
            replace(
                nominal,
                retardation_time=tau,
                external_damping=c,
                payload_mass=rng.uniform(20.0, 100.0),
                payload_position=rng.uniform(0.0, nominal.length),
            )
        )
    return out


def _record(name: str, vehicle, seed: int, cache: Path | None, noise: float = 0.05):
    """(vehicle, true critical thrust, mode, record), the noise-free record simulated or from
    the cache, then sensor noise of ``noise`` times each channel's RMS added (drawn from
    ``seed``, so the levels of noise of one study share the response)."""
    path = None if cache is None else cache / f'{name}.pkl'
    if path is not None and path.exists():
        with open(path, 'rb') as handle:
            entry = pickle.load(handle)
    else:
        truth = assess(vehicle, windows=False)
        levels = [Level(f * truth.critical_thrust, 300.0) for f in FRACTIONS]
        record = simulate(vehicle, levels, SENSORS, seed=seed, noise=0.0)
        entry = (vehicle, truth.critical_thrust, truth.mode.value, record)
        if path is not None:
            with open(path, 'wb') as handle:
                pickle.dump(entry, handle)
    vehicle, critical, mode, record = entry
    rms = np.sqrt(np.mean(record.accel**2, axis=0))
    rng = np.random.default_rng([seed, 1])
    accel = record.accel + noise * rms * rng.standard_normal(record.accel.shape)
    return vehicle, critical, mode, replace(record, accel=accel)


def _identify(vehicle, record):
    prior = replace(vehicle, retardation_time=0.0, external_damping=0.0)
    return identify_record(prior, record, worst_case=False)


def _frequency_errors(vehicle, result) -> list[tuple[float, float]]:
    """(true damping ratio, relative error of the natural frequency, NaN when not found) of
    each mode and segment, against the true vehicle's complex eigenvalues."""
    hull = reduced_hull(hull_matrices(vehicle, SENSORS))
    out = []
    for s in result.segments:
        if s.identified is None:
            continue
        truth = hull.modes(s.thrust_n, vehicle.retardation_time, vehicle.external_damping)
        for j, m in enumerate(s.identified.modes):
            error = m.frequency_hz / truth.natural_hz[j] - 1.0
            out.append((float(truth.damping_ratio[j]), error))
            if abs(error) > GROSS:
                print(
                    f'     mode {j + 1} at {s.thrust_n:.4g} N: {m.frequency_hz:.4g} Hz '
                    f'(damping ratio {m.damping_ratio:.3f}, MAC {m.mac:.3f}) for the true '
                    f'{truth.natural_hz[j]:.4g} Hz ({truth.damping_ratio[j]:.3f})'
                )
    return out


def _frequency_table(errors: list[tuple[float, float]]) -> None:
    e = np.array(errors, dtype=float).reshape(-1, 2)
    for low, high in DAMPING_CLASSES:
        inside = (e[:, 0] >= low) & (e[:, 0] < high)
        err = np.abs(e[inside, 1])
        found = np.isfinite(err)
        if not inside.any():
            continue
        print(
            f'frequency error, damping ratio {low:g} to {high:g}: {inside.sum()} modes, found '
            f'{found.sum()}; median {np.median(err[found]) if found.any() else math.nan:.2%}, '
            f'90 % {np.quantile(err[found], 0.9) if found.any() else math.nan:.2%}, max '
            f'{np.max(err[found]) if found.any() else math.nan:.2%}; within 0.5 %: '
            f'{np.mean(err[found] <= 0.005) if found.any() else math.nan:.0%}'
        )


def calibration(count: int, cache: Path | None, seed: int = 77, noise: float = 0.05) -> None:
    rows, reasons, errors = [], {}, []
    for k, vehicle in enumerate(_vehicles(seed, count)):
        _, critical, mode, record = _record(f'cal{k}', vehicle, 1000 * seed + k, cache, noise)
        result = _identify(vehicle, record)
        errors += _frequency_errors(vehicle, result)
        e = result.extrapolation
        if e.value is None:
            reasons[e.code] = reasons.get(e.code, 0) + 1
            print(f'  {k:2d} {mode:10s} none ({e.reason})')
            continue
        high = math.inf if e.high is None else e.high
        inside = e.low <= critical <= high
        rows.append((e.value / critical - 1.0, inside, (high - e.low) / critical))
        print(
            f'  {k:2d} {mode:10s} {e.kind:10s} {rows[-1][0]:+.1%} band '
            f'{e.low / critical - 1.0:+.1%} to {high / critical - 1.0:+.1%} '
            f'(Birge {e.birge_ratio:.2f}) {"holds" if inside else "MISSES"} the truth'
        )
    a = np.array(rows, dtype=float).reshape(-1, 3)
    print(f'vehicles: {count} (seed {seed}, noise {noise:g}); extrapolation given for {len(a)}')
    _frequency_table(errors)
    if len(a):
        closed = np.isfinite(a[:, 2])
        print(
            f'error: median {np.median(np.abs(a[:, 0])):.1%}, max {np.max(np.abs(a[:, 0])):.1%};'
            f' band open upwards for {int((~closed).sum())}; closed band width median '
            f'{np.median(a[closed, 2]) if closed.any() else math.nan:.1%} of the truth'
        )
        print(
            f'nominal 90 % band holds the truth: {int(a[:, 1].sum())} of {len(a)} '
            f'({np.mean(a[:, 1]):.0%})'
        )
    for code, n in sorted(reasons.items(), key=lambda item: -item[1]):
        print(f'  none, {n}x: {code}')


def spread(cache: Path | None, seeds: int = 8) -> None:
    vehicles = _vehicles(2024, 3)
    for k in (0, 2):
        values, stds = [], []
        for s in range(seeds):
            _, critical, _, record = _record(f'seed{k}_{s}', vehicles[k], 500 + s, cache)
            e = _identify(vehicles[k], record).extrapolation
            if len(e.indicator) != len(FRACTIONS):
                continue
            values.append(e.indicator)
            stds.append(e.indicator_std)
        v, s = np.array(values), np.array(stds)
        ratio = np.std(v, axis=0, ddof=1) / np.sqrt(np.mean(s**2, axis=0))
        print(
            f'vehicle {k} ({len(v)} seeds): flutter margin scatter over seeds / its deviation '
            'within a record, per level: ' + ', '.join(f'{r:.2f}' for r in ratio)
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--vehicles', type=int, default=40, help='how many (default 40)')
    parser.add_argument('--seed', type=int, default=77, help='of the vehicles (default 77)')
    parser.add_argument(
        '--noise', type=float, default=0.05, help='sensor noise, of the RMS (default 0.05)'
    )
    parser.add_argument(
        '--cache', type=Path, default=None, help='keep the noise-free responses here'
    )
    parser.add_argument(
        '--spread', action='store_true', help='the jackknife check instead of the calibration'
    )
    args = parser.parse_args(argv)
    count, seed, noise, cache = args.vehicles, args.seed, args.noise, args.cache
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    print('== calibration of the extrapolated critical thrust (bench/identify_calibration.py)')
    print(f'band: {margin.BAND_QUANTILES[0]:.0%} to {margin.BAND_QUANTILES[1]:.0%} quantiles')
    with threadpool_limits(limits=1, user_api='blas'):
        if args.spread:
            spread(cache)
        else:
            calibration(count, cache, seed, noise)
    return 0


if __name__ == '__main__':
    sys.exit(main())
