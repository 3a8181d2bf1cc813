"""Random column configurations for the tests that compare the engine's methods."""

from __future__ import annotations

import math

import numpy as np

from beck_monitor.engine.column import Column, PointMass, Support


def random_column(
    rng: np.random.Generator,
    damped: bool = False,
    *,
    nearest: float = 0.05,
    stiffest: float = 300.0,
) -> Column:
    """Up to two masses (with or without rotary inertia) and two supports (elastic up to
    ``stiffest`` or rigid), no closer to the clamp than ``nearest``, an optional foundation,
    and damping when ``damped``."""
    masses = tuple(
        PointMass(
            float(rng.uniform(nearest, 1.0)),
            float(rng.uniform(0.0, 2.0)),
            float(rng.choice([0.0, rng.uniform(0.0, 0.05)])),
        )
        for _ in range(rng.integers(0, 3))
    )
    supports = tuple(
        Support(
            float(rng.uniform(nearest, 1.0)),
            float(rng.choice([math.inf, rng.uniform(1.0, stiffest)])),
        )
        for _ in range(rng.integers(0, 3))
    )
    return Column(
        kappa=float(rng.choice([0.0, rng.uniform(0.0, 100.0)])),
        internal_damping=float(rng.uniform(0.0, 0.02)) if damped else 0.0,
        external_damping=float(rng.uniform(0.0, 2.0)) if damped else 0.0,
        masses=masses,
        supports=supports,
    )


def tip_payload_column(rng: np.random.Generator, damped: bool = False) -> Column:
    """A payload near the tip (mass ratio 0.6 to 1.4, at xi 0.9 to 1), an optional elastic
    support and foundation, and light damping when ``damped``: columns whose windows go
    stable -> flutter -> divergence -> flutter (shared/REFERENCE.md, "Stability windows"),
    several boundaries up to p = 150."""
    supports = ()
    if rng.random() < 0.5:
        supports = (Support(float(rng.uniform(0.2, 0.9)), float(rng.uniform(1.0, 100.0))),)
    return Column(
        kappa=float(rng.choice([0.0, rng.uniform(0.0, 30.0)])),
        internal_damping=float(rng.uniform(0.001, 0.005)) if damped else 0.0,
        external_damping=float(rng.uniform(0.0, 0.5)) if damped else 0.0,
        masses=(PointMass(float(rng.uniform(0.9, 1.0)), float(rng.uniform(0.6, 1.4))),),
        supports=supports,
    )
