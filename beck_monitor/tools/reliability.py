"""The probability of instability below a thrust, for uncertain parameters: ``reliability``.

``reliability`` or ``python -m beck_monitor.tools.reliability``. The vehicle is the node's
parameter file; the uncertain parameters, named as in the parameter table and in SI, with their
distributions in a YAML file::

    distributions:
      vehicle.external_damping: {distribution: lognormal, mean: 20.0, std: 15.0}
      payload.mass: {distribution: normal, mean: 150.0, std: 60.0,
                     truncate: {low: 60.0, high: 300.0}}
      vehicle.internal_damping_time: {distribution: uniform, low: 0.0, high: 0.002}
    correlations:
      - [vehicle.external_damping, payload.mass, 0.3]

(correlations are those of a normal copula). The failure event is ``critical thrust <= T``: the
first critical thrust as ``query --params`` gives it (``sweep``'s evaluation), a configuration
stable up to p_max counted at the thrust of p_max (a lower bound: the probability is then an
upper bound, and ``censored`` says how many of the points the answer rests on that concerned:
the failing points of the sample, or FORM's and SORM's design point and the differences taken
around it). Methods (OpenTURNS):

- ``form``: the design point (most probable failure point) and the importance factors; no
  sampling interval (an approximation whose error is not estimated).
- ``sorm``: FORM's design point with the curvatures there; the probability is Breitung's and the
  interval spans Breitung's, Hohenbichler's and Tvedt's approximations.
- ``subset``: subset simulation, for small probabilities; interval from its variance estimate.
- ``mc``: crude Monte Carlo on the dask cluster, the check of the others; Clopper-Pearson
  interval.

::

    reliability --params config/monitor.yaml --distributions damping.yaml --thrust 3.0e5 \\
        --method form --json
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import math
from pathlib import Path
import sys
import time
from typing import Any, NamedTuple, TYPE_CHECKING

from beck_monitor.core.params import inert, load_params_file, model_settings_from, SPECS, validate
from beck_monitor.core.strict_json import dumps
from beck_monitor.tools import cli, cluster
from beck_monitor.tools.cluster import ClusterError
from beck_monitor.tools.sweep import Evaluator, FAILED, SWEPT_GROUPS

if TYPE_CHECKING:
    import numpy as np

METHODS = ('form', 'sorm', 'subset', 'mc')
KINDS = ('normal', 'lognormal', 'uniform')
CONFIDENCE = 0.95
# Evaluations FORM's and SORM's optimiser may spend looking for the design point.
DESIGN_POINT_CALLS = 200
# Levels subset simulation may take (each about a tenth of the probability of the last):
# past them, about 1e-15, it stops and says so.
SUBSET_LEVELS = 15
# Points of a subset level per call of the limit state (one batch on the cluster): a level's
# size is a whole number of them.
SUBSET_BLOCK = 200
# Finite-difference steps of the limit state's gradient and Hessian, in each marginal's
# standard normal space (``_Steps``): the limit state carries a relative error of about 1e-6
# (the engine's located load), so a gradient's noise is about 1e-6 / (2 * 0.01) per unit of
# it and a Hessian's 2e-6 / 0.1^2, against truncation errors of order step^2.
GRADIENT_STEP = 1e-2
HESSIAN_STEP = 0.1
# A distribution's reach checked against the parameter's range: its quantiles at these levels.
REACH = 1e-12
MAX_SAMPLES = 10**7
DEFAULT_SAMPLES = {'mc': 10000, 'subset': 1000}
# Thrust levels of the picture, as fractions of --thrust.
PLOT_LEVELS = (0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4)


@dataclass(frozen=True)
class Marginal:
    """One uncertain parameter: its table name, distribution and parameters (SI)."""

    name: str
    kind: str
    first: float
    second: float
    truncate: tuple[float, float] | None = None

    def distribution(self):
        """The OpenTURNS distribution."""
        import openturns as ot

        if self.kind == 'normal':
            base = ot.Normal(self.first, self.second)
        elif self.kind == 'lognormal':
            base = ot.LogNormalMuSigma(self.first, self.second, 0.0).getDistribution()
        else:
            base = ot.Uniform(self.first, self.second)
        if self.truncate is None:
            return base
        return ot.TruncatedDistribution(base, ot.Interval(*self.truncate))


@dataclass(frozen=True)
class Uncertainty:
    """The marginals and the normal copula's correlation matrix (rows in marginal order)."""

    marginals: tuple[Marginal, ...]
    correlation: tuple[tuple[float, ...], ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.marginals)

    def distribution(self):
        import openturns as ot

        d = len(self.marginals)
        matrix = ot.CorrelationMatrix(d)
        for i in range(d):
            for j in range(d):
                matrix[i, j] = self.correlation[i][j]
        copula = ot.NormalCopula(matrix) if d > 1 else ot.IndependentCopula(1)
        return ot.JointDistribution([m.distribution() for m in self.marginals], copula)


def _number(value: Any, name: str) -> float:
    return cli.number(value, name)


