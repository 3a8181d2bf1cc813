"""Hermite cubic finite elements of Beck's column (source paper, Eq. 8).

Each node carries a deflection and a slope; node 0 is clamped and removed, so N elements give
2 N degrees of freedom ordered (w_1, theta_1, ..., w_N, theta_N). In these coordinates the
equation of motion is

    M q'' + C q' + (K - p L) q = 0,   L = G - B,

with K the bending, foundation and support stiffness, G the geometric stiffness of
integral(eta' d eta'), and B the non-symmetric tip term of p eta'(1) d eta(1) (row of the tip
deflection, column of the tip slope). Rigid supports are imposed as constraints through an
orthonormal basis ``T`` of the admissible displacements, so every matrix here is already
expressed in that basis.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import null_space

from beck_monitor.column import Column


@dataclass(frozen=True)
class BareBeam:
    """Matrices of the bare clamped beam with N elements, in the 2 N free nodal coordinates."""

    elements: int
    mass: np.ndarray
    bending: np.ndarray
    geometric: np.ndarray
    tip: np.ndarray


def _element_matrices(h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mass = h / 420.0 * np.array([
        [156.0, 22.0 * h, 54.0, -13.0 * h],
        [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
        [54.0, 13.0 * h, 156.0, -22.0 * h],
        [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h]])
    bending = 1.0 / h ** 3 * np.array([
        [12.0, 6.0 * h, -12.0, 6.0 * h],
        [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
        [-12.0, -6.0 * h, 12.0, -6.0 * h],
        [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h]])
    geometric = 1.0 / (30.0 * h) * np.array([
        [36.0, 3.0 * h, -36.0, 3.0 * h],
        [3.0 * h, 4.0 * h * h, -3.0 * h, -h * h],
        [-36.0, -3.0 * h, 36.0, -3.0 * h],
        [3.0 * h, -h * h, -3.0 * h, 4.0 * h * h]])
    return mass, bending, geometric


@lru_cache(maxsize=16)
def bare_beam(elements: int) -> BareBeam:
    """Assemble (and cache) the bare beam; the matrices are read-only."""
    if isinstance(elements, bool) or not isinstance(elements, (int, np.integer)) or elements < 2:
        raise ValueError(f'elements must be an integer >= 2, got {elements!r}')
    elements = int(elements)
    h = 1.0 / elements
    me, ke, ge = _element_matrices(h)
    size = 2 * (elements + 1)
    mass = np.zeros((size, size))
    bending = np.zeros((size, size))
    geometric = np.zeros((size, size))
    for e in range(elements):
        sl = slice(2 * e, 2 * e + 4)
        mass[sl, sl] += me
        bending[sl, sl] += ke
        geometric[sl, sl] += ge
    free = slice(2, size)
    tip = np.zeros((size - 2, size - 2))
    # Follower force, Eq. (6) and (8): p * eta'(1) * d eta(1).
    tip[-2, -1] = 1.0
    matrices = [mass[free, free], bending[free, free], geometric[free, free], tip]
    for matrix in matrices:
        matrix.setflags(write=False)
    return BareBeam(elements, *matrices)


def shape_vectors(elements: int, xi: float) -> tuple[np.ndarray, np.ndarray]:
    """Deflection and slope at ``xi`` as row vectors over the free coordinates.

    ``n @ q`` is eta(xi) and ``d @ q`` is eta'(xi), from the Hermite shape functions of the
    element that holds ``xi``, so attachments may sit anywhere, not only at nodes.
    """
    h = 1.0 / elements
    e = min(int(xi * elements), elements - 1)
    s = xi * elements - e
    values = np.array([1.0 - 3.0 * s ** 2 + 2.0 * s ** 3, h * (s - 2.0 * s ** 2 + s ** 3),
                       3.0 * s ** 2 - 2.0 * s ** 3, h * (-s ** 2 + s ** 3)])
    slopes = np.array([(-6.0 * s + 6.0 * s ** 2) / h, 1.0 - 4.0 * s + 3.0 * s ** 2,
                       (6.0 * s - 6.0 * s ** 2) / h, -2.0 * s + 3.0 * s ** 2])
    n = np.zeros(2 * (elements + 1))
    d = np.zeros(2 * (elements + 1))
    n[2 * e:2 * e + 4] = values
    d[2 * e:2 * e + 4] = slopes
    return n[2:], d[2:]


@dataclass(frozen=True)
class FiniteElementModel:
    """The column's matrices in the admissible coordinates z, q = T z.

    Attributes
    ----------
    mass, stiffness, load, damping : ndarray
        M, K (unloaded), L = G - B and C; the loaded stiffness is ``stiffness - p * load``.
    basis : ndarray
        T, orthonormal, mapping admissible to nodal coordinates (identity without rigid
        supports).
    column : Column
        The description the model was built from.
    elements : int
        Number of elements.
    """

    mass: np.ndarray
    stiffness: np.ndarray
    load: np.ndarray
    damping: np.ndarray
    basis: np.ndarray
    column: Column
    elements: int

    @property
    def damped(self) -> bool:
        return self.column.damped


def attachments(column: Column, elements: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point-mass and elastic-support additions and the rigid constraint rows.

    Returns (extra mass, extra stiffness, constraint rows), each over the free nodal
    coordinates; every addition is an outer product of shape vectors.
    """
    size = 2 * elements
    extra_mass = np.zeros((size, size))
    extra_stiffness = np.zeros((size, size))
    constraints = []
    for m in column.masses:
        n, d = shape_vectors(elements, m.xi)
        extra_mass += m.ratio * np.outer(n, n) + m.rotary * np.outer(d, d)
    for s in column.supports:
        n, _ = shape_vectors(elements, s.xi)
        if s.rigid:
            if np.any(n):
                constraints.append(n)
        else:
            extra_stiffness += s.stiffness * np.outer(n, n)
    rows = np.array(constraints).reshape(-1, size)
    return extra_mass, extra_stiffness, rows


def constraint_basis(rows: np.ndarray, size: int) -> np.ndarray:
    """Orthonormal basis of the displacements that satisfy every rigid-support row."""
    if rows.shape[0] == 0:
        return np.eye(size)
    return null_space(rows)


def assemble(column: Column, elements: int = 40) -> FiniteElementModel:
    """Assemble the full finite-element model of ``column`` with ``elements`` elements.

    Parameters
    ----------
    column : Column
        Dimensionless description.
    elements : int
        Number of Hermite cubic elements (>= 2).

    Returns
    -------
    FiniteElementModel
    """
    beam = bare_beam(elements)
    extra_mass, extra_stiffness, rows = attachments(column, elements)
    basis = constraint_basis(rows, 2 * elements)
    # The foundation and external damping act on the distributed mass only (REFERENCE.md).
    mass = beam.mass + extra_mass
    stiffness = beam.bending + column.kappa * beam.mass + extra_stiffness
    load = beam.geometric - beam.tip
    damping = column.internal_damping * beam.bending + column.external_damping * beam.mass

    def project(matrix: np.ndarray) -> np.ndarray:
        return basis.T @ matrix @ basis

    return FiniteElementModel(project(mass), project(stiffness), project(load),
                              project(damping), basis, column, int(elements))
