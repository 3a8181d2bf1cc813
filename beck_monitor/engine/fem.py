"""Hermite cubic finite elements of Beck's column (source paper, Eq. 8).

Each node carries a deflection and a slope; node 0 is clamped and removed, so N elements give
2 N degrees of freedom ordered (w_1, theta_1, ..., w_N, theta_N). The elements are equal but
for the nodes moved onto attachments (see ``mesh``). In these coordinates the equation of
motion is

    M q'' + C q' + (K - p L) q = 0,   L = G - B,

with K the bending, foundation and support stiffness, G the geometric stiffness of
integral(eta' d eta'), and B the non-symmetric tip term of p eta'(1) d eta(1) (row of the tip
deflection, column of the tip slope). Rigid supports are imposed as constraints through an
orthonormal basis ``T`` of the admissible displacements, so every matrix here is already
expressed in that basis.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import null_space

from beck_monitor.engine.column import Column


@dataclass(frozen=True)
class BareBeam:
    """Matrices of the bare clamped beam on ``nodes``, in the 2 N free nodal coordinates."""

    nodes: tuple[float, ...]
    mass: np.ndarray
    bending: np.ndarray
    geometric: np.ndarray
    tip: np.ndarray

    @property
    def elements(self) -> int:
        return len(self.nodes) - 1


def _split(pattern: list[list[tuple[float, int]]]) -> np.ndarray:
    """Coefficients of h^0, h^1, h^2 of a 4 x 4 element matrix given as (coefficient, power)."""
    out = np.zeros((3, 4, 4))
    for i, row in enumerate(pattern):
        for j, (value, power) in enumerate(row):
            out[power, i, j] = value
    return out


# Hermite cubic element matrices (per unit of their prefactor), by powers of the length h.
_MASS = _split(
    [
        [(156, 0), (22, 1), (54, 0), (-13, 1)],
        [(22, 1), (4, 2), (13, 1), (-3, 2)],
        [(54, 0), (13, 1), (156, 0), (-22, 1)],
        [(-13, 1), (-3, 2), (-22, 1), (4, 2)],
    ]
)
_BENDING = _split(
    [
        [(12, 0), (6, 1), (-12, 0), (6, 1)],
        [(6, 1), (4, 2), (-6, 1), (2, 2)],
        [(-12, 0), (-6, 1), (12, 0), (-6, 1)],
        [(6, 1), (2, 2), (-6, 1), (4, 2)],
    ]
)
_GEOMETRIC = _split(
    [
        [(36, 0), (3, 1), (-36, 0), (3, 1)],
        [(3, 1), (4, 2), (-3, 1), (-1, 2)],
        [(-36, 0), (-3, 1), (36, 0), (-3, 1)],
        [(3, 1), (-1, 2), (-3, 1), (4, 2)],
    ]
)


def _element_matrices(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Consistent mass, bending and geometric matrices, one 4 x 4 block per element length."""
    h = np.asarray(h, dtype=float)
    powers = np.stack([np.ones_like(h), h, h * h], axis=1)

    def scaled(pattern: np.ndarray, factor: np.ndarray) -> np.ndarray:
        return factor[:, None, None] * np.einsum('ek,kij->eij', powers, pattern)

    return (
        scaled(_MASS, h / 420.0),
        scaled(_BENDING, h**-3.0),
        scaled(_GEOMETRIC, 1.0 / (30.0 * h)),
    )


def _check_elements(elements: int) -> int:
    if isinstance(elements, bool) or not isinstance(elements, (int, np.integer)) or elements < 2:
        raise ValueError(f'elements must be an integer >= 2, got {elements!r}')
    return int(elements)


@lru_cache(maxsize=16)
def uniform_nodes(elements: int) -> tuple[float, ...]:
    """Node positions of ``elements`` equal elements on [0, 1]."""
    elements = _check_elements(elements)
    return tuple(np.linspace(0.0, 1.0, elements + 1).tolist())


# Attachments closer together than this fraction of an element share one node (the first of
# them; the others act through the element's shape functions), and so do attachments this
# close to the clamp or the tip. Every element is then at least this fraction of the uniform
# length, so no element stiffness exceeds 1 / SHARED_NODE^3 times the uniform one. The
# trade-off: a rotary inertia off its node loses the jump of the bending moment there,
# an error that grows with its distance from the node, so the fraction is kept small.
SHARED_NODE = 0.05


def attachment_nodes(elements: int, positions: tuple[float, ...]) -> tuple[float, ...]:
    """The positions among ``positions`` that get a node of their own in ``mesh``.

    Sorted positions closer than ``SHARED_NODE / elements`` to the previous node (or to the
    clamp or the tip) share that node.
    """
    gap = SHARED_NODE / elements
    placed: list[float] = []
    last = 0.0
    for x in sorted(set(positions)):
        if x - last < gap or 1.0 - x < gap:
            continue
        placed.append(x)
        last = x
    return tuple(placed)


