"""Stability maps: the first critical load and the stability windows against a position.

``stability_map`` or ``python -m beck_monitor.stability_map``. Two kinds of picture:

- ``curves``: the first critical load against the position of a support (or a point mass), one
  curve per support stiffness (or mass ratio), each point marked flutter or divergence. This is
  the source paper's result: a support moving towards the tip or stiffening turns the first
  instability from flutter into divergence.
- ``chart``: the (position, load) plane shaded by state for one stiffness (or mass ratio),
  rasterised from the stability windows up to p_max; it shows the windows and the loads where
  the column restabilises.

Dimensionless by default (xi, p = P L^2 / EI, s = k_s L^3 / EI, mu = M / (m L)). With
``--params FILE`` (the node's parameter file) the axes are physical: payload position along
the hull in m, thrust in N, support stiffness in N/m, payload mass in kg; the support follows
the payload or stays put as the file says. Examples::

    stability_map curves --values 50,100,200,500,rigid --output doc/critical_load_curves.png
    stability_map chart --values 200 --count 100 --loads 100 --output doc/stability_chart.png
    stability_map curves --params config/monitor.yaml --sweep mass --values 30,60,120

Each picture is written as PNG with a CSV of the same data next to it. The computation lives in
``critical_load_curves`` and ``stability_chart`` (plain data, no matplotlib).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass, replace
import math
import multiprocessing
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Iterable, Sequence, TextIO

import numpy as np

from beck_monitor.column import Column, PointMass, Support
from beck_monitor.model import build_model
from beck_monitor.params import load_params_file, model_settings_from, vehicle_from
from beck_monitor.quantities import with_prefix
from beck_monitor.settings import ModelSettings
from beck_monitor.stability import critical_load, stability_windows, State, Window
from beck_monitor.vehicle import Vehicle

SWEEPS = ('support', 'mass')
KINDS = ('curves', 'chart')
STATE_CODES = {State.STABLE: 0, State.FLUTTER: 1, State.DIVERGENCE: 2}
STATE_NAMES = ('stable', 'flutter', 'divergence')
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
                vehicle = replace(self.vehicle, payload_position=position,
                                  support_stiffness=value)
            else:
                vehicle = replace(self.vehicle, payload_position=position, payload_mass=value)
            return vehicle.column()
        if self.sweep == 'support':
            supports = (Support(position, value),) if value > 0.0 else ()
            return Column(self.kappa, supports=supports)
        return Column(self.kappa, masses=(PointMass(position, value),))

    def model(self, position: float, value: float):
        return build_model(self.column(position, value), self.settings.elements,
                           self.settings.modes)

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
        return np.array([next((w.start for w in ws if w.state is not State.STABLE), math.nan)
                         for ws in self.windows])

    @property
    def first_modes(self) -> list[str]:
        """First instability at each position ('stable' if none up to p_max)."""
        return [next((w.state.value for w in ws if w.state is not State.STABLE), 'stable')
                for ws in self.windows]


# -- the sweeps ------------------------------------------------------------------------------

def _critical_task(task: tuple[Family, float, float]) -> tuple[float, str]:
    family, position, value = task
    result = critical_load(family.model(position, value), family.settings.p_max)
    if result.critical_load is None:
        return math.nan, 'stable'
    return result.critical_load, result.mode.value


def _windows_task(task: tuple[Family, float, float]) -> tuple[Window, ...]:
    family, position, value = task
    return stability_windows(family.model(position, value), family.settings.p_max).windows


class Progress:
    """A one-line text bar on ``stream``, shown only once a sweep has run for ``delay`` s."""

    def __init__(self, total: int, label: str, stream: TextIO | None = sys.stderr,
                 delay: float = 0.5, width: int = 30) -> None:
        self.total, self.label, self.stream = total, label, stream
        self.delay, self.width = delay, width
        self.start = time.perf_counter()
        self.drawn = -math.inf
        self.shown = False

    def update(self, done: int) -> None:
        elapsed = time.perf_counter() - self.start
        if self.stream is None or (elapsed < self.delay and done < self.total):
            return
        if not self.shown and done >= self.total:
            return
        if elapsed - self.drawn < 0.1 and done < self.total:
            return
        self.drawn = elapsed
        filled = int(self.width * done / max(self.total, 1))
        bar = '#' * filled + '.' * (self.width - filled)
        self.stream.write(f'\r{self.label} [{bar}] {done}/{self.total} {elapsed:5.1f} s')
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown and self.stream is not None:
            self.stream.write('\n')
            self.stream.flush()


# The engine's matrices are small (16 to 80 rows): BLAS threads only add overhead there (a
# single-threaded window search is about a third faster), and with several workers they also
# compete for the cores. Each forked worker therefore turns the OpenBLAS threads of numpy and
# scipy off; best effort, without a dependency (threadpoolctl does the same thing generally).
_BLAS_SETTERS = ('scipy_openblas_set_num_threads64_', 'scipy_openblas_set_num_threads',
                 'openblas_set_num_threads64_', 'openblas_set_num_threads')


def _single_threaded_blas() -> None:
    import ctypes

    try:
        with open('/proc/self/maps') as maps:
            paths = {line.split()[-1] for line in maps if 'openblas' in line.lower()}
    except OSError:
        return
    for path in paths:
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SETTERS:
            setter = getattr(library, name, None)
            if setter is not None:
                setter(1)
                break


def _run(function: Callable[[Any], Any], tasks: list[Any], workers: int | None,
         label: str, progress: TextIO | None) -> list[Any]:
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f'workers must be a positive integer, got {workers!r}')
    bar = Progress(len(tasks), label, progress)
    results = []
    try:
        if workers == 1 or len(tasks) < 2:
            for task in tasks:
                results.append(function(task))
                bar.update(len(results))
        else:
            chunk = max(1, len(tasks) // (workers * 16))
            with multiprocessing.get_context().Pool(
                    min(workers, len(tasks)), initializer=_single_threaded_blas) as pool:
                for result in pool.imap(function, tasks, chunksize=chunk):
                    results.append(result)
                    bar.update(len(results))
    finally:
        bar.close()
    return results


def _check_positions(family: Family, positions: Iterable[float]) -> np.ndarray:
    positions = np.asarray(list(positions), dtype=float)
    if positions.ndim != 1 or positions.size == 0:
        raise ValueError('positions must be a non-empty sequence of numbers')
    if not np.all(np.isfinite(positions)) or positions.min() < 0.0 or (
            positions.max() > family.length):
        raise ValueError(f'positions must lie on the column, 0 to {family.length:g}, got '
                         f'{positions.min():g} to {positions.max():g}')
    return positions


def critical_load_curves(family: Family, positions: Iterable[float], values: Iterable[float],
                         *, workers: int | None = 1,
                         progress: TextIO | None = None) -> CriticalCurves:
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
        Processes; None uses every core.
    progress : file or None
        Where to draw a progress bar (e.g. ``sys.stderr``); None for none.

    Returns
    -------
    CriticalCurves
    """
    positions = _check_positions(family, positions)
    values = np.asarray(list(values), dtype=float)
    if values.size == 0 or np.any(np.isnan(values)) or np.any(values < 0.0):
        raise ValueError(f'values must be numbers >= 0, got {values.tolist()!r}')
    tasks = [(family, float(x), float(v)) for v in values for x in positions]
    results = _run(_critical_task, tasks, workers, 'critical loads', progress)
    shape = (values.size, positions.size)
    loads = np.array([load for load, _ in results]).reshape(shape)
    modes = np.array([mode for _, mode in results], dtype=object).reshape(shape)
    return CriticalCurves(family, positions, values, loads, modes)


