"""Design sweeps of a vehicle over its parameters, on a dask cluster: ``sweep``.

``sweep`` or ``python -m beck_monitor.tools.sweep``. The vehicle is the node's parameter file;
the ranges, in SI and named as in the parameter table (``beck_monitor.core.params``), come from
a YAML file::

    ranges:
      payload.mass: {low: 20.0, high: 100.0}
      payload.position: {low: 1.0, high: 5.0}
      support.stiffness: {low: 1.0e4, high: 1.0e6, scale: log}

and the points from a full grid (``--grid N``: N values per parameter) or from ``--samples N``
points of a Latin hypercube or a scrambled Sobol sequence (``--design lhs|sobol``, ``--seed``)::

    sweep --params config/monitor.yaml --ranges ranges.yaml --grid 21 --out study/
    sweep --params config/monitor.yaml --ranges ranges.yaml --samples 100000 --design sobol \\
        --scheduler tcp://10.0.0.5:8786 --out study/

Each point is answered as ``query --params`` answers the same configuration
(``query.physical_assessment``): first critical thrust, mode, flutter frequency; with
``--windows`` every stability window up to p_max, with ``--worst-case`` the worst case over the
file's ``uncertainty.*`` box, with ``--thrust`` the margin and state at that thrust. Results are
written as they come, one Parquet file per task under ``DIR/points/`` (read them together with
``pyarrow.parquet.read_table('DIR/points')``), ``DIR/sweep.json`` describes the sweep, and
``DIR/pairs.png`` (and ``DIR/slice.png`` for a grid) show where instability sets in.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, TYPE_CHECKING

from beck_monitor.core.params import (
    inert,
    load_params_file,
    model_settings_from,
    physical_ranges_from,
    SPECS,
    validate,
    vehicle_from,
)
from beck_monitor.core.strict_json import dumps
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.tools import cli, cluster
from beck_monitor.tools.cluster import ClusterError

if TYPE_CHECKING:
    import numpy as np

# numpy, the engine, dask and pyarrow are imported once the arguments are checked.

DESIGNS = ('lhs', 'sobol')
SCALES = ('linear', 'log')
# The parameters a sweep may vary: the vehicle's, its payload's and its support's numbers.
SWEPT_GROUPS = ('vehicle.', 'payload.', 'support.')
MAX_PARAMETERS = 12
MAX_GRID = 1000
# Points of one sweep: the inputs of a Latin hypercube are drawn at once (8 bytes per
# parameter per point); the results go to disk as they come.
MAX_POINTS = 10**7
STATES = ('stable', 'flutter', 'divergence')
FAILED = 'failed'


@dataclass(frozen=True)
class Range:
    """One swept parameter: its table name and SI bounds, spaced linearly or logarithmically."""

    name: str
    low: float
    high: float
    scale: str = 'linear'

    def at(self, unit: np.ndarray) -> np.ndarray:
        """Values at unit coordinates in [0, 1]."""
        import numpy as np

        if self.scale == 'log':
            return self.low * (self.high / self.low) ** unit
        return self.low + (self.high - self.low) * np.asarray(unit)

    @property
    def centre(self) -> float:
        """The value at the unit coordinate 0.5."""
        return float(self.at(0.5))


def read_ranges(path: str | Path, base: Mapping[str, Any]) -> tuple[Range, ...]:
    """The ranges of a YAML file ``ranges: {name: {low, high[, scale]}}``, checked.

    Every name must be a number of the parameter table's vehicle, payload or support groups;
    each bound must pass the table's check of that parameter, and the centre of the ranges
    (the other parameters as in ``base``) must make a vehicle, and so must each bound with
    the others as in ``base`` unless ``vehicle.length`` is swept too. Whether a point's
    values make one together (a payload position within a length swept too) is then the
    point's own answer: a point that does not is a failure with its reason, as one beyond
    the engine's checked range is. Raises ValueError naming the file and the bad entry.
    """
    where = f'--ranges {str(path)!r}'
    document = cli.read_yaml(path, where)
    if not isinstance(document, dict) or not isinstance(document.get('ranges'), dict):
        raise ValueError(f'{where} must hold a mapping ranges: {{name: {{low: .., high: ..}}}}')
    unknown = sorted(str(key) for key in document if key != 'ranges')
    if unknown:
        raise ValueError(f'{where}: unknown key {unknown[0]!r} (known: ranges)')
    entries = document['ranges']
    if not entries:
        raise ValueError(f'{where}: ranges is empty')
    if len(entries) > MAX_PARAMETERS:
        raise ValueError(f'{where}: at most {MAX_PARAMETERS} parameters, got {len(entries)}')
    ranges = tuple(_range(str(name), entry, where) for name, entry in entries.items())
    names = {r.name for r in ranges}
    for r in ranges:
        why = inert(r.name, base, names)
        if why:
            raise ValueError(f'{where}: {r.name} has no effect here: {why}')
    if 'vehicle.length' not in names:
        # A position is the only number held against another (the hull's length): with the
        # length fixed, a bound off the hull fails at every point that has it.
        for r in ranges:
            for key, bound in (('low', r.low), ('high', r.high)):
                try:
                    validate({**base, r.name: bound})
                except ValueError as error:
                    raise ValueError(
                        f'{where}: {r.name}.{key} = {bound:g}{_unit(r.name)}: {error}; move '
                        'its bounds within the range'
                    ) from None
    centre = {r.name: r.centre for r in ranges}
    try:
        validate({**base, **centre})
    except ValueError as error:
        shown = ', '.join(f'{name} = {value:g}' for name, value in centre.items())
        raise ValueError(f'{where}: at the centre of the ranges ({shown}): {error}') from None
    return ranges


def _unit(name: str) -> str:
    unit = SPECS[name].unit
    return f' {unit}' if unit else ''


def _range(name: str, entry: Any, where: str) -> Range:
    spec = SPECS.get(name)
    if spec is None or not name.startswith(SWEPT_GROUPS) or spec.kind is not float:
        swept = sorted(
            n for n, s in SPECS.items() if n.startswith(SWEPT_GROUPS) and s.kind is float
        )
        raise ValueError(
            f'{where}: {name!r} is not a parameter a sweep varies (known: {", ".join(swept)})'
        )
    if not isinstance(entry, dict) or not {'low', 'high'} <= set(entry):
        raise ValueError(f'{where}: {name} must be {{low: .., high: ..}}, got {cli.shown(entry)}')
    extra = sorted(str(key) for key in entry if key not in ('low', 'high', 'scale'))
    if extra:
        raise ValueError(f'{where}: {name}: unknown key {extra[0]!r} (known: low, high, scale)')
    low, high = (
        cli.number(entry[key], f'{where}: {name}.{key}', -math.inf, math.inf)
        for key in ('low', 'high')
    )
    scale = entry.get('scale', 'linear')
    if scale not in SCALES:
        raise ValueError(f'{where}: {name}.scale must be linear or log, got {cli.shown(scale)}')
    if not low < high:
        raise ValueError(f'{where}: {name} must have low < high, got {low!r} and {high!r}')
    if scale == 'log' and low <= 0.0:
        raise ValueError(f'{where}: {name} on a log scale must have low > 0, got {low!r}')
    for bound in (low, high):
        try:
            spec.check(bound)
        except ValueError as error:
            raise ValueError(f'{where}: {error}') from None
    return Range(name, low, high, scale)


# -- the design ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Design:
    """Where the points lie: ``grid`` (``count`` values per parameter), ``lhs`` or ``sobol``
    (``count`` points in all, from ``seed``)."""

    kind: str
    count: int
    seed: int = 0

    def points(self, dimensions: int) -> int:
        """Points in all."""
        return self.count**dimensions if self.kind == 'grid' else self.count

    def unit_chunks(self, dimensions: int, size: int) -> Iterator[tuple[int, np.ndarray]]:
        """``(first point number, unit coordinates (n, dimensions))``, ``size`` points at a
        time, generated as they are asked for (a Latin hypercube at once: its strata are
        global)."""
        import numpy as np
        from scipy.stats import qmc

        total = self.points(dimensions)
        if self.kind == 'grid':
            axis = np.linspace(0.0, 1.0, self.count)
            shape = (self.count,) * dimensions
            for start in range(0, total, size):
                index = np.unravel_index(np.arange(start, min(total, start + size)), shape)
                yield start, np.stack([axis[i] for i in index], axis=1)
        elif self.kind == 'lhs':
            unit = qmc.LatinHypercube(dimensions, seed=self.seed).random(total)
            for start in range(0, total, size):
                yield start, unit[start : start + size]
        else:
            import warnings

            sobol = qmc.Sobol(dimensions, scramble=True, seed=self.seed)
            for start in range(0, total, size):
                with warnings.catch_warnings():
                    # Balance properties hold for powers of two; other counts are still
                    # a low-discrepancy sequence, which is all a sweep asks of them.
                    warnings.simplefilter('ignore', UserWarning)
                    yield start, sobol.random(min(size, total - start))


# -- one batch of points ---------------------------------------------------------------------


@dataclass(frozen=True)
class Evaluator:
    """The answers to a batch of points (sent to the workers: plain, picklable data).

    Attributes
    ----------
    base : tuple of (str, value)
        The parameter set of the file, validated.
    names : tuple of str
        The swept parameters, in the columns' order.
    settings : ModelSettings
        The file's model settings.
    windows : bool
        Also every stability window up to p_max.
    worst_case : bool
        Also the worst case over the file's ``uncertainty.*`` box.
    thrust : float or None
        Thrust (N) of the ``margin`` and ``state`` columns.
    """

    base: tuple[tuple[str, Any], ...]
    names: tuple[str, ...]
    settings: ModelSettings
    windows: bool = False
    worst_case: bool = False
    thrust: float | None = None
    ranges: tuple[Range, ...] = field(default=())

    def columns(self) -> list[str]:
        out = ['point', *self.names, 'critical_thrust_n', 'critical_load', 'mode']
        out += ['flutter_frequency_hz', 'searched_thrust_n', 'model', 'reason']
        if self.thrust is not None:
            out += ['margin', 'state']
        if self.worst_case:
            out += ['worst_critical_thrust_n', 'worst_mode']
        if self.windows:
            out.append('windows')
        return out

    def point(self, overrides: Mapping[str, float]) -> dict[str, Any]:
        """The answer at one configuration (the columns after the parameters)."""
        from beck_monitor.tools.query import physical_assessment

        row: dict[str, Any] = {
            'critical_thrust_n': math.nan,
            'critical_load': math.nan,
            'mode': FAILED,
            'flutter_frequency_hz': math.nan,
            'searched_thrust_n': math.nan,
            'model': '',
            'reason': '',
        }
        if self.thrust is not None:
            row.update(margin=math.nan, state='unknown')
        if self.worst_case:
            row.update(worst_critical_thrust_n=math.nan, worst_mode=FAILED)
        if self.windows:
            row['windows'] = []
        try:
            values = validate({**dict(self.base), **overrides})
            # Every point, not only the file's vehicle, must lie in the engine's checked
            # range: beyond it (a tail of a distribution, say) a damped search may not settle.
            cli.check_column(vehicle_from(values).column(), 'at this point')
            assessment = physical_assessment(values, self.settings, windows=self.windows)
        except cli.ENGINE_ERRORS as error:
            row['reason'] = cli.engine_failure(error)
            return row
        critical = assessment.critical_thrust
        stable = f'stable up to p_max = {self.settings.p_max:g}'
        model = assessment.model
        frequency = assessment.flutter_frequency_hz
        row.update(
            critical_thrust_n=critical if math.isfinite(critical) else math.nan,
            critical_load=(
                math.nan if assessment.critical_load is None else assessment.critical_load
            ),
            mode='stable' if assessment.mode is None else assessment.mode.value,
            flutter_frequency_hz=(math.nan if frequency is None else frequency),
            searched_thrust_n=assessment.searched_thrust,
            model=f'full, {model.elements} elements'
            if model.modes is None
            else f'reduced, {model.modes} modes',
            reason='' if math.isfinite(critical) else stable,
        )
        if self.thrust is not None:
            row['margin'] = assessment.margin(self.thrust)
            # Beyond the first instability the state needs the windows (or the spectrum).
            row['state'] = (
                assessment.state_at(self.thrust).value
                if assessment.covers(self.thrust)
                else 'unknown'
            )
        if self.windows:
            row['windows'] = [
                {'from_n': w.start, 'to_n': w.end, 'state': w.state.value}
                for w in assessment.windows
            ]
        if self.worst_case:
            from beck_monitor.core.params import checked_ranges
            from beck_monitor.engine.robust import vehicle_worst_case

            try:
                vehicle = vehicle_from(values)
                worst = vehicle_worst_case(vehicle, checked_ranges(vehicle, values), self.settings)
            except cli.ENGINE_ERRORS as error:
                row['reason'] = f'worst case: {cli.engine_failure(error)}'
            else:
                thrust = worst.critical_thrust_n
                row['worst_critical_thrust_n'] = thrust if math.isfinite(thrust) else math.nan
                mode = worst.result.mode
                row['worst_mode'] = 'stable' if mode is None else mode.value
        return row

    def __call__(self, batch: tuple[int, np.ndarray]) -> dict[str, list[Any]]:
        """Columns (``columns()``) of the points ``batch = (first number, values (n, d))``."""
        start, values = batch
        table: dict[str, list[Any]] = {name: [] for name in self.columns()}
        for i, row in enumerate(values):
            overrides = {name: float(x) for name, x in zip(self.names, row)}
            answer = self.point(overrides)
            table['point'].append(start + i)
            for name in self.names:
                table[name].append(overrides[name])
            for key, value in answer.items():
                table[key].append(value)
        return table


def schema(evaluator: Evaluator):
    """The Parquet schema of the points' files."""
    import pyarrow as pa

    fields = [pa.field('point', pa.int64())]
    fields += [pa.field(name, pa.float64()) for name in evaluator.names]
    fields += [
        pa.field('critical_thrust_n', pa.float64()),
        pa.field('critical_load', pa.float64()),
        pa.field('mode', pa.string()),
        pa.field('flutter_frequency_hz', pa.float64()),
        pa.field('searched_thrust_n', pa.float64()),
        pa.field('model', pa.string()),
        pa.field('reason', pa.string()),
    ]
    if evaluator.thrust is not None:
        fields += [pa.field('margin', pa.float64()), pa.field('state', pa.string())]
    if evaluator.worst_case:
        fields += [
            pa.field('worst_critical_thrust_n', pa.float64()),
            pa.field('worst_mode', pa.string()),
        ]
    if evaluator.windows:
        window = pa.struct(
            [('from_n', pa.float64()), ('to_n', pa.float64()), ('state', pa.string())]
        )
        fields.append(pa.field('windows', pa.list_(window)))
    return pa.schema(fields)