def mesh(elements: int, positions: tuple[float, ...] = ()) -> tuple[float, ...]:
    """Nodes of ``elements`` near-equal elements with a node at every attachment position.

    A point mass with rotary inertia makes the bending moment jump, which cubic elements can
    only represent at a node: inside an element the error falls as h, on a node as h^4. The
    nearest node of the uniform mesh moves to each position (``attachment_nodes``); when it
    is taken, a node is inserted. Nodes that moved lie within half an element of their
    place and at least ``SHARED_NODE`` elements from each other, so no element is shorter
    than ``SHARED_NODE`` elements.
    """
    elements = _check_elements(elements)
    nodes = list(uniform_nodes(elements))
    taken = {0, elements}
    extra = []
    for x in attachment_nodes(elements, positions):
        k = int(round(x * elements))
        if k not in taken:
            nodes[k] = x
            taken.add(k)
        else:
            extra.append(x)
    return tuple(sorted(nodes + extra))


def _assemble(nodes: tuple[float, ...]) -> list[np.ndarray]:
    """Mass, bending and geometric matrices over every nodal coordinate (clamp included)."""
    elements = len(nodes) - 1
    me, ke, ge = _element_matrices(np.diff(nodes))
    size = 2 * (elements + 1)
    index = 2 * np.arange(elements)[:, None] + np.arange(4)[None, :]
    rows = np.broadcast_to(index[:, :, None], (elements, 4, 4)).ravel()
    cols = np.broadcast_to(index[:, None, :], (elements, 4, 4)).ravel()
    matrices = []
    for blocks in (me, ke, ge):
        full = np.zeros((size, size))
        np.add.at(full, (rows, cols), blocks.ravel())
        matrices.append(full)
    return matrices


@lru_cache(maxsize=16)
def _uniform(elements: int) -> np.ndarray:
    """Mass, bending and geometric matrices of the uniform mesh, stacked; read-only."""
    matrices = np.stack(_assemble(uniform_nodes(elements)))
    matrices.setflags(write=False)
    return matrices


# Two Gauss-Legendre points on [0, 1]: exact for the quadratic slope of a cubic.
_GAUSS2 = tuple(zip((0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0)), (0.5, 0.5)))

_PATTERNS = np.stack([_MASS, _BENDING, _GEOMETRIC])


def _element_block(h: float) -> np.ndarray:
    """Mass, bending and geometric matrices of one element of length ``h``, stacked."""
    factors = np.array([h / 420.0, h**-3.0, 1.0 / (30.0 * h)])
    return factors[:, None, None] * (
        _PATTERNS[:, 0] + h * _PATTERNS[:, 1] + h * h * _PATTERNS[:, 2]
    )


@lru_cache(maxsize=64)
def bare_beam(nodes: tuple[float, ...] | int) -> BareBeam:
    """Assemble (and cache) the bare beam on ``nodes`` (or N equal elements); read-only.

    A payload update moves one or two nodes, so the uniform beam is patched element by
    element where the lengths differ instead of assembling it again.
    """
    if not isinstance(nodes, tuple):
        nodes = uniform_nodes(nodes)
    elements = len(nodes) - 1
    uniform = _uniform(elements)
    lengths = np.diff(nodes)
    changed = np.flatnonzero(np.abs(lengths - 1.0 / elements) > 1e-15)
    matrices = uniform.copy()
    if changed.size:
        before = _element_block(1.0 / elements)
        for e in changed:
            block = slice(2 * e, 2 * e + 4)
            matrices[:, block, block] += _element_block(float(lengths[e])) - before
    free = list(matrices[:, 2:, 2:])
    tip = np.zeros_like(free[0])
    # Follower force, Eq. (6) and (8): p * eta'(1) * d eta(1).
    tip[-2, -1] = 1.0
    free.append(tip)
    for matrix in free:
        matrix.setflags(write=False)
    return BareBeam(tuple(nodes), *free)


def shape_vectors(nodes: tuple[float, ...], xi: float) -> tuple[np.ndarray, np.ndarray]:
    """Deflection and slope at ``xi`` as row vectors over the free coordinates.

    ``n @ q`` is eta(xi) and ``d @ q`` is eta'(xi), from the Hermite shape functions of the
    element that holds ``xi``.
    """
    elements = len(nodes) - 1
    e = min(max(int(np.searchsorted(nodes, xi, side='right')) - 1, 0), elements - 1)
    h = nodes[e + 1] - nodes[e]
    s = (xi - nodes[e]) / h
    values = np.array(
        [
            1.0 - 3.0 * s**2 + 2.0 * s**3,
            h * (s - 2.0 * s**2 + s**3),
            3.0 * s**2 - 2.0 * s**3,
            h * (-(s**2) + s**3),
        ]
    )
    slopes = np.array(
        [
            (-6.0 * s + 6.0 * s**2) / h,
            1.0 - 4.0 * s + 3.0 * s**2,
            (6.0 * s - 6.0 * s**2) / h,
            -2.0 * s + 3.0 * s**2,
        ]
    )
    n = np.zeros(2 * (elements + 1))
    d = np.zeros(2 * (elements + 1))
    n[2 * e : 2 * e + 4] = values
    d[2 * e : 2 * e + 4] = slopes
    return n[2:], d[2:]


