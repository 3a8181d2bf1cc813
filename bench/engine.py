"""Benchmark of the stability engine: model rebuild, critical load and window search.

Prints figures (markdown tables, to paste into the README), it is not a test. Every iteration
is a payload change of the default vehicle (``params.DEFAULTS``): a new payload mass and
position with the support following it, turned into a new Column, a rebuilt model and a
search. Measured side by side:

- the reduced model (``modes=16``, 40 elements) and the full model (``modes=None``);
- a naive baseline written here, independent of the engine's search: the full finite-element
  matrices (``fem.assemble``), the generalised eigenproblem ``scipy.linalg.eig(K - p L, M)``
  on a uniform load step of 0.25 from 0, stopping at the first unstable load, then bisection
  between the last stable and the first unstable load to 1e-6;
- the completed windows of an assessment (``assessment.all_windows``: the search on the reduced
  model, every boundary after the first located again on the full model), their cost, and the
  accuracy of the first and of the later boundaries against the full model at 2 N elements;
- ``query --batch`` with windows on payloads at the tip (section 3c) against the naive script
  in the same run, A/B: the later boundaries by Newton steps (``refine_windows_from``), by the
  bracket and locator (``refine_windows``), and not at all; the sensitivities from eigenvalue
  derivatives and, as before, from differences of whole searches; with the BLAS threads as
  set and with one; and every boundary of the completed windows against the full model's own
  search on random payloads near the tip;
- a converged reference, also independent of the engine's search: 160 elements, the ten
  largest eigenvalues 1 / Omega^2 of (K - p L)^-1 M (well conditioned for the low modes,
  unlike Omega^2 whose round-off grows with the largest, N^4-sized, eigenvalue), step 1 then
  bisection to 1e-9 relative. It costs seconds per configuration, so it runs on a subset.

Usage: ``python bench/engine.py [--quick] [--profile] [--part batch|grid]``; ``--profile``
prints only a cProfile of the reduced rebuild + critical load; ``--part batch`` runs section 3c
alone (query --batch with windows against the naive script, its breakdown and its accuracy);
``--part grid`` only compares the window search from its default grid with the same search
from a grid twice as fine and from grids 1.5 and 2 times as coarse, on random reduced models.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import contextlib
import cProfile
import ctypes
import dataclasses
import io
import json
import math
import os
import platform
import pstats
import sys
import time

import numpy as np
import scipy
import scipy.linalg
from scipy.sparse.linalg import ArpackNoConvergence, eigs, LinearOperator
from threadpoolctl import threadpool_limits

from beck_monitor.core import params
from beck_monitor.engine import assessment, fem, sensitivity, stability
from beck_monitor.engine import model as model_module
from beck_monitor.engine.assessment import all_windows, first_instability
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.model import build_model
from beck_monitor.engine.sensitivity import column_sensitivities
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.stability import critical_load, refine_windows, stability_windows
from beck_monitor.tools import query

ELEMENTS = 40
MODES = 16
P_MAX = 150.0
DAMPING = 0.01
CONVERGED_ELEMENTS = 160
CURVE_MODES = (8, 10, 12, 14, 16, 20, 24, 32)
# Payload sweep of the default 6 m, 40 kg/m hull: 10 positions x 5 masses, support following.
POSITIONS_M = tuple(0.6 * (i + 1) for i in range(10))
MASSES_KG = (15.0, 60.0, 120.0, 240.0, 480.0)

TARGET_CRITICAL_MS = 1.0
TARGET_SPEEDUP = 100.0
TARGET_ACCURACY_PCT = 0.1
TARGET_WINDOWS_MS = 10.0
TARGET_BATCH_SPEEDUP = 30.0
TARGET_BATCH_ACCURACY_PCT = 0.05
# The completed windows' reference: the full model's own search on a grid this fine.
REFERENCE_STEP = stability.DEFAULT_STEP / 4.0
# query --batch with windows: dimensionless cases with a payload at or near the tip, whose
# windows go stable -> flutter -> divergence -> flutter (shared/REFERENCE.md): (xi, mass
# ratio, kappa, support (xi, stiffness) or None).
BATCH_CASES = tuple(
    (xi, ratio, kappa, support)
    for xi, ratio in ((1.0, 0.8), (1.0, 1.0), (1.0, 1.2), (0.95, 1.0))
    for kappa, support in ((0.0, None), (20.0, None), (0.0, (0.5, 50.0)))
)

_STABLE, _DIVERGENCE, _FLUTTER = 'stable', 'divergence', 'flutter'
TIMING_HEADER = ('Case', 'Median ms', 'p90 ms', 'Min ms', 'Samples', 'Evaluations')


@dataclasses.dataclass(frozen=True)
class Settings:
    """Repetition counts; ``quick`` trades precision of the figures for a shorter run."""

    configs: int
    reduced_reps: int
    full_configs: int
    naive_configs: int
    converged_configs: int
    windows_reps: int
    full_windows_configs: int
    damped_full_configs: int
    damped_full_windows_configs: int
    curve_reps: int
    batch_reps: int
    batch_accuracy_columns: int


FULL_RUN = Settings(
    configs=50,
    reduced_reps=5,
    full_configs=50,
    naive_configs=50,
    converged_configs=5,
    windows_reps=2,
    full_windows_configs=8,
    damped_full_configs=1,
    damped_full_windows_configs=1,
    curve_reps=2,
    batch_reps=5,
    batch_accuracy_columns=40,
)
QUICK_RUN = Settings(
    configs=10,
    reduced_reps=2,
    full_configs=10,
    naive_configs=5,
    converged_configs=1,
    windows_reps=1,
    full_windows_configs=2,
    damped_full_configs=1,
    damped_full_windows_configs=1,
    curve_reps=1,
    batch_reps=2,
    batch_accuracy_columns=6,
)


# --- machine ------------------------------------------------------------------------------


def _cpu_model() -> str:
    try:
        with open('/proc/cpuinfo') as handle:
            for line in handle:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def _blas_threads() -> list[str]:
    """Threads of every OpenBLAS loaded in this process (numpy's and scipy's may differ)."""
    try:
        with open('/proc/self/maps') as handle:
            paths = sorted(
                {
                    line.split()[-1]
                    for line in handle
                    if 'openblas' in line.lower() and line.split()[-1].startswith('/')
                }
            )
    except OSError:
        return ['unknown (no /proc/self/maps)']
    names = (
        'scipy_openblas_get_num_threads64_',
        'scipy_openblas_get_num_threads',
        'openblas_get_num_threads64_',
        'openblas_get_num_threads',
    )
    out = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in names:
            function = getattr(lib, name, None)
            if function is not None:
                function.restype = ctypes.c_int
                out.append(f'{os.path.basename(path)}: {function()}')
                break
    return out or ['unknown (no OpenBLAS found)']


def machine_info() -> list[str]:
    env = ', '.join(
        f'{k}={os.environ[k]}'
        for k in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')
        if k in os.environ
    )
    try:
        with open('/proc/loadavg') as handle:
            load = ' '.join(handle.read().split()[:3])
    except OSError:
        load = 'unknown'
    return [
        f'- CPU: {_cpu_model()} ({os.cpu_count()} logical CPUs), load average at start {load}',
        f'- Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}',
        f'- BLAS threads: {"; ".join(_blas_threads())}'
        + (f' (environment: {env})' if env else ' (no thread variables set)'),
    ]


# --- configurations -------------------------------------------------------------------------


def payloads(count: int) -> list[tuple[float, float]]:
    """(mass kg, position m) pairs, positions cycling fastest, spread over the full sweep."""
    every = [(mass, position) for mass in MASSES_KG for position in POSITIONS_M]
    index = np.unique(np.linspace(0, len(every) - 1, count).round().astype(int))
    return [every[i] for i in index]


def make_column(vehicle, payload: tuple[float, float], damping: float = 0.0) -> Column:
    column = vehicle.with_payload(mass=payload[0], position=payload[1]).column()
    if damping:
        column = dataclasses.replace(column, internal_damping=damping)
    return column


# --- baselines written here -----------------------------------------------------------------


def naive_critical(
    column: Column,
    elements: int = ELEMENTS,
    step: float = 0.25,
    p_max: float = P_MAX,
    tolerance: float = 1e-6,
) -> tuple[float | None, str]:
    """The typical research script: uniform load steps of scipy.linalg.eig(K - p L, M)."""
    matrices = fem.assemble(column, elements)
    stiffness, load, mass = matrices.stiffness, matrices.load, matrices.mass

    def state(p: float) -> str:
        w = scipy.linalg.eig(stiffness - p * load, mass, right=False)
        w = w[np.isfinite(w)]
        if np.any(np.abs(w.imag) > 1e-6 * np.abs(w)):
            return _FLUTTER
        if np.any(w.real < 0.0):
            return _DIVERGENCE
        return _STABLE

    last = 0.0
    for i in range(1, int(math.floor(p_max / step)) + 1):
        p = i * step
        current = state(p)
        if current != _STABLE:
            break
        last = p
    else:
        return None, _STABLE
    a, b = last, p
    while b - a > tolerance:
        mid = 0.5 * (a + b)
        current = state(mid)
        if current == _STABLE:
            a = mid
        else:
            b = mid
    return 0.5 * (a + b), state(b)


def converged_critical(
    column: Column,
    elements: int = CONVERGED_ELEMENTS,
    step: float = 1.0,
    p_max: float = P_MAX,
    rtol: float = 1e-9,
    count: int = 10,
) -> float | None:
    """Reference first critical load from the ``count`` lowest modes, N elements.

    At each load the largest eigenvalues mu = 1 / Omega^2 of (K - p L)^-1 M come from ARPACK
    on an LU factor (dense eigenvalues when ARPACK does not converge): flutter is a complex
    mu, divergence a negative one. Step ``step`` from 0, then bisection to ``rtol``.
    """
    matrices = fem.assemble(column, elements)
    stiffness, load, mass = matrices.stiffness, matrices.load, matrices.mass
    size = stiffness.shape[0]
    start = np.random.default_rng(0).standard_normal(size)

    def stable(p: float) -> bool:
        dynamic = stiffness - p * load
        factor = scipy.linalg.lu_factor(dynamic, check_finite=False)

        def apply(x: np.ndarray) -> np.ndarray:
            return scipy.linalg.lu_solve(factor, mass @ x, check_finite=False)

        operator = LinearOperator((size, size), matvec=apply, dtype=float)
        try:
            mu = eigs(
                operator,
                k=count,
                which='LM',
                v0=start,
                ncv=4 * count,
                tol=1e-13,
                return_eigenvectors=False,
            )
        except ArpackNoConvergence:
            mu = scipy.linalg.eigvals(np.linalg.solve(dynamic, mass), check_finite=False)
        top = np.max(np.abs(mu))
        return not (np.any(np.abs(mu.imag) > 1e-7 * top) or np.any(mu.real < -1e-9 * top))

    last = 0.0
    for i in range(1, int(math.floor(p_max / step)) + 1):
        p = i * step
        if not stable(p):
            break
        last = p
    else:
        return None
    a, b = last, p
    while b - a > rtol * b:
        mid = 0.5 * (a + b)
        if stable(mid):
            a = mid
        else:
            b = mid
    return 0.5 * (a + b)


# --- timing ---------------------------------------------------------------------------------


@dataclasses.dataclass
class Timing:
    seconds: list[float] = dataclasses.field(default_factory=list)
    evaluations: list[int] = dataclasses.field(default_factory=list)

    @property
    def median_ms(self) -> float:
        return float(np.median(self.seconds)) * 1e3

    @property
    def min_ms(self) -> float:
        return float(np.min(self.seconds)) * 1e3

    @property
    def p90_ms(self) -> float:
        return float(np.percentile(self.seconds, 90)) * 1e3


def time_runs(items: Sequence, reps: int, run: Callable) -> tuple[Timing, list]:
    """Time ``run(item)`` over every item, ``reps`` times; returns the last results."""
    timing = Timing()
    results: list = [None] * len(items)
    for _ in range(reps):
        for i, item in enumerate(items):
            start = time.perf_counter()
            result = run(item)
            timing.seconds.append(time.perf_counter() - start)
            evaluations = getattr(result, 'evaluations', None)
            if evaluations is not None:
                timing.evaluations.append(evaluations)
            results[i] = result
    return timing, results


def relative_errors(values: Sequence, references: Sequence) -> list[float]:
    """|value / reference - 1| in percent, where both exist (None is stable to p_max)."""
    out = []
    for value, reference in zip(values, references):
        if value is None and reference is None:
            continue
        if value is None or reference is None:
            out.append(math.inf)
        else:
            out.append(abs(value / reference - 1.0) * 100.0)
    return out


def _fmt(value: float, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    if math.isinf(value):
        return 'inf'
    return f'{value:.{digits}f}'


def _pct(value: float) -> str:
    if math.isinf(value):
        return 'missed'
    return f'{value:.2e}'


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = [
        '| ' + ' | '.join(header) + ' |',
        '|' + '|'.join('---' if i == 0 else '---:' for i in range(len(header))) + '|',
    ]
    lines += ['| ' + ' | '.join(str(c) for c in row) + ' |' for row in rows]
    return lines


def _timing_row(case: str, timing: Timing) -> list[str]:
    evals = str(int(np.median(timing.evaluations))) if timing.evaluations else '-'
    return [
        case,
        _fmt(timing.median_ms),
        _fmt(timing.p90_ms),
        _fmt(timing.min_ms),
        str(len(timing.seconds)),
        evals,
    ]


# --- query --batch with windows -------------------------------------------------------------


def located_completion(model, result):
    """The completion of a window search ``result`` on ``model`` as it was before Newton's
    steps: every later boundary bracketed and located on the full model by
    ``refine_windows`` (the A of the A/B; ``assessment._completed`` is the B)."""
    if model.modes is None or len(result.windows) < 3:
        return result
    return refine_windows(result, build_model(model.column, model.elements, None), keep=1)


def located_windows(model, p_max: float):
    """``assessment.all_windows`` with ``located_completion``."""
    return located_completion(model, stability_windows(model, p_max))


def batch_columns() -> list[Column]:
    return [
        Column(
            kappa=kappa,
            masses=(PointMass(xi, ratio),),
            supports=() if support is None else (Support(*support),),
        )
        for xi, ratio, kappa, support in BATCH_CASES
    ]


def batch_input(columns: Sequence[Column]) -> bytes:
    lines = [
        json.dumps(
            {
                'kappa': c.kappa,
                'masses': [[m.xi, m.ratio] for m in c.masses],
                'supports': [[s.xi, s.stiffness] for s in c.supports],
                'p_max': P_MAX,
            }
        )
        for c in columns
    ]
    return ('\n'.join(lines) + '\n').encode()


def tip_columns(count: int, seed: int = 2020) -> list[Column]:
    """Random payloads near the tip (undamped; every fourth lightly damped), as
    test/random_columns.py's ``tip_payload_column``."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        support = (
            (Support(float(rng.uniform(0.2, 0.9)), float(rng.uniform(1.0, 100.0))),)
            if rng.random() < 0.5
            else ()
        )
        damped = i % 4 == 3
        out.append(
            Column(
                kappa=float(rng.choice([0.0, rng.uniform(0.0, 30.0)])),
                internal_damping=float(rng.uniform(0.001, 0.005)) if damped else 0.0,
                external_damping=float(rng.uniform(0.0, 0.5)) if damped else 0.0,
                masses=(PointMass(float(rng.uniform(0.9, 1.0)), float(rng.uniform(0.6, 1.4))),),
                supports=support,
            )
        )
    return out


