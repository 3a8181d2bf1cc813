"""The stability maps' computations: plain data, no matplotlib.

The first critical load against the position of a support or a point mass
(``critical_load_curves``), the stability windows over (position, load)
(``stability_chart``) and the destabilising paradox (``paradox_curves``), evaluated on the
design cluster (``tools.cluster``)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
import math
import sys
from typing import Any, TextIO, TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.quantities import with_prefix
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.vehicle import Vehicle
from beck_monitor.tools import cluster

if TYPE_CHECKING:
    from beck_monitor.engine.stability import Window


# The engine (scipy) is imported where a configuration is solved, after the arguments are
# checked: a refusal does not wait for it.

SWEEPS = ('support', 'mass')
KINDS = ('curves', 'chart', 'paradox')
STATE_NAMES = ('stable', 'flutter', 'divergence')
# Codes of the states by their value (State.value), in STATE_NAMES order.
STATE_CODES = {name: code for code, name in enumerate(STATE_NAMES)}
DEFAULT_VALUES = {'support': (50.0, 100.0, 200.0, 500.0, math.inf), 'mass': (0.25, 0.5, 1.0, 2.0)}
DEFAULT_CHART_VALUE = {'support': 200.0, 'mass': 1.0}


@dataclass(frozen=True)
class Family:
    """What is swept: a support or a point mass moved along the column, or a payload on a hull.

    Attributes
    ----------
    sweep : str
        'support' (curves differ by support stiffness) or 'mass' (by mass ratio or payload mass).
    kappa : float
        Foundation stiffness of the dimensionless column (ignored with a vehicle).
    vehicle : Vehicle or None
        Physical case: positions are payload positions (m), values support stiffnesses (N/m)
        or payload masses (kg), loads thrusts (N).
    settings : ModelSettings
        Elements, modes and p_max (dimensionless).
    """

    sweep: str = 'support'
    kappa: float = 0.0
    vehicle: Vehicle | None = None
    settings: ModelSettings = ModelSettings()

    def __post_init__(self) -> None:
        if self.sweep not in SWEEPS:
            raise ValueError(f"sweep must be 'support' or 'mass', got {self.sweep!r}")

    @property
    def physical(self) -> bool:
        return self.vehicle is not None

    @property
    def load_scale(self) -> float:
        """Newtons per unit of p (physical case), else 1."""
        return 1.0 if self.vehicle is None else self.vehicle.load_scale

    @property
    def length(self) -> float:
        return 1.0 if self.vehicle is None else self.vehicle.length

    def column(self, position: float, value: float) -> Column:
        """The column with the attachment at ``position`` and stiffness/mass ``value``."""
        if self.vehicle is not None:
            if self.sweep == 'support':
                vehicle = replace(self.vehicle, payload_position=position, support_stiffness=value)
            else:
                vehicle = replace(self.vehicle, payload_position=position, payload_mass=value)
            return vehicle.column()
        if self.sweep == 'support':
            supports = (Support(position, value),) if value > 0.0 else ()
            return Column(self.kappa, supports=supports)
        return Column(self.kappa, masses=(PointMass(position, value),))

    # Labels for pictures and CSV headers.
    def position_label(self) -> str:
        if self.physical:
            return 'payload position x from the clamped end (m)'
        what = 'support' if self.sweep == 'support' else 'point mass'
        return f'{what} position \u03be = x / L'

    def load_label(self) -> str:
        if self.physical:
            return 'thrust P (kN)'
        return 'load p = P L\u00b2 / EI'

    def value_name(self) -> str:
        if self.sweep == 'support':
            return 'support stiffness k_s (N/m)' if self.physical else 'support stiffness s'
        return 'payload mass (kg)' if self.physical else 'mass ratio \u03bc'

    def value_text(self, value: float) -> str:
        if self.sweep == 'support':
            if self.physical or math.isinf(value):
                return _support(value)
            return f's = {value:g}'
        return f'{value:g} kg' if self.physical else f'\u03bc = {value:g}'

    def subject(self, value: float) -> str:
        """What moves in a chart of ``value``, for its title."""
        if not self.physical:
            what = 'support' if self.sweep == 'support' else 'point mass'
            return f'{what} {self.value_text(value)} moved along the column'
        if self.sweep == 'support':
            return f'payload moved along the hull, support {self.value_text(value)}'
        return f'payload of {value:g} kg moved along the hull'

    def setting_text(self) -> str:
        """The fixed part of the configuration, for titles."""
        if self.vehicle is None:
            return f'\u03ba = {self.kappa:g}' if self.kappa else 'no foundation'
        v = self.vehicle
        parts = [f'L = {v.length:g} m']
        if self.sweep == 'support':
            parts.append(f'payload {v.payload_mass:g} kg')
            support = 'support'
        elif v.support_stiffness > 0.0:
            # The vehicle's own support: a stiffness whatever is swept.
            support = 'support ' + _support(v.support_stiffness)
        else:
            return ', '.join(parts + ['no support'])
        if v.support_follows_payload:
            parts.append(f'{support} at the payload')
        else:
            parts.append(f'{support} fixed at {v.support_position:g} m')
        return ', '.join(parts)


def _stiffness(value: float) -> str:
    return with_prefix(value, 'N/m', 4)


def _support(stiffness: float) -> str:
    """A support's stiffness in words: N/m, or rigid (inf)."""
    return 'rigid' if math.isinf(stiffness) else _stiffness(stiffness)


