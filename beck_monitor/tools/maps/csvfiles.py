"""The stability maps as CSV files, one beside each picture."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TYPE_CHECKING

from beck_monitor.tools.maps.sweeps import (
    CriticalCurves,
    ParadoxCurves,
    StabilityChart,
    STATE_NAMES,
)

if TYPE_CHECKING:
    pass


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