def searched_sensitivities(column, settings, *, supports_follow=True, answered=None):
    """``column_sensitivities`` as they were before eigenvalue derivatives: every
    derivative a central difference of whole first-instability searches (the B of the A/B
    on the sensitivities)."""
    follower = sensitivity._follower
    sensitivity._follower = lambda c, s, a, *_: (None, sensitivity._evaluation(c, s))
    try:
        return column_sensitivities(column, settings, supports_follow=supports_follow)
    finally:
        sensitivity._follower = follower


def _batch_figures(columns: Sequence[Column], variants, reps: int) -> dict:
    """Per case, the best of ``reps`` interleaved answers of each query --batch variant and
    of the naive script (the machine's load moves them alike, and each gets the same
    statistic, so a disturbed run favours neither); ms. A variant is (name, completed
    windows, sensitivities)."""
    lines = [batch_input([c]) for c in columns]
    newton = assessment._completed
    derivatives = sensitivity.column_sensitivities

    def case_ms(line: bytes, windows, sensitivities=derivatives) -> float:
        # query's windows: the answering model's search, completed by ``windows``.
        assessment._completed = windows
        sensitivity.column_sensitivities = sensitivities
        try:
            out = io.StringIO()
            start = time.perf_counter()
            query.run_batch(io.BytesIO(line), out)
            elapsed = (time.perf_counter() - start) * 1e3
            # An error line is fast and answers nothing: a variant must answer every case.
            answer = json.loads(out.getvalue())
            if 'error' in answer:
                raise RuntimeError(f'query --batch answered an error: {answer["error"]}')
            return elapsed
        finally:
            assessment._completed = newton
            sensitivity.column_sensitivities = derivatives

    for _, windows, sensitivities in variants:
        case_ms(lines[0], windows, sensitivities)

    def naive_ms(column: Column) -> float:
        start = time.perf_counter()
        naive_critical(column)
        return (time.perf_counter() - start) * 1e3

    best = {name: [math.inf] * len(lines) for name, _, _ in variants}
    naive = [math.inf] * len(lines)
    for _ in range(reps):
        for i, (line, column) in enumerate(zip(lines, columns)):
            for name, windows, sensitivities in variants:
                best[name][i] = min(best[name][i], case_ms(line, windows, sensitivities))
            naive[i] = min(naive[i], naive_ms(column))
    return {'query': best, 'naive': naive}


