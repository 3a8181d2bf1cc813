"""Stability maps: the first critical load and the stability windows against a position.

``stability_map`` or ``python -m beck_monitor.tools.stability_map``. Three kinds of picture:

- ``curves``: the first critical load against the position of a support (or a point mass), one
  curve per support stiffness (or mass ratio), each point marked flutter or divergence. This is
  the source paper's result: a support moving towards the tip or stiffening turns the first
  instability from flutter into divergence.
- ``chart``: the (position, load) plane shaded by state for one stiffness (or mass ratio),
  rasterised from the stability windows up to p_max; it shows the windows and the loads where
  the column restabilises.
- ``paradox``: the first critical load of Beck's column against its internal (Kelvin-Voigt)
  damping on a log axis, one curve per external damping, with the undamped value marked: the
  destabilising paradox (20.05 undamped, 10.94 for any small internal damping).

Dimensionless by default (xi, p = P L^2 / EI, s = k_s L^3 / EI, mu = M / (m L)). With
``--params FILE`` (the node's parameter file) the axes are physical: payload position along
the hull in m, thrust in N, support stiffness in N/m, payload mass in kg; the support follows
the payload or stays put as the file says. Examples::

    stability_map curves --values 50,100,200,500,rigid --output doc/critical_load_curves.png
    stability_map chart --values 200 --count 100 --loads 100 --output doc/stability_chart.png
    stability_map curves --params config/monitor.yaml --sweep mass --values 30,60,120
    stability_map paradox --values 0,0.5,2,5 --output doc/paradox.png

Each picture is written as PNG with a CSV of the same data next to it. The computation lives in
``critical_load_curves``, ``stability_chart`` and ``paradox_curves`` (plain data, no
matplotlib).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Sequence
import csv
from dataclasses import dataclass, replace
import math
from pathlib import Path
import sys
import time
from typing import Any, TextIO, TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from beck_monitor.core.params import load_params_file, model_settings_from, vehicle_from
from beck_monitor.engine.column import Column, PointMass, Support
from beck_monitor.engine.quantities import with_prefix
from beck_monitor.engine.settings import ModelSettings
from beck_monitor.engine.vehicle import Vehicle
from beck_monitor.tools import cli, cluster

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
# Colours of the states (stable, flutter, divergence), kept apart for colour-blind readers.
STATE_COLOURS = ('#f2f2f2', '#e66100', '#5d3a9b')
DPI = 100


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

    def model(self, position: float, value: float):
        from beck_monitor.engine.model import trusted_model

        return trusted_model(self.column(position, value), self.settings)

    # Labels for pictures and CSV headers.
    def position_label(self) -> str:
        if self.physical:
            return 'payload position x from the nose (m)'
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
            if math.isinf(value):
                return 'rigid'
            return _stiffness(value) if self.physical else f's = {value:g}'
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
            support = 'support ' + self.value_text(v.support_stiffness)
        else:
            return ', '.join(parts + ['no support'])
        if v.support_follows_payload:
            parts.append(f'{support} at the payload')
        else:
            parts.append(f'{support} fixed at {v.support_position:g} m')
        return ', '.join(parts)


def _stiffness(value: float) -> str:
    return with_prefix(value, 'N/m', 4)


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
    from beck_monitor.engine.stability import critical_load

    family, position, value = task
    result = critical_load(family.model(position, value), family.settings.p_max)
    if result.critical_load is None:
        return math.nan, 'stable'
    return result.critical_load, result.mode.value


def _windows_task(task: tuple[Family, float, float]) -> tuple[Window, ...]:
    from beck_monitor.engine.stability import stability_windows

    family, position, value = task
    return stability_windows(family.model(position, value), family.settings.p_max).windows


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
    from beck_monitor.engine.model import trusted_model
    from beck_monitor.engine.stability import critical_load

    kappa, gamma, external, settings = task
    model = trusted_model(Column(kappa, gamma, external), settings)
    result = critical_load(model, settings.p_max)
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


# -- CSV -------------------------------------------------------------------------------------


def _number(value: float) -> str:
    return '' if math.isnan(value) else repr(float(value))


def write_curves_csv(curves: CriticalCurves, path: str | Path) -> None:
    """One row per point: value, position, critical load (and thrust, N), first instability."""
    family = curves.family
    header = ['value', 'position', 'critical_load', 'mode']
    if family.physical:
        header[0] = 'support_stiffness_n_per_m' if family.sweep == 'support' else 'payload_kg'
        header[1] = 'payload_position_m'
        header.insert(3, 'critical_thrust_n')
    else:
        header[0] = 'support_stiffness' if family.sweep == 'support' else 'mass_ratio'
        header[1] = 'xi'
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for i, value in enumerate(curves.values):
            for j, position in enumerate(curves.positions):
                row = [repr(float(value)), repr(float(position)), _number(curves.loads[i, j])]
                if family.physical:
                    row.append(_number(curves.thrusts[i, j]))
                row.append(curves.modes[i, j])
                writer.writerow(row)


def write_chart_csv(chart: StabilityChart, path: str | Path) -> None:
    """One row per raster cell: position, load (and thrust, N), state."""
    family = chart.family
    header = (
        ['payload_position_m', 'load', 'thrust_n', 'state']
        if family.physical
        else ['xi', 'load', 'state']
    )
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for j, position in enumerate(chart.positions):
            for i, load in enumerate(chart.loads):
                row = [repr(float(position)), repr(float(load))]
                if family.physical:
                    row.append(repr(float(load * family.load_scale)))
                row.append(STATE_NAMES[chart.states[i, j]])
                writer.writerow(row)


def write_paradox_csv(curves: ParadoxCurves, path: str | Path) -> None:
    """One row per point, gamma = 0 first in each curve: c, gamma, critical load, type."""
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['external_damping', 'internal_damping', 'critical_load', 'mode'])
        for i, c in enumerate(curves.external):
            writer.writerow(
                [
                    repr(float(c)),
                    '0.0',
                    _number(curves.undamped_loads[i]),
                    curves.undamped_modes[i],
                ]
            )
            for j, gamma in enumerate(curves.gammas):
                writer.writerow(
                    [
                        repr(float(c)),
                        repr(float(gamma)),
                        _number(curves.loads[i, j]),
                        curves.modes[i, j],
                    ]
                )


# -- pictures --------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _switches(positions: np.ndarray, modes: Sequence[str]) -> list[float]:
    """Midpoints between neighbouring positions whose first instability differs."""
    return [
        0.5 * (positions[j] + positions[j + 1])
        for j in range(len(positions) - 1)
        if modes[j] != modes[j + 1] and 'stable' not in (modes[j], modes[j + 1])
    ]


def _runs(kinds: Sequence[str]) -> list[slice]:
    """Slices of consecutive equal entries."""
    cuts = [0] + [j for j in range(1, len(kinds)) if kinds[j] != kinds[j - 1]] + [len(kinds)]
    return [slice(a, b) for a, b in zip(cuts, cuts[1:])]


def plot_curves(
    curves: CriticalCurves, path: str | Path, size: tuple[int, int] = (900, 560)
) -> None:
    """Write the critical-load curves as a PNG of ``size`` pixels."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    family = curves.family
    fig, ax = plt.subplots(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI, layout='constrained')
    scale = 1e-3 * family.load_scale if family.physical else 1.0
    colours = plt.get_cmap('viridis')(np.linspace(0.0, 0.85, max(len(curves.values), 2)))
    handles = []
    for i, value in enumerate(curves.values):
        y = curves.loads[i] * scale
        modes = curves.modes[i]
        colour = colours[i]
        # Lines join neighbours of one kind only: across a switch the load jumps or kinks,
        # and the dotted vertical line marks it instead.
        for segment in _runs(list(modes)):
            ax.plot(
                curves.positions[segment], y[segment], '-', color=colour, linewidth=1.2, alpha=0.7
            )
        handles.append(
            Line2D(
                [], [], color=colour, marker='o', markersize=4.5, label=family.value_text(value)
            )
        )
        flutter = modes == 'flutter'
        divergence = modes == 'divergence'
        ax.plot(
            curves.positions[flutter],
            y[flutter],
            'o',
            color=colour,
            markersize=4.5,
            linestyle='none',
        )
        ax.plot(
            curves.positions[divergence],
            y[divergence],
            's',
            markerfacecolor='white',
            markeredgecolor=colour,
            markeredgewidth=1.3,
            markersize=4.5,
            linestyle='none',
        )
        for x in _switches(curves.positions, list(modes)):
            ax.axvline(x, color=colour, linestyle=':', linewidth=1.0, alpha=0.8)
    ax.set_xlabel(family.position_label())
    ax.set_ylabel('first critical ' + family.load_label())
    what = (
        'support'
        if family.sweep == 'support'
        else ('payload' if family.physical else 'point mass')
    )
    ax.set_title(
        f"Beck's column: first critical load against {what} position\n"
        f'({family.setting_text()}; p_max = {family.settings.p_max:g})',
        fontsize=11,
    )
    ax.grid(True, color='0.9')
    ax.set_xlim(curves.positions.min(), curves.positions.max())
    ax.set_ylim(bottom=0.0)
    fig.legend(
        handles=handles,
        title=family.value_name(),
        loc='outside right upper',
        fontsize=9,
        title_fontsize=9,
        frameon=False,
    )
    kinds = [
        Line2D([], [], marker='o', color='0.3', linestyle='none', label='flutter'),
        Line2D(
            [],
            [],
            marker='s',
            markerfacecolor='white',
            markeredgecolor='0.3',
            linestyle='none',
            label='divergence',
        ),
        Line2D([], [], color='0.3', linestyle=':', label='switch'),
    ]
    fig.legend(
        handles=kinds,
        title='first instability',
        loc='outside right lower',
        fontsize=9,
        title_fontsize=9,
        frameon=False,
    )
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plot_chart(
    chart: StabilityChart, path: str | Path, size: tuple[int, int] = (900, 560)
) -> None:
    """Write the stability chart as a PNG of ``size`` pixels."""
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    family = chart.family
    fig, ax = plt.subplots(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI, layout='constrained')
    scale = 1e-3 * family.load_scale if family.physical else 1.0
    x = chart.positions
    # Cell edges halfway between the positions (the first and last cells are half-cells).
    x_edges = (
        np.concatenate([[x[0]], 0.5 * (x[1:] + x[:-1]), [x[-1]]])
        if x.size > 1
        else (np.array([x[0] - 0.5, x[0] + 0.5]))
    )
    p_max = family.settings.p_max
    y_edges = np.linspace(0.0, p_max, chart.loads.size + 1) * scale
    cmap = ListedColormap(STATE_COLOURS)
    norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5], cmap.N)
    ax.pcolormesh(
        x_edges, y_edges, chart.states, cmap=cmap, norm=norm, shading='flat', rasterized=True
    )
    first = chart.first_critical * scale
    for segment in _runs(chart.first_modes):
        ax.plot(x[segment], first[segment], color='black', linewidth=1.2)
    ax.set_xlim(x_edges[0], x_edges[-1])
    ax.set_ylim(0.0, p_max * scale)
    ax.set_xlabel(family.position_label())
    ax.set_ylabel(family.load_label())
    ax.set_title(
        f"Beck's column: stability chart, {family.subject(chart.value)}\n"
        f'({family.setting_text()}; {x.size} positions x {chart.loads.size} loads)',
        fontsize=11,
    )
    handles = [
        Patch(facecolor=colour, edgecolor='0.5', label=name)
        for colour, name in zip(STATE_COLOURS, STATE_NAMES)
    ]
    handles.append(Line2D([], [], color='black', label='first critical load'))
    fig.legend(
        handles=handles,
        loc='outside right upper',
        fontsize=9,
        frameon=False,
        title='state',
        title_fontsize=9,
    )
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plot_paradox(
    curves: ParadoxCurves, path: str | Path, size: tuple[int, int] = (900, 560)
) -> None:
    """Write the first critical load against internal damping (log axis) as a PNG."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI, layout='constrained')
    colours = plt.get_cmap('viridis')(np.linspace(0.0, 0.85, max(len(curves.external), 2)))
    left = curves.gammas.min() / 2.0
    handles = []
    for i, c in enumerate(curves.external):
        colour = colours[i]
        y = curves.loads[i]
        modes = list(curves.modes[i])
        for segment in _runs(modes):
            ax.plot(curves.gammas[segment], y[segment], '-', color=colour, linewidth=1.3)
        flutter = curves.modes[i] == 'flutter'
        divergence = curves.modes[i] == 'divergence'
        ax.plot(curves.gammas[flutter], y[flutter], 'o', color=colour, markersize=3.5)
        ax.plot(
            curves.gammas[divergence],
            y[divergence],
            's',
            markerfacecolor='white',
            markeredgecolor=colour,
            markersize=4.0,
            linestyle='none',
        )
        undamped = curves.undamped_loads[i]
        if math.isfinite(undamped):
            # gamma = 0 has no place on a log axis: its value is a dashed level and a diamond
            # on the left edge, so the jump to the damped limit stays visible.
            ax.axhline(undamped, color=colour, linestyle='--', linewidth=0.9, alpha=0.7)
            ax.plot([left], [undamped], 'D', color=colour, markersize=7, clip_on=False, zorder=5)
        at_zero = f'{undamped:.4g}' if math.isfinite(undamped) else 'stable'
        handles.append(
            Line2D(
                [],
                [],
                color=colour,
                marker='o',
                markersize=4,
                label=f'c = {c:g} (\u03b3 = 0: {at_zero})',
            )
        )
    ax.set_xscale('log')
    ax.set_xlim(left, curves.gammas.max())
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel('internal (Kelvin-Voigt) damping \u03b3')
    ax.set_ylabel('first critical load p = P L\u00b2 / EI')
    foundation = f'\u03ba = {curves.kappa:g}' if curves.kappa else 'no foundation'
    ax.set_title(
        "Beck's column: the destabilising paradox\n"
        f'({foundation}; p_max = {curves.settings.p_max:g})',
        fontsize=11,
    )
    ax.grid(True, which='both', color='0.92')
    fig.legend(
        handles=handles,
        title='external damping',
        loc='outside right upper',
        fontsize=9,
        title_fontsize=9,
        frameon=False,
    )
    kinds = [
        Line2D([], [], marker='o', color='0.3', linestyle='none', label='flutter'),
        Line2D(
            [],
            [],
            marker='s',
            markerfacecolor='white',
            markeredgecolor='0.3',
            linestyle='none',
            label='divergence',
        ),
        Line2D([], [], marker='D', color='0.3', linestyle='--', label='\u03b3 = 0'),
    ]
    fig.legend(
        handles=kinds,
        title='first instability',
        loc='outside right lower',
        fontsize=9,
        title_fontsize=9,
        frameon=False,
    )
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


# -- command line ----------------------------------------------------------------------------

DEFAULT_OUTPUT = {
    'curves': 'critical_load_curves.png',
    'chart': 'stability_chart.png',
    'paradox': 'paradox.png',
}
DEFAULT_EXTERNAL_DAMPING = (0.0, 0.5, 2.0, 5.0)
DEFAULT_GAMMA_RANGE = (1e-6, 0.1)
# Internal damping of the paradox picture: a log axis over at most these decades.
GAMMA_LIMITS = (1e-8, 10.0)
MAX_WORKERS = 64


def _values(text: str) -> list[float]:
    parts = text.split(',')
    if len(parts) > cli.MAX_VALUES:
        raise ValueError(f'--values takes at most {cli.MAX_VALUES} values, got {len(parts)}')
    out = []
    for part in parts:
        if part.strip().lower() in ('rigid', 'inf'):
            out.append(math.inf)
            continue
        value = cli.literal(part)
        if isinstance(value, str):
            raise ValueError(
                "--values takes numbers separated by commas ('rigid' for a rigid "
                f'support), got {cli.shown(part)}'
            )
        out.append(cli.number(value, '--values', 0.0))
    return out


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().split('x')
    if len(parts) != 2 or not all(part.strip().isdigit() for part in parts):
        raise ValueError(f'--size takes WIDTHxHEIGHT in pixels, got {cli.shown(text)}')
    width, height = (int(part) for part in parts)
    (w_low, h_low), (w_high, h_high) = cli.MIN_PIXELS, cli.MAX_PIXELS
    if not (w_low <= width <= w_high and h_low <= height <= h_high):
        raise ValueError(
            f'--size must be from {w_low}x{h_low} to {w_high}x{h_high}, got {cli.shown(text)}'
        )
    return width, height


def build_parser() -> argparse.ArgumentParser:
    parser = cli.Parser(
        prog='stability_map',
        description=(
            "Critical-load curves and stability charts of Beck's column against the position of a "
            'support or a point mass (or, with --params, of the payload along the hull), and the '
            'destabilising paradox: the first critical load against internal damping.'
        ),
    )
    parser.add_argument(
        'kind',
        nargs='?',
        choices=KINDS,
        default='curves',
        help='curves: first critical load per value; chart: states in the '
        '(position, load) plane for one value; paradox: first critical load '
        'against internal damping, one curve per external damping '
        '(default curves)',
    )
    parser.add_argument(
        '--sweep',
        choices=SWEEPS,
        default='support',
        help='vary a support (values: stiffnesses) or a mass (values: mass '
        'ratios, or payload masses in kg with --params); default support',
    )
    parser.add_argument(
        '--values',
        type=cli.argument(lambda text: _values(str(text))),
        default=None,
        metavar='V1,V2,...',
        help="stiffnesses s = k_s L^3/EI ('rigid' allowed) or mass ratios "
        'mu = M/(mL); N/m or kg with --params. Chart: one value. Paradox: '
        'external damping values c (default 0,0.5,2,5). Default support '
        '50,100,200,500,rigid (chart 200), mass 0.25,0.5,1,2 (chart 1); with '
        f"--params the file's value (curves: x0.5, x1, x2); at most "
        f'{cli.MAX_VALUES}',
    )
    parser.add_argument(
        '--range',
        type=float,
        nargs=2,
        default=None,
        metavar=('FROM', 'TO'),
        help='position range: xi, or m with --params (default the whole '
        'column); paradox: internal damping range (default 1e-6 0.1)',
    )
    parser.add_argument(
        '--count',
        type=cli.argument(lambda value: cli.integer(value, '--count', 2, cli.MAX_POSITIONS)),
        default=None,
        help='number of positions (default 61 for curves, 100 for a chart) or of damping '
        f'values (paradox, default 41); at most {cli.MAX_POSITIONS}',
    )
    parser.add_argument(
        '--loads',
        type=cli.argument(lambda value: cli.integer(value, '--loads', 2, cli.MAX_LOADS)),
        default=200,
        help=f'load rows of a chart (default 200, at most {cli.MAX_LOADS})',
    )
    parser.add_argument(
        '--p-max',
        type=cli.argument(
            lambda value: cli.number(value, '--p-max', 0.0, cli.MAX_P_MAX, low_open=True)
        ),
        default=None,
        help='largest dimensionless load P L^2/EI searched (default 150, or '
        f"the file's model.p_max; at most {cli.MAX_P_MAX:g})",
    )
    parser.add_argument(
        '--kappa',
        type=cli.argument(lambda value: cli.number(value, '--kappa', 0.0, cli.MAX_COEFFICIENT)),
        default=0.0,
        help='foundation stiffness k L^4/EI, dimensionless case (default 0)',
    )
    parser.add_argument(
        '--elements',
        type=cli.argument(lambda value: cli.integer(value, '--elements', 2, cli.MAX_ELEMENTS)),
        default=None,
        help=f'finite elements (default 40, at most {cli.MAX_ELEMENTS})',
    )
    # '' stands for the default (the file's model.modes, else 16); None is the full model.
    parser.add_argument(
        '--modes',
        type=cli.argument(lambda value: '' if value == '' else cli.modes(value, '--modes')),
        default='',
        metavar='R|full',
        help="modes of the reduced model, or 'full' (default 16)",
    )
    parser.add_argument(
        '--params', metavar='FILE', help="the node's YAML parameter file: physical axes (m, N)"
    )
    parser.add_argument(
        '--output',
        '-o',
        default=None,
        metavar='PNG',
        help='picture to write, with a .csv of the same data next to it '
        '(default critical_load_curves.png, stability_chart.png or '
        'paradox.png)',
    )
    parser.add_argument(
        '--size',
        type=cli.argument(lambda text: _size(str(text))),
        default=(900, 560),
        metavar='WxH',
        help='picture size in pixels (default 900x560)',
    )
    parser.add_argument(
        '--workers',
        type=cli.argument(lambda value: cli.integer(value, '--workers', 1, MAX_WORKERS)),
        default=None,
        help='worker processes of the local dask cluster (default: every core; 1 runs '
        'here, without a cluster)',
    )
    parser.add_argument(
        '--scheduler',
        type=cli.argument(lambda value: cluster.check_scheduler(str(value))),
        default=None,
        metavar='ADDRESS',
        help='a running dask scheduler to run on (default: a local cluster on 127.0.0.1)',
    )
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser


def _check_values(family: Family, values: Sequence[float]) -> None:
    """Refuse values whose dimensionless stiffness or mass ratio is beyond the limits."""
    for value in values:
        if family.sweep == 'mass':
            if math.isinf(value):
                raise ValueError('--values: a mass cannot be rigid')
            ratio = (
                value
                if family.vehicle is None
                else value / (family.vehicle.mass_per_length * family.vehicle.length)
            )
            if ratio > cli.MAX_COEFFICIENT:
                raise ValueError(
                    f'--values {value:g}: mass ratio {ratio:g} is beyond {cli.MAX_COEFFICIENT:g}'
                )
        elif not math.isinf(value):
            v = family.vehicle
            stiffness = value if v is None else value * v.length**3 / v.bending_stiffness
            if stiffness > cli.MAX_SUPPORT_STIFFNESS:
                raise ValueError(
                    f'--values {value:g}: support stiffness s = {stiffness:g} is '
                    f"beyond {cli.MAX_SUPPORT_STIFFNESS:g}; use 'rigid'"
                )


def _family_from(args: argparse.Namespace) -> tuple[Family, list[float], tuple[float, float]]:
    """The family, values and position range asked for on the command line."""
    if args.params is not None:
        values = load_params_file(args.params)
        vehicle = vehicle_from(values)
        settings = cli.settings(args.elements, args.modes, args.p_max, model_settings_from(values))
        family = Family(args.sweep, vehicle=vehicle, settings=settings)
        cli.check_column(vehicle.column(), f'the vehicle of {args.params}')
        own = vehicle.support_stiffness if args.sweep == 'support' else vehicle.payload_mass
        if args.values is not None:
            chosen = args.values
        elif args.kind == 'chart' or own == 0.0 or math.isinf(own):
            chosen = [own]
        else:
            chosen = [0.5 * own, own, 2.0 * own]
        span = (0.0, vehicle.length)
    else:
        settings = cli.settings(args.elements, args.modes, args.p_max)
        family = Family(args.sweep, kappa=args.kappa, settings=settings)
        if args.values is not None:
            chosen = args.values
        elif args.kind == 'chart':
            chosen = [DEFAULT_CHART_VALUE[args.sweep]]
        else:
            chosen = list(DEFAULT_VALUES[args.sweep])
        span = (0.0, 1.0)
    _check_values(family, chosen)
    if args.kind == 'chart' and len(chosen) != 1:
        raise ValueError(f'a chart takes one value, got --values {len(chosen)} values')
    if args.range is not None:
        low, high = args.range
        if not (span[0] <= low < high <= span[1]):
            raise ValueError(
                f'--range must satisfy {span[0]:g} <= FROM < TO <= {span[1]:g}, '
                f'got {low:g} {high:g}'
            )
        span = (low, high)
    count = args.count or (61 if args.kind == 'curves' else 100)
    if args.kind == 'curves' and count * len(chosen) > cli.MAX_MAP_POINTS:
        raise ValueError(
            f'--count x values = {count * len(chosen)} engine runs, at most {cli.MAX_MAP_POINTS}'
        )
    damped = family.vehicle is not None and family.vehicle.column().damped
    # At most a mass and a support (a payload with its support) at once.
    cli.check_work(settings, 2, damped, count * len(chosen), first_only=args.kind == 'curves')
    return family, chosen, span


def _paradox_from(args: argparse.Namespace) -> tuple[np.ndarray, list[float], ModelSettings]:
    """Internal damping axis, external damping values and settings of a paradox picture."""
    if args.params is not None:
        raise ValueError('paradox is dimensionless: --params does not apply')
    if args.sweep != 'support':
        raise ValueError('paradox moves nothing along the column: --sweep does not apply')
    external = list(DEFAULT_EXTERNAL_DAMPING if args.values is None else args.values)
    for c in external:
        if c > cli.MAX_COEFFICIENT:
            raise ValueError(
                f'--values: external damping must be <= {cli.MAX_COEFFICIENT:g}, got {c:g}'
            )
    low, high = DEFAULT_GAMMA_RANGE if args.range is None else args.range
    if not (GAMMA_LIMITS[0] <= low < high <= GAMMA_LIMITS[1]):
        raise ValueError(
            f'--range (internal damping) must satisfy {GAMMA_LIMITS[0]:g} <= FROM '
            f'< TO <= {GAMMA_LIMITS[1]:g}, got {low:g} {high:g}'
        )
    count = args.count or 41
    if count > cli.MAX_GAMMA_COUNT:
        raise ValueError(f'--count must be <= {cli.MAX_GAMMA_COUNT} for paradox, got {count}')
    if (count + 1) * len(external) > cli.MAX_MAP_POINTS:
        raise ValueError(
            f'(--count + 1) x values = {(count + 1) * len(external)} engine runs, '
            f'at most {cli.MAX_MAP_POINTS}'
        )
    settings = cli.settings(args.elements, args.modes, args.p_max)
    cli.check_work(settings, 0, True, (count + 1) * len(external), first_only=True)
    return np.geomspace(low, high, count), external, settings


@cli.quiet_on_broken_pipe
def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        output = cli.check_output(
            DEFAULT_OUTPUT[args.kind] if args.output is None else args.output, '.png'
        )
        if args.kind == 'paradox':
            gammas, external, settings = _paradox_from(args)
        else:
            family, values, span = _family_from(args)
    except ValueError as error:
        parser.error(str(error))
    progress = None if args.quiet else sys.stderr
    start = time.perf_counter()
    csv_path = output.with_suffix('.csv')
    try:
        if args.kind == 'paradox':
            paradox = paradox_curves(
                gammas,
                external,
                kappa=args.kappa,
                settings=settings,
                workers=args.workers,
                progress=progress,
                scheduler=args.scheduler,
            )
            write_paradox_csv(paradox, csv_path)
            plot_paradox(paradox, output, args.size)
        elif args.kind == 'curves':
            positions = np.linspace(span[0], span[1], args.count or 61)
            curves = critical_load_curves(
                family,
                positions,
                values,
                workers=args.workers,
                progress=progress,
                scheduler=args.scheduler,
            )
            write_curves_csv(curves, csv_path)
            plot_curves(curves, output, args.size)
        else:
            positions = np.linspace(span[0], span[1], args.count or 100)
            chart = stability_chart(
                family,
                positions,
                values[0],
                args.loads,
                workers=args.workers,
                progress=progress,
                scheduler=args.scheduler,
            )
            write_chart_csv(chart, csv_path)
            plot_chart(chart, output, args.size)
    except OSError as error:
        parser.error(f'cannot write {error.filename}: {error.strerror}')
    except cluster.ClusterError as error:
        parser.error(str(error))
    except cli.ENGINE_ERRORS as error:
        parser.error(cli.engine_failure(error))
    sys.stdout.write(f'wrote {output} and {csv_path} in {time.perf_counter() - start:.1f} s\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
