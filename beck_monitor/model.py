"""Structural models in mass-normalised form, full or reduced to the unloaded modes.

Both kinds are written as z'' + C z' + (K - p L) z = 0 with an identity mass matrix, so the
stability analysis sees one form:

- the *full* model is the finite-element model after a Cholesky change of variables;
- the *reduced* model keeps the first r unloaded modes of the current configuration
  (payload and supports included), where K is diagonal (Omega_k^2).

The reduced model's modes come from a Rayleigh-Ritz step on the continuous column (Eq. 7 of
the source paper) with a basis of two kinds: the bare uniform beam's low finite-element modes,
cached per element count, and the exact static deflection under each attachment (a unit
force, or a unit moment for rotary inertia), which carries the kink an attachment puts into
the deflection and a rigid support's reaction. Every integral the Ritz matrices need is
exact: the modes' own ones are cached, a static shape's bending energy with any shape is that
shape's deflection (or slope) at the load (it is a Green's function), and its other integrals
with the modes are closed-form combinations of the modes' cached moments. A payload change
therefore costs a few small products and one small dense eigenproblem, with no mesh to
rebuild; the full model, which does move a node onto each attachment, is the reference it
is tested against.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
import math

import numpy as np
from scipy.linalg import cholesky, eigh, solve_triangular
from scipy.linalg.lapack import dgeev, dsygv

from beck_monitor.column import Column
from beck_monitor.fem import assemble, bare_beam, uniform_nodes

# Bare modes kept in the Ritz basis beyond the r modes wanted. With the static shapes of the
# attachments, 0, 2, 4 or 6 more give the same first critical loads against the full model
# (r = 16: at most 1.0e-4 apart on 90 payload and random configurations, median 1e-5): what
# remains is the truncation to r modes itself. 2 keep a margin at the lowest cost.
RITZ_EXTRA_MODES = 2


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
        wr, wi, _, _, info = dgeev(pencil, compute_vl=0, compute_vr=0)
        if info != 0:
            raise np.linalg.LinAlgError('eigenvalues did not converge')
        # A few values: plain Python is quicker than array operations here.
        wr, wi = wr.tolist(), wi.tolist()
        scale = max(max(math.hypot(r, i) for r, i in zip(wr, wi)), np.finfo(float).tiny)
        return np.array(sorted(1.0 / r for r, i in zip(wr, wi)
                               if abs(i) <= 1e-9 * scale and r > 1e-12 * scale))


# Gauss-Legendre points on [0, 1]: four are exact for the degree-6 product of two cubics.
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)
_GAUSS_X, _GAUSS_W = 0.5 * (_GAUSS_X + 1.0), 0.5 * _GAUSS_W
# An attachment closer to the clamp than this (in elements) moves nothing: no static shape.
_AT_CLAMP = 1e-6
# Ritz basis directions with less mass norm than this (the basis has unit norms) are dropped.
_DEPENDENT = 1e-10
# Static shapes of loads closer than this are the same function to round-off; one serves.
_SAME_LOAD = 1e-4
# Hermite cubic shape functions of an element of unit length, by powers of the local
# coordinate t (rows) and nodal value (w0, theta0, w1, theta1; columns). The slope
# columns scale with the element length.
_HERMITE = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                     [-3.0, -2.0, 3.0, -1.0], [2.0, 1.0, -2.0, 1.0]])


@dataclass(frozen=True)
class _Modes:
    """The bare uniform beam's modes, with what a Ritz step needs of them; read-only.

    Attributes
    ----------
    tip : ndarray
        (2, 2 N): every mode's deflection and slope at the tip.
    local : ndarray
        (N, 4, 4 N): per element, the coefficients of t^0..t^3 (t the local coordinate)
        of every mode's deflection, then of its slope.
    moments : ndarray
        (N, 8, 14 N): per element, the coefficients of tau^0..tau^7 of A_k, the integral of
        x^k phi from 0 to a point tau of the element, for k = 0..3 in turn, then of the
        whole-beam constants T0 and T1 (the integrals of phi and of x phi) and phi(1), so
        that one product gives all seven.
    forms : ndarray
        (3, 2 N, 2 N): the modes' mass, geometric and bending forms: I, the integrals of
        phi_i' phi_j', and the diagonal of their eigenvalues (bending energies, EI = 1).
    """

    tip: np.ndarray
    local: np.ndarray
    moments: np.ndarray
    forms: np.ndarray

    @property
    def elements(self) -> int:
        return self.local.shape[0]

    @property
    def count(self) -> int:
        return self.tip.shape[1]

    def locate(self, x: float) -> tuple[int, list[float]]:
        """Element holding ``x`` and the powers 0..7 of the local coordinate there."""
        element = min(int(x * self.elements), self.elements - 1)
        t = x * self.elements - element
        powers = [1.0]
        for _ in range(7):
            powers.append(powers[-1] * t)
        return element, powers


@lru_cache(maxsize=8)
def _modes(elements: int) -> _Modes:
    beam = bare_beam(uniform_nodes(elements))
    bending, shapes = eigh(beam.bending, beam.mass)
    nodal = np.vstack([np.zeros((2, shapes.shape[1])), shapes])
    count = nodal.shape[1]
    h = 1.0 / elements
    scale = np.array([1.0, h, 1.0, h])
    local = np.zeros((elements, 4, 2, count))
    moments = np.zeros((elements, 8, 4, count))
    for e in range(elements):
        # Deflection coefficients by power of t; d/dx = (1/h) d/dt.
        value = (_HERMITE * scale) @ nodal[2 * e:2 * e + 4]
        local[e, :, 0] = value
        local[e, :3, 1] = np.arange(1, 4)[:, None] * value[1:] / h
        for k in range(4):
            # x^k = (e h + h t)^k by powers of t, times the deflection, integrated in t.
            power = [math.comb(k, a) * (e * h) ** (k - a) * h ** a for a in range(k + 1)]
            product = np.zeros((k + 4, count))
            for a in range(k + 1):
                product[a:a + 4] += power[a] * value
            moments[e, 1:k + 5, k] = h * product / np.arange(1, k + 5)[:, None]
    # From the clamp to each element's start, folded into the constant term.
    moments[1:, 0] = np.cumsum(moments[:-1].sum(axis=1), axis=0)
    totals = (moments[-1, 0] + moments[-1, 1:].sum(axis=0))[:2]
    extended = np.zeros((elements, 8, 7, count))
    extended[:, :, :4] = moments
    extended[:, 0, 4:6] = totals
    extended[:, 0, 6] = nodal[-2]
    forms = np.stack([np.eye(count), shapes.T @ beam.geometric @ shapes, np.diag(bending)])
    out = _Modes(nodal[-2:].copy(), local.reshape(elements, 4, -1),
                 extended.reshape(elements, 8, -1), forms)
    for array in (out.tip, out.local, out.moments, out.forms):
        array.setflags(write=False)
    return out


def _static(x: float, xi: float, moment: bool) -> tuple[float, float]:
    """Cantilever deflection and slope (EI = 1) at ``x`` under a unit force, or a unit
    moment, at ``xi``.

    The exact piecewise-cubic solution: the Green's function of that load, so its bending
    energy with any clamped shape phi is phi(xi) (force) or phi'(xi) (moment).
    """
    near = min(x, xi)
    if moment:
        return near * (2.0 * x - near) / 2.0, near
    return near * near * (3.0 * max(x, xi) - near) / 6.0, near * (2.0 * xi - near) / 2.0


def _distinct(loads: list[tuple[float, bool]]) -> list[tuple[float, bool]]:
    """Sorted static loads, one shape for loads of a kind closer than ``_SAME_LOAD``.

    Two attachments a hair apart would put two nearly equal static shapes into the basis, a
    nearly singular Ritz mass matrix. The first one's shape serves both; and since the force
    shape's derivative with respect to its position is the moment shape there, that shape
    joins the basis for the second one's offset (two rigid supports close together react
    with a couple). Each attachment still acts at its own position.
    """
    kept: list[tuple[float, bool]] = []
    last = {False: -1.0, True: -1.0}
    for xi, moment in loads:
        if xi - last[moment] >= _SAME_LOAD:
            kept.append((xi, moment))
            last[moment] = xi
        elif not moment and xi != last[False] and (last[False], True) not in kept:
            kept.append((last[False], True))
    return sorted(set(kept))


def _mode_terms(bare: _Modes, count: int, positions: list[float],
                loads: list[tuple[float, bool]]) -> tuple[np.ndarray, ...]:
    """What the first ``count`` modes contribute at the attachments.

    Returns their deflections and slopes at each position, (len(positions), count) each,
    and their integrals with each static shape s, of phi s and of phi' s',
    (len(loads), count) each. From s piecewise polynomial (cubic up to xi, linear beyond
    for a force) those are combinations of the moments A_k(xi), the whole-beam integrals
    T_k and phi(1): for a force, phi s: (3 xi A2 - A3) / 6 + xi^2 / 2 (T1 - A1)
    - xi^3 / 6 (T0 - A0), phi' s' = A1 - xi A0 + xi^2 / 2 phi(1); for a moment,
    A2 / 2 + xi (T1 - A1) - xi^2 / 2 (T0 - A0) and xi phi(1) - A0.
    """
    full = bare.count
    deflection = np.empty((len(positions), count))
    slope = np.empty_like(deflection)
    cross_m = np.empty((len(loads), count))
    cross_g = np.empty_like(cross_m)
    for i, x in enumerate(positions):
        element, powers = bare.locate(x)
        point = np.dot(powers[:4], bare.local[element])
        deflection[i], slope[i] = point[:count], point[full:full + count]
        here = [k for k, (xi, _) in enumerate(loads) if xi == x]
        if not here:
            continue
        terms = np.dot(powers, bare.moments[element]).reshape(7, full)[:, :count]
        x2, x3 = x * x, x * x * x
        rows = []
        for k in here:
            if loads[k][1]:
                rows.append([x2 / 2.0, -x, 0.5, 0.0, -x2 / 2.0, x, 0.0])
                rows.append([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, x])
            else:
                rows.append([x3 / 6.0, -x2 / 2.0, x / 2.0, -1.0 / 6.0, -x3 / 6.0, x2 / 2.0,
                             0.0])
                rows.append([-x, 1.0, 0.0, 0.0, 0.0, 0.0, x2 / 2.0])
        # Columns: A0..A3 from here, T0, T1 and phi(1) for the whole beam.
        combined = np.dot(rows, terms)
        cross_m[here], cross_g[here] = combined[0::2], combined[1::2]
    return deflection, slope, cross_m, cross_g


_GAUSS = tuple(zip(_GAUSS_X.tolist(), _GAUSS_W.tolist()))


def _static_products(loads: list[tuple[float, bool]]
                     ) -> tuple[list[list[float]], list[list[float]]]:
    """Integrals of s_k s_l and of s_k' s_l' over the beam for the static shapes.

    Gauss points on the pieces between the attachments, where every product is a
    polynomial of degree 6 at most; a handful of numbers, so plain Python.
    """
    if len(loads) == 1 and not loads[0][1]:
        # One force (the payload with the support under it): the polynomials integrated.
        xi = loads[0][0]
        x4 = xi ** 4
        return ([[x4 * xi ** 3 * 33.0 / 1260.0 + x4 / 324.0 * ((3.0 - xi) ** 3 - 8.0 * xi ** 3)]],
                [[2.0 * x4 * xi / 15.0 + (1.0 - xi) * x4 / 4.0]])
    size = len(loads)
    mass = [[0.0] * size for _ in range(size)]
    geometric = [[0.0] * size for _ in range(size)]
    cuts = sorted({0.0, 1.0} | {xi for xi, _ in loads})
    for a, b in zip(cuts, cuts[1:]):
        for g, w in _GAUSS:
            x = a + (b - a) * g
            weight = (b - a) * w
            values = [_static(x, xi, moment) for xi, moment in loads]
            for k, (wk, sk) in enumerate(values):
                for j in range(k, size):
                    mass[k][j] += weight * wk * values[j][0]
                    geometric[k][j] += weight * sk * values[j][1]
    for k in range(size):
        for j in range(k):
            mass[k][j], geometric[k][j] = mass[j][k], geometric[j][k]
    return mass, geometric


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
        Finite elements of the bare-beam modes behind it.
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
    bare = _modes(elements)
    rigid = sum(s.rigid and s.xi * elements > _AT_CLAMP for s in column.supports)
    count = min(2 * elements, modes + RITZ_EXTRA_MODES + rigid)
    # One static shape per attachment position (a force), and one per rotary inertia.
    loads = {(m.xi, False) for m in column.masses} | {(s.xi, False) for s in column.supports}
    loads |= {(m.xi, True) for m in column.masses if m.rotary > 0.0}
    loads = _distinct(sorted(load for load in loads if load[0] * elements > _AT_CLAMP))
    positions = sorted({m.xi for m in column.masses} | {s.xi for s in column.supports})
    deflection, slope, cross_m, cross_g = _mode_terms(bare, count, positions, loads)
    size = count + len(loads)
    # Deflection and slope of every basis function at each attachment and at the tip.
    at_w = np.empty((len(positions) + 1, size))
    at_s = np.empty_like(at_w)
    at_w[:-1, :count], at_s[:-1, :count] = deflection, slope
    at_w[-1, :count], at_s[-1, :count] = bare.tip[:, :count]
    # The mass, geometric and bending forms of the basis, one array.
    forms = np.zeros((3, size, size))
    forms[:, :count, :count] = bare.forms[:, :count, :count]
    if loads:
        _add_static_shapes(loads, positions, cross_m, cross_g, count, forms, at_w, at_s)
    mass, geometric, bending = forms
    stiffness = bending + column.kappa * mass
    inertia = mass.copy()
    for m in column.masses:
        w = at_w[positions.index(m.xi)]
        inertia += (m.ratio * w)[:, None] * w
        if m.rotary > 0.0:
            w = at_s[positions.index(m.xi)]
            inertia += (m.rotary * w)[:, None] * w
    constraints = []
    for support in column.supports:
        w = at_w[positions.index(support.xi)]
        if support.rigid:
            if support.xi * elements > _AT_CLAMP:
                constraints.append(w)
        else:
            stiffness += (support.stiffness * w)[:, None] * w
    load = geometric - at_w[-1][:, None] * at_s[-1]
    damping = (column.internal_damping * bending + column.external_damping * mass
               if column.damped else None)
    return _ritz(column, elements, modes, inertia, stiffness, load, damping,
                 np.array(constraints).reshape(-1, size), len(loads))


def _add_static_shapes(loads: list[tuple[float, bool]], positions: list[float],
                       cross_m: np.ndarray, cross_g: np.ndarray, count: int,
                       forms: np.ndarray, at_w: np.ndarray, at_s: np.ndarray) -> None:
    """Fill the static shapes' rows and columns of the Ritz forms, in place.

    ``forms`` stacks the mass, geometric and bending forms; ``cross_m`` and ``cross_g`` are
    the modes' integrals with each static shape (``_mode_terms``); ``at_w`` and ``at_s``
    hold the modes' deflections and slopes at the positions and the tip already. Each
    static shape is scaled to unit mass norm, like the mass-normalised modes.
    """
    inner_m, inner_g = _static_products(loads)
    size = len(loads)
    norm = [math.sqrt(inner_m[k][k]) for k in range(size)]
    values = [[_static(x, xi, moment) for xi, moment in loads] for x in positions + [1.0]]
    at_w[:, count:] = [[v[0] / n for v, n in zip(row, norm)] for row in values]
    at_s[:, count:] = [[v[1] / n for v, n in zip(row, norm)] for row in values]
    # A static shape is a Green's function: its bending energy with any shape is that
    # shape's deflection (or slope) where its load acts.
    where = [positions.index(xi) for xi, _ in loads]
    green = [[values[i][j][1 if moment else 0] for j in range(size)]
             for i, (_, moment) in zip(where, loads)]
    blocks = np.array([inner_m, inner_g, green])
    blocks[2] = 0.5 * (blocks[2] + blocks[2].T)
    scale = np.array(norm)
    forms[:, count:, count:] = blocks / (scale[:, None] * scale)
    rows = np.array([cross_m, cross_g,
                     [(at_s if moment else at_w)[i, :count] for i, (_, moment) in
                      zip(where, loads)]]) / scale[:, None]
    forms[:, count:, :count] = rows
    forms[:, :count, count:] = rows.transpose(0, 2, 1)


def _ritz(column: Column, elements: int, modes: int, mass: np.ndarray, stiffness: np.ndarray,
          load: np.ndarray, damping: np.ndarray | None, constraints: np.ndarray,
          statics: int) -> StructuralModel:
    """Rayleigh-Ritz on the basis behind the matrices: the first ``modes`` unloaded modes.

    Rigid supports restrict the coefficients to the null space of ``constraints``; nearly
    dependent basis functions (attachments almost on top of each other) are dropped.
    """
    transform = None
    if constraints.shape[0]:
        # The null space by SVD with a rank cutoff: rigid supports closer than about 1e-10
        # give rows parallel to round-off, which act as one support.
        _, strength, directions = np.linalg.svd(constraints)
        rank = int(np.count_nonzero(strength > _DEPENDENT * strength[0]))
        transform = directions[rank:].T
        mass, stiffness = (transform.T @ mass @ transform,
                           transform.T @ stiffness @ transform)
    # LAPACK's symmetric-definite solver directly: scipy's wrapper costs as much again.
    omega2, vectors, info = dsygv(stiffness, mass)
    if info != 0 or not omega2[0] > 0.0:
        # Unloaded, the column is positive definite: anything else is a dependent basis.
        strength, directions = np.linalg.eigh(mass)
        keep = strength > _DEPENDENT * strength[-1]
        scale = directions[:, keep] / np.sqrt(strength[keep])
        omega2, vectors = np.linalg.eigh(scale.T @ stiffness @ scale)
        vectors = scale @ vectors
        if not omega2[0] > 0.0:
            raise np.linalg.LinAlgError('the reduced basis lost positive definiteness')
    modes = min(modes, omega2.size)
    shapes = vectors[:, :modes]
    if transform is not None:
        shapes = transform @ shapes
    projected = shapes.T @ load @ shapes
    damping = (shapes.T @ damping @ shapes if damping is not None
               else np.zeros((modes, modes)))
    return StructuralModel(np.diag(omega2[:modes]), projected, damping, column, elements,
                           modes)


def build_model(column: Column, elements: int = 40, modes: int | None = 16) -> StructuralModel:
    """The reduced model with ``modes`` modes, or the full model when ``modes`` is None."""
    if modes is None:
        return full_model(column, elements)
    return reduced_model(column, elements, modes)