SENSITIVITY_PART = "sensitivities (column_sensitivities from the windows' first boundary)"


def batch_breakdown(columns: Sequence[Column], reps: int) -> dict[str, float]:
    """Per part of a batch line's answer, the best of ``reps`` runs per case, mean over
    the cases (ms): the answering model, the reduced window search, the full model and its
    Newton boundaries, the sensitivities."""
    settings = ModelSettings(ELEMENTS, MODES, P_MAX)

    def best(run: Callable[[], object]) -> float:
        out = math.inf
        for _ in range(reps):
            start = time.perf_counter()
            run()
            out = min(out, time.perf_counter() - start)
        return out * 1e3

    names = (
        f'answering model (reduced r={MODES}, N={ELEMENTS})',
        'reduced window search (stability_windows)',
        f'full model N={ELEMENTS} (build_model)',
        'later boundaries by Newton steps (refine_windows_from)',
        SENSITIVITY_PART,
    )
    parts: dict[str, list[float]] = {name: [] for name in names}
    for column in columns:
        model = assessment.answering_model(column, settings)
        result = stability_windows(model, P_MAX)
        full = build_model(column, ELEMENTS, None)
        answered = (model, all_windows(model, P_MAX))
        runs = (
            lambda: assessment.answering_model(column, settings),
            lambda: stability_windows(model, P_MAX),
            lambda: build_model(column, ELEMENTS, None),
            lambda: stability.refine_windows_from(result, model, full, keep=1),
            lambda: column_sensitivities(column, settings, answered=answered),
        )
        for name, run in zip(names, runs):
            parts[name].append(best(run))
    return {name: float(np.mean(values)) for name, values in parts.items()}