def rasterise(windows: Sequence[Window], loads: np.ndarray) -> np.ndarray:
    """State codes (``STATE_NAMES``) of ``windows`` at each load, as ``state_at`` gives them."""
    ends = np.array([w.end for w in windows])
    codes = np.array([STATE_CODES[w.state] for w in windows])
    # state_at: the first window whose end is >= p; beyond the last end, the last window.
    index = np.minimum(np.searchsorted(ends, loads, side='left'), len(windows) - 1)
    out = codes[index]
    out[~(loads > 0.0)] = STATE_CODES[State.STABLE]
    return out


def stability_chart(family: Family, positions: Iterable[float], value: float,
                    load_count: int = 200, *, workers: int | None = 1,
                    progress: TextIO | None = None) -> StabilityChart:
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
    workers, progress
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
    windows = tuple(_run(_windows_task, tasks, workers, 'stability windows', progress))
    p_max = family.settings.p_max
    loads = (np.arange(load_count) + 0.5) * p_max / load_count
    states = np.stack([rasterise(ws, loads) for ws in windows], axis=1)
    return StabilityChart(family, value, positions, loads, states, windows)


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
    header = (['payload_position_m', 'load', 'thrust_n', 'state'] if family.physical
              else ['xi', 'load', 'state'])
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


