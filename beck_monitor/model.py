"""Structural models in mass-normalised form, full or reduced to the unloaded modes.

Both kinds are written as z'' + C z' + (K - p L) z = 0 with an identity mass matrix, so the
stability analysis sees one form:

- the *full* model is the finite-element model after a Cholesky change of variables;
- the *reduced* model projects it onto the first r unloaded modes of the current configuration
  (payload and supports included), where K is diagonal (Omega_k^2).

The reduced model's modes come from a Rayleigh-Ritz step on a cached basis: the bare beam's
low modes plus the static deflection under each attachment (a unit force, or a unit moment for
rotary inertia). That basis spans the attachment's local effect, including a rigid support's
reaction, so a payload change costs a small dense eigenproblem instead of a full one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import cholesky, eigh, solve_triangular
from scipy.linalg.lapack import dgeev, dsygv

from beck_monitor.column import Column
from beck_monitor.fem import (assemble, attachment_positions, bare_beam, mesh,
                              shape_vectors, uniform_nodes)

# Bare modes kept in the Ritz basis beyond the r modes wanted. With the static vectors of the
# attachments, 4 more already leave the critical load where the exact current modes put it
# (to 1e-7 relative); what remains is the truncation to r modes itself.
RITZ_EXTRA_MODES = 4


@dataclass(frozen=True)
class StructuralModel:
    """z'' + C z' + (K - p L) z = 0, identity mass; time unit of the source paper's Eq. 7.

    Attributes
    ----------
    stiffness, load, damping : ndarray
        K, L and C (square, size ``size``).
    column : Column
        The configuration it describes.
    elements : int
        Finite elements behind it.
    modes : int or None
        Number of modes for a reduced model, None for the full one.
    """

    stiffness: np.ndarray
    load: np.ndarray
    damping: np.ndarray
    column: Column
    elements: int
    modes: int | None

    @property
    def size(self) -> int:
        return self.stiffness.shape[0]

    @property
    def damped(self) -> bool:
        return self.column.damped

    def dynamic_matrices(self, loads: np.ndarray) -> np.ndarray:
        """K - p L for each load; shape (len(loads), n, n)."""
        loads = np.asarray(loads, dtype=float).reshape(-1, 1, 1)
        return self.stiffness[None] - loads * self.load[None]

    def state_matrices(self, loads: np.ndarray) -> np.ndarray:
        """First-order matrices [[0, I], [-(K - p L), -C]]; shape (len(loads), 2n, 2n)."""
        dynamic = self.dynamic_matrices(loads)
        n = self.size
        out = np.zeros((dynamic.shape[0], 2 * n, 2 * n))
        out[:, :n, n:] = np.eye(n)
        out[:, n:, :n] = -dynamic
        out[:, n:, n:] = -self.damping
        return out

    def omega_squared(self, loads: np.ndarray) -> np.ndarray:
        """Eigenvalues Omega^2 of K - p L (undamped), shape (len(loads), n), complex."""
        return np.linalg.eigvals(self.dynamic_matrices(loads)).astype(complex)

    def exponents(self, loads: np.ndarray) -> np.ndarray:
        """Eigenvalues lambda of the motion exp(lambda tau), shape (len(loads), 2n).

        Undamped models give +-i sqrt(Omega^2) without the cost of the doubled system.
        """
        if not self.damped:
            root = np.sqrt(-self.omega_squared(loads))
            return np.concatenate([root, -root], axis=1)
        return np.linalg.eigvals(self.state_matrices(loads))

    def divergence_loads(self) -> np.ndarray:
        """Real loads p >= 0 where K - p L is singular (a zero eigenvalue), ascending.

        Divergence can begin or end only at these loads, damped or not.
        """
        # K is positive definite, so solve the pencil (L, K) for 1/p: finite, well scaled.
        if self.modes is None:
            pencil = np.linalg.solve(self.stiffness, self.load)
        else:
            pencil = self.load / np.diag(self.stiffness)[:, None]
        wr, wi, _, _, _ = dgeev(pencil, compute_vl=0, compute_vr=0)
        scale = max(np.max(np.hypot(wr, wi)), np.finfo(float).tiny)
        real = wr[(np.abs(wi) <= 1e-9 * scale) & (wr > 1e-12 * scale)]
        return np.sort(1.0 / real)


@dataclass(frozen=True)
class _Cached:
    modes: np.ndarray


@lru_cache(maxsize=16)
def _cached(elements: int) -> _Cached:
    beam = bare_beam(uniform_nodes(elements))
    return _Cached(eigh(beam.bending, beam.mass)[1])


def _carried_modes(elements: int, nodes: tuple[float, ...], count: int) -> np.ndarray:
    """The first ``count`` uniform-mesh bare modes, as nodal values and slopes on ``nodes``.

    Each mode is its own Hermite interpolant, so only the nodes that moved need new rows.
    """
    modes = _cached(elements).modes[:, :count]
    uniform = uniform_nodes(elements)
    if nodes == uniform:
        return modes
    if len(nodes) == len(uniform):
        carried = modes.copy()
        for k in np.flatnonzero(np.array(nodes) != np.array(uniform)):
            n, d = shape_vectors(uniform, nodes[k])
            carried[2 * k - 2] = n @ modes
            carried[2 * k - 1] = d @ modes
        return carried
    rows = []
    for x in nodes[1:]:
        rows.extend(shape_vectors(uniform, x))
    return np.array(rows) @ modes


def _static_shapes(nodes: tuple[float, ...], xi: float, moment: bool) -> np.ndarray:
    """Cantilever deflection (EI = 1) under a unit force, or unit moment, at ``xi``.

    The exact cubic solution; Hermite elements with a node at ``xi`` reproduce it at the
    nodes, so it equals K^-1 n (or K^-1 d) without a solve.
    """
    x = np.array(nodes[1:])
    inside = x <= xi
    if moment:
        w = np.where(inside, 0.5 * x * x, xi * x - 0.5 * xi * xi)
        slope = np.where(inside, x, xi)
    else:
        w = np.where(inside, x * x * (3.0 * xi - x) / 6.0, xi * xi * (3.0 * x - xi) / 6.0)
        slope = np.where(inside, x * (2.0 * xi - x) / 2.0, 0.5 * xi * xi)
    return np.column_stack([w, slope]).ravel()


def _check_modes(modes: int | None, size: int) -> None:
    if modes is None:
        return
    if isinstance(modes, bool) or not isinstance(modes, (int, np.integer)) or modes < 1:
        raise ValueError(f'modes must be a positive integer or None (full model), got {modes!r}')
    if modes > size:
        raise ValueError(f'modes must be <= the {size} degrees of freedom, got {modes!r}')


def full_model(column: Column, elements: int = 40) -> StructuralModel:
    """The full finite-element model, mass-normalised through the Cholesky factor of M."""
    fem = assemble(column, elements)
    factor = cholesky(fem.mass, lower=True)

    def normalise(matrix: np.ndarray) -> np.ndarray:
        half = solve_triangular(factor, matrix, lower=True)
        return solve_triangular(factor, half.T, lower=True).T

    return StructuralModel(normalise(fem.stiffness), normalise(fem.load),
                           normalise(fem.damping), column, fem.elements, None)


def reduced_model(column: Column, elements: int = 40, modes: int = 16) -> StructuralModel:
    """Project onto the first ``modes`` unloaded modes of the current configuration.

    Parameters
    ----------
    column : Column
        Configuration, with its payload and supports.
    elements : int
        Finite elements of the underlying model.
    modes : int
        Number of modes r kept.

    Returns
    -------
    StructuralModel
        K = diag(Omega_k^2), L and C projected on the mass-normalised modes.
    """
    if isinstance(elements, bool) or not isinstance(elements, (int, np.integer)) or elements < 2:
        raise ValueError(f'elements must be an integer >= 2, got {elements!r}')
    elements = int(elements)
    _check_modes(modes, 2 * elements)
    nodes = mesh(elements, attachment_positions(column))
    beam = bare_beam(nodes)
    # Ritz basis: the bare modes plus the static deflection under each attachment, which
    # carries its kink (and a rigid support's reaction).
    loads = set()
    masses = []
    for m in column.masses:
        n, d = shape_vectors(nodes, m.xi)
        masses.append((m.ratio, n))
        loads.add((m.xi, False))
        if m.rotary > 0.0:
            masses.append((m.rotary, d))
            loads.add((m.xi, True))
    springs = []
    rows = []
    for support in column.supports:
        n, _ = shape_vectors(nodes, support.xi)
        loads.add((support.xi, False))
        if support.rigid:
            if np.any(n):
                rows.append(n)
        else:
            springs.append((support.stiffness, n))
    statics = [_static_shapes(nodes, xi, moment) for xi, moment in sorted(loads) if xi > 0.0]
    # Never more basis vectors than degrees of freedom: a coarse mesh with many modes would
    # make the Ritz mass singular.
    bare = max(1, min(2 * elements - len(statics), modes + RITZ_EXTRA_MODES + len(rows)))
    basis = _carried_modes(elements, nodes, bare)
    if statics:
        basis = np.hstack([basis, np.array(statics).T])
    if rows:
        rows = np.array(rows)
        # Keep the part of each basis vector that satisfies the rigid constraints.
        basis = basis - rows.T @ np.linalg.solve(rows @ rows.T, rows @ basis)
        basis = _independent(basis)
    elif statics:
        # Unit scale for the static columns; the bare modes are mass-normalised already.
        basis[:, bare:] /= np.linalg.norm(basis[:, bare:], axis=0)
    try:
        return _ritz(column, beam, basis, masses, springs, modes)
    except np.linalg.LinAlgError:
        # Nearly dependent basis vectors (attachments almost on top of each other).
        return _ritz(column, beam, _independent(basis), masses, springs, modes)


def _independent(basis: np.ndarray) -> np.ndarray:
    """An orthonormal basis of the span of ``basis``, without its empty directions."""
    basis, triangle = np.linalg.qr(basis)
    strength = np.abs(np.diag(triangle))
    return basis[:, strength > 1e-10 * np.max(strength)]


def _ritz(column: Column, beam, basis: np.ndarray, masses: list, springs: list,
          modes: int) -> StructuralModel:
    """Rayleigh-Ritz on ``basis``: the first ``modes`` unloaded modes and the projections."""
    ritz_mass = basis.T @ beam.mass @ basis
    ritz_stiffness = basis.T @ beam.bending @ basis + column.kappa * ritz_mass
    for ratio, vector in masses:
        projected = basis.T @ vector
        ritz_mass += ratio * np.outer(projected, projected)
    for stiffness, vector in springs:
        projected = basis.T @ vector
        ritz_stiffness += stiffness * np.outer(projected, projected)
    modes = min(modes, basis.shape[1])
    # LAPACK's symmetric-definite solver directly: scipy's wrapper costs as much again.
    omega2, vectors, info = dsygv(ritz_stiffness, ritz_mass)
    if info != 0 or not omega2[0] > 0.0:
        # Unloaded, the column is positive definite: anything else is a lost basis.
        raise np.linalg.LinAlgError('the reduced basis lost positive definiteness')
    shapes = basis @ vectors[:, :modes]
    omega2 = omega2[:modes]
    load = shapes.T @ beam.geometric @ shapes - np.outer(shapes[-2], shapes[-1])
    if column.damped:
        damping = shapes.T @ (column.internal_damping * beam.bending
                              + column.external_damping * beam.mass) @ shapes
    else:
        damping = np.zeros((modes, modes))
    return StructuralModel(np.diag(omega2), load, damping, column, beam.elements, modes)


def build_model(column: Column, elements: int = 40, modes: int | None = 16) -> StructuralModel:
    """The reduced model with ``modes`` modes, or the full model when ``modes`` is None."""
    if modes is None:
        return full_model(column, elements)
    return reduced_model(column, elements, modes)