@dataclass(frozen=True)
class CriticalCurves:
    """First critical load against position, one row per value.

    Attributes
    ----------
    family : Family
        What was swept.
    positions : ndarray, shape (n,)
        xi, or payload position in m.
    values : ndarray, shape (k,)
        Support stiffnesses or mass ratios (N/m or kg in the physical case); inf is rigid.
    loads : ndarray, shape (k, n)
        Dimensionless first critical load p; NaN where stable up to p_max.
    modes : ndarray of str, shape (k, n)
        'flutter', 'divergence', or 'stable' (stable up to p_max).
    """

    family: Family
    positions: np.ndarray
    values: np.ndarray
    loads: np.ndarray
    modes: np.ndarray

    @property
    def thrusts(self) -> np.ndarray:
        """First critical thrust, N (= loads in the dimensionless case)."""
        return self.loads * self.family.load_scale


@dataclass(frozen=True)
class StabilityChart:
    """States on a (position, load) grid for one value, from the windows at each position.

    Attributes
    ----------
    family : Family
        What was swept.
    value : float
        The support stiffness or mass ratio (payload mass, kg).
    positions : ndarray, shape (n,)
        xi, or payload position in m.
    loads : ndarray, shape (m,)
        Dimensionless loads of the raster's rows (cell centres on [0, p_max]).
    states : ndarray of int, shape (m, n)
        0 stable, 1 flutter, 2 divergence (``STATE_NAMES``).
    windows : tuple of tuple of Window
        The engine's windows at each position.
    """

    family: Family
    value: float
    positions: np.ndarray
    loads: np.ndarray
    states: np.ndarray
    windows: tuple[tuple[Window, ...], ...]

    @property
    def first_critical(self) -> np.ndarray:
        """First critical load at each position (NaN if none up to p_max)."""
        return np.array(
            [
                next((w.start for w in ws if w.state.value != 'stable'), math.nan)
                for ws in self.windows
            ]
        )

    @property
    def first_modes(self) -> list[str]:
        """First instability at each position ('stable' if none up to p_max)."""
        return [
            next((w.state.value for w in ws if w.state.value != 'stable'), 'stable')
            for ws in self.windows
        ]


# -- the sweeps ------------------------------------------------------------------------------


def _critical_task(task: tuple[Family, float, float]) -> tuple[float, str]:
    from beck_monitor.engine.assessment import first_instability

    family, position, value = task
    _, result = first_instability(family.column(position, value), family.settings)
    if result.critical_load is None:
        return math.nan, 'stable'
    return result.critical_load, result.mode.value


def _windows_task(task: tuple[Family, float, float]) -> tuple[Window, ...]:
    from beck_monitor.engine.assessment import answered_windows

    family, position, value = task
    # As query answers them: the critical-load map's model, near misses checked.
    return answered_windows(family.column(position, value), family.settings)[1].windows


def progress_bar(
    total: int, label: str, stream: TextIO | None = sys.stderr, delay: float = 0.5
) -> tqdm:
    """A tqdm bar on ``stream`` that appears only once a sweep has run for ``delay`` s."""
    return cluster.progress_bar(total, label, stream, delay)


@dataclass(frozen=True)
class _Each:
    """``function`` of every task of a batch (a picklable task of the cluster)."""

    function: Callable[[Any], Any]

    def __call__(self, batch: list[Any]) -> list[Any]:
        return [self.function(task) for task in batch]