def attachment_positions(column: Column) -> tuple[float, ...]:
    """Positions of every point mass and support, where the mesh puts nodes."""
    return tuple(sorted({m.xi for m in column.masses} | {s.xi for s in column.supports}))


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
        Number of elements (one more than asked for where two attachments share a node's
        neighbourhood).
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


def mean_slope(nodes: tuple[float, ...], a: float, b: float) -> np.ndarray:
    """(eta(b) - eta(a)) / (b - a) as a row vector over the free coordinates, a < b.

    The mean of the slope over [a, b], by Gauss points on each element piece (the slope is
    quadratic there): no difference of two nearly equal deflections, however close a and b.
    """
    cuts = [a] + [x for x in nodes if a < x < b] + [b]
    row = np.zeros(2 * (len(nodes) - 1))
    for lo, hi in zip(cuts, cuts[1:]):
        for t, w in _GAUSS2:
            row += (w * (hi - lo) / (b - a)) * shape_vectors(nodes, lo + (hi - lo) * t)[1]
    return row


def rigid_rows(
    points: list[float],
    value: Callable[[float], np.ndarray],
    slope_mean: Callable[[float, float], np.ndarray],
) -> list[np.ndarray]:
    """Constraint rows of rigid supports at ``points``, in a well-conditioned form.

    eta = 0 at the first, then the divided differences (eta(x_k) - eta(x_{k-1})) /
    (x_k - x_{k-1}) = 0: the same conditions as eta = 0 at each, whose rows become parallel
    as two supports close in, while these tend to the slope at the point, so that two pins
    close together clamp the column there with no threshold on their gap.
    """
    points = sorted(set(points))
    rows = [value(points[0])] if points else []
    rows += [slope_mean(a, b) for a, b in zip(points, points[1:])]
    return rows


def attachments(
    column: Column, nodes: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point-mass and elastic-support additions and the rigid constraint rows.

    Returns (extra mass, extra stiffness, constraint rows), each over the free nodal
    coordinates; every addition is an outer product of shape vectors.
    """
    size = 2 * (len(nodes) - 1)
    extra_mass = np.zeros((size, size))
    extra_stiffness = np.zeros((size, size))
    for m in column.masses:
        n, d = shape_vectors(nodes, m.xi)
        extra_mass += m.ratio * np.outer(n, n) + m.rotary * np.outer(d, d)
    for s in column.supports:
        if not s.rigid:
            n, _ = shape_vectors(nodes, s.xi)
            extra_stiffness += s.stiffness * np.outer(n, n)
    # A pin on the clamp constrains nothing.
    pins = [s.xi for s in column.supports if s.rigid and s.xi > 0.0]
    rows = rigid_rows(
        pins, lambda x: shape_vectors(nodes, x)[0], lambda a, b: mean_slope(nodes, a, b)
    )
    return extra_mass, extra_stiffness, np.array(rows).reshape(-1, size)


def constraint_basis(rows: np.ndarray, size: int) -> np.ndarray:
    """Orthonormal basis of the displacements that satisfy every rigid-support row."""
    if rows.shape[0] == 0:
        return np.eye(size)
    # Each condition at unit length: a pin near the clamp has a tiny row, still a condition.
    return null_space(rows / np.linalg.norm(rows, axis=1, keepdims=True))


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
    nodes = mesh(_check_elements(elements), attachment_positions(column))
    beam = bare_beam(nodes)
    extra_mass, extra_stiffness, rows = attachments(column, nodes)
    basis = constraint_basis(rows, 2 * beam.elements)
    # The foundation and external damping act on the distributed mass only (REFERENCE.md).
    mass = beam.mass + extra_mass
    stiffness = beam.bending + column.kappa * beam.mass + extra_stiffness
    load = beam.geometric - beam.tip
    damping = column.internal_damping * beam.bending + column.external_damping * beam.mass

    def project(matrix: np.ndarray) -> np.ndarray:
        # Without a rigid support the basis is the identity: nothing to project.
        return basis.T @ matrix @ basis if rows.shape[0] else matrix

    return FiniteElementModel(
        project(mass),
        project(stiffness),
        project(load),
        project(damping),
        basis,
        column,
        beam.elements,
    )