def _marginal(name: str, entry: Any, base: Mapping[str, Any], where: str) -> Marginal:
    spec = SPECS.get(name)
    if spec is None or not name.startswith(SWEPT_GROUPS) or spec.kind is not float:
        raise ValueError(f'{where}: {name!r} is not an uncertain number of the parameter table')
    if not isinstance(entry, dict) or entry.get('distribution') not in KINDS:
        raise ValueError(
            f'{where}: {name} must be {{distribution: {"|".join(KINDS)}, ...}}, got '
            f'{cli.shown(entry)}'
        )
    kind = entry['distribution']
    keys = ('low', 'high') if kind == 'uniform' else ('mean', 'std')
    allowed = {'distribution', 'truncate', *keys}
    extra = sorted(str(key) for key in entry if key not in allowed)
    missing = [key for key in keys if key not in entry]
    if extra or missing:
        problem = f'unknown key {extra[0]!r}' if extra else f'no {missing[0]}'
        raise ValueError(
            f'{where}: {name} ({kind}): {problem} (keys: {", ".join(keys)}, truncate)'
        )
    first, second = (_number(entry[key], f'{where}: {name}.{key}') for key in keys)
    if kind == 'uniform' and not first < second:
        raise ValueError(f'{where}: {name} must have low < high, got {first!r} and {second!r}')
    if kind != 'uniform' and not second > 0.0:
        raise ValueError(f'{where}: {name}.std must be > 0, got {second!r}')
    if kind == 'lognormal' and not first > 0.0:
        raise ValueError(f'{where}: {name}.mean of a lognormal must be > 0, got {first!r}')
    truncate = None
    if 'truncate' in entry:
        bounds = entry['truncate']
        if not isinstance(bounds, dict) or set(bounds) != {'low', 'high'}:
            raise ValueError(
                f'{where}: {name}.truncate must be {{low: .., high: ..}}, got {cli.shown(bounds)}'
            )
        low, high = (_number(bounds[k], f'{where}: {name}.truncate.{k}') for k in ('low', 'high'))
        if not low < high:
            raise ValueError(f'{where}: {name}.truncate must have low < high')
        truncate = (low, high)
    marginal = Marginal(name, kind, first, second, truncate)
    try:
        if truncate is not None:
            import openturns as ot

            if (
                Marginal(name, kind, first, second)
                .distribution()
                .computeProbability(ot.Interval(*truncate))
                <= 1e-300
            ):
                raise ValueError(f'{where}: {name}.truncate holds no probability')
        distribution = marginal.distribution()
        quantiles = [distribution.computeQuantile(level)[0] for level in (REACH, 1.0 - REACH)]
    except (TypeError, RuntimeError) as error:
        # OpenTURNS' own refusals of the parameters (SWIG raises them as these): a lognormal
        # whose std dwarfs its mean beyond floating point, a truncation below its resolution.
        why = ' '.join(str(error).split())
        raise ValueError(f'{where}: {name} ({kind}) cannot be built: {why}') from None
    unit = f' {spec.unit}' if spec.unit else ''
    for level, value in zip((REACH, 1.0 - REACH), quantiles):
        try:
            validate({**base, name: value})
        except ValueError as error:
            # A uniform's reach is its own bounds: those move, the others' tails are cut.
            fix = 'move its bounds within the range' if kind == 'uniform' else 'truncate it'
            raise ValueError(
                f'{where}: {name} reaches {value:.4g}{unit} (quantile {level:.15g}), where '
                f'{error}; {fix}'
            ) from None
    return marginal


def read_distributions(path: str | Path, base: Mapping[str, Any]) -> Uncertainty:
    """The distributions of a YAML file (module docstring), checked: every parameter a
    number of the table's vehicle, payload or support groups, each distribution within the
    parameter's range (quantiles ``REACH`` and ``1 - REACH``), the correlation matrix
    positive definite. ValueError naming the file and the bad entry."""
    where = f'--distributions {str(path)!r}'
    document = cli.read_yaml(path, where)
    if not isinstance(document, dict) or not isinstance(document.get('distributions'), dict):
        raise ValueError(f'{where} must hold a mapping distributions: {{name: {{...}}}}')
    unknown = sorted(str(k) for k in document if k not in ('distributions', 'correlations'))
    if unknown:
        raise ValueError(
            f'{where}: unknown key {unknown[0]!r} (known: distributions, correlations)'
        )
    entries = document['distributions']
    if not entries or len(entries) > 12:
        raise ValueError(f'{where}: from 1 to 12 distributions, got {len(entries)}')
    marginals = tuple(_marginal(str(n), e, base, where) for n, e in entries.items())
    names = [m.name for m in marginals]
    for name in names:
        why = inert(name, base, names)
        if why:
            raise ValueError(f'{where}: {name} has no effect here: {why}')
    d = len(names)
    matrix = [[1.0 if i == j else 0.0 for j in range(d)] for i in range(d)]
    pairs = document.get('correlations') or []
    if not isinstance(pairs, list):
        raise ValueError(f'{where}: correlations must be a list of [name, name, rho]')
    given: dict[frozenset[int], int] = {}
    for number, pair in enumerate(pairs, 1):
        if not (isinstance(pair, list) and len(pair) == 3 and all(p in names for p in pair[:2])):
            raise ValueError(
                f'{where}: a correlation must be [name, name, rho] of two distributions, '
                f'got {cli.shown(pair)}'
            )
        i, j = names.index(pair[0]), names.index(pair[1])
        if i == j:
            raise ValueError(f'{where}: a correlation joins two parameters, got {pair[0]} twice')
        if frozenset((i, j)) in given:
            # In either order, a later pair would silently replace the earlier one.
            raise ValueError(
                f'{where}: the correlation of {pair[0]} and {pair[1]} is given twice '
                f'(correlations {given[frozenset((i, j))]} and {number}): give it once'
            )
        given[frozenset((i, j))] = number
        rho = cli.number(pair[2], f'{where}: correlation of {pair[0]} and {pair[1]}', -1.0, 1.0)
        matrix[i][j] = matrix[j][i] = rho
    import numpy as np

    if d > 1 and np.linalg.eigvalsh(np.array(matrix)).min() <= 1e-10:
        raise ValueError(f'{where}: the correlations do not make a positive definite matrix')
    return Uncertainty(marginals, tuple(tuple(row) for row in matrix))