def _run(
    function: Callable[[Any], Any],
    tasks: list[Any],
    workers: int | None,
    label: str,
    progress: TextIO | None,
    scheduler: str | None = None,
) -> list[Any]:
    """``function`` of every task, in order: here with one worker, else on the dask cluster
    (``cluster.open_cluster``: a local one of ``workers`` processes, or ``scheduler``'s)."""
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f'workers must be a positive integer, got {workers!r}')
    each = _Each(function)
    if scheduler is None and (workers == 1 or len(tasks) < 2):
        results = {}
        for number, batch in cluster.map_batches(
            None, each, cluster.chunks(tasks, 1), total=len(tasks), label=label, progress=progress
        ):
            results[number] = batch
        return [result for number in sorted(results) for result in results[number]]
    with cluster.open_cluster(scheduler, workers) as client:
        size = cluster.batch_size(len(tasks), cluster.worker_count(client))
        results = dict(
            cluster.map_batches(
                client,
                each,
                cluster.chunks(tasks, size),
                total=len(tasks),
                label=label,
                progress=progress,
            )
        )
    return [result for number in sorted(results) for result in results[number]]


def _check_positions(family: Family, positions: Iterable[float]) -> np.ndarray:
    positions = np.asarray(list(positions), dtype=float)
    if positions.ndim != 1 or positions.size == 0:
        raise ValueError('positions must be a non-empty sequence of numbers')
    if (
        not np.all(np.isfinite(positions))
        or positions.min() < 0.0
        or (positions.max() > family.length)
    ):
        raise ValueError(
            f'positions must lie on the column, 0 to {family.length:g}, got '
            f'{positions.min():g} to {positions.max():g}'
        )
    return positions


def critical_load_curves(
    family: Family,
    positions: Iterable[float],
    values: Iterable[float],
    *,
    workers: int | None = 1,
    progress: TextIO | None = None,
    scheduler: str | None = None,
) -> CriticalCurves:
    """First critical load and its type at every (value, position).

    Parameters
    ----------
    family : Family
        What is swept, and the model settings.
    positions : sequence of float
        Positions xi (or payload positions, m).
    values : sequence of float
        Support stiffnesses s (N/m; inf for rigid) or mass ratios mu (payload masses, kg).
    workers : int or None
        Worker processes of a local dask cluster; None uses every core, 1 runs here.
    progress : file or None
        Where to draw a progress bar (e.g. ``sys.stderr``); None for none.
    scheduler : str or None
        Address of a running dask scheduler to run on instead (``--scheduler``).

    Returns
    -------
    CriticalCurves
    """
    positions = _check_positions(family, positions)
    values = np.asarray(list(values), dtype=float)
    if values.size == 0 or np.any(np.isnan(values)) or np.any(values < 0.0):
        raise ValueError(f'values must be numbers >= 0, got {values.tolist()!r}')
    tasks = [(family, float(x), float(v)) for v in values for x in positions]
    results = _run(_critical_task, tasks, workers, 'critical loads', progress, scheduler)
    shape = (values.size, positions.size)
    loads = np.array([load for load, _ in results]).reshape(shape)
    modes = np.array([mode for _, mode in results], dtype=object).reshape(shape)
    return CriticalCurves(family, positions, values, loads, modes)


def rasterise(windows: Sequence[Window], loads: np.ndarray) -> np.ndarray:
    """State codes (``STATE_NAMES``) of ``windows`` at each load, as ``state_at`` gives them."""
    ends = np.array([w.end for w in windows])
    codes = np.array([STATE_CODES[w.state.value] for w in windows])
    # state_at: the first window whose end is >= p; beyond the last end, the last window.
    index = np.minimum(np.searchsorted(ends, loads, side='left'), len(windows) - 1)
    out = codes[index]
    out[~(loads > 0.0)] = STATE_CODES['stable']
    return out