# -- the sweep -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepSummary:
    """What a finished sweep wrote.

    Attributes
    ----------
    directory : Path
        The ``--out`` directory.
    points : int
        Points evaluated.
    failed : int
        Points the engine refused (their ``reason`` says why).
    stable : int
        Points stable up to p_max.
    files : int
        Parquet files under ``directory / 'points'``.
    seconds : float
        Wall time of the evaluation, s.
    workers : int
        Workers of the cluster at the start (1: in this process).
    batch : int
        Points per task.
    """

    directory: Path
    points: int
    failed: int
    stable: int
    files: int
    seconds: float
    workers: int
    batch: int


def run_sweep(
    evaluator: Evaluator,
    design: Design,
    out: Path,
    *,
    client: Any = None,
    batch: int | None = None,
    progress: Any = None,
    on_result: Any = None,
) -> SweepSummary:
    """Evaluate every point of ``design`` over ``evaluator.ranges``, writing as results come.

    Parameters
    ----------
    evaluator : Evaluator
        The answers per point; its ``ranges`` give the swept parameters.
    design : Design
        Grid, Latin hypercube or Sobol points.
    out : Path
        Directory (created) of ``points/part-NNNNNN.parquet``, one per task.
    client : distributed.Client or None
        The cluster; None evaluates here.
    batch : int or None
        Points per task (None: see ``cluster.batch_size``).
    progress : file or None
        Where to draw the progress bar.
    on_result : callable or None
        Passed to ``cluster.map_batches``.

    Returns
    -------
    SweepSummary
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from beck_monitor.tools.cluster import batch_size, map_batches, worker_count

    ranges = evaluator.ranges
    total = design.points(len(ranges))
    workers = 1 if client is None else worker_count(client)
    size = batch_size(total, workers, batch)
    folder = out / 'points'
    folder.mkdir(parents=True, exist_ok=True)
    table_schema = schema(evaluator)

    def batches() -> Iterator[tuple[int, tuple[int, Any]]]:
        import numpy as np

        for number, (start, unit) in enumerate(design.unit_chunks(len(ranges), size)):
            values = np.stack([r.at(unit[:, k]) for k, r in enumerate(ranges)], axis=1)
            yield number, (start, values)

    start = time.perf_counter()
    points = failed = stable = files = 0
    for number, columns in map_batches(
        client,
        evaluator,
        batches(),
        sizes=lambda item: len(item[1]),
        total=total,
        label='sweep',
        progress=progress,
        on_result=on_result,
    ):
        table = pa.Table.from_pydict(columns, schema=table_schema)
        target = folder / f'part-{number:06d}.parquet'
        partial = target.with_suffix('.partial')
        pq.write_table(table, partial)
        # A file appears whole or not at all: a sweep stopped half-way leaves readable parts.
        os.replace(partial, target)
        points += table.num_rows
        failed += columns['mode'].count(FAILED)
        stable += columns['mode'].count('stable')
        files += 1
    seconds = time.perf_counter() - start
    return SweepSummary(out, points, failed, stable, files, seconds, workers, size)


def read_points(out: Path, columns: Sequence[str] | None = None):
    """The points of a sweep as one pyarrow Table, in point order."""
    import pyarrow.parquet as pq

    table = pq.read_table(out / 'points', columns=None if columns is None else list(columns))
    if 'point' in table.column_names:
        table = table.sort_by('point')
    return table


# -- pictures --------------------------------------------------------------------------------

MAX_PLOTTED = 20000
MODE_COLOURS = {'flutter': '#e66100', 'divergence': '#5d3a9b', 'stable': '#bbbbbb'}
# A point the engine refused: no answer, which must not look like a stable one.
FAILED_COLOUR = '#d7191c'
_SHOWN = {'stable': 'stable up to p_max'}
DPI = 100


def _label(r: Range) -> str:
    unit = SPECS[r.name].unit
    return f'{r.name} ({unit})' if unit else r.name


def plot_pairs(out: Path, ranges: Sequence[Range], path: Path) -> None:
    """Pair plot: below the diagonal the first critical thrust over each pair of parameters,
    above it the first instability's kind, on the diagonal the thrust against each parameter."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    names = [r.name for r in ranges]
    table = read_points(out, [*names, 'critical_thrust_n', 'mode'])
    if table.num_rows > MAX_PLOTTED:
        pick = np.sort(np.random.default_rng(0).choice(table.num_rows, MAX_PLOTTED, False))
        table = table.take(pick)
    x = {name: table.column(name).to_numpy() for name in names}
    thrust = table.column('critical_thrust_n').to_numpy(zero_copy_only=False) * 1e-3
    modes = np.array(table.column('mode').to_pylist(), dtype=object)
    d = len(names)
    side = min(12.0, 2.6 * d + 1.5)
    fig, axes = plt.subplots(
        d, d, figsize=(side + 2.0, side), dpi=DPI, squeeze=False, layout='constrained'
    )
    finite = np.isfinite(thrust)
    low, high = (np.nanmin(thrust), np.nanmax(thrust)) if finite.any() else (0.0, 1.0)
    marker = max(1.0, 12.0 - 2.0 * math.log10(max(10, table.num_rows)))
    image = None
    failed = modes == FAILED
    for i in range(d):
        for j in range(d):
            ax = axes[i][j]
            if i == j:
                for mode, colour in MODE_COLOURS.items():
                    at = modes == mode
                    ax.scatter(x[names[j]][at], thrust[at], s=marker, c=colour, label=mode)
                ax.set_ylabel('critical thrust (kN)', fontsize=8)
            elif i > j:
                # No thrust: stable up to p_max (grey) or refused by the engine (red).
                for at, colour in ((~finite & ~failed, '#bbbbbb'), (failed, FAILED_COLOUR)):
                    ax.scatter(x[names[j]][at], x[names[i]][at], s=marker, c=colour, marker='x')
                image = ax.scatter(
                    x[names[j]][finite],
                    x[names[i]][finite],
                    s=marker,
                    c=thrust[finite],
                    cmap='viridis',
                    vmin=low,
                    vmax=high,
                )
            else:
                for mode, colour in (*MODE_COLOURS.items(), (FAILED, FAILED_COLOUR)):
                    at = modes == mode
                    ax.scatter(x[names[j]][at], x[names[i]][at], s=marker, c=colour)
            if ranges[j].scale == 'log':
                ax.set_xscale('log')
            if i != j and ranges[i].scale == 'log':
                ax.set_yscale('log')
            if i == d - 1:
                ax.set_xlabel(_label(ranges[j]), fontsize=8)
            if j == 0 and i != j:
                ax.set_ylabel(_label(ranges[i]), fontsize=8)
            ax.tick_params(labelsize=7)
    handles = [
        plt.Line2D([], [], marker='o', linestyle='none', color=c, label=_SHOWN.get(m, m))
        for m, c in MODE_COLOURS.items()
    ]
    handles.append(
        plt.Line2D(
            [], [], marker='o', linestyle='none', color=FAILED_COLOUR, label='failed (no answer)'
        )
    )
    fig.legend(handles=handles, title='first instability', loc='outside right upper', fontsize=8)
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.6, label='first critical thrust (kN)')
    fig.suptitle(
        f'Where instability sets in ({table.num_rows} points)\nbelow the diagonal: critical '
        'thrust; above: kind of the first instability',
        fontsize=10,
    )
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plot_slice(out: Path, ranges: Sequence[Range], count: int, path: Path) -> None:
    """The first critical thrust over the grid's first two parameters, the others at their
    middle grid value; the boundaries between kinds of first instability drawn over it (a
    single parameter: the thrust against it)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    names = [r.name for r in ranges]
    table = read_points(out, ['point', *names, 'critical_thrust_n', 'mode'])
    shape = (count,) * len(names)
    index = np.unravel_index(table.column('point').to_numpy(), shape)
    middle = (count - 1) // 2
    keep = np.ones(table.num_rows, dtype=bool)
    for k in range(2, len(names)):
        keep &= index[k] == middle
    thrust = table.column('critical_thrust_n').to_numpy(zero_copy_only=False)[keep] * 1e-3
    codes = np.array(
        [STATES.index(m) if m in STATES else -1 for m in table.column('mode').to_pylist()]
    )[keep]
    fig, ax = plt.subplots(figsize=(8.0, 5.6), dpi=DPI, layout='constrained')
    fixed = ', '.join(
        f'{r.name} = {float(r.at(np.array(middle / (count - 1)))):.4g}' for r in ranges[2:]
    )
    if len(names) == 1:
        xs = table.column(names[0]).to_numpy()
        ax.plot(xs, thrust, color='0.3', linewidth=1.0)
        for code, state in enumerate(STATES):
            at = codes == code
            if state != 'stable':
                ax.plot(xs[at], thrust[at], 'o', color=MODE_COLOURS[state], label=state, ms=4)
        # Points without a thrust, along the axis: stable up to p_max, or refused.
        for code, colour, label in (
            (0, MODE_COLOURS['stable'], 'stable up to p_max'),
            (-1, FAILED_COLOUR, 'failed (no answer)'),
        ):
            at = codes == code
            if at.any():
                ax.scatter(
                    xs[at],
                    np.zeros(int(at.sum())),
                    transform=ax.get_xaxis_transform(),
                    marker='|',
                    s=200,
                    color=colour,
                    label=label,
                )
        ax.set_xlabel(_label(ranges[0]))
        ax.set_ylabel('first critical thrust (kN)')
        ax.legend(title='first instability', fontsize=8)
    else:
        order = np.lexsort((index[1][keep], index[0][keep]))
        grid = thrust[order].reshape(count, count)
        kinds = codes[order].reshape(count, count).astype(float)
        xs = ranges[0].at(np.linspace(0.0, 1.0, count))
        ys = ranges[1].at(np.linspace(0.0, 1.0, count))
        # Cells without a thrust: stable up to p_max (grey) and refused by the engine (red),
        # beneath the thrust's colours.
        from matplotlib.colors import ListedColormap
        from matplotlib.patches import Patch

        blank = np.where(kinds == -1.0, 1.0, np.where(kinds == 0.0, 0.0, np.nan))
        ax.pcolormesh(
            xs,
            ys,
            np.ma.masked_invalid(blank.T),
            shading='nearest',
            cmap=ListedColormap([MODE_COLOURS['stable'], FAILED_COLOUR]),
            vmin=0.0,
            vmax=1.0,
        )
        mesh = ax.pcolormesh(
            xs, ys, np.ma.masked_invalid(grid.T), shading='nearest', cmap='viridis'
        )
        fig.colorbar(mesh, ax=ax, label='first critical thrust (kN)')
        unstable = np.ma.masked_less(kinds, 1.0)
        if unstable.count() and np.unique(unstable.compressed()).size > 1:
            # Between flutter (1) and divergence (2) cells only.
            ax.contour(xs, ys, unstable.T, levels=[1.5], colors='white', linewidths=1.2)
        ax.legend(
            handles=[
                Patch(color=MODE_COLOURS['stable'], label='stable up to p_max'),
                Patch(color=FAILED_COLOUR, label='failed (no answer)'),
            ],
            fontsize=8,
            loc='upper right',
        )
        if ranges[0].scale == 'log':
            ax.set_xscale('log')
        if ranges[1].scale == 'log':
            ax.set_yscale('log')
        ax.set_xlabel(_label(ranges[0]))
        ax.set_ylabel(_label(ranges[1]))
    ax.set_title(
        'First critical thrust' + (f' ({fixed})' if fixed else '') + '; white: flutter | '
        'divergence boundary',
        fontsize=10,
    )
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


# -- command line ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(
        prog='sweep',
        description='First critical thrust of a vehicle over a grid or a sample of its '
        'parameters, on a dask cluster; results in Parquet.',
    )
    parser.add_argument('--params', required=True, metavar='FILE', help="the node's YAML file")
    parser.add_argument(
        '--ranges',
        required=True,
        metavar='FILE',
        help='YAML of ranges: {name: {low: .., high: .., scale: linear|log}} (SI)',
    )
    parser.add_argument(
        '--grid',
        type=cli.argument(lambda value: cli.integer(value, '--grid', 2, MAX_GRID)),
        default=None,
        metavar='N',
        help='a full grid of N values per parameter',
    )
    parser.add_argument(
        '--samples',
        type=cli.argument(lambda value: cli.integer(value, '--samples', 1, MAX_POINTS)),
        default=None,
        metavar='N',
        help='N sampled points (see --design)',
    )
    parser.add_argument('--design', choices=DESIGNS, default=None, help='lhs (default) or sobol')
    parser.add_argument(
        '--seed',
        type=cli.argument(lambda value: cli.integer(value, '--seed', 0, 2**63 - 1)),
        default=0,
        help='seed of the sampled design (default 0)',
    )
    parser.add_argument(
        '--thrust',
        type=cli.argument(
            lambda value: cli.number(value, '--thrust', -cli.MAX_THRUST, cli.MAX_THRUST)
        ),
        default=None,
        help='thrust, N: margin and state columns at it',
    )
    parser.add_argument('--windows', action='store_true', help='every window up to p_max')
    parser.add_argument(
        '--worst-case',
        action='store_true',
        help="the worst case over the file's uncertainty.* box at every point",
    )
    parser.add_argument('--out', required=True, metavar='DIR', help='directory of the results')
    cluster.add_arguments(parser)
    parser.add_argument(
        '--batch-size',
        type=cli.argument(lambda value: cli.integer(value, '--batch-size', 1, 100000)),
        default=None,
        metavar='N',
        help='points per task (default: about 8 tasks per worker, at most 256 points)',
    )
    parser.add_argument('--no-plots', action='store_true', help='no summary pictures')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser


def _check_out(text: str) -> Path:
    if not text.strip():
        raise ValueError('--out must name a directory, got an empty name')
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise ValueError(f'--out {text!r} is a file, not a directory')
    if (path / 'points').exists() and any((path / 'points').iterdir()):
        raise ValueError(f'--out {text!r} holds a sweep already; give a new or empty directory')
    parent = path if path.exists() else path.parent
    if parent.exists() and not parent.is_dir():
        raise ValueError(f'--out: {str(parent)!r} is a file, not a directory')
    if not parent.is_dir():
        raise ValueError(f'--out: the directory {str(parent)!r} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f'--out: the directory {str(parent)!r} is not writable')
    return path


def prepare(args: argparse.Namespace) -> tuple[Evaluator, Design, Path]:
    """The evaluator, design and output directory of the arguments; ValueError naming the
    first bad one (nothing is computed)."""
    if args.grid is None and args.samples is None:
        raise ValueError('give --grid N or --samples N')
    if args.grid is not None and args.samples is not None:
        raise ValueError('--grid and --samples exclude each other')
    if args.grid is not None and args.design is not None:
        raise ValueError('--design is for --samples; a grid has no design to choose')
    out = _check_out(args.out)
    values = load_params_file(args.params)
    vehicle = vehicle_from(values)
    ranges = read_ranges(args.ranges, values)
    settings = model_settings_from(values)
    design = (
        Design('grid', args.grid)
        if args.grid is not None
        else Design(args.design or 'lhs', args.samples, args.seed)
    )
    total = design.points(len(ranges))
    if total > MAX_POINTS:
        raise ValueError(
            f'--grid {args.grid} over {len(ranges)} parameters is {total:.3g} points, '
            f'at most {MAX_POINTS:.0e}'
        )
    cli.check_column(vehicle.column(), f'the vehicle of {args.params}')
    damped = vehicle.column().damped or any('damping' in r.name for r in ranges)
    cli.check_work(settings, 2, damped)
    if args.worst_case and physical_ranges_from(values).empty:
        raise ValueError(f'--worst-case: {args.params} has no uncertainty.* range (min < max)')
    evaluator = Evaluator(
        tuple(values.items()),
        tuple(r.name for r in ranges),
        settings,
        windows=args.windows,
        worst_case=args.worst_case,
        thrust=args.thrust,
        ranges=ranges,
    )
    return evaluator, design, out


def manifest(evaluator: Evaluator, design: Design, summary: SweepSummary) -> dict[str, Any]:
    """The JSON description of a sweep (``DIR/sweep.json``)."""
    s = evaluator.settings
    return {
        'parameters': [
            {
                'name': r.name,
                'low': r.low,
                'high': r.high,
                'scale': r.scale,
                'unit': SPECS[r.name].unit,
            }
            for r in evaluator.ranges
        ],
        'design': {'kind': design.kind, 'count': design.count, 'seed': design.seed},
        'model': {'elements': s.elements, 'modes': s.modes, 'p_max': s.p_max},
        'thrust_n': evaluator.thrust,
        'windows': evaluator.windows,
        'worst_case': evaluator.worst_case,
        'points': summary.points,
        'failed': summary.failed,
        'stable': summary.stable,
        'files': summary.files,
        'seconds': summary.seconds,
        'workers': summary.workers,
        'batch': summary.batch,
        'columns': evaluator.columns(),
    }


@cli.quiet_on_broken_pipe
def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        evaluator, design, out = prepare(args)
    except ValueError as error:
        parser.error(str(error))
    from beck_monitor.tools.cluster import open_cluster

    progress = None if args.quiet else sys.stderr
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        if args.workers == 1 and args.scheduler is None:
            summary = run_sweep(evaluator, design, out, batch=args.batch_size, progress=progress)
        else:
            with open_cluster(args.scheduler, args.workers) as client:
                summary = run_sweep(
                    evaluator, design, out, client=client, batch=args.batch_size, progress=progress
                )
        (out / 'sweep.json').write_text(dumps(manifest(evaluator, design, summary)) + '\n')
        if not args.no_plots:
            plot_pairs(out, evaluator.ranges, out / 'pairs.png')
            if design.kind == 'grid':
                plot_slice(out, evaluator.ranges, design.count, out / 'slice.png')
    except ClusterError as error:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # nothing was written: the directory is not left behind
        parser.error(str(error))
    except OSError as error:
        parser.error(f'cannot write {error.filename or out}: {error.strerror or error}')
    rate = summary.points / summary.seconds if summary.seconds > 0 else math.inf
    sys.stdout.write(
        f'wrote {summary.points} points ({summary.failed} failed, {summary.stable} stable up '
        f'to p_max) to {out} in {summary.seconds:.1f} s: {rate:.0f} points/s on '
        f'{summary.workers} worker{"s" if summary.workers != 1 else ""}\n'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
