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
the deflection and a rigid support's reaction. Attachments side by side enter through
divided differences of those shapes (``_static_loads``), which keep a limit as their gap
closes, so the basis never holds two nearly equal functions. Every integral the Ritz matrices
need is exact: the modes' own ones are cached, a static shape's bending energy with any shape
is that shape's deflection (or slope, or mean slope) at the load (it is a Green's function),
and its other integrals with the modes are closed-form combinations of the modes' cached
moments. A payload change therefore costs a few small products and one small dense
eigenproblem, with no mesh to rebuild; the full model, which does move a node onto each
attachment, is the reference it is tested against.

The reduced model is trusted only where it is checked: ``trusted_model`` answers with the
full model beyond that range, and every model says which kind it is (``kind``, ``note``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
import math
from typing import cast, NamedTuple

import numpy as np
from scipy.linalg import eigh
from scipy.linalg.lapack import dgeev, dpotrf, dsygv, dtrtrs

from beck_monitor.engine.column import Column
from beck_monitor.engine.fem import assemble, bare_beam, rigid_rows, uniform_nodes
from beck_monitor.engine.settings import ModelSettings

# Bare modes kept in the Ritz basis beyond the r modes wanted. With the static shapes of the
# attachments, more extra modes leave the first critical loads where they are: what remains
# is the truncation to r modes itself. 2 keep a margin at the lowest cost.
RITZ_EXTRA_MODES = 2


@dataclass(frozen=True)
class ModelDerivative:
    """The derivative of a model's matrices with respect to one parameter, in the model's
    coordinates: d(K), d(L), d(C) and d(M), the mass matrix being the identity at the
    parameter's value (so the motion's operator changes by -dM (K - p L) besides).

    Attributes
    ----------
    stiffness, load, damping, mass : ndarray
        Square, of the model's size.
    """

    stiffness: np.ndarray
    load: np.ndarray
    damping: np.ndarray
    mass: np.ndarray


@dataclass(frozen=True)
class RitzModes:
    """What a reduced model keeps of its Rayleigh-Ritz step, for derivatives of its
    matrices: every unloaded Ritz mode (the first ``kept`` are the model's coordinates),
    the Ritz load and damping forms and the basis' deflections at the attachments.

    Attributes
    ----------
    inverse : ndarray
        1 / Omega^2 of every mode, ascending (all > 0), as LAPACK's dsygv gives them.
    vectors : ndarray
        Their eigenvectors, K-normalised, in the constrained coordinates.
    transform : ndarray or None
        Ritz coefficients per constrained coordinate (rigid supports), None without.
    kept : int
        Modes kept by the model: the last ``kept`` columns of ``vectors``, backwards.
    load, damping : ndarray or None
        The Ritz load form L and damping form C (None undamped).
    deflections, slopes : dict of float to ndarray
        Deflection and slope of every basis function at each attachment position.
    """

    inverse: np.ndarray
    vectors: np.ndarray
    transform: np.ndarray | None
    kept: int
    load: np.ndarray
    damping: np.ndarray | None
    deflections: dict[float, np.ndarray]
    slopes: dict[float, np.ndarray]

    def derivative(self, at: float, mass: bool) -> ModelDerivative:
        """The derivative of the model's matrices with respect to a point mass ratio
        (``mass``) or a support stiffness at the attachment position ``at``.

        Either adds w w^T (w the basis' deflections at ``at``) to the Ritz mass or stiffness
        form, which does not change the Ritz basis; the kept modes then turn towards the
        others (first-order perturbation of a symmetric-definite eigenproblem: component
        (phi_j^T dK phi_i - Omega_i^2 phi_j^T dM phi_i) / (Omega_i^2 - Omega_j^2) along each
        mode j not kept), which moves L and C in the model's coordinates. A turn within the
        kept modes is a change of coordinates that leaves every eigenvalue as it is, and is
        left out.
        """
        _, shapes = self._mode_shapes
        # On the modes w w^T is (Phi^T w)(Phi^T w)^T. The stiffest modes' coefficients are of
        # the size of their Omega over a nearly dependent basis: Phi^T (w w^T) Phi would let
        # them cancel (percents of error in some entries), the rank-one product keeps each
        # mode's own round-off.
        w = self.deflections[at] @ shapes
        outer = np.outer(w, w)
        zero = np.zeros_like(outer)
        return self._turned(zero if mass else outer, outer if mass else zero, None, None)

    @cached_property
    def _mode_shapes(self) -> tuple[np.ndarray, np.ndarray]:
        """Omega^2 of every mode, ascending, and the modes' shapes over the basis."""
        omega2 = 1.0 / self.inverse[::-1]
        shapes = self.vectors[:, ::-1] * np.sqrt(omega2)
        if self.transform is not None:
            shapes = self.transform @ shapes
        return omega2, shapes

    def form_derivative(
        self,
        stiffness: np.ndarray | None,
        mass: np.ndarray | None,
        load: np.ndarray | None = None,
        damping: np.ndarray | None = None,
    ) -> ModelDerivative:
        """The derivative of the model's matrices for changes of the Ritz stiffness, mass,
        load and damping forms (square, over the basis; None for no change): the change of
        the kept modes' forms, and their turn towards the others as in ``derivative``."""
        _, shapes = self._mode_shapes
        size = shapes.shape[1]

        def modal(change: np.ndarray | None) -> np.ndarray:
            return np.zeros((size, size)) if change is None else shapes.T @ change @ shapes

        return self._turned(modal(stiffness), modal(mass), load, damping)

    def _turned(
        self,
        d_stiffness: np.ndarray,
        d_mass: np.ndarray,
        load: np.ndarray | None,
        damping: np.ndarray | None,
    ) -> ModelDerivative:
        """``form_derivative`` from the changes of the stiffness and mass forms on the modes
        (``d_stiffness``, ``d_mass``) and of the load and damping forms over the basis."""
        kept = self.kept
        omega2, shapes = self._mode_shapes
        inside, outside = shapes[:, :kept], shapes[:, kept:]
        gap = omega2[None, :kept] - omega2[kept:, None]
        turn = (d_stiffness[kept:, :kept] - omega2[None, :kept] * d_mass[kept:, :kept]) / gap
        moved = outside @ turn

        def carried(form: np.ndarray | None, change: np.ndarray | None) -> np.ndarray:
            out = np.zeros((kept, kept))
            if form is not None:
                out += inside.T @ form @ moved + moved.T @ form @ inside
            if change is not None:
                out += inside.T @ change @ inside
            return out

        return ModelDerivative(
            d_stiffness[:kept, :kept],
            carried(self.load, load),
            carried(self.damping, damping),
            d_mass[:kept, :kept],
        )


# Half-bandwidth of the finite-element matrices: a Hermite element couples the deflection and
# slope of two neighbouring nodes, and every attachment sits on a node.
BAND = 3


@dataclass(frozen=True)
class BandedForms:
    """A full model's finite-element matrices in LAPACK's band storage (``BAND`` sub- and
    superdiagonals, and ``BAND`` rows above them for the factorisation's fill-in), with the
    Cholesky factor F of M behind its mass-normalised form: K - p L - sigma is F^-1 (K - p L
    - sigma M) F^-T there, whose factorisation costs O(n) instead of O(n^3).

    Attributes
    ----------
    stiffness, load, damping, mass : ndarray
        K, L, C and M, each (3 ``BAND`` + 1, n).
    factor : ndarray
        F, lower triangular (n, n).
    """

    stiffness: np.ndarray
    load: np.ndarray
    damping: np.ndarray
    mass: np.ndarray
    factor: np.ndarray


def _banded(matrices: np.ndarray) -> np.ndarray | None:
    """A stack of matrices (k, n, n) in band storage (``BandedForms``), (k, 3 ``BAND`` + 1,
    n); None if any has entries beyond the band."""
    rows, columns, target = _band_indices(matrices.shape[1])
    inside = matrices[:, rows, columns]
    if np.count_nonzero(inside) != np.count_nonzero(matrices):
        return None
    out = np.zeros((matrices.shape[0], 3 * BAND + 1, matrices.shape[1]))
    out[:, target, columns] = inside
    return out


@lru_cache(maxsize=8)
def _band_indices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows i and columns j of the entries within ``BAND`` of the diagonal of an n x n
    matrix, and the row 2 BAND + i - j of band storage where each goes."""
    rows, columns = np.nonzero(np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= BAND)
    return rows, columns, 2 * BAND + rows - columns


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
    note : str
        Why this kind of model answers, when it is not the one asked for (empty otherwise):
        ``trusted_model`` says here why the reduced model was not trusted.
    ritz : RitzModes or None
        A reduced model's Ritz modes, for the derivatives of its matrices (None for the full
        model, or where the Ritz basis was nearly dependent).
    banded : BandedForms or None
        A full model's banded finite-element matrices (None for a reduced model, or with
        rigid supports, whose constraints couple distant nodes).
    """

    stiffness: np.ndarray
    load: np.ndarray
    damping: np.ndarray
    column: Column
    elements: int
    modes: int | None
    note: str = field(default='', compare=False)
    ritz: RitzModes | None = field(default=None, compare=False, repr=False)
    banded: BandedForms | None = field(default=None, compare=False, repr=False)

    @property
    def size(self) -> int:
        return self.stiffness.shape[0]

    @property
    def kind(self) -> str:
        """'reduced' (a Ritz model on ``modes`` unloaded modes) or 'full' (finite elements)."""
        return 'full' if self.modes is None else 'reduced'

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

    def singular_pencil(self) -> np.ndarray:
        """The matrix whose eigenvalues mu give the loads p = 1 / mu where K - p L is
        singular: K^(-1/2) L K^(-T/2)."""
        # K is positive definite, so solve the pencil (L, K) for 1/p, in coordinates where
        # K is the identity: the loads where K - p L is singular are a static property,
        # and there they do not depend on the masses that set the modal coordinates (a
        # heavy payload's slow mode would otherwise swamp every other load).
        if self.modes is None:
            factor = _cholesky(self.stiffness)
            return _lower_solve(factor, _lower_solve(factor, self.load).T).T
        root = 1.0 / np.sqrt(self.stiffness.diagonal())
        return root[:, None] * self.load * root

    def divergence_loads(self) -> np.ndarray:
        """Real loads p >= 0 where K - p L is singular (a zero eigenvalue), ascending.

        Divergence can begin or end only at these loads, damped or not.
        """
        return singular_loads(self.singular_pencil())


def _cholesky(matrix: np.ndarray) -> np.ndarray:
    """The lower Cholesky factor of a symmetric positive definite ``matrix``, from LAPACK
    directly (scipy's wrapper costs as much again on these sizes)."""
    factor, info = dpotrf(matrix, lower=1, clean=1)
    if info > 0:
        raise np.linalg.LinAlgError(f'{info}-th leading minor is not positive definite')
    if info < 0:
        raise np.linalg.LinAlgError(f'dpotrf: argument {-info} is not valid')
    return cast(np.ndarray, factor)


def _lower_solve(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """F^-1 ``rhs`` for the lower triangular ``factor`` F, from LAPACK directly."""
    solved, info = dtrtrs(factor, rhs, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError('singular triangular factor')
    return cast(np.ndarray, solved)


def singular_loads(pencil: np.ndarray) -> np.ndarray:
    """``StructuralModel.divergence_loads`` from its ``singular_pencil``, which may be
    overwritten."""
    # The transpose has the same eigenvalues and is already in LAPACK's column order.
    wr, wi, _, _, info = dgeev(pencil.T, compute_vl=0, compute_vr=0, overwrite_a=1)
    if info != 0:
        raise np.linalg.LinAlgError('eigenvalues did not converge')
    return _real_loads(wr, wi)


# The power of the pencil behind ``singular_floor``, 2^_FLOOR_SQUARINGS: the bound falls to
# the spectral radius as the power grows, each doubling for one more small product, but the
# round-off added to keep it a bound weighs more against the shrinking power's norm.
_FLOOR_SQUARINGS = 3
_FLOOR_POWER = 2**_FLOOR_SQUARINGS
_EPS = float(np.finfo(float).eps)
_TINY = float(np.finfo(float).tiny)


def singular_floor(pencil: np.ndarray) -> float:
    """A load below which K - p L is never singular, from its ``singular_pencil`` without
    its eigenvalues: 1 / rho for a bound rho >= |mu| of every eigenvalue mu.

    rho(B)^k = rho(B^k) <= ||B^k||_F for any power k and any consistent norm (Gelfand's
    formula makes the bound tend to the spectral radius as k grows), here k =
    ``_FLOOR_POWER`` by repeated squaring of B scaled to unit norm. The round-off of the
    squarings (a few n eps in that norm) and of the last norm's sum (n^2 eps at most) is
    added to that norm, which keeps the bound an upper one however nearly nilpotent B is.
    0 where the pencil is not finite, infinity where it is zero.
    """
    # Scaled by its largest entry first: no square overflows, and those that underflow are
    # negligible against the largest, one.
    top = float(np.abs(pencil).max())
    if not (math.isfinite(top) and top > 0.0):
        return math.inf if top == 0.0 else 0.0
    power = pencil / top
    flat = power.ravel()
    unit = math.sqrt(flat @ flat)
    power /= unit
    norm = top * unit
    for _ in range(_FLOOR_SQUARINGS):
        power = power @ power
    n = pencil.shape[0]
    slack = _EPS * n * (2.0 * _FLOOR_POWER + n)
    flat = power.ravel()
    return 1.0 / (norm * (math.sqrt(flat @ flat) + slack) ** (1.0 / _FLOOR_POWER))


def _real_loads(wr: np.ndarray, wi: np.ndarray) -> np.ndarray:
    """The loads 1 / mu, ascending, of the eigenvalues mu = wr + i wi of the pencil that are
    real and positive: within 1e-9 of the axis and above 1e-12, both relative to the
    largest |mu|."""
    # A follower load often has no real singular load at all: every eigenvalue comes in a
    # complex pair far from the axis, and |wr| + |wi| bounds the scale from above.
    flat = np.abs(wi)
    bound = max(float(np.abs(wr).max()) + float(flat.max()), _TINY)
    if float(flat.min()) > 1e-9 * bound:
        return np.empty(0)
    scale = max(float(np.hypot(wr, wi).max()), _TINY)
    real = wr[(flat <= 1e-9 * scale) & (wr > 1e-12 * scale)]
    return np.sort(1.0 / real)


# Gauss-Legendre points on [0, 1]: four are exact for the degree-6 product of two cubics (and
# for the degree-7 moment integrals of a mode), two for the quadratic slope of a cubic.
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)
_GAUSS_X, _GAUSS_W = 0.5 * (_GAUSS_X + 1.0), 0.5 * _GAUSS_W
_GAUSS = tuple(zip(_GAUSS_X.tolist(), _GAUSS_W.tolist()))
_GAUSS2 = ((0.5 - 0.5 / math.sqrt(3.0), 0.5), (0.5 + 0.5 / math.sqrt(3.0), 0.5))
# An attachment closer to the clamp than this (in elements) moves nothing: no static shape.
_AT_CLAMP = 1e-6
# Ritz basis directions with less mass norm than this (the basis has unit norms) are dropped.
_DEPENDENT = 1e-10
# Hermite cubic shape functions of an element of unit length, by powers of the local
# coordinate t (rows) and nodal value (w0, theta0, w1, theta1; columns). The slope
# columns scale with the element length.
_HERMITE = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-3.0, -2.0, 3.0, -1.0], [2.0, 1.0, -2.0, 1.0]]
)
# A static load: (xi, False) a unit force at xi, (xi, True) a unit moment at xi, and
# (xi, False, end) the divided difference of the force shapes at xi and end, a unit moment
# spread evenly over [xi, end].
Load = tuple[float, bool] | tuple[float, bool, float]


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
        elements = self.local.shape[0]
        element = min(int(x * elements), elements - 1)
        t = x * elements - element
        t2 = t * t
        t3 = t2 * t
        t4 = t3 * t
        t5 = t4 * t
        t6 = t5 * t
        return element, [1.0, t, t2, t3, t4, t5, t6, t6 * t]

    def locate_many(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``locate`` of every point of ``x``: elements (k,) and powers (k, 8)."""
        elements = self.local.shape[0]
        element = np.minimum((x * elements).astype(int), elements - 1)
        t = x * elements - element
        powers = np.empty((x.size, 8))
        powers[:, 0] = 1.0
        powers[:, 1:] = t[:, None]
        return element, np.cumprod(powers, axis=1)

    def pieces(self, a: float, b: float) -> list[tuple[float, float]]:
        """[a, b] cut at the element nodes inside it."""
        n = self.elements
        cuts = (
            [a]
            + [k / n for k in range(int(a * n) + 1, int(math.ceil(b * n))) if a < k / n < b]
            + [b]
        )
        return list(zip(cuts, cuts[1:]))


# The bare beam's modes per element count, the only part of a reduced model whose cost
# grows with the mesh: the newest _MODES_KEPT counts are kept.
_MODES: dict[int, _Modes] = {}
_MODES_KEPT = 8


def reduction_ready(elements: int) -> bool:
    """Whether a reduced model on ``elements`` elements costs only its small products here:
    the bare beam's modes for that count are cached in this process."""
    return elements in _MODES


def prepare_reduction(elements: int) -> None:
    """Compute and cache the bare beam's modes for ``elements`` elements, if not cached yet:
    so that the time of a reduced model's rebuild that follows is its recurring cost."""
    _modes(elements)


def _modes(elements: int) -> _Modes:
    known = _MODES.pop(elements, None)
    if known is None:
        known = _bare_modes(elements)
    _MODES[elements] = known  # the newest last
    while len(_MODES) > _MODES_KEPT:
        del _MODES[next(iter(_MODES))]
    return known


def _bare_modes(elements: int) -> _Modes:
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
        value = (_HERMITE * scale) @ nodal[2 * e : 2 * e + 4]
        local[e, :, 0] = value
        local[e, :3, 1] = np.arange(1, 4)[:, None] * value[1:] / h
        for k in range(4):
            # x^k = (e h + h t)^k by powers of t, times the deflection, integrated in t.
            power = [math.comb(k, a) * (e * h) ** (k - a) * h**a for a in range(k + 1)]
            product = np.zeros((k + 4, count))
            for a in range(k + 1):
                product[a : a + 4] += power[a] * value
            moments[e, 1 : k + 5, k] = h * product / np.arange(1, k + 5)[:, None]
    # From the clamp to each element's start, folded into the constant term.
    moments[1:, 0] = np.cumsum(moments[:-1].sum(axis=1), axis=0)
    totals = (moments[-1, 0] + moments[-1, 1:].sum(axis=0))[:2]
    extended = np.zeros((elements, 8, 7, count))
    extended[:, :, :4] = moments
    extended[:, 0, 4:6] = totals
    extended[:, 0, 6] = nodal[-2]
    forms = np.stack([np.eye(count), shapes.T @ beam.geometric @ shapes, np.diag(bending)])
    out = _Modes(
        nodal[-2:].copy(), local.reshape(elements, 4, -1), extended.reshape(elements, 8, -1), forms
    )
    for array in (out.tip, out.local, out.moments, out.forms):
        array.setflags(write=False)
    return out


def _static(x: float, xi: float, moment: bool, end: float | None = None) -> tuple[float, float]:
    """Cantilever deflection and slope (EI = 1) at ``x`` under a unit force, or a unit
    moment, at ``xi``; with ``end``, under a unit moment spread evenly over [xi, end].

    The exact piecewise-cubic solution: the Green's function of that load, so its bending
    energy with any clamped shape phi is phi(xi) (force), phi'(xi) (moment) or
    (phi(end) - phi(xi)) / (end - xi) (spread moment). The spread moment's shape is the
    divided difference of the force shapes at xi and end (the force shape's derivative
    with respect to its position is the moment shape), written without that difference,
    so it stays exact however close the two positions are.
    """
    if end is not None and moment:
        return _second_difference(x, xi, end)[:2]
    if end is not None:
        if x <= xi:
            return x * x / 2.0, x
        if x >= end:
            middle = 0.5 * (xi + end)
            return middle * x - (xi * xi + xi * end + end * end) / 6.0, middle
        width = end - xi
        u, v = (x - xi) / width, (end - x) / width
        return (
            (3.0 * x * x * v + u * (2.0 * x * x + 2.0 * x * xi - xi * xi)) / 6.0,
            0.5 * u * (x + xi) + v * x,
        )
    near = min(x, xi)
    if moment:
        return near * (2.0 * x - near) / 2.0, near
    return near * near * (3.0 * max(x, xi) - near) / 6.0, near * (2.0 * xi - near) / 2.0


def _second_difference(x: float, xi: float, end: float) -> tuple[float, float, float]:
    """Deflection, slope and curvature at ``x`` of the static shape of the second divided
    difference of force shapes with the rotary inertia's moment shape at ``xi``: the
    integral over zeta between xi and end of |end - zeta| / (end - xi)^2 times the shape
    max(x - zeta, 0) (the shape under a unit curvature load at zeta).

    For the moment shape m at xi and the divided difference D over [xi, end] it is
    (D - m) / (end - xi): the same space as the two, but with a limit (no difference of
    two nearly equal shapes) when a support closes in on a payload with rotary inertia.
    """
    low, high = min(xi, end), max(xi, end)
    width = high - low
    if x <= low:
        return 0.0, 0.0, 0.0
    if end > xi:
        if x >= high:
            return 0.5 * (x - high) + width / 3.0, 0.5, 0.0
        t = (x - low) / width
        return width * ((1.0 - t) * t * t / 2.0 + t**3 / 3.0), t - 0.5 * t * t, (1.0 - t) / width
    if x >= high:
        return 0.5 * (x - low) - width / 3.0, 0.5, 0.0
    t = (x - low) / width
    return width * t**3 / 6.0, 0.5 * t * t, t / width


def _curvature(x: float, xi: float, moment: bool, end: float | None = None) -> float:
    """Curvature at ``x`` of the static shape of a load (see ``_static``)."""
    if end is not None and moment:
        return _second_difference(x, xi, end)[2]
    if end is not None:
        if x <= xi:
            return 1.0
        return 0.0 if x >= end else (end - x) / (end - xi)
    if x >= xi:
        return 0.0
    return 1.0 if moment else xi - x


def _breaks(load: Load) -> tuple[float, ...]:
    """Where a static shape's polynomial pieces meet."""
    return tuple(load[::2])


def _static_loads(column: Column, elements: int) -> list[Load]:
    """The static loads of the Ritz basis: one shape per attachment position and one per
    rotary inertia.

    The force shapes at the sorted positions x_1 < ... < x_n enter as the force at x_1 and
    the divided differences over [x_{k-1}, x_k]: the same space, but two attachments a hair
    apart no longer give two nearly equal shapes (a nearly singular Ritz mass matrix); their
    divided difference tends to the moment shape at the point, so the basis, and every
    answer, is continuous in the gap with no threshold where it changes. Where that moment
    shape is in the basis already (a rotary inertia at one end), the second divided
    difference takes the divided difference's place. Two rotary inertias closer together
    than round-off can tell apart remain nearly dependent; ``_ritz`` drops what is left.
    """
    positions = sorted({m.xi for m in column.masses} | {s.xi for s in column.supports})
    positions = [x for x in positions if x * elements > _AT_CLAMP]
    rotary = sorted(
        {m.xi for m in column.masses if m.rotary > 0.0 and m.xi * elements > _AT_CLAMP}
    )
    loads: list[Load] = [(positions[0], False)] if positions else []
    for a, b in zip(positions, positions[1:]):
        # Next to a rotary inertia the divided difference tends to its moment shape, so
        # the pair enters as the second divided difference with that moment shape.
        if a in rotary:
            loads.append((a, True, b))
        elif b in rotary:
            loads.append((b, True, a))
        else:
            loads.append((a, False, b))
    return loads + [(x, True) for x in rotary]


def _mode_point(bare: _Modes, count: int, x: float) -> tuple[np.ndarray, np.ndarray]:
    """Deflections and slopes of the first ``count`` modes at ``x``."""
    element, powers = bare.locate(x)
    point = np.dot(powers[:4], bare.local[element])
    return point[:count], point[bare.count : bare.count + count]


def _mode_cross(bare: _Modes, count: int, x: float, moment: bool) -> np.ndarray:
    """The first ``count`` modes' integrals with the static shape s of a force (or moment)
    at ``x``, of phi s and of phi' s', (2, count).

    From s piecewise polynomial (cubic up to x, linear beyond for a force) those are
    combinations of the moments A_k(x), the whole-beam integrals T_k and phi(1): for a
    force, phi s: (3 x A2 - A3) / 6 + x^2 / 2 (T1 - A1) - x^3 / 6 (T0 - A0),
    phi' s' = A1 - x A0 + x^2 / 2 phi(1); for a moment, A2 / 2 + x (T1 - A1)
    - x^2 / 2 (T0 - A0) and x phi(1) - A0.
    """
    element, powers = bare.locate(x)
    terms = np.dot(powers, bare.moments[element]).reshape(7, bare.count)[:, :count]
    x2, x3 = x * x, x * x * x
    # Columns: A0..A3 from here, T0, T1 and phi(1) for the whole beam.
    if moment:
        rows = [[x2 / 2.0, -x, 0.5, 0.0, -x2 / 2.0, x, 0.0], [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, x]]
    else:
        rows = [
            [x3 / 6.0, -x2 / 2.0, x / 2.0, -1.0 / 6.0, -x3 / 6.0, x2 / 2.0, 0.0],
            [-x, 1.0, 0.0, 0.0, 0.0, 0.0, x2 / 2.0],
        ]
    return np.dot(rows, terms)


def _gauss_points(
    pieces: list[tuple[float, float]], rule: tuple[tuple[float, float], ...]
) -> tuple[np.ndarray, np.ndarray]:
    """The points of the Gauss ``rule`` on each piece and their weights (times the piece's
    length), as arrays: the integrals over many pieces in a few array products."""
    lo = np.array([a for a, _ in pieces])
    width = np.array([b - a for a, b in pieces])
    nodes = np.array([t for t, _ in rule])
    weights = np.array([w for _, w in rule])
    return (
        (lo[:, None] + width[:, None] * nodes).ravel(),
        (width[:, None] * weights).ravel(),
    )


def _moment_terms(bare: _Modes, count: int, z: np.ndarray) -> np.ndarray:
    """A0..A3, T0, T1 and phi(1) of the first ``count`` modes at each point of ``z``
    (``_mode_cross``'s terms), (len(z), 7, count)."""
    element, powers = bare.locate_many(z)
    moments = bare.moments.reshape(bare.elements, 8, 7, bare.count)[:, :, :, :count]
    return np.einsum('jk,jkic->jic', powers, moments[element])


def _mode_terms(bare: _Modes, count: int, loads: list[Load]) -> np.ndarray:
    """The first ``count`` modes' integrals with each static shape, (2, len(loads), count):
    of phi s, then of phi' s'.

    A spread moment's are the mean of the moment's over [xi, end], by Gauss points on each
    element piece (polynomials of degree 7 at most there: exact), all points at once.
    """
    out = np.empty((2, len(loads), count))
    for k, load in enumerate(loads):
        if len(load) == 2:
            out[:, k] = _mode_cross(bare, count, load[0], load[1])
            continue
        if load[1]:
            out[:, k] = _mode_second_difference(bare, count, load[0], load[2])
            continue
        a, b = load[0], load[2]
        z, w = _gauss_points(bare.pieces(a, b), _GAUSS)
        terms = _moment_terms(bare, count, z)
        # ``_mode_cross``'s rows of a moment at each point, weighted.
        rows = np.zeros((z.size, 2, 7))
        rows[:, 0, 0] = 0.5 * z * z
        rows[:, 0, 1] = -z
        rows[:, 0, 2] = 0.5
        rows[:, 0, 4] = -0.5 * z * z
        rows[:, 0, 5] = z
        rows[:, 1, 0] = -1.0
        rows[:, 1, 6] = z
        out[:, k] = np.einsum('j,jri,jic->rc', w, rows, terms) / (b - a)
    return out


def _mode_second_difference(bare: _Modes, count: int, xi: float, end: float) -> np.ndarray:
    """The modes' integrals with the second-difference shape (``_second_difference``),
    (2, count): the weighted mean over zeta of those with max(x - zeta, 0), which are
    T1 - A1 - zeta (T0 - A0) and phi(1) - phi(zeta); Gauss points on each element piece
    (degree 6 at most there: exact), all points at once."""
    low, high = min(xi, end), max(xi, end)
    width = high - low
    z, w = _gauss_points(bare.pieces(low, high), _GAUSS)
    terms = _moment_terms(bare, count, z)
    element, powers = bare.locate_many(z)
    value = np.einsum('jk,jkc->jc', powers[:, :4], bare.local[:, :, :count][element])
    weight = w * np.abs(end - z) / (width * width)
    total = np.empty((2, count))
    total[0] = weight @ (terms[:, 5] - terms[:, 1] - z[:, None] * (terms[:, 4] - terms[:, 0]))
    total[1] = weight @ (terms[:, 6] - value)
    return total


def _static_products(loads: list[Load]) -> tuple[list[list[float]], list[list[float]]]:
    """Integrals of s_k s_l and of s_k' s_l' over the beam for the static shapes.

    Gauss points on the pieces between the attachments, where every product is a
    polynomial of degree 6 at most; a handful of numbers, so plain Python.
    """
    if len(loads) == 1 and len(loads[0]) == 2 and not loads[0][1]:
        # One force (the payload with the support under it): the polynomials integrated.
        xi = loads[0][0]
        x4 = xi**4
        return (
            [[x4 * xi**3 * 33.0 / 1260.0 + x4 / 324.0 * ((3.0 - xi) ** 3 - 8.0 * xi**3)]],
            [[2.0 * x4 * xi / 15.0 + (1.0 - xi) * x4 / 4.0]],
        )
    size = len(loads)
    mass = [[0.0] * size for _ in range(size)]
    geometric = [[0.0] * size for _ in range(size)]
    cuts = sorted({0.0, 1.0} | {x for load in loads for x in _breaks(load)})
    for a, b in zip(cuts, cuts[1:]):
        for g, w in _GAUSS:
            x = a + (b - a) * g
            weight = (b - a) * w
            values = [_static(x, *load) for load in loads]
            for k, (wk, sk) in enumerate(values):
                for j in range(k, size):
                    mass[k][j] += weight * wk * values[j][0]
                    geometric[k][j] += weight * sk * values[j][1]
    for k in range(size):
        for j in range(k):
            mass[k][j], geometric[k][j] = mass[j][k], geometric[j][k]
    return mass, geometric


class _Basis:
    """Deflections and slopes of the Ritz basis (``count`` modes, then the static shapes,
    unscaled) at points of the column."""

    def __init__(self, bare: _Modes, count: int, loads: list[Load]) -> None:
        self.bare, self.count, self.loads = bare, count, loads

    def at(self, x: float) -> tuple[np.ndarray, np.ndarray]:
        w, s = _mode_point(self.bare, self.count, x)
        statics = [_static(x, *load) for load in self.loads]
        return (
            np.concatenate([w, [v for v, _ in statics]]),
            np.concatenate([s, [d for _, d in statics]]),
        )

    def _mode_slopes(self, x: np.ndarray) -> np.ndarray:
        """Slope of every mode at each point of ``x``, (len(x), count)."""
        bare = self.bare
        element, powers = bare.locate_many(x)
        local = bare.local[:, :, bare.count : bare.count + self.count]
        return cast(np.ndarray, np.einsum('jk,jkc->jc', powers[:, :4], local[element]))

    def _mode_curvatures(self, x: np.ndarray) -> np.ndarray:
        """Curvature of every mode at each point of ``x``, (len(x), count)."""
        bare = self.bare
        element, powers = bare.locate_many(x)
        slope = bare.local[:, :, bare.count : bare.count + self.count][element]
        return cast(
            np.ndarray,
            (
                slope[:, 1]
                + 2.0 * powers[:, 1, None] * slope[:, 2]
                + 3.0 * powers[:, 2, None] * slope[:, 3]
            )
            * bare.elements,
        )

    def _pieces(self, a: float, b: float, elements: bool) -> list[tuple[float, float]]:
        """[a, b] cut where a static shape changes polynomial, and where an element does
        (``elements``, for the modes): on each piece each of them is one polynomial."""
        found = {a, b} | {x for load in self.loads for x in _breaks(load) if a < x < b}
        if elements:
            found |= {x for piece in self.bare.pieces(a, b) for x in piece}
        cuts = sorted(found)
        return list(zip(cuts, cuts[1:]))

    def _integrated(
        self,
        a: float,
        b: float,
        weigh: Callable[[np.ndarray, np.ndarray], np.ndarray],
        modes: Callable[[np.ndarray], np.ndarray],
        static: Callable[[float, Load], float],
    ) -> np.ndarray:
        """The integral over [a, b] of a weight times a property of every basis function, by
        Gauss points on the pieces where each is one polynomial: the modes' per element
        (``modes`` at the points), the static shapes' between their breaks (``static`` at a
        point). ``weigh(z, w)`` turns the Gauss weights w at the points z into the weight's."""
        out = np.empty(self.count + len(self.loads))
        z, w = _gauss_points(self._pieces(a, b, True), _GAUSS2)
        out[: self.count] = weigh(z, w) @ modes(z)
        z, w = _gauss_points(self._pieces(a, b, False), _GAUSS2)
        weight = weigh(z, w).tolist()
        points = z.tolist()
        out[self.count :] = [
            math.fsum(c * static(x, load) for c, x in zip(weight, points)) for load in self.loads
        ]
        return out

    def weighted_curvature(self, xi: float, end: float) -> np.ndarray:
        """The bending energy of the second-difference shape with every basis function:
        their curvature weighted by |end - zeta| / (end - xi)^2 between xi and end, by
        Gauss points on the pieces where each curvature is one line (the modes' per
        element, the static shapes' between their breaks)."""
        low, high = min(xi, end), max(xi, end)
        return self._integrated(
            low,
            high,
            lambda z, w: w * np.abs(end - z) / (high - low) ** 2,
            self._mode_curvatures,
            lambda x, load: _curvature(x, *load),
        )

    def mean_slope(self, a: float, b: float) -> np.ndarray:
        """(f(b) - f(a)) / (b - a) for every basis function f, a < b, without the
        difference: Gauss points on the pieces where each slope is one quadratic (the
        modes' per element, the static shapes' between their breaks)."""
        return self._integrated(
            a, b, lambda z, w: w / (b - a), self._mode_slopes, lambda x, load: _static(x, *load)[1]
        )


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
    factor = _cholesky(fem.mass)
    n = fem.mass.shape[0]
    # F^-1 A F^-T for K, L (and C) from two triangular solves with every matrix side by
    # side; an undamped column's C is zero, and stays so.
    matrices = [fem.stiffness, fem.load] + ([fem.damping] if column.damped else [])
    half = _lower_solve(factor, np.hstack(matrices))
    blocks = np.hstack([half[:, k * n : (k + 1) * n].T for k in range(len(matrices))])
    normalised = _lower_solve(factor, blocks)
    stiffness, load, *damping = (
        normalised[:, k * n : (k + 1) * n].T for k in range(len(matrices))
    )
    bands = _banded(np.stack((fem.stiffness, fem.load, fem.damping, fem.mass)))
    banded = None
    if bands is not None:
        banded = BandedForms(bands[0], bands[1], bands[2], bands[3], factor)
    return StructuralModel(
        stiffness,
        load,
        damping[0] if damping else np.zeros((n, n)),
        column,
        fem.elements,
        None,
        banded=banded,
    )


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
    forms = _ritz_forms(column, elements, modes)
    attachments = (
        {x: forms.at_w[i] for i, x in enumerate(forms.positions)},
        {x: forms.at_s[i] for i, x in enumerate(forms.positions)},
    )
    return _ritz(
        column,
        elements,
        modes,
        forms.inertia,
        forms.stiffness,
        forms.load,
        forms.damping,
        forms.constraints.reshape(-1, forms.inertia.shape[0]),
        forms.mass,
        attachments,
    )


class _Forms(NamedTuple):
    """The Ritz forms of a column on its basis (``_ritz_forms``).

    Attributes
    ----------
    inertia, stiffness, load : ndarray
        Mass (point masses and rotary inertias included), stiffness (foundation and elastic
        supports included) and follower-load forms.
    damping : ndarray or None
        Damping form (None undamped).
    constraints : ndarray
        Rows of the rigid supports' conditions.
    mass : ndarray
        The column's own mass form.
    positions : list of float
        Attachment positions, ascending; ``at_w`` and ``at_s`` hold the basis' deflections
        and slopes there (then at the tip).
    loads : list of Load
        The static shapes' loads, after the ``bare_modes`` modes of the bare beam.
    bare_modes : int
        How many of the bare beam's modes the basis holds.
    scale : ndarray
        The basis functions' scale (1 for the modes, the static shapes' mass norms).
    """

    inertia: np.ndarray
    stiffness: np.ndarray
    load: np.ndarray
    damping: np.ndarray | None
    constraints: np.ndarray
    mass: np.ndarray
    positions: list[float]
    at_w: np.ndarray
    at_s: np.ndarray
    loads: list[Load]
    bare_modes: int
    scale: np.ndarray


def _ritz_forms(column: Column, elements: int, modes: int, extra: tuple[Load, ...] = ()) -> _Forms:
    """The Ritz forms of ``column`` on the basis of ``modes`` modes (``reduced_model``), with
    the static shapes of the ``extra`` loads after the attachments' own."""
    bare = _modes(elements)
    pins = sorted({s.xi for s in column.supports if s.rigid and s.xi * elements > _AT_CLAMP})
    count = min(2 * elements, modes + RITZ_EXTRA_MODES + len(pins))
    loads = _static_loads(column, elements) + list(extra)
    basis = _Basis(bare, count, loads)
    positions = sorted({m.xi for m in column.masses} | {s.xi for s in column.supports})
    size = count + len(loads)
    # Deflection and slope of every basis function at each attachment and at the tip.
    at_w = np.empty((len(positions) + 1, size))
    at_s = np.empty_like(at_w)
    for i, x in enumerate(positions + [1.0]):
        at_w[i], at_s[i] = basis.at(x)
    # The mass, geometric and bending forms of the basis, one array.
    forms = np.zeros((3, size, size))
    forms[:, :count, :count] = bare.forms[:, :count, :count]
    scale = np.ones(size)
    if loads:
        scale[count:] = _add_static_shapes(basis, positions, forms, at_w)
    at_w /= scale
    at_s /= scale
    mass, geometric, bending = forms
    stiffness = bending + column.kappa * mass
    inertia = mass.copy()
    for m in column.masses:
        w = at_w[positions.index(m.xi)]
        inertia += (m.ratio * w)[:, None] * w
        if m.rotary > 0.0:
            w = at_s[positions.index(m.xi)]
            inertia += (m.rotary * w)[:, None] * w
    for support in column.supports:
        if not support.rigid:
            w = at_w[positions.index(support.xi)]
            stiffness += (support.stiffness * w)[:, None] * w
    constraints = np.array(
        rigid_rows(
            pins, lambda x: at_w[positions.index(x)], lambda a, b: basis.mean_slope(a, b) / scale
        )
    )
    load = geometric - at_w[-1][:, None] * at_s[-1]
    damping = (
        column.internal_damping * bending + column.external_damping * mass
        if column.damped
        else None
    )
    return _Forms(
        inertia,
        stiffness,
        load,
        damping,
        constraints,
        mass,
        positions,
        at_w,
        at_s,
        loads,
        count,
        scale,
    )


@dataclass(frozen=True)
class PositionDerivative:
    """The derivative of a reduced model's matrices with respect to the position of
    everything attached at one point (``position_derivative``), and the models nearby.

    Attributes
    ----------
    derivative : ModelDerivative
        In the model's coordinates.
    column : Column
        The configuration differentiated.
    at : float
        The attachments' position.
    """

    derivative: ModelDerivative
    column: Column
    at: float
    elements: int = field(repr=False)
    modes: int = field(repr=False)
    forms: _Forms = field(repr=False)
    motion: np.ndarray = field(repr=False)

    def model_at(self, step: float) -> StructuralModel:
        """The reduced model with the attachments moved by ``step`` (in xi), on the basis
        whose force shape at ``at`` has moved by ``step`` along the moment shape there:
        a Ritz model of the moved column, off the rebuilt one by the Ritz error's change
        only, from the forms at hand and one small eigenproblem."""
        forms, at = self.forms, self.at
        size = forms.inertia.shape[0] - 1
        to = at + step
        column = self.column
        moved = replace(
            column,
            masses=tuple(replace(m, xi=to) if m.xi == at else m for m in column.masses),
            supports=tuple(replace(s, xi=to) if s.xi == at else s for s in column.supports),
        )
        basis = _Basis(_modes(self.elements), forms.bare_modes, forms.loads)
        there = basis.at(to)[0] / forms.scale
        here = forms.at_w[forms.positions.index(at)]
        ratio = sum(m.ratio for m in column.masses if m.xi == at)
        spring = sum(s.stiffness for s in column.supports if s.xi == at)
        moving = np.outer(there, there) - np.outer(here, here)
        inertia = forms.inertia + ratio * moving if ratio else forms.inertia
        stiffness = forms.stiffness + spring * moving if spring else forms.stiffness
        # The moved basis in terms of the basis with the moment shape: V + step m motion^T.
        onto = np.zeros((size + 1, size))
        onto[:size] = np.eye(size)
        onto[size] = step * self.motion

        def on(form: np.ndarray) -> np.ndarray:
            return onto.T @ form @ onto

        damping = None if forms.damping is None else on(forms.damping)
        return _ritz(
            moved,
            self.elements,
            self.modes,
            on(inertia),
            on(stiffness),
            on(forms.load),
            damping,
            np.zeros((0, size)),
            on(forms.mass),
        )


def position_derivative(model: StructuralModel, at: float) -> PositionDerivative | None:
    """The derivative of a reduced model's matrices with respect to the position of
    everything attached at ``at`` (point masses and elastic supports, moving together).

    The Ritz basis moves with the attachments: the force shape at ``at`` moves along the
    moment shape there (the derivative of a force's Green's function with respect to its
    position), so the forms are taken on the basis with that moment shape added, and the
    basis' motion enters each form besides the attachments' own (a point mass or spring's
    m w w^T changes by m (w' w^T + w w'^T), w' the basis' slopes). The kept modes then turn
    towards the others (``RitzModes.form_derivative``). Exact to first order for the
    model as ``reduced_model`` builds it at each position.

    Returns
    -------
    PositionDerivative or None
        None where it is not written out here: the full model, a reduced model without Ritz
        modes, rigid supports (their conditions move with the basis too), a rotary inertia
        at ``at`` or next to it, or an attachment at the clamp.
    """
    ritz, column = model.ritz, model.column
    if model.modes is None or ritz is None or ritz.transform is not None:
        return None
    elements = model.elements
    at_clamp = at * elements <= _AT_CLAMP
    if at_clamp or any(m.rotary > 0.0 for m in column.masses if m.xi == at):
        return None
    forms = _ritz_forms(column, elements, model.modes, ((at, True),))
    size = forms.inertia.shape[0] - 1
    count = forms.bare_modes
    if size != ritz.vectors.shape[0]:
        return None
    # How much of the force shape at ``at`` each static shape holds: its motion is that much
    # of the moment shape (the last basis function, scaled to unit mass norm).
    motion = np.zeros(size)
    for k, load in enumerate(forms.loads[:-1]):
        if len(load) == 2:
            weight = 1.0 if load[0] == at and not load[1] else 0.0
        elif load[1]:
            if at in (load[0], load[2]):
                return None
            weight = 0.0
        else:
            width = load[2] - load[0]
            weight = -1.0 / width if load[0] == at else 1.0 / width if load[2] == at else 0.0
        motion[count + k] = weight * forms.scale[-1] / forms.scale[count + k]
    i = forms.positions.index(at)
    w, slope = forms.at_w[i, :size], forms.at_s[i, :size]
    attached = np.outer(slope, w)
    attached += attached.T
    ratio = sum(m.ratio for m in column.masses if m.xi == at)
    spring = sum(s.stiffness for s in column.supports if s.xi == at)

    def basis_motion(form: np.ndarray) -> np.ndarray:
        return np.outer(motion, form[size, :size]) + np.outer(form[:size, size], motion)

    damping = None if forms.damping is None else basis_motion(forms.damping)
    derivative = ritz.form_derivative(
        spring * attached + basis_motion(forms.stiffness),
        ratio * attached + basis_motion(forms.inertia),
        basis_motion(forms.load),
        damping,
    )
    return PositionDerivative(derivative, column, at, elements, model.modes, forms, motion)


def _add_static_shapes(
    basis: _Basis, positions: list[float], forms: np.ndarray, at_w: np.ndarray
) -> np.ndarray:
    """Fill the static shapes' rows and columns of the Ritz forms, in place, and return
    the shapes' mass norms, by which the caller scales them to unit norm like the
    mass-normalised modes.

    ``forms`` stacks the mass, geometric and bending forms; ``at_w`` holds the basis'
    deflections at the positions and the tip (unscaled).
    """
    loads, count = basis.loads, basis.count
    inner_m, inner_g = _static_products(loads)
    cross = _mode_terms(basis.bare, count, loads)
    size = len(loads)
    # A static shape is a Green's function: its bending energy with any shape is that
    # shape's deflection, slope or mean slope where its load acts.
    green = np.empty((size, count + size))
    for k, load in enumerate(loads):
        if len(load) == 3 and load[1]:
            green[k] = basis.weighted_curvature(load[0], load[2])
        elif len(load) == 3:
            green[k] = basis.mean_slope(load[0], load[2])
        elif load[1]:
            green[k] = basis.at(load[0])[1]
        else:
            green[k] = at_w[positions.index(load[0])]
    norm = np.sqrt(np.diag(inner_m))
    statics = np.array([inner_m, inner_g, green[:, count:]])
    statics[2] = 0.5 * (statics[2] + statics[2].T)
    forms[:, count:, count:] = statics / (norm[:, None] * norm)
    rows = np.array([cross[0], cross[1], green[:, :count]]) / norm[:, None]
    forms[:, count:, :count] = rows
    forms[:, :count, count:] = rows.transpose(0, 2, 1)
    return norm


def _ritz(
    column: Column,
    elements: int,
    modes: int,
    mass: np.ndarray,
    stiffness: np.ndarray,
    load: np.ndarray,
    damping: np.ndarray | None,
    constraints: np.ndarray,
    distributed: np.ndarray,
    attachments: tuple[dict[float, np.ndarray], dict[float, np.ndarray]] | None = None,
) -> StructuralModel:
    """Rayleigh-Ritz on the basis behind the matrices: the first ``modes`` unloaded modes.

    Rigid supports restrict the coefficients to the null space of ``constraints``. Where
    the basis is nearly dependent (a static shape the modes nearly hold already), the
    directions kept are those with a distributed-mass norm (``distributed``, the column's
    own mass form) well above round-off: the point masses, up to a million times the
    column's, must not decide which shapes count.
    """
    transform = None
    every = None
    if constraints.shape[0]:
        # The null space by SVD of the rows at unit length (``rigid_rows`` keeps supports
        # side by side apart); the cutoff only drops a condition the others imply.
        rows = constraints / np.linalg.norm(constraints, axis=1, keepdims=True)
        _, strength, directions = np.linalg.svd(rows)
        rank = int(np.count_nonzero(strength > _DEPENDENT * strength[0]))
        transform = directions[rank:].T
        mass, stiffness, distributed = (
            transform.T @ mass @ transform,
            transform.T @ stiffness @ transform,
            transform.T @ distributed @ transform,
        )
    # LAPACK's symmetric-definite solver directly: scipy's wrapper costs as much again. The
    # pencil is (M, K), for 1 / Omega^2: the slow modes are its largest eigenvalues, whose
    # round-off scales with them and not with the stiffest direction of the basis (a second
    # divided difference next to a rotary inertia grows stiff as its gap closes); and the
    # Cholesky factor is K's, which no payload mass can make nearly singular.
    inverse, vectors, info = dsygv(mass, stiffness)
    every_inverse = inverse
    if info == 0 and inverse[-1] > 0.0:
        # Ascending 1 / Omega^2: the first modes are the last columns, backwards.
        kept = min(modes, int(np.count_nonzero(inverse > 0.0)))
        inverse = inverse[: -kept - 1 : -1]
        omega2 = 1.0 / inverse
        shapes = vectors[:, : -kept - 1 : -1] / np.sqrt(inverse)
        if every_inverse[0] > 0.0:
            every = (every_inverse, vectors)
    else:
        omega2 = np.zeros(1)
    if info != 0 or not omega2[0] > 0.0:
        # Unloaded, the column is positive definite: anything else is a dependent basis.
        every = None
        strength, directions = np.linalg.eigh(distributed)
        keep = strength > _DEPENDENT * strength[-1]
        scale = directions[:, keep] / np.sqrt(strength[keep])
        omega2, vectors = eigh(scale.T @ stiffness @ scale, scale.T @ mass @ scale)
        if not omega2[0] > 0.0:
            raise np.linalg.LinAlgError('the reduced basis lost positive definiteness')
        omega2 = omega2[:modes]
        shapes = scale @ vectors[:, :modes]
    modes = omega2.size
    if transform is not None:
        shapes = transform @ shapes
    projected = shapes.T @ load @ shapes
    ritz = None
    if every is not None and attachments is not None:
        # Kept as they are: the derivatives' products are made only when asked for.
        ritz = RitzModes(*every, transform, modes, load, damping, *attachments)
    damping = shapes.T @ damping @ shapes if damping is not None else np.zeros((modes, modes))
    return StructuralModel(np.diag(omega2), projected, damping, column, elements, modes, ritz=ritz)


def perturbed(model: StructuralModel, derivative: ModelDerivative, step: float) -> StructuralModel:
    """``model`` with its matrices moved by ``step`` along ``derivative`` (to first order),
    in the identity-mass form again (K, L and C times M^-1)."""
    n = model.size
    moved = np.hstack(
        [
            model.stiffness + step * derivative.stiffness,
            model.load + step * derivative.load,
            model.damping + step * derivative.damping,
        ]
    )
    if derivative.mass.any():
        # One solve with the three side by side.
        moved = np.linalg.solve(np.eye(n) + step * derivative.mass, moved)
    return StructuralModel(
        moved[:, :n],
        moved[:, n : 2 * n],
        moved[:, 2 * n :],
        model.column,
        model.elements,
        model.modes,
    )


def build_model(column: Column, elements: int = 40, modes: int | None = 16) -> StructuralModel:
    """The reduced model with ``modes`` modes, or the full model when ``modes`` is None.

    It answers with the model asked for, checked or not; ``trusted_model`` is the one a
    monitor should use.
    """
    if modes is None:
        return full_model(column, elements)
    return reduced_model(column, elements, modes)


# The attachments within which the reduced model (16 modes or more) is trusted, with any
# foundation and support stiffness: test/test_extremes.py holds it to the exact solution
# there (README states how closely). Heavier payloads put slow modes below the column's own,
# and the first r unloaded modes then miss the shapes of buckling and of the faster pairs;
# there the full model answers.
TRUSTED_MASS_RATIO = 100.0
TRUSTED_ROTARY_RATIO = 10.0
TRUSTED_MODES = 16
# Damped, the first critical load converges more slowly with the modes than undamped:
# Kelvin-Voigt damping weighs each mode by its bending energy, so the truncated modes still move
# the damped flutter boundary. A damped reduced answer is therefore located again on a model of
# DAMPED_CHECK_MODES more modes, which answers where the two agree within DAMPED_AGREEMENT
# (relative to max(1, p)); the full model answers where they do not (``assessment``,
# ``first_instability``; test/test_extremes.py holds both to the exact column).
DAMPED_CHECK_MODES = 8
DAMPED_AGREEMENT = 3e-4


def untrusted_reason(column: Column) -> str:
    """Why no reduced model is trusted for ``column`` ('' if one with at least
    ``TRUSTED_MODES`` modes is)."""
    for m in column.masses:
        if m.ratio > TRUSTED_MASS_RATIO:
            return (
                f'mass ratio {m.ratio:.6g} at xi = {m.xi:.6g} above '
                f'{TRUSTED_MASS_RATIO:g}, where the reduced model is checked'
            )
        if m.rotary > TRUSTED_ROTARY_RATIO:
            return (
                f'rotary inertia ratio {m.rotary:.6g} at xi = {m.xi:.6g} above '
                f'{TRUSTED_ROTARY_RATIO:g}, where the reduced model is checked'
            )
    return ''


def checked_modes(modes: int, elements: int) -> int:
    """Modes of the richer model a damped answer of ``modes`` modes is checked on (capped
    at the basis' degrees of freedom)."""
    return min(modes + DAMPED_CHECK_MODES, 2 * elements)


def trusted_modes(settings: ModelSettings) -> int | None:
    """Modes of the reduced model ``trusted_model`` builds for ``settings`` (None: full)."""
    if settings.modes is None:
        return None
    return _trusted_count(settings.modes, settings.elements)


def _trusted_count(modes: int, elements: int) -> int:
    return min(max(modes, TRUSTED_MODES), 2 * elements)


def trusted_model(column: Column, settings: ModelSettings = ModelSettings()) -> StructuralModel:
    """The model the engine trusts for ``column``: the reduced one the settings ask for
    where it is checked against the full model, the full model otherwise.

    Parameters
    ----------
    column : Column
        Configuration.
    settings : ModelSettings
        Elements N and modes r (None asks for the full model). Fewer than
        ``TRUSTED_MODES`` modes are raised to that many.

    Returns
    -------
    StructuralModel
        ``kind`` says which model it is; ``note`` says why, where it is not the one asked
        for.
    """
    if settings.modes is None:
        return full_model(column, settings.elements)
    elements = settings.elements
    if isinstance(elements, (int, np.integer)) and not isinstance(elements, bool):
        _check_modes(settings.modes, 2 * elements)
    reason = untrusted_reason(column)
    if reason:
        return replace(
            full_model(column, settings.elements),
            note=f'full model instead of the reduced one: {reason}',
        )
    modes = _trusted_count(settings.modes, settings.elements)
    model = reduced_model(column, settings.elements, modes)
    if modes != settings.modes:
        return replace(
            model,
            note=f'{modes} modes instead of {settings.modes}: the reduced '
            f'model is checked with {TRUSTED_MODES} or more',
        )
    return model
