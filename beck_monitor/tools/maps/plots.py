"""The stability maps as pictures (matplotlib, imported on first use)."""

from __future__ import annotations

from collections.abc import Sequence
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from beck_monitor.tools.maps.sweeps import (
    CriticalCurves,
    ParadoxCurves,
    StabilityChart,
    STATE_NAMES,
)

if TYPE_CHECKING:
    pass


# Colours of the states (stable, flutter, divergence), kept apart for colour-blind readers.
STATE_COLOURS = ('#f2f2f2', '#e66100', '#5d3a9b')
DPI = 100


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
