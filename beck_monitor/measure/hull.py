"""The hull's lateral vibration in SI units: the finite-element model with its damping split.

The equation of motion of the column (``engine.fem``), in dimensionless time tau = t / T
(T = ``Vehicle.time_scale``), is

    M q'' + (gamma Kb + c Mb) q' + (K - p L) q = f,

with Kb the bending stiffness (Kelvin-Voigt internal damping acts as it does, gamma = tau_r / T)
and Mb the distributed mass (the flow's viscous damping acts on it, c = c_SI L^2 / sqrt(m EI)).
The two damping matrices are kept apart so that a damping can be changed, or fitted, without
assembling again. The lateral deflection at x metres is w = L n(x / L) q, so an acceleration
is (L / T^2) n q''.

``ReducedHull`` projects every matrix on the lowest unloaded, undamped modes of (K, M): the
small model that model updating evaluates many times. ``HullModes`` are the complex modes of
either at one thrust: the frequencies, damping ratios and shapes at the sensors that an
identification measures.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np
from scipy.linalg import eig, eigh

from beck_monitor.engine.fem import assemble, attachment_positions, mesh, shape_vectors
from beck_monitor.engine.vehicle import Vehicle

# Unloaded modes the reduced model keeps: the engine's finding (REFERENCE.md) that 12-16
# modes carry the first critical loads to about 0.01 %; the lowest three modes' frequencies
# and damping ratios converge faster still.
REDUCED_MODES = 14


@dataclass(frozen=True)
class HullModes:
    """The complex modes of a hull at one thrust, lowest natural frequency first.

    Attributes
    ----------
    thrust_n : float
        Thrust, N.
    frequency_hz : ndarray
        Damped natural frequencies |Im s| / (2 pi), Hz (s the root in 1/s).
    damping_ratio : ndarray
        -Re s / |s|, dimensionless (negative for a growing mode).
    roots : ndarray
        The roots s, 1/s, with Im s > 0 (one of each oscillating pair; no real roots).
    shapes : ndarray
        Complex displacement at the sensors, one column per mode, each of unit norm.
    """

    thrust_n: float
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    roots: np.ndarray
    shapes: np.ndarray

    @property
    def natural_hz(self) -> np.ndarray:
        """Natural frequencies |s| / (2 pi), Hz: what SSI identifies as a mode's frequency
        (above the damped one by 1 / sqrt(1 - zeta^2), 5 % at zeta = 0.3)."""
        return np.abs(self.roots) / (2.0 * math.pi)


@dataclass(frozen=True)
class HullMatrices:
    """M, K, L, Kb, Mb of a hull (dimensionless) and its sensor rows.

    Attributes
    ----------
    vehicle : Vehicle
        The vehicle; its damping values are ignored here (``damping`` takes them apart).
    mass, stiffness, load, bending, beam_mass : ndarray
        M, K (unloaded), L = G - B, the bending stiffness Kb and the distributed mass Mb.
    sensors : ndarray
        Rows n(x / L) giving the deflection (in units of L) at each sensor position.
    positions_m : tuple of float
        The sensor positions, m from the clamped end.
    """

    vehicle: Vehicle
    mass: np.ndarray
    stiffness: np.ndarray
    load: np.ndarray
    bending: np.ndarray
    beam_mass: np.ndarray
    sensors: np.ndarray
    positions_m: tuple[float, ...]

    @property
    def size(self) -> int:
        return self.mass.shape[0]

    def damping(self, retardation_time: float, external_damping: float) -> np.ndarray:
        """The damping matrix of a retardation time (s) and a flow damping (N s/m^2)."""
        s = self.vehicle.scales
        return (retardation_time * s.retardation_time) * self.bending + (
            external_damping * s.external_damping
        ) * self.beam_mass

    def modes(
        self,
        thrust_n: float,
        retardation_time: float,
        external_damping: float,
        foundation_stiffness: float | None = None,
    ) -> HullModes:
        """The complex modes at ``thrust_n`` with the given damping (s, N s/m^2) and, when
        given, foundation stiffness (N/m^2; else the vehicle's)."""
        p = self.vehicle.thrust_to_load(thrust_n)
        n = self.size
        shift = _foundation_shift(self.vehicle, foundation_stiffness)
        dynamic = self.stiffness + shift * self.beam_mass - p * self.load
        damping = self.damping(retardation_time, external_damping)
        # The state-space pencil: x = [q, q'], B x' = A x.
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -np.linalg.solve(self.mass, dynamic)
        a[n:, n:] = -np.linalg.solve(self.mass, damping)
        lam, vectors = eig(a)
        return _modes_from(self, thrust_n, lam, vectors[:n])


def _foundation_shift(vehicle: Vehicle, foundation_stiffness: float | None) -> float:
    """kappa - kappa_vehicle (dimensionless) of another foundation stiffness (N/m^2): the
    Winkler foundation acts on the distributed mass matrix (``engine.fem``), so the stiffness
    of another foundation is K + (kappa - kappa_vehicle) Mb."""
    if foundation_stiffness is None:
        return 0.0
    return (
        foundation_stiffness - vehicle.foundation_stiffness
    ) * vehicle.scales.foundation_stiffness


def _modes_from(
    hull: HullMatrices, thrust_n: float, lam: np.ndarray, vectors: np.ndarray
) -> HullModes:
    """Keep one root of each oscillating pair (Im > 0), by natural frequency."""
    scale = hull.vehicle.time_scale
    # A pair's two roots are conjugate: one with Im > 0 stands for both. Real roots (the
    # overdamped high modes under internal damping, a mode past divergence) do not vibrate,
    # so no record shows them.
    keep = lam.imag > 1e-9 * np.max(np.abs(lam))
    lam, vectors = lam[keep], vectors[:, keep]
    roots = lam / scale
    # By natural frequency |s|: a high mode near critical damping (internal damping grows as
    # omega^2) keeps a small damped frequency |Im s|, and ordered by it would slip in among
    # the lowest modes the identification pairs by index.
    order = np.argsort(np.abs(roots))
    roots, vectors = roots[order], vectors[:, order]
    shapes = hull.sensors @ vectors
    norms = np.linalg.norm(shapes, axis=0)
    shapes = shapes / np.where(norms > 0.0, norms, 1.0)
    magnitude = np.abs(roots)
    return HullModes(
        float(thrust_n),
        np.abs(roots.imag) / (2.0 * math.pi),
        -roots.real / np.where(magnitude > 0.0, magnitude, 1.0),
        roots,
        shapes,
    )


def check_positions(vehicle: Vehicle, positions_m: tuple[float, ...]) -> tuple[float, ...]:
    """Sensor positions (m from the clamp) checked against the hull (ValueError naming one)."""
    positions = tuple(float(x) for x in positions_m)
    if not positions:
        raise ValueError('at least one sensor position is needed')
    for x in positions:
        if not math.isfinite(x) or not 0.0 < x <= vehicle.length:
            raise ValueError(
                f'sensor position {x!r} m is off the hull (0 < x <= {vehicle.length:g} m; '
                'the clamp does not move)'
            )
    if len(set(positions)) != len(positions):
        raise ValueError(f'sensor positions repeat: {positions}')
    return positions


def hull_matrices(
    vehicle: Vehicle, positions_m: tuple[float, ...], elements: int = 24
) -> HullMatrices:
    """Assemble the finite-element matrices of ``vehicle`` with its damping taken apart.

    Parameters
    ----------
    vehicle : Vehicle
        The hull, payload and support (its damping values are not used).
    positions_m : tuple of float
        Sensor positions, m from the clamped end (0 < x <= L).
    elements : int
        Hermite cubic elements along the hull.
    """
    positions = check_positions(vehicle, positions_m)
    column = vehicle.column()
    # Each damping alone at unit strength: its matrix, in the admissible coordinates.
    internal = assemble(replace(column, internal_damping=1.0, external_damping=0.0), elements)
    external = assemble(replace(column, internal_damping=0.0, external_damping=1.0), elements)
    # The mesh assemble used: the same call on the same column and element count.
    nodes = mesh(elements, attachment_positions(column))
    rows = np.array(
        [shape_vectors(nodes, x / vehicle.length)[0] @ internal.basis for x in positions]
    )
    return HullMatrices(
        vehicle,
        internal.mass,
        internal.stiffness,
        internal.load,
        internal.damping,
        external.damping,
        rows,
        positions,
    )


@dataclass(frozen=True)
class ReducedHull:
    """``HullMatrices`` projected on its lowest ``REDUCED_MODES`` unloaded modes (M = I)."""

    full: HullMatrices
    stiffness: np.ndarray
    load: np.ndarray
    bending: np.ndarray
    beam_mass: np.ndarray
    sensors: np.ndarray

    @property
    def vehicle(self) -> Vehicle:
        return self.full.vehicle

    @property
    def size(self) -> int:
        return self.stiffness.shape[0]

    def modes(
        self,
        thrust_n: float,
        retardation_time: float,
        external_damping: float,
        foundation_stiffness: float | None = None,
    ) -> HullModes:
        """The complex modes at ``thrust_n`` with the given damping (s, N s/m^2) and, when
        given, foundation stiffness (N/m^2; else the vehicle's)."""
        s = self.vehicle.scales
        p = self.vehicle.thrust_to_load(thrust_n)
        n = self.size
        shift = _foundation_shift(self.vehicle, foundation_stiffness)
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -(self.stiffness + shift * self.beam_mass - p * self.load)
        a[n:, n:] = -(
            (retardation_time * s.retardation_time) * self.bending
            + (external_damping * s.external_damping) * self.beam_mass
        )
        lam, vectors = eig(a)
        return _modes_from(self, thrust_n, lam, vectors[:n])


def reduced_hull(full: HullMatrices, modes: int = REDUCED_MODES) -> ReducedHull:
    """Project ``full`` on its lowest ``modes`` unloaded undamped modes."""
    modes = min(int(modes), full.size)
    _, phi = eigh(full.stiffness, full.mass, subset_by_index=(0, modes - 1))

    def project(matrix: np.ndarray) -> np.ndarray:
        return phi.T @ matrix @ phi

    return ReducedHull(
        full,
        project(full.stiffness),
        project(full.load),
        project(full.bending),
        project(full.beam_mass),
        full.sensors @ phi,
    )