def stability_chart(
    family: Family,
    positions: Iterable[float],
    value: float,
    load_count: int = 200,
    *,
    workers: int | None = 1,
    progress: TextIO | None = None,
    scheduler: str | None = None,
) -> StabilityChart:
    """States on a (position, load) raster from the windows up to p_max at each position.

    Parameters
    ----------
    family : Family
        What is swept, and the model settings (p_max is the top of the chart).
    positions : sequence of float
        Positions xi (or payload positions, m), the chart's columns.
    value : float
        Support stiffness s or mass ratio mu (N/m or kg in the physical case).
    load_count : int
        Rows of the raster: loads at the cell centres (i + 1/2) p_max / load_count.
    workers, progress, scheduler
        As for ``critical_load_curves``.

    Returns
    -------
    StabilityChart
    """
    positions = _check_positions(family, positions)
    value = float(value)
    if math.isnan(value) or value < 0.0:
        raise ValueError(f'value must be a number >= 0, got {value!r}')
    if isinstance(load_count, bool) or not isinstance(load_count, int) or load_count < 2:
        raise ValueError(f'load_count must be an integer >= 2, got {load_count!r}')
    tasks = [(family, float(x), value) for x in positions]
    windows = tuple(_run(_windows_task, tasks, workers, 'stability windows', progress, scheduler))
    p_max = family.settings.p_max
    loads = (np.arange(load_count) + 0.5) * p_max / load_count
    states = np.stack([rasterise(ws, loads) for ws in windows], axis=1)
    return StabilityChart(family, value, positions, loads, states, windows)


# -- the destabilising paradox ---------------------------------------------------------------


@dataclass(frozen=True)
class ParadoxCurves:
    """First critical load against internal damping, one row per external damping.

    Attributes
    ----------
    gammas : ndarray, shape (n,)
        Internal (Kelvin-Voigt) damping gamma, all > 0 (a logarithmic axis).
    external : ndarray, shape (k,)
        External damping c L^2 / sqrt(m EI) of each row.
    loads : ndarray, shape (k, n)
        Dimensionless first critical load p; NaN where stable up to p_max.
    modes : ndarray of str, shape (k, n)
        'flutter', 'divergence', or 'stable'.
    undamped_loads : ndarray, shape (k,)
        First critical load at gamma = 0 for each row (NaN if stable up to p_max).
    undamped_modes : ndarray of str, shape (k,)
        Its type.
    kappa : float
        Foundation stiffness k L^4 / EI.
    settings : ModelSettings
        Elements, modes and p_max.
    """

    gammas: np.ndarray
    external: np.ndarray
    loads: np.ndarray
    modes: np.ndarray
    undamped_loads: np.ndarray
    undamped_modes: np.ndarray
    kappa: float
    settings: ModelSettings


def _paradox_task(task: tuple[float, float, float, ModelSettings]) -> tuple[float, str]:
    from beck_monitor.engine.assessment import first_instability

    kappa, gamma, external, settings = task
    # The answering path: a damped answer is checked on more modes, as the node's is.
    _, result = first_instability(Column(kappa, gamma, external), settings)
    if result.critical_load is None:
        return math.nan, 'stable'
    return result.critical_load, result.mode.value


def paradox_curves(
    gammas: Iterable[float],
    external: Iterable[float],
    *,
    kappa: float = 0.0,
    settings: ModelSettings = ModelSettings(),
    workers: int | None = 1,
    progress: TextIO | None = None,
    scheduler: str | None = None,
) -> ParadoxCurves:
    """First critical load of Beck's column against internal damping (the paradox).

    Parameters
    ----------
    gammas : sequence of float
        Internal damping values gamma > 0.
    external : sequence of float
        External damping values c >= 0, one curve each.
    kappa : float
        Foundation stiffness k L^4 / EI.
    settings : ModelSettings
        Elements, modes and p_max.
    workers, progress, scheduler
        As for ``critical_load_curves``.

    Returns
    -------
    ParadoxCurves
        With the value at gamma = 0 of every curve beside it.
    """
    gammas = np.asarray(list(gammas), dtype=float)
    external = np.asarray(list(external), dtype=float)
    if gammas.size == 0 or not np.all(np.isfinite(gammas)) or np.any(gammas <= 0.0):
        raise ValueError('internal damping values must be finite and > 0 (a log axis)')
    if external.size == 0 or not np.all(np.isfinite(external)) or np.any(external < 0.0):
        raise ValueError('external damping values must be finite and >= 0')
    axis = np.concatenate([[0.0], gammas])
    tasks = [(float(kappa), float(g), float(c), settings) for c in external for g in axis]
    results = _run(_paradox_task, tasks, workers, 'critical loads', progress, scheduler)
    shape = (external.size, axis.size)
    loads = np.array([load for load, _ in results]).reshape(shape)
    modes = np.array([mode for _, mode in results], dtype=object).reshape(shape)
    return ParadoxCurves(
        gammas,
        external,
        loads[:, 1:],
        modes[:, 1:],
        loads[:, 0],
        modes[:, 0],
        float(kappa),
        settings,
    )