# -- the limit state -------------------------------------------------------------------------


class LimitState:
    """Critical thrusts of samples of the uncertain parameters, on the cluster or here.

    A configuration stable up to p_max counts at the thrust of p_max (a lower bound). An engine
    refusal raises ValueError naming the point: a probability over points that cannot be
    assessed is not known.
    """

    def __init__(self, evaluator: Evaluator, client: Any = None, batch: int | None = None):
        self.evaluator = evaluator
        self.client = client
        self.batch = batch
        self.evaluations = 0
        # What each call saw, in order: what a method that found no answer had seen (four
        # numbers a call, whatever its size).
        self.seen: list[Call] = []

    def thrusts(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(critical thrust, N, with p_max's thrust for a stable one; whether stable) of
        every row of ``points``."""
        import numpy as np

        from beck_monitor.tools.cluster import batch_size, map_batches, worker_count

        points = np.atleast_2d(np.asarray(points, dtype=float))
        n = len(points)
        workers = 1 if self.client is None else worker_count(self.client)
        size = batch_size(n, workers, self.batch)
        batches = (
            (k, (k * size, points[k * size : (k + 1) * size])) for k in range(-(-n // size))
        )
        thrust = np.empty(n)
        stable = np.zeros(n, dtype=bool)
        for number, columns in map_batches(
            self.client if n > 1 else None, self.evaluator, batches, sizes=lambda b: len(b[1])
        ):
            for k, mode in enumerate(columns['mode']):
                if mode == FAILED:
                    where = ', '.join(
                        f'{name} = {columns[name][k]:.6g}' for name in self.evaluator.names
                    )
                    raise ValueError(
                        f'the engine refused the point {where}: {columns["reason"][k]}'
                    )
            first = number * size
            critical = np.array(columns['critical_thrust_n'])
            searched = np.array(columns['searched_thrust_n'])
            is_stable = np.isnan(critical)
            thrust[first : first + len(critical)] = np.where(is_stable, searched, critical)
            stable[first : first + len(critical)] = is_stable
        self.evaluations += n
        if n:
            self.seen.append(Call(float(thrust.min()), float(thrust.max()), int(stable.sum()), n))
        return thrust, stable


class Call(NamedTuple):
    """One call of ``LimitState.thrusts``: its lowest and highest thrust (N; p_max's for a
    stable point), how many of its points were stable up to p_max, and how many it had."""

    lowest: float
    highest: float
    stable: int
    points: int


def _spread(calls: Sequence[Call]) -> tuple[float, float, int, int]:
    """The lowest and highest thrust of ``calls``, their stable points and all their points."""
    return (
        min(c.lowest for c in calls),
        max(c.highest for c in calls),
        sum(c.stable for c in calls),
        sum(c.points for c in calls),
    )


@dataclass(frozen=True)
class Estimate:
    """A probability of ``critical thrust <= thrust`` and how it was found.

    ``interval`` is None where the method gives none (``interval_reason`` says why);
    ``design_point`` and ``importance`` None for the sampling methods.
    """

    method: str
    thrust: float
    probability: float
    interval: tuple[float, float] | None
    interval_reason: str
    evaluations: int
    design_point: dict[str, float] | None = None
    importance: dict[str, float] | None = None
    reliability_index: float | None = None
    censored: int = 0
    samples: int | None = None
    # 'confidence': a confidence interval at CONFIDENCE; 'spread': the range of SORM's
    # approximations, a measure of the curvature's effect and no confidence interval.
    interval_kind: str = 'confidence'

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            'probability': self.probability,
            'interval': None if self.interval is None else list(self.interval),
            'confidence': (
                CONFIDENCE
                if self.interval is not None and self.interval_kind == 'confidence'
                else None
            ),
            'method': self.method,
            'evaluations': self.evaluations,
            'thrust_n': self.thrust,
            'design_point': self.design_point,
            'importance': self.importance,
            'reliability_index': self.reliability_index,
            'censored': self.censored,
            # Failing points stable up to p_max count at its thrust, a lower bound of their
            # critical thrust: the probability is then an upper bound.
            'upper_bound': self.censored > 0,
            'samples': self.samples,
        }
        if self.interval is None:
            out['interval_reason'] = self.interval_reason
            out['confidence_reason'] = self.interval_reason
        elif self.interval_kind == 'spread':
            out['confidence_reason'] = (
                "the interval spans Breitung's, Hohenbichler's and Tvedt's approximations: "
                'not a confidence interval'
            )
        if self.design_point is None:
            why = f'{self.method} samples the distribution: it has no design point (use form)'
            out.update(design_point_reason=why, importance_reason=why)
            out['reliability_index_reason'] = why
        if self.samples is None:
            out['samples_reason'] = f'{self.method} is not a sampling method'
        return out


class _Steps:
    """The points either side of a parameter value one ``step`` apart in the standard
    normal space of its own marginal: x+- = F^-1(Phi(Phi^-1(F(x)) +- step)).

    OpenTURNS' default finite differences step 1e-5 in the parameter's own unit, noise for a
    stiffness of 1e6 N/m (the engine's load is known to about 1e-6 relative) and off its
    support for a small damping near 0. A step in each marginal's standard space is the same
    fraction of its spread wherever the point lies, and stays inside its support."""

    def __init__(self, uncertainty: Uncertainty) -> None:
        self.marginals = [m.distribution() for m in uncertainty.marginals]

    def around(self, x: Sequence[float], step: float) -> list[tuple[float, float]]:
        from scipy.stats import norm

        out = []
        for marginal, value in zip(self.marginals, x):
            u = float(norm.ppf(min(max(marginal.computeCDF(value), 1e-15), 1.0 - 1e-15)))
            low, high = (
                marginal.computeQuantile(float(norm.cdf(u + sign * step)))[0] for sign in (-1, 1)
            )
            if not low < value < high:
                # Where the quantiles do not straddle the value (a flat distribution function,
                # a tail beyond 1e-15), a step of the same size relative to the value.
                size = step * max(abs(value), 1e-12)
                low, high = value - size, value + size
            out.append((low, high))
        return out


class _Seen:
    """Which points a method evaluated were stable up to p_max (counted at its thrust, a
    lower bound of their critical thrust): where a method's answer rests on such points,
    the limit state it saw lies below the true one and its probability is an upper bound.

    The stable points are kept (few where p_max reaches the instabilities); every evaluated
    point only with ``every`` (FORM's and SORM's few hundred), which lets ``count`` tell a
    point not evaluated yet from an unstable one. ``last`` holds the stable flags of the
    newest call of each kind ('gradient', 'hessian')."""

    def __init__(self, every: bool) -> None:
        # An error of the limit state itself (the engine's, or this module's), which
        # OpenTURNS passes on with its own type: it must not read as OpenTURNS' refusal.
        self.error: Exception | None = None
        self.stable: set[tuple[float, ...]] = set()
        self.evaluated: set[tuple[float, ...]] | None = set() if every else None
        self.last: dict[str, list[bool]] = {}

    def add(self, points: np.ndarray, stable: np.ndarray, kind: str | None = None) -> None:
        keys = list(map(tuple, points.tolist()))
        flags = [bool(f) for f in stable]
        self.stable.update(k for k, f in zip(keys, flags) if f)
        if self.evaluated is not None:
            self.evaluated.update(keys)
        if kind is not None:
            self.last[kind] = flags

    def count(self, points: Any, limit: LimitState) -> int:
        """How many of ``points`` are stable up to p_max. With ``every``, those not
        evaluated yet are evaluated by ``limit`` (and counted in its evaluations); without,
        every one of them must have been."""
        import numpy as np

        keys = [tuple(float(v) for v in p) for p in points]
        if self.evaluated is not None:
            missing = [k for k in dict.fromkeys(keys) if k not in self.evaluated]
            if missing:
                _, stable = limit.thrusts(np.array(missing))
                self.add(np.array(missing), stable)
        return sum(k in self.stable for k in keys)


def _ot_event(uncertainty: Uncertainty, limit: LimitState, thrust: float, seen: _Seen):
    import numpy as np
    import openturns as ot

    def values(points: np.ndarray, kind: str | None = None) -> np.ndarray:
        points = np.atleast_2d(np.asarray(points, dtype=float))
        try:
            critical, stable = limit.thrusts(points)
        except Exception as error:
            seen.error = error
            raise
        seen.add(points, stable, kind)
        # Relative to the thrust: the optimiser's tolerances are absolute (1e-5).
        return critical / thrust - 1.0

    def g(sample: Any) -> list[list[float]]:
        return [[float(v)] for v in values(np.array(sample))]

    steps = _Steps(uncertainty)
    d = len(uncertainty.names)

    def gradient(point: Any) -> list[list[float]]:
        # Central differences, every point of them in one call (one batch on the cluster).
        x = np.array(point, dtype=float)
        around = steps.around(x, GRADIENT_STEP)
        points = np.repeat(x[None, :], 2 * d, axis=0)
        for i, (low, high) in enumerate(around):
            points[2 * i, i], points[2 * i + 1, i] = low, high
        g_ = values(points, 'gradient')
        return [
            [float((g_[2 * i + 1] - g_[2 * i]) / (high - low))]
            for i, (low, high) in enumerate(around)
        ]

    def hessian(point: Any) -> list[list[list[float]]]:
        x = np.array(point, dtype=float)
        around = steps.around(x, HESSIAN_STEP)
        pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
        points = [x.copy()]
        for i, (low, high) in enumerate(around):
            for end in (low, high):
                p = x.copy()
                p[i] = end
                points.append(p)
        for i, j in pairs:
            for a in around[i]:
                for b in around[j]:
                    p = x.copy()
                    p[i], p[j] = a, b
                    points.append(p)
        g_ = values(np.array(points), 'hessian')
        centre = g_[0]
        h = np.zeros((d, d))
        for i, (low, high) in enumerate(around):
            below, above = g_[1 + 2 * i], g_[2 + 2 * i]
            left, right = x[i] - low, high - x[i]
            h[i, i] = 2.0 * ((above - centre) / right - (centre - below) / left) / (left + right)
        start = 1 + 2 * d
        for k, (i, j) in enumerate(pairs):
            mm, mp, pm, pp = g_[start + 4 * k : start + 4 * k + 4]
            width_i = around[i][1] - around[i][0]
            width_j = around[j][1] - around[j][0]
            h[i, j] = h[j, i] = (pp - pm - mp + mm) / (width_i * width_j)
        return [[[float(h[i, j])] for j in range(d)] for i in range(d)]

    distribution = uncertainty.distribution()
    function = ot.PythonFunction(d, 1, func_sample=g, gradient=gradient, hessian=hessian)
    output = ot.CompositeRandomVector(function, ot.RandomVector(distribution))
    return distribution, ot.ThresholdEvent(output, ot.LessOrEqual(), 0.0)


class NoDesignPoint(RuntimeError):
    """FORM or SORM found no design point at ``thrust``: the message says what the points
    it tried showed (all unstable, all stable, or both: the optimiser did not settle)."""

    def __init__(
        self, method: str, thrust: float, seen: Sequence[Call], error: BaseException
    ) -> None:
        at = f'{thrust:g} N'
        if not seen:
            why = ' '.join(str(error).split())
        else:
            lowest, highest, stable, points = _spread(seen)
            spread = f'critical thrust {lowest:.4g} to {highest:.4g} N'
            if stable == points:
                # Each counts at p_max's thrust: the limit state the optimiser saw is flat
                # (or p_max's thrust alone), whatever the critical thrusts beyond it are.
                span = f'{lowest:.4g}' + (f' to {highest:.4g}' if highest > lowest else '')
                why = (
                    f'every configuration it tried is stable up to p_max (its thrust {span} '
                    'N), so what it saw of the limit state '
                    'is not the critical thrust and tells nothing of the probability: '
                    'raise model.p_max'
                )
            elif stable:
                why = (
                    f'{stable} of the {points} configurations it tried are stable up to '
                    f'p_max, counted at its thrust ({spread}): where they are, the limit '
                    'state is not the critical thrust, and it found no design point: raise '
                    'model.p_max (--method mc gives an upper bound)'
                )
            elif highest <= thrust:
                why = (
                    f'every configuration it tried is unstable at or below {at} ({spread}): '
                    'the probability is close to 1 (--method mc tells how close)'
                )
            elif lowest > thrust:
                why = (
                    f'no configuration it tried is unstable at or below {at} ({spread}): the '
                    'probability is small or zero (try --method subset or mc)'
                )
            else:
                why = (
                    f'its points lie either side of {at} ({spread}) but it found no design '
                    f'point within {DESIGN_POINT_CALLS} evaluations (try --method mc)'
                )
        super().__init__(f'{method} at {at}: {why}')
        self.thrust = thrust


def _analytical(
    method: str, uncertainty: Uncertainty, limit: LimitState, thrust: float
) -> Estimate:
    import openturns as ot

    before, seen = limit.evaluations, len(limit.seen)
    points = _Seen(every=True)
    distribution, event = _ot_event(uncertainty, limit, thrust, points)
    solver = ot.AbdoRackwitz()
    solver.setStartingPoint(distribution.getMean())
    # Where no instability lies at or below the thrust, the optimiser walks towards the
    # distributions' tails, whose columns (huge damping) are the slowest to search: bound it.
    solver.setMaximumCallsNumber(DESIGN_POINT_CALLS)
    algorithm = ot.FORM(solver, event) if method == 'form' else ot.SORM(solver, event)
    try:
        algorithm.run()
    except RuntimeError as error:
        if points.error is not None:
            raise points.error from None
        raise NoDesignPoint(method, thrust, limit.seen[seen:], error) from None
    result = algorithm.getResult()
    names = uncertainty.names
    point = result.getPhysicalSpaceDesignPoint()
    # The answer rests on the design point and the differences taken around it (the last
    # gradient; SORM's Hessian there): a stable one among them puts p_max's thrust where the
    # method takes the limit state for an instability's. The optimiser evaluated the design
    # point already.
    here = points.count([list(point)], limit)
    kinds = ('gradient',) if method == 'form' else ('gradient', 'hessian')
    censored = here + sum(sum(points.last.get(kind, [])) for kind in kinds)
    factors = result.getImportanceFactors()
    common = dict(
        design_point={n: float(point[i]) for i, n in enumerate(names)},
        importance={n: float(factors[i]) for i, n in enumerate(names)},
        reliability_index=float(result.getHasoferReliabilityIndex()),
        evaluations=limit.evaluations - before,
        censored=censored,
    )
    if method == 'form':
        return Estimate(
            'form',
            thrust,
            float(result.getEventProbability()),
            None,
            'FORM linearises the limit state at the design point: its error is not '
            'estimated (check it with --method mc or subset)',
            **common,
        )
    variants = [
        float(result.getEventProbabilityBreitung()),
        float(result.getEventProbabilityHohenbichler()),
        float(result.getEventProbabilityTvedt()),
    ]
    finite = [v for v in variants if math.isfinite(v)]
    return Estimate(
        'sorm',
        thrust,
        variants[0],
        (min(finite), max(finite)) if finite else None,
        'no SORM approximation is finite here',
        interval_kind='spread',
        **common,
    )


def _subset(
    uncertainty: Uncertainty, limit: LimitState, thrust: float, samples: int, seed: int
) -> Estimate:
    import openturns as ot

    ot.RandomGenerator.SetSeed(seed)
    before, seen = limit.evaluations, len(limit.seen)
    # Every point of the last level's sample was evaluated, at that level or before it.
    points = _Seen(every=False)
    _, event = _ot_event(uncertainty, limit, thrust, points)
    algorithm = ot.SubsetSampling(event)
    # One block is one call of the limit state: the cluster evaluates it in batches.
    block = min(samples, SUBSET_BLOCK)
    per_level = block * max(1, samples // block)
    algorithm.setBlockSize(block)
    algorithm.setMaximumOuterSampling(max(1, samples // block))
    # The last level's samples: which of its failing points are stable up to p_max.
    algorithm.setKeepSample(True)
    # Where no failure can be reached, the levels would go on to OpenTURNS' floor (1e-154):
    # about 150 levels, hours of searches. Each level takes a tenth of the last.
    budget = SUBSET_LEVELS * per_level
    algorithm.setStopCallback(lambda: limit.evaluations - before > budget)

    def unfinished(levels: str, error: BaseException | None = None) -> SubsetUnfinished:
        lowest, _, stable, count = _spread(limit.seen[seen:])
        spent = limit.evaluations - before
        if error is not None and not stable:
            return SubsetUnfinished(
                f'subset at {thrust:g} N: OpenTURNS stopped after {levels} ({spent} '
                f'evaluations; the lowest critical thrust {lowest:.4g} N): '
                f'{" ".join(str(error).split())} (try --method mc)'
            )
        if lowest <= thrust or error is not None:
            # Points fail, yet the levels did not narrow onto them: where most points are
            # stable up to p_max they tie at its thrust, and a level's quantile stays there.
            detail = f'{spent} evaluations; the lowest critical thrust {lowest:.4g} N'
            if stable:
                detail += (
                    f'; {stable} of its {count} points stable up to p_max, tied at its thrust'
                )
            advice = 'raise model.p_max, or try --method mc' if stable else 'try --method mc'
            reach = 'did not reach the failures it found' if lowest <= thrust else 'found none'
            return SubsetUnfinished(
                f'subset at {thrust:g} N: its levels {reach} within {levels} ({detail}): {advice}'
            )
        return SubsetUnfinished(
            f'subset at {thrust:g} N: no failure within {levels} '
            f'({spent} evaluations; the lowest critical thrust found '
            f'{lowest:.4g} N): the probability is below what it can tell (try form)'
        )

    try:
        algorithm.run()
    except (RuntimeError, TypeError) as error:
        # OpenTURNS raises its own refusals as these (SWIG). The budget's stop is one; points
        # tied at p_max's thrust give a level no spread, and its variance estimate another.
        if points.error is not None:
            raise points.error from None
        if limit.evaluations - before > budget:
            raise unfinished(f'{SUBSET_LEVELS} levels') from None
        if not limit.seen[seen:]:
            raise
        raise unfinished(f'{algorithm.getStepsNumber()} levels', error) from None
    if _spread(limit.seen[seen:])[0] > thrust:
        # Levels of few points can stall short of the event and still end with an estimate
        # (OpenTURNS 1.28 gave 0.01 for an event no point reached): no point failed, so no
        # probability was measured.
        raise unfinished(f'{algorithm.getStepsNumber()} levels')
    result = algorithm.getResult()
    p = float(result.getProbabilityEstimate())
    last = algorithm.getStepsNumber() - 1
    failing = algorithm.getInputSample(last, ot.SubsetSampling.EVENT1)
    censored = points.count(list(failing), limit)
    if algorithm.getStepsNumber() <= 1:
        # The first level reached the event: that is crude Monte Carlo on its samples, whose
        # exact interval holds where the asymptotic one collapses (every sample failing).
        failures = round(p * per_level)
        interval = clopper_pearson(failures, per_level)
        p = failures / per_level
    else:
        interval = _subset_interval(
            list(algorithm.getProbabilityEstimatePerStep()),
            list(algorithm.getGammaPerStep()),
            per_level,
        )
    return Estimate(
        'subset',
        thrust,
        p,
        interval,
        '',
        limit.evaluations - before,
        censored=censored,
        samples=per_level,
    )


def _subset_interval(
    probabilities: Sequence[float], gammas: Sequence[float], per_level: int
) -> tuple[float, float]:
    """The confidence interval of a subset estimate from its levels' probabilities
    (``probabilities[k]``: the estimate after level k) and their chains' correlation factors.

    Each level's conditional probability c has the coefficient of variation
    sqrt((1 - c) / (c N) (1 + gamma)) (Au and Beck 2001). OpenTURNS adds their squares, as if
    the levels were independent, but each level's chains start from the last one's failing
    points: its interval holds the probability far less often than it says on limit states
    whose probability is known (doc/studies.md). Their sum, the bound for fully correlated
    levels, with a lognormal interval (the estimate is a product of the levels' and skewed,
    its mean above its median), holds it about as often as it says.
    """
    conditional = [probabilities[0]] + [
        b / a for a, b in zip(probabilities, probabilities[1:]) if a > 0.0
    ]
    delta = sum(
        math.sqrt(max(0.0, (1.0 - c) / (c * per_level) * (1.0 + g)))
        for c, g in zip(conditional, gammas)
        if c > 0.0
    )
    p = probabilities[-1]
    width = _z() * math.sqrt(math.log1p(delta * delta))
    return p * math.exp(-width), min(1.0, p * math.exp(width))


class SubsetUnfinished(RuntimeError):
    """Subset simulation reached no failure within ``SUBSET_LEVELS`` levels."""


def _z() -> float:
    from scipy.stats import norm

    return float(norm.ppf(0.5 + 0.5 * CONFIDENCE))


def clopper_pearson(failures: int, n: int) -> tuple[float, float]:
    """The exact binomial (Clopper-Pearson) interval of ``failures`` in ``n`` at
    ``CONFIDENCE``."""
    from scipy.stats import beta

    alpha = 1.0 - CONFIDENCE
    low = 0.0 if failures == 0 else float(beta.ppf(alpha / 2, failures, n - failures + 1))
    high = 1.0 if failures == n else float(beta.ppf(1 - alpha / 2, failures + 1, n - failures))
    return low, high


@dataclass(frozen=True)
class MonteCarlo:
    """Critical thrusts (N) of a crude Monte Carlo sample, for estimates at any thrust."""

    thrusts: np.ndarray
    stable: np.ndarray

    def estimate(self, thrust: float, evaluations: int) -> Estimate:
        n = len(self.thrusts)
        failed = self.thrusts <= thrust
        failures = int(failed.sum())
        return Estimate(
            'mc',
            thrust,
            failures / n,
            clopper_pearson(failures, n),
            '',
            evaluations,
            censored=int((failed & self.stable).sum()),
            samples=n,
        )


def monte_carlo(uncertainty: Uncertainty, limit: LimitState, samples: int, seed: int):
    """Critical thrusts of ``samples`` points drawn from the distribution (seeded)."""
    import numpy as np
    import openturns as ot

    ot.RandomGenerator.SetSeed(seed)
    points = np.array(uncertainty.distribution().getSample(samples))
    thrusts, stable = limit.thrusts(points)
    return MonteCarlo(thrusts, stable)


def estimate(
    method: str,
    uncertainty: Uncertainty,
    limit: LimitState,
    thrust: float,
    samples: int,
    seed: int,
) -> Estimate:
    """``method``'s estimate of the probability that the critical thrust is <= ``thrust``."""
    if method in ('form', 'sorm'):
        return _analytical(method, uncertainty, limit, thrust)
    if method == 'subset':
        return _subset(uncertainty, limit, thrust, samples, seed)
    before = limit.evaluations
    sample = monte_carlo(uncertainty, limit, samples, seed)
    return sample.estimate(thrust, limit.evaluations - before)


def plot_probability(estimates: Sequence[Estimate], thrust: float, path: Path) -> None:
    """The probability against thrust with its intervals, ``thrust`` marked."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.0, 5.0), dpi=100, layout='constrained')
    xs = [e.thrust * 1e-3 for e in estimates]
    ys = [e.probability for e in estimates]
    ax.plot(xs, ys, 'o-', color='#e66100', label=f'{estimates[0].method} estimate')
    with_interval = [e for e in estimates if e.interval is not None]
    if with_interval:
        ax.fill_between(
            [e.thrust * 1e-3 for e in with_interval],
            [max(e.interval[0], 1e-12) for e in with_interval],
            [e.interval[1] for e in with_interval],
            color='#e66100',
            alpha=0.2,
            label=f'{100 * CONFIDENCE:g} % interval',
        )
    ax.axvline(thrust * 1e-3, color='0.3', linestyle=':', label='--thrust')
    if any(y > 0 for y in ys):
        ax.set_yscale('log')
    ax.set_xlabel('thrust T (kN)')
    ax.set_ylabel('P(first critical thrust <= T)')
    ax.set_title('Probability of instability below a thrust', fontsize=11)
    ax.grid(True, which='both', color='0.92')
    ax.legend(fontsize=9)
    fig.savefig(path)
    plt.close(fig)


# -- command line ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(
        prog='reliability',
        description='Probability that the first critical thrust lies below a thrust, for '
        'parameter distributions (OpenTURNS; Monte Carlo on a dask cluster).',
    )
    parser.add_argument('--params', required=True, metavar='FILE', help="the node's YAML file")
    parser.add_argument(
        '--distributions', required=True, metavar='FILE', help='YAML of the distributions (SI)'
    )
    parser.add_argument(
        '--thrust',
        required=True,
        # A first critical thrust is positive: at T <= 0 there is no question to answer.
        type=cli.argument(
            lambda value: cli.number(value, '--thrust', 0.0, cli.MAX_THRUST, low_open=True)
        ),
        help='thrust T > 0, N: the probability of a first critical thrust <= T',
    )
    parser.add_argument('--method', choices=METHODS, default='form', help='default form')
    parser.add_argument(
        '--samples',
        type=cli.argument(lambda value: cli.integer(value, '--samples', 10, MAX_SAMPLES)),
        default=None,
        help='mc: sample size (default 10000); subset: points per level (default 1000; at most '
        f'{SUBSET_BLOCK} or a multiple of it)',
    )
    parser.add_argument(
        '--seed',
        type=cli.argument(lambda value: cli.integer(value, '--seed', 0, 2**31 - 1)),
        default=0,
        help='seed of the sampling methods (default 0)',
    )
    cluster.add_arguments(parser)
    parser.add_argument(
        '--plot',
        metavar='PNG',
        default=None,
        help='picture of the probability against thrust (0.6 T to 1.4 T)',
    )
    parser.add_argument('--json', action='store_true', help='print one strict JSON object')
    return parser


def prepare(args: argparse.Namespace) -> tuple[Evaluator, Uncertainty]:
    values = load_params_file(args.params)
    uncertainty = read_distributions(args.distributions, values)
    settings = model_settings_from(values)
    damped = any('damping' in name for name in uncertainty.names) or any(
        values[name] > 0.0
        for name in ('vehicle.internal_damping_time', 'vehicle.external_damping')
    )
    cli.check_work(settings, 2, damped)
    if args.method in ('form', 'sorm') and args.samples is not None:
        raise ValueError(f'--samples is for mc and subset; {args.method} chooses its points')
    if args.method == 'subset' and args.samples is not None:
        if args.samples > SUBSET_BLOCK and args.samples % SUBSET_BLOCK:
            raise ValueError(
                f'--samples of subset must be at most {SUBSET_BLOCK} or a multiple of it '
                f'(its levels are blocks of {SUBSET_BLOCK}), got {args.samples}'
            )
    if args.plot is not None:
        cli.check_output(args.plot, '.png', '--plot')
    evaluator = Evaluator(tuple(values.items()), uncertainty.names, settings)
    return evaluator, uncertainty


@cli.quiet_on_broken_pipe
def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        evaluator, uncertainty = prepare(args)
    except ValueError as error:
        parser.error(str(error))
    from beck_monitor.tools.cluster import open_cluster

    samples = args.samples or DEFAULT_SAMPLES.get(args.method, 0)
    start = time.perf_counter()
    try:
        if args.workers == 1 and args.scheduler is None:
            estimates = _run(args, evaluator, uncertainty, None, samples)
        else:
            with open_cluster(args.scheduler, args.workers) as client:
                estimates = _run(args, evaluator, uncertainty, client, samples)
        if args.plot is not None:
            plot_probability(estimates[1:] or estimates, args.thrust, Path(args.plot))
    except ClusterError as error:
        parser.error(str(error))
    except OSError as error:
        parser.error(f'cannot write {error.filename}: {error.strerror}')
    except cli.ENGINE_ERRORS as error:
        parser.error(cli.engine_failure(error))
    except (NoDesignPoint, SubsetUnfinished) as error:
        parser.error(f'{error}')
    except RuntimeError as error:
        # OpenTURNS raises its other failures as these.
        parser.error(f'{args.method} failed: {" ".join(str(error).split())}')
    answer = estimates[0].to_dict()
    answer['seconds'] = time.perf_counter() - start
    if args.json:
        sys.stdout.write(dumps(answer) + '\n')
    else:
        interval = answer['interval']
        shown = (
            f'[{interval[0]:.4g}, {interval[1]:.4g}]'
            if interval is not None
            else f'no interval ({answer["interval_reason"]})'
        )
        sys.stdout.write(
            f'P(critical thrust <= {args.thrust:g} N) = {answer["probability"]:.4g} '
            f'({args.method}, {answer["evaluations"]} evaluations), {shown}\n'
        )
        if answer['upper_bound']:
            sys.stdout.write(
                f'  an upper bound: {answer["censored"]} of the points the answer rests on '
                'are stable up to p_max, counted at its thrust\n'
            )
        if answer['design_point'] is not None:
            for name, value in answer['design_point'].items():
                sys.stdout.write(
                    f'  design point {name} = {value:.6g}, importance '
                    f'{answer["importance"][name]:.3f}\n'
                )
    return 0


def _run(
    args: argparse.Namespace,
    evaluator: Evaluator,
    uncertainty: Uncertainty,
    client: Any,
    samples: int,
) -> list[Estimate]:
    """The estimate at --thrust, then (with --plot) at ``PLOT_LEVELS`` of it."""
    limit = LimitState(evaluator, client)
    levels = [args.thrust * level for level in PLOT_LEVELS] if args.plot else []
    if args.method == 'mc':
        sample = monte_carlo(uncertainty, limit, samples, args.seed)
        return [sample.estimate(t, limit.evaluations) for t in [args.thrust, *levels]]
    first = estimate(args.method, uncertainty, limit, args.thrust, samples, args.seed)
    rest = []
    for thrust in levels:
        try:
            rest.append(estimate(args.method, uncertainty, limit, thrust, samples, args.seed))
        except (NoDesignPoint, SubsetUnfinished) as error:
            # A level of the picture without a design point (no instability that low, say)
            # is left out of it; the answer at --thrust stands.
            sys.stderr.write(f'reliability: --plot leaves out {error}\n')
    return [first, *rest]


if __name__ == '__main__':
    sys.exit(main())
