"""Settings of the stability engine: discretisation, reduced-model size and search range.

They belong to the engine, which every front end (node, ``query``, ``stability_map``) drives;
the ROS parameter table (``beck_monitor.core.params``) takes its defaults from here.
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_ELEMENTS = 40
DEFAULT_MODES = 16
DEFAULT_P_MAX = 150.0


@dataclass(frozen=True)
class ModelSettings:
    """How the engine models and searches one configuration.

    Attributes
    ----------
    elements : int
        Finite elements along the hull (N).
    modes : int or None
        Modes of the reduced model (r); None for the full finite-element model.
    p_max : float
        Largest dimensionless load P L^2 / EI searched for stability windows.
    """

    elements: int = DEFAULT_ELEMENTS
    modes: int | None = DEFAULT_MODES
    p_max: float = DEFAULT_P_MAX