# -- pictures --------------------------------------------------------------------------------

def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _switches(positions: np.ndarray, modes: Sequence[str]) -> list[float]:
    """Midpoints between neighbouring positions whose first instability differs."""
    return [0.5 * (positions[j] + positions[j + 1]) for j in range(len(positions) - 1)
            if modes[j] != modes[j + 1] and 'stable' not in (modes[j], modes[j + 1])]


def _runs(kinds: Sequence[str]) -> list[slice]:
    """Slices of consecutive equal entries."""
    cuts = [0] + [j for j in range(1, len(kinds)) if kinds[j] != kinds[j - 1]] + [len(kinds)]
    return [slice(a, b) for a, b in zip(cuts, cuts[1:])]


def plot_curves(curves: CriticalCurves, path: str | Path, size: tuple[int, int] = (900, 560)
                ) -> None:
    """Write the critical-load curves as a PNG of ``size`` pixels."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    family = curves.family
    fig, ax = plt.subplots(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI,
                           layout='constrained')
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
            ax.plot(curves.positions[segment], y[segment], '-', color=colour, linewidth=1.2,
                    alpha=0.7)
        handles.append(Line2D([], [], color=colour, marker='o', markersize=4.5,
                              label=family.value_text(value)))
        flutter = modes == 'flutter'
        divergence = modes == 'divergence'
        ax.plot(curves.positions[flutter], y[flutter], 'o', color=colour, markersize=4.5,
                linestyle='none')
        ax.plot(curves.positions[divergence], y[divergence], 's', markerfacecolor='white',
                markeredgecolor=colour, markeredgewidth=1.3, markersize=4.5, linestyle='none')
        for x in _switches(curves.positions, list(modes)):
            ax.axvline(x, color=colour, linestyle=':', linewidth=1.0, alpha=0.8)
    ax.set_xlabel(family.position_label())
    ax.set_ylabel('first critical ' + family.load_label())
    what = 'support' if family.sweep == 'support' else (
        'payload' if family.physical else 'point mass')
    ax.set_title(f"Beck's column: first critical load against {what} position\n"
                 f'({family.setting_text()}; p_max = {family.settings.p_max:g})',
                 fontsize=11)
    ax.grid(True, color='0.9')
    ax.set_xlim(curves.positions.min(), curves.positions.max())
    ax.set_ylim(bottom=0.0)
    fig.legend(handles=handles, title=family.value_name(), loc='outside right upper',
               fontsize=9, title_fontsize=9, frameon=False)
    kinds = [Line2D([], [], marker='o', color='0.3', linestyle='none', label='flutter'),
             Line2D([], [], marker='s', markerfacecolor='white', markeredgecolor='0.3',
                    linestyle='none', label='divergence'),
             Line2D([], [], color='0.3', linestyle=':', label='switch')]
    fig.legend(handles=kinds, title='first instability', loc='outside right lower',
               fontsize=9, title_fontsize=9, frameon=False)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def plot_chart(chart: StabilityChart, path: str | Path, size: tuple[int, int] = (900, 560)
               ) -> None:
    """Write the stability chart as a PNG of ``size`` pixels."""
    plt = _pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    family = chart.family
    fig, ax = plt.subplots(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI,
                           layout='constrained')
    scale = 1e-3 * family.load_scale if family.physical else 1.0
    x = chart.positions
    # Cell edges halfway between the positions (the first and last cells are half-cells).
    x_edges = np.concatenate([[x[0]], 0.5 * (x[1:] + x[:-1]), [x[-1]]]) if x.size > 1 else (
        np.array([x[0] - 0.5, x[0] + 0.5]))
    p_max = family.settings.p_max
    y_edges = np.linspace(0.0, p_max, chart.loads.size + 1) * scale
    cmap = ListedColormap(STATE_COLOURS)
    norm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5], cmap.N)
    ax.pcolormesh(x_edges, y_edges, chart.states, cmap=cmap, norm=norm, shading='flat',
                  rasterized=True)
    first = chart.first_critical * scale
    for segment in _runs(chart.first_modes):
        ax.plot(x[segment], first[segment], color='black', linewidth=1.2)
    ax.set_xlim(x_edges[0], x_edges[-1])
    ax.set_ylim(0.0, p_max * scale)
    ax.set_xlabel(family.position_label())
    ax.set_ylabel(family.load_label())
    ax.set_title(f"Beck's column: stability chart, {family.subject(chart.value)}\n"
                 f'({family.setting_text()}; {x.size} positions x {chart.loads.size} loads)',
                 fontsize=11)
    handles = [Patch(facecolor=colour, edgecolor='0.5', label=name)
               for colour, name in zip(STATE_COLOURS, STATE_NAMES)]
    handles.append(Line2D([], [], color='black', label='first critical load'))
    fig.legend(handles=handles, loc='outside right upper', fontsize=9, frameon=False,
               title='state', title_fontsize=9)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


# -- command line ----------------------------------------------------------------------------

class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        self.exit(2, f'{self.prog}: error: {message}\n')


def _values(text: str) -> list[float]:
    out = []
    for part in text.split(','):
        part = part.strip()
        if part.lower() in ('rigid', 'inf'):
            out.append(math.inf)
            continue
        try:
            value = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--values takes numbers separated by commas ('rigid' for a rigid support), "
                f'got {part!r}') from None
        if math.isnan(value) or value < 0.0:
            raise argparse.ArgumentTypeError(f'--values must be >= 0, got {part!r}')
        out.append(value)
    return out


def _integer(name: str, low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f'{name} takes an integer >= {low}, got {text!r}') from None
        if value < low:
            raise argparse.ArgumentTypeError(f'{name} takes an integer >= {low}, got {text!r}')
        return value
    return parse


def _positive(name: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{name} takes a number, got {text!r}') from None
        if not (math.isfinite(value) and value > 0.0):
            raise argparse.ArgumentTypeError(f'{name} must be finite and > 0, got {text!r}')
        return value
    return parse


def _modes(text: str) -> int | None:
    if text == 'full':
        return None
    return _integer('--modes', 1)(text)


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(part) for part in text.lower().split('x'))
    except ValueError:
        raise argparse.ArgumentTypeError(f'--size takes WIDTHxHEIGHT in pixels, got {text!r}')
    if width < 200 or height < 150:
        raise argparse.ArgumentTypeError(f'--size must be at least 200x150, got {text!r}')
    return width, height


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog='stability_map', description=(
        "Critical-load curves and stability charts of Beck's column against the position of a "
        'support or a point mass (or, with --params, of the payload along the hull).'))
    parser.add_argument('kind', nargs='?', choices=KINDS, default='curves',
                        help='curves: first critical load per value; chart: states in the '
                        '(position, load) plane for one value (default curves)')
    parser.add_argument('--sweep', choices=SWEEPS, default='support',
                        help='vary a support (values: stiffnesses) or a mass (values: mass '
                        'ratios, or payload masses in kg with --params); default support')
    parser.add_argument('--values', type=_values, default=None, metavar='V1,V2,...',
                        help="stiffnesses s = k_s L^3/EI ('rigid' allowed) or mass ratios "
                        'mu = M/(mL); N/m or kg with --params. Chart: one value. Default '
                        'support 50,100,200,500,rigid (chart 200), mass 0.25,0.5,1,2 (chart 1); '
                        "with --params the file's value (curves: x0.5, x1, x2)")
    parser.add_argument('--range', type=float, nargs=2, default=None, metavar=('FROM', 'TO'),
                        help='position range: xi, or m with --params (default the whole '
                        'column)')
    parser.add_argument('--count', type=_integer('--count', 2), default=None,
                        help='number of positions (default 61 for curves, 100 for a chart)')
    parser.add_argument('--loads', type=_integer('--loads', 2), default=200,
                        help='load rows of a chart (default 200)')
    parser.add_argument('--p-max', type=_positive('--p-max'), default=None,
                        help='largest dimensionless load P L^2/EI searched (default 150, or '
                        "the file's model.p_max)")
    parser.add_argument('--kappa', type=float, default=0.0,
                        help='foundation stiffness k L^4/EI, dimensionless case (default 0)')
    parser.add_argument('--elements', type=_integer('--elements', 2), default=None,
                        help='finite elements (default 40)')
    parser.add_argument('--modes', type=_modes, default=16, metavar='R|full',
                        help="modes of the reduced model, or 'full' (default 16)")
    parser.add_argument('--params', metavar='FILE',
                        help="the node's YAML parameter file: physical axes (m, N)")
    parser.add_argument('--output', '-o', default=None, metavar='PNG',
                        help='picture to write, with a .csv of the same data next to it '
                        '(default critical_load_curves.png or stability_chart.png)')
    parser.add_argument('--size', type=_size, default=(900, 560), metavar='WxH',
                        help='picture size in pixels (default 900x560)')
    parser.add_argument('--workers', type=_integer('--workers', 1), default=None,
                        help='worker processes (default: every core)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser


def _family_from(args: argparse.Namespace) -> tuple[Family, list[float], tuple[float, float]]:
    """The family, values and position range asked for on the command line."""
    if args.params is not None:
        values = load_params_file(args.params)
        vehicle = vehicle_from(values)
        base = model_settings_from(values)
        settings = ModelSettings(args.elements or base.elements, args.modes,
                                 args.p_max or base.p_max)
        family = Family(args.sweep, vehicle=vehicle, settings=settings)
        own = vehicle.support_stiffness if args.sweep == 'support' else vehicle.payload_mass
        if args.values is not None:
            chosen = args.values
        elif args.kind == 'chart' or own == 0.0 or math.isinf(own):
            chosen = [own]
        else:
            chosen = [0.5 * own, own, 2.0 * own]
        span = (0.0, vehicle.length)
    else:
        if not (math.isfinite(args.kappa) and args.kappa >= 0.0):
            raise ValueError(f'--kappa must be finite and >= 0, got {args.kappa!r}')
        settings = ModelSettings(args.elements or 40, args.modes, args.p_max or 150.0)
        family = Family(args.sweep, kappa=args.kappa, settings=settings)
        if args.values is not None:
            chosen = args.values
        elif args.kind == 'chart':
            chosen = [DEFAULT_CHART_VALUE[args.sweep]]
        else:
            chosen = list(DEFAULT_VALUES[args.sweep])
        span = (0.0, 1.0)
    if args.sweep == 'mass' and any(math.isinf(v) for v in chosen):
        raise ValueError('--values: a mass cannot be rigid')
    if args.kind == 'chart' and len(chosen) != 1:
        raise ValueError(f'a chart takes one value, got --values {len(chosen)} values')
    if args.range is not None:
        low, high = args.range
        if not (span[0] <= low < high <= span[1]):
            raise ValueError(f'--range must satisfy {span[0]:g} <= FROM < TO <= {span[1]:g}, '
                             f'got {low:g} {high:g}')
        span = (low, high)
    return family, chosen, span


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        family, values, span = _family_from(args)
    except ValueError as error:
        parser.error(str(error))
    count = args.count or (61 if args.kind == 'curves' else 100)
    positions = np.linspace(span[0], span[1], count)
    output = Path(args.output or ('critical_load_curves.png' if args.kind == 'curves'
                                  else 'stability_chart.png'))
    if output.suffix.lower() != '.png':
        parser.error(f'--output must name a .png file, got {str(output)!r}')
    if not output.parent.is_dir():
        parser.error(f'--output directory {str(output.parent)!r} does not exist')
    progress = None if args.quiet else sys.stderr
    start = time.perf_counter()
    csv_path = output.with_suffix('.csv')
    if args.kind == 'curves':
        curves = critical_load_curves(family, positions, values, workers=args.workers,
                                      progress=progress)
        write_curves_csv(curves, csv_path)
        plot_curves(curves, output, args.size)
    else:
        chart = stability_chart(family, positions, values[0], args.loads,
                                workers=args.workers, progress=progress)
        write_chart_csv(chart, csv_path)
        plot_chart(chart, output, args.size)
    sys.stdout.write(f'wrote {output} and {csv_path} in {time.perf_counter() - start:.1f} s\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