def run_batch_windows(settings: Settings) -> tuple[float, float, float]:
    """query --batch with windows against the naive script, same run, A/B on the completed
    windows, with the BLAS threads as set and with one; the boundaries against the full
    model's own search. Returns (ratio as set, ratio with one thread, worst boundary
    error %)."""
    columns = batch_columns()

    def without_refinement(model, result):
        return result

    eigen = column_sensitivities
    newton = assessment._completed
    variants = (
        ('Newton steps on the full model (refine_windows_from)', newton, eigen),
        ('the same, sensitivities by whole searches (before)', newton, searched_sensitivities),
        ('bracket + locator on the full model (refine_windows)', located_completion, eigen),
        ('no full-model boundaries (the reduced search alone)', without_refinement, eigen),
    )
    contexts = (
        ('BLAS threads as set', contextlib.nullcontext),
        ('one BLAS thread (threadpoolctl)', lambda: threadpool_limits(limits=1)),
    )
    figures = {}
    for label, context in contexts:
        with context():
            figures[label] = _batch_figures(columns, variants, settings.batch_reps)

    # The completed windows' cost alone, A/B on prebuilt reduced models (threads as set).
    models = [build_model(c, ELEMENTS, MODES) for c in columns]
    refinements = (
        (variants[0][0], assessment.all_windows),
        (variants[2][0], located_windows),
    )
    completed = {name: math.inf for name, _ in refinements}
    for _ in range(settings.batch_reps):
        for name, windows in refinements:
            start = time.perf_counter()
            results = [windows(m, P_MAX) for m in models]
            completed[name] = min(
                completed[name], (time.perf_counter() - start) / len(models) * 1e3
            )
    boundaries = sum(len(r.windows) - 1 for r in results)

    print()
    print(
        f'### 3c. query --batch with windows (p_max {P_MAX:g}) against the naive script, same run'
    )
    print()
    print(
        f'{len(columns)} cases: payload mass ratios 0.8 to 1.2 at xi 0.95 and 1, with and '
        'without a foundation (kappa 20) or a support (xi 0.5, 50); each answer has the '
        f'windows, model and sensitivities ({boundaries} boundaries in all). Per case the best '
        f'of {settings.batch_reps} interleaved answers of each variant and of the naive script '
        'on the same column; means over the cases, and the case mu = 1 at the tip alone '
        '(`{"masses": [[1, 1]]}`). Completed windows alone (prebuilt reduced models, threads '
        'as set): '
        + '; '.join(f'{name.split(" (")[0]} {_fmt(ms)} ms' for name, ms in completed.items())
        + '.'
    )
    print()
    tip = next(
        i
        for i, (xi, ratio, kappa, support) in enumerate(BATCH_CASES)
        if (xi, ratio, kappa, support) == (1.0, 1.0, 0.0, None)
    )
    rows = []
    for label, _ in contexts:
        best, naive = figures[label]['query'], figures[label]['naive']
        naive_mean = float(np.mean(naive))
        for name, _, _ in variants:
            mean = float(np.mean(best[name]))
            rows.append(
                [
                    label,
                    name,
                    _fmt(mean),
                    f'{naive_mean / mean:.1f}x',
                    _fmt(best[name][tip]),
                    f'{naive[tip] / best[name][tip]:.1f}x',
                ]
            )
        rows.append(
            [
                label,
                f'naive eig(K - pL, M) step 0.25 + bisection, N={ELEMENTS}',
                _fmt(naive_mean, 0),
                '1x',
                _fmt(naive[tip], 0),
                '1x',
            ]
        )
    print(
        '\n'.join(
            _table(
                [
                    'BLAS',
                    'Completed windows by',
                    'ms per case',
                    'naive / query',
                    'mu = 1 at the tip, ms',
                    'naive / query',
                ],
                rows,
            )
        )
    )
    sys.stdout.flush()
    ratios = []
    for label, _ in contexts:
        best, naive = figures[label]['query'], figures[label]['naive']
        ratios.append(float(np.mean(naive)) / float(np.mean(best[variants[0][0]])))

    with threadpool_limits(limits=1):
        parts = batch_breakdown(columns, settings.batch_reps)
    total = float(np.mean(figures['one BLAS thread (threadpoolctl)']['query'][variants[0][0]]))
    naive_one = float(np.mean(figures['one BLAS thread (threadpoolctl)']['naive']))
    print()
    print(
        'Where a case goes (one BLAS thread, each part alone, best of '
        f'{settings.batch_reps}, means over the cases). A batch line answers the windows, the '
        'model and the sensitivities; the naive script finds the first critical load only '
        '(no windows, no derivatives).'
    )
    print()
    rows = [[name, _fmt(ms), f'{ms / total * 100.0:.0f} %'] for name, ms in parts.items()]
    rows.append(['query --batch line, all of it (above)', _fmt(total), '100 %'])
    rows.append(['the same without the sensitivities', _fmt(total - parts[SENSITIVITY_PART]), '-'])
    print('\n'.join(_table(['Part of a batch case', 'ms', 'share'], rows)))
    print()
    print(
        f'Naive script per case {_fmt(naive_one, 0)} ms: {naive_one / total:.1f}x the whole '
        f'line, {naive_one / (total - parts[SENSITIVITY_PART]):.1f}x the line without the '
        'sensitivities.'
    )
    sys.stdout.flush()

    # Accuracy: every boundary against the full model's own search, N = 40; the first is the
    # reduced model's (the payload path's critical load), the later ones located again.
    first: list[float] = []
    later: list[float] = []
    mismatches = 0
    accuracy_columns = tip_columns(settings.batch_accuracy_columns) + columns
    for column in accuracy_columns:
        p_max = 80.0 if column.damped else P_MAX
        result = all_windows(build_model(column, ELEMENTS, MODES), p_max)
        # The reference on a grid four times finer than the default: its windows do not
        # lean on the rules that find the narrow ones from the default grid.
        reference = stability_windows(
            build_model(column, ELEMENTS, None), p_max, step=REFERENCE_STEP
        ).windows
        if [w.state for w in result.windows] != [w.state for w in reference]:
            mismatches += 1
            continue
        errors = [
            abs(a.start / b.start - 1.0) * 100.0 for a, b in zip(result.windows[1:], reference[1:])
        ]
        first.extend(errors[:1])
        later.extend(errors[1:])
    worst = max(first + later) if first + later else math.nan
    print()
    print(
        f'Completed windows against the full model N={ELEMENTS} (its own search, step '
        f'{REFERENCE_STEP:g}): '
        f'{len(accuracy_columns)} columns ({settings.batch_accuracy_columns} random payloads '
        f'near the tip, a quarter damped with p_max 80, and the {len(columns)} batch cases); '
        f"{len(first)} first boundaries (the reduced model's) within "
        f'{_pct(max(first) if first else math.nan)} %, {len(later)} later ones (Newton steps) '
        f'within {_pct(max(later) if later else math.nan)} %; {mismatches} window sequences '
        'differed.'
    )
    sys.stdout.flush()
    return ratios[0], ratios[1], worst


# --- the window search's grid -------------------------------------------------------------


def mixed_columns(count: int, seed: int, damped: bool) -> list[Column]:
    """Random columns, as test/random_columns.py's: every other one a payload near the tip
    (``tip_columns``' kind, windows everywhere up to p = 150), the others up to two masses
    (with rotary inertia or not) and two supports (elastic or rigid) anywhere, a foundation
    or not; lightly damped throughout when ``damped``."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        if i % 2:
            support = (
                (Support(float(rng.uniform(0.2, 0.9)), float(rng.uniform(1.0, 100.0))),)
                if rng.random() < 0.5
                else ()
            )
            out.append(
                Column(
                    kappa=float(rng.choice([0.0, rng.uniform(0.0, 30.0)])),
                    internal_damping=float(rng.uniform(0.001, 0.005)) if damped else 0.0,
                    external_damping=float(rng.uniform(0.0, 0.5)) if damped else 0.0,
                    masses=(
                        PointMass(float(rng.uniform(0.9, 1.0)), float(rng.uniform(0.6, 1.4))),
                    ),
                    supports=support,
                )
            )
            continue
        masses = tuple(
            PointMass(
                float(rng.uniform(0.05, 1.0)),
                float(rng.uniform(0.0, 2.0)),
                float(rng.choice([0.0, rng.uniform(0.0, 0.05)])),
            )
            for _ in range(rng.integers(0, 3))
        )
        supports = tuple(
            Support(
                float(rng.uniform(0.05, 1.0)),
                float(rng.choice([math.inf, rng.uniform(1.0, 300.0)])),
            )
            for _ in range(rng.integers(0, 3))
        )
        out.append(
            Column(
                kappa=float(rng.choice([0.0, rng.uniform(0.0, 100.0)])),
                internal_damping=float(rng.uniform(0.0, 0.02)) if damped else 0.0,
                external_damping=float(rng.uniform(0.0, 2.0)) if damped else 0.0,
                masses=masses,
                supports=supports,
            )
        )
    return out


def run_grid(quick: bool) -> None:
    """The window search from its default grid against the same search from finer and
    coarser ones, on random reduced models: how many window sequences differ."""
    undamped, damped = (200, 40) if quick else (2000, 400)
    steps = (
        stability.DEFAULT_STEP / 2.0,
        stability.DEFAULT_STEP * 1.5,
        stability.DEFAULT_STEP * 2.0,
    )
    print()
    print(f'### Window search grid: step {stability.DEFAULT_STEP:g} against others')
    print()
    rows = []
    for label, columns, p_max in (
        ('undamped, p_max 150', mixed_columns(undamped, 7, False), 150.0),
        ('damped, p_max 80', mixed_columns(damped, 8, True), 80.0),
    ):
        differ = dict.fromkeys(steps, 0)
        evaluations = dict.fromkeys((stability.DEFAULT_STEP,) + steps, 0)
        narrow = 0
        for column in columns:
            model = build_model(column, ELEMENTS, MODES)
            default = stability_windows(model, p_max)
            evaluations[stability.DEFAULT_STEP] += default.evaluations
            for step in steps:
                other = stability_windows(model, p_max, step=step)
                evaluations[step] += other.evaluations
                same = [w.state for w in other.windows] == [w.state for w in default.windows]
                if same:
                    same = np.allclose(
                        [w.start for w in other.windows],
                        [w.start for w in default.windows],
                        rtol=1e-6,
                        atol=1e-6,
                    )
                differ[step] += not same
                if step < stability.DEFAULT_STEP:
                    narrow += sum(
                        w.end - w.start < stability.DEFAULT_STEP for w in other.windows[1:-1]
                    )
        rows.append(
            [label, str(len(columns)), str(narrow)]
            + [f'{differ[step]} ({evaluations[step] / len(columns):.0f})' for step in steps]
            + [f'{evaluations[stability.DEFAULT_STEP] / len(columns):.0f}']
        )
        sys.stdout.flush()
    header = ['Columns', 'count', f'windows narrower than {stability.DEFAULT_STEP:g}']
    header += [f'differ from step {step:g} (evaluations)' for step in steps]
    header += [f'evaluations at step {stability.DEFAULT_STEP:g}']
    print('\n'.join(_table(header, rows)))


# --- the benchmark --------------------------------------------------------------------------


def profile_reduced(vehicle, configs: list, reps: int = 20) -> None:
    """cProfile of rebuild + critical load of the reduced model (the node's payload path)."""
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(reps):
        for payload in configs:
            critical_load(build_model(make_column(vehicle, payload), ELEMENTS, MODES), P_MAX)
    profiler.disable()
    for key in ('tottime', 'cumulative'):
        stream = io.StringIO()
        stats = pstats.Stats(profiler, stream=stream).strip_dirs().sort_stats(key)
        stats.print_stats(25)
        print(
            f'\n### cProfile, reduced rebuild + critical load, {reps * len(configs)} calls, '
            f'sorted by {key}\n'
        )
        print('```')
        print(stream.getvalue().strip())
        print('```')


def run(settings: Settings, quick: bool) -> None:
    started = time.perf_counter()
    vehicle = params.vehicle_from(params.DEFAULTS)
    configs = payloads(settings.configs)

    def subset(count: int) -> list:
        return [
            configs[i]
            for i in np.unique(np.linspace(0, len(configs) - 1, count).round().astype(int))
        ]

    print('## beck_monitor engine benchmark' + (' (--quick)' if quick else ''))
    print()
    print('\n'.join(machine_info()))
    print(
        f'- Vehicle: params.DEFAULTS (L = {vehicle.length} m, m = {vehicle.mass_per_length} '
        f'kg/m, support {vehicle.support_stiffness:g} N/m following the payload); '
        f'{len(configs)} payload configurations from masses {MASSES_KG} kg x positions '
        f'{POSITIONS_M[0]:.1f}..{POSITIONS_M[-1]:.1f} m'
    )
    print(
        f'- Each timed iteration: with_payload().column(), build_model(elements={ELEMENTS}), '
        f'then critical_load or stability_windows(p_max={P_MAX:g})'
    )
    sys.stdout.flush()

    def crit(modes, damping=0.0):
        return lambda payload: critical_load(
            build_model(make_column(vehicle, payload, damping), ELEMENTS, modes), P_MAX
        )

    # Cold first call (bare-beam matrices and modes not cached yet), then warm-up.
    model_module._MODES.clear()
    fem.bare_beam.cache_clear()
    start = time.perf_counter()
    crit(MODES)(configs[0])
    cold_ms = (time.perf_counter() - start) * 1e3
    for payload in configs[:3]:
        crit(MODES)(payload)
        crit(MODES, DAMPING)(payload)
        naive_critical(make_column(vehicle, payload))
    crit(None)(configs[0])

    # 1. Rebuild + first critical load.
    reduced, reduced_results = time_runs(configs, settings.reduced_reps, crit(MODES))
    full_items = subset(settings.full_configs)
    full, full_results = time_runs(full_items, 1, crit(None))
    naive_items = subset(settings.naive_configs)
    naive, naive_results = time_runs(
        naive_items, 1, lambda payload: naive_critical(make_column(vehicle, payload))
    )
    sys.stdout.flush()
    converged_items = subset(settings.converged_configs)
    converged_start = time.perf_counter()
    converged = [converged_critical(make_column(vehicle, payload)) for payload in converged_items]
    converged_seconds = (time.perf_counter() - converged_start) / max(1, len(converged_items))

    reduced_by = {c: r.critical_load for c, r in zip(configs, reduced_results)}
    full_by = {c: r.critical_load for c, r in zip(full_items, full_results)}
    naive_by = {c: r[0] for c, r in zip(naive_items, naive_results)}
    reduced_vs_converged = relative_errors([reduced_by[c] for c in converged_items], converged)
    full_vs_converged = relative_errors(
        [full_by.get(c) for c in converged_items if c in full_by],
        [v for c, v in zip(converged_items, converged) if c in full_by],
    )
    naive_vs_converged = relative_errors(
        [naive_by[c] for c in converged_items if c in naive_by],
        [v for c, v in zip(converged_items, converged) if c in naive_by],
    )
    naive_vs_full = relative_errors(
        [naive_by[c] for c in naive_items if c in full_by],
        [full_by[c] for c in naive_items if c in full_by],
    )
    speedup = naive.median_ms / reduced.median_ms
    criticals = [v for v in reduced_by.values() if v is not None]
    modes_seen = sorted({str(r.mode) for r in reduced_results})

    print()
    print('### 1. Payload change: rebuild the model and find the first critical load')
    print()
    rows = [
        _timing_row(f'reduced r={MODES}, N={ELEMENTS}', reduced),
        _timing_row(f'full, N={ELEMENTS} ({2 * ELEMENTS} dof)', full),
        _timing_row(f'naive eig(K - pL, M) step 0.25 + bisection, N={ELEMENTS}', naive),
        [f'reduced r={MODES}, cold first call (caches empty)', _fmt(cold_ms), '-', '-', '1', '-'],
        [
            f'converged reference, N={CONVERGED_ELEMENTS}, own solver',
            _fmt(converged_seconds * 1e3, 0),
            '-',
            '-',
            str(len(converged_items)),
            '-',
        ],
    ]
    print('\n'.join(_table(TIMING_HEADER, rows)))
    print()
    print(
        f'Speed-up reduced vs naive (medians): {speedup:.1f}x; reduced vs full: '
        f'{full.median_ms / reduced.median_ms:.1f}x. Critical loads found '
        f'{min(criticals):.3f}..{max(criticals):.3f} ({", ".join(modes_seen)}); '
        f'{len(reduced_by) - len(criticals)} configurations stable up to p_max.'
    )
    print()
    acc_rows = []
    for name, errors, against in (
        (f'reduced r={MODES}, N={ELEMENTS}', reduced_vs_converged, 'converged'),
        (f'full, N={ELEMENTS}', full_vs_converged, 'converged'),
        (f'naive, N={ELEMENTS}', naive_vs_converged, 'converged'),
        (f'naive, N={ELEMENTS}', naive_vs_full, f'full N={ELEMENTS}'),
    ):
        acc_rows.append(
            [
                name,
                against,
                str(len(errors)),
                _pct(float(np.mean(errors))) if errors else 'n/a',
                _pct(max(errors)) if errors else 'n/a',
            ]
        )
    print(
        '\n'.join(
            _table(['Critical load of', 'vs', 'Configs', 'Mean error %', 'Max error %'], acc_rows)
        )
    )
    print()
    print(
        f'Converged reference: N={CONVERGED_ELEMENTS} on {len(converged_items)} of the '
        f'configurations, values ' + ', '.join(_fmt(v, 6) for v in converged) + '.'
    )
    sys.stdout.flush()

    # 2. and 3. Window search up to p_max, undamped and damped.
    def windows(modes, damping=0.0):
        def search(payload):
            return stability_windows(
                build_model(make_column(vehicle, payload, damping), ELEMENTS, modes), P_MAX
            )

        return search

    def prebuilt(modes, damping, items):
        return {
            payload: build_model(make_column(vehicle, payload, damping), ELEMENTS, modes)
            for payload in items
        }

    full_windows_items = subset(settings.full_windows_configs)
    models = prebuilt(MODES, 0.0, configs)
    search_only, _ = time_runs(
        configs, settings.windows_reps, lambda payload: stability_windows(models[payload], P_MAX)
    )
    reduced_windows, _ = time_runs(configs, settings.windows_reps, windows(MODES))
    full_windows, _ = time_runs(full_windows_items, 1, windows(None))
    sys.stdout.flush()

    damped_full_items = subset(settings.damped_full_configs)
    damped_full_windows_items = subset(settings.damped_full_windows_configs)
    damped_reduced, damped_results = time_runs(
        configs, settings.windows_reps, crit(MODES, DAMPING)
    )
    damped_full, damped_full_results = time_runs(damped_full_items, 1, crit(None, DAMPING))
    checked_models: list = []

    def checked(payload):
        # The engine's damped answer: located again on more modes, the full model where the
        # two disagree (assessment.first_instability).
        model, result = first_instability(
            make_column(vehicle, payload, DAMPING), ModelSettings(ELEMENTS, MODES, P_MAX)
        )
        checked_models.append(model)
        return result

    damped_checked, _ = time_runs(configs, settings.windows_reps, checked)
    escalated = sum(model.kind == 'full' for model in checked_models[-len(configs) :])
    damped_models = prebuilt(MODES, DAMPING, configs)
    damped_search_only, _ = time_runs(
        configs,
        settings.windows_reps,
        lambda payload: stability_windows(damped_models[payload], P_MAX),
    )
    damped_reduced_windows, _ = time_runs(configs, settings.windows_reps, windows(MODES, DAMPING))
    damped_full_windows, _ = time_runs(damped_full_windows_items, 1, windows(None, DAMPING))
    damped_by = {c: r.critical_load for c, r in zip(configs, damped_results)}
    damped_vs_full = relative_errors(
        [damped_by[c] for c in damped_full_items], [r.critical_load for r in damped_full_results]
    )

    print()
    print(
        f'### 2. Window search on [0, {P_MAX:g}] (stability_windows) and '
        f'3. the damped path (internal damping gamma = {DAMPING:g})'
    )
    print()
    rows = [
        _timing_row(f'undamped, reduced r={MODES}: search only (model prebuilt)', search_only),
        _timing_row(f'undamped, reduced r={MODES}: rebuild + search', reduced_windows),
        _timing_row(f'undamped, full N={ELEMENTS}: rebuild + search', full_windows),
        _timing_row(f'damped, reduced r={MODES}: rebuild + critical load', damped_reduced),
        _timing_row(
            f"damped, the engine's answer (r={MODES} checked on more modes)", damped_checked
        ),
        _timing_row(f'damped, full N={ELEMENTS}: rebuild + critical load', damped_full),
        _timing_row(
            f'damped, reduced r={MODES}: search only (model prebuilt)', damped_search_only
        ),
        _timing_row(f'damped, reduced r={MODES}: rebuild + search', damped_reduced_windows),
        _timing_row(f'damped, full N={ELEMENTS}: rebuild + search', damped_full_windows),
    ]
    print('\n'.join(_table(TIMING_HEADER, rows)))
    print()
    print(f'The damped check sent {escalated} of {len(configs)} configurations to the full model.')
    if damped_vs_full:
        print(
            f'Damped critical load, reduced vs full N={ELEMENTS} on {len(damped_vs_full)} '
            f'configurations: max error {_pct(max(damped_vs_full))} %.'
        )
    sys.stdout.flush()

    # 3b. Completed windows: reduced search, later boundaries on the full model.
    completed, _ = time_runs(
        configs,
        settings.windows_reps,
        lambda payload: all_windows(
            build_model(make_column(vehicle, payload), ELEMENTS, MODES), P_MAX
        ),
    )
    damped_completed, _ = time_runs(
        configs[::5],
        1,
        lambda payload: all_windows(
            build_model(make_column(vehicle, payload, DAMPING), ELEMENTS, MODES), P_MAX
        ),
    )
    first_errors: dict[str, list[float]] = {'reduced': [], 'completed': []}
    later_errors: dict[str, list[float]] = {'reduced': [], 'completed': []}
    mismatches = 0
    for payload in full_windows_items:
        column = make_column(vehicle, payload)
        reference = stability_windows(build_model(column, 2 * ELEMENTS, None), P_MAX).windows
        for name, result in (
            ('reduced', stability_windows(build_model(column), P_MAX)),
            ('completed', all_windows(build_model(column), P_MAX)),
        ):
            if [w.state for w in result.windows] != [w.state for w in reference]:
                mismatches += 1
                continue
            errors = [
                abs(a.start / b.start - 1.0) for a, b in zip(result.windows[1:], reference[1:])
            ]
            first_errors[name].extend(errors[:1])
            later_errors[name].extend(errors[1:])
    print()
    print(
        '### 3b. Completed windows (assessment.all_windows: later boundaries on the full '
        f'model N={ELEMENTS})'
    )
    print()
    rows = [
        _timing_row('undamped: rebuild + search + full-model boundaries', completed),
        _timing_row(f'damped (gamma = {DAMPING:g}): the same', damped_completed),
    ]
    print('\n'.join(_table(TIMING_HEADER, rows)))
    print()
    rows = [
        [
            name,
            str(len(first_errors[name])),
            _pct(max(first_errors[name])) if first_errors[name] else 'n/a',
            str(len(later_errors[name])),
            _pct(max(later_errors[name])) if later_errors[name] else 'n/a',
        ]
        for name in ('reduced', 'completed')
    ]
    print(
        '\n'.join(
            _table(
                [
                    'Windows of',
                    'First boundaries',
                    'Max error %',
                    'Later boundaries',
                    'Max error %',
                ],
                rows,
            )
        )
    )
    print()
    print(
        f'Against the full model N={2 * ELEMENTS} on {len(full_windows_items)} payload '
        f'configurations; {mismatches} window sequences differed from it.'
    )
    sys.stdout.flush()

    # 4. Accuracy / speed curve over the number of modes.
    curve_rows = []
    full_values = [full_by.get(c) for c in configs]
    for modes in CURVE_MODES:
        timing, results = time_runs(configs, settings.curve_reps, crit(modes))
        errors = relative_errors([r.critical_load for r in results], full_values)
        errors = [e for e, f in zip(errors, full_values) if f is not None or math.isinf(e)]
        curve_rows.append(
            [
                str(modes),
                _fmt(timing.median_ms),
                _fmt(timing.p90_ms),
                _fmt(timing.min_ms),
                str(int(np.median(timing.evaluations))),
                _pct(float(np.mean(errors))) if errors else 'n/a',
                _pct(max(errors)) if errors else 'n/a',
            ]
        )
    print()
    print(
        f'### 4. Modes r: rebuild + critical load time and error vs the full model '
        f'(N={ELEMENTS}), {len(configs)} configurations'
    )
    print()
    print(
        '\n'.join(
            _table(
                [
                    'r',
                    'Median ms',
                    'p90 ms',
                    'Min ms',
                    'Evaluations',
                    'Mean error %',
                    'Max error %',
                ],
                curve_rows,
            )
        )
    )
    print()
    if any(c not in full_by for c in configs):
        print(
            f'(Errors over the {sum(c in full_by for c in configs)} configurations that have '
            f'a full-model value.)'
        )
        print()

    batch_speedup, batch_speedup_one, batch_worst = run_batch_windows(settings)
    print()

    # Targets.
    accuracy = max(reduced_vs_converged) if reduced_vs_converged else math.nan
    targets = [
        (
            'reduced rebuild + critical load, median',
            f'{reduced.median_ms:.2f} ms',
            f'<= {TARGET_CRITICAL_MS:g} ms',
            reduced.median_ms <= TARGET_CRITICAL_MS,
        ),
        (
            'speed-up vs naive baseline',
            f'{speedup:.1f}x',
            f'>= {TARGET_SPEEDUP:g}x',
            speedup >= TARGET_SPEEDUP,
        ),
        (
            'reduced critical load vs converged, max error',
            f'{accuracy:.2e} %',
            f'<= {TARGET_ACCURACY_PCT:g} %',
            accuracy <= TARGET_ACCURACY_PCT,
        ),
        (
            'window search (reduced, search only), median',
            f'{search_only.median_ms:.2f} ms',
            f'<= {TARGET_WINDOWS_MS:g} ms',
            search_only.median_ms <= TARGET_WINDOWS_MS,
        ),
        (
            'window search (reduced, rebuild + search), median',
            f'{reduced_windows.median_ms:.2f} ms',
            f'<= {TARGET_WINDOWS_MS:g} ms',
            reduced_windows.median_ms <= TARGET_WINDOWS_MS,
        ),
        (
            'query --batch with windows vs naive script (3c)',
            f'{batch_speedup:.1f}x',
            f'>= {TARGET_BATCH_SPEEDUP:g}x',
            batch_speedup >= TARGET_BATCH_SPEEDUP,
        ),
        (
            'query --batch with windows vs naive script, one BLAS thread (3c)',
            f'{batch_speedup_one:.1f}x',
            f'>= {TARGET_BATCH_SPEEDUP:g}x',
            batch_speedup_one >= TARGET_BATCH_SPEEDUP,
        ),
        (
            'completed windows vs full model, worst boundary (3c)',
            f'{batch_worst:.2e} %',
            f'<= {TARGET_BATCH_ACCURACY_PCT:g} %',
            batch_worst <= TARGET_BATCH_ACCURACY_PCT,
        ),
    ]
    print('### Targets')
    print()
    rows = [
        [name, measured, goal, 'PASS' if ok else 'MISS'] for name, measured, goal, ok in targets
    ]
    print('\n'.join(_table(['Target', 'Measured', 'Goal', 'Result'], rows)))
    print()
    print(f'Total benchmark time: {time.perf_counter() - started:.0f} s')
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true', help='fewer configurations and reps')
    parser.add_argument(
        '--profile',
        action='store_true',
        help='only print a cProfile of the reduced rebuild + critical load',
    )
    parser.add_argument(
        '--part',
        choices=('all', 'batch', 'grid'),
        default='all',
        help='batch: only section 3c (query --batch with windows against the naive script); '
        'grid: only the window search from its default grid against finer and coarser ones',
    )
    args, _ = parser.parse_known_args(argv)
    if args.part == 'grid':
        print('## beck_monitor engine benchmark, the window search grid')
        run_grid(args.quick)
        return 0
    if args.part == 'batch':
        settings = QUICK_RUN if args.quick else FULL_RUN
        print(
            '## beck_monitor engine benchmark, section 3c' + (' (--quick)' if args.quick else '')
        )
        print()
        print('\n'.join(machine_info()))
        ratio, ratio_one, worst = run_batch_windows(settings)
        print()
        print(
            f'3c: {ratio:.1f}x as set, {ratio_one:.1f}x with one BLAS thread (target '
            f'{TARGET_BATCH_SPEEDUP:g}x); worst boundary {worst:.2e} % (target '
            f'{TARGET_BATCH_ACCURACY_PCT:g} %)'
        )
        return 0
    if args.profile:
        vehicle = params.vehicle_from(params.DEFAULTS)
        configs = payloads(QUICK_RUN.configs if args.quick else FULL_RUN.configs)
        for payload in configs[:3]:
            critical_load(build_model(make_column(vehicle, payload), ELEMENTS, MODES), P_MAX)
        profile_reduced(vehicle, configs, 2 if args.quick else 4)
        return 0
    run(QUICK_RUN if args.quick else FULL_RUN, args.quick)
    return 0


if __name__ == '__main__':
    sys.exit(main())
