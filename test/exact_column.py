"""Exact characteristic equation of Beck's column with point attachments (test reference).

This module is an independent reference for the physics tests: it shares nothing with the
engine except the dataclasses of :mod:`beck_monitor.engine.column`. With time dependence
``exp(lam * tau)`` the deflection ``w(xi)`` of every uniform segment obeys

    (1 + gamma lam) w'''' + p w'' + (kappa + lam^2 + c lam) w = 0,

clamped at xi = 0 (w = w' = 0) and, under the tangential follower force, free of moment and
shear at xi = 1 (w''(1) = w'''(1) = 0). Integrating the weak form

    int(a w'' dw'' - p w' dw' + q w dw) + p w'(1) dw(1)
        + sum(mu lam^2 w dw) + sum(j lam^2 w' dw') + sum(s w dw) = 0,

with a = 1 + gamma lam and q = kappa + lam^2 + c lam, by parts segment by segment gives, at an
attachment xi_k (jump [[f]] = f(xi_k+) - f(xi_k-); w and w' are continuous):

    dw' :  -a [[w'']]  + j lam^2 w'          = 0  ->  [[w'']]  = +j lam^2 w' / a,
    dw  :  +a [[w''']] + (mu lam^2 + s) w    = 0  ->  [[w''']] = -(mu lam^2 + s) w / a.

The terms -p w' dw that integration of -p w' dw' leaves at interior points cancel between the
two sides because w' is continuous, and at the tip it cancels the follower term p w'(1) dw(1);
that is why the tip condition is w'''(1) = 0 and not a w'''(1) + p w'(1) = 0 (the conservative
"dead load" condition). An attachment at xi = 1 is the same jump followed by w'' = w''' = 0,
i.e. a w''(1-) = -j lam^2 w'(1) and a w'''(1-) = (mu lam^2 + s) w(1). External damping c acts
on the distributed mass only, so point masses contribute mu lam^2 and never mu c lam.

A rigid support imposes w(xi_s) = 0 and carries an unknown reaction, a free jump of w''' at
xi_s. The unknowns are then w''(0), w'''(0) and one reaction per rigid support, the
conditions are w(xi_s) = 0 for each rigid support plus w''(1) = w'''(1) = 0, and the
characteristic function is the determinant of that square system.

Each segment is propagated with the matrix exponential of the companion system, which is exact
for any root structure (p = 0, double roots, lam = 0, ...). The state is scaled as
(w, w'/r0, w''/r0^2, w'''/r0^3) with a positive real r0 chosen from |q / a| and |p / a|: the
companion matrix is then balanced, and the determinant changes only by a positive factor.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import os

# Everything here is 4x4 algebra, which multithreaded OpenBLAS slows down by an order of
# magnitude on a busy machine (threads spin for tiny products). This only takes effect if
# numpy is not imported yet; a conftest.py setting it is the sure way.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402
import scipy.optimize  # noqa: E402

from beck_monitor.engine.column import Column  # noqa: E402

__all__ = [
    'characteristic',
    'normalised_characteristic',
    'undamped_omegas',
    'refine_exponent',
    'divergence_load',
    'coalescence',
    'flutter_onset',
    'axis_crossing',
    'auto_scale',
]

# Attachments closer than this are treated as one station; positions are dimensionless.
_SAME_STATION = 1e-12


def _stations(column: Column) -> list[tuple[float, float, float, float, bool]]:
    """Group attachments by position: (xi, mass, rotary, spring, rigid), sorted along xi.

    Attachments at xi = 0 are dropped: the clamp makes w = w' = 0 there, so masses, springs
    and rigid supports at the clamp do nothing (a rigid support there would even add an
    identically zero condition row and make the determinant vanish everywhere).
    """
    table: dict[float, list] = {}

    def slot(xi: float) -> list:
        for key, value in table.items():
            if abs(key - xi) <= _SAME_STATION:
                return value
        table[xi] = [0.0, 0.0, 0.0, False]
        return table[xi]

    for m in column.masses:
        entry = slot(m.xi)
        entry[0] += m.ratio
        entry[1] += m.rotary
    for s in column.supports:
        entry = slot(s.xi)
        if s.rigid:
            entry[3] = True
        else:
            entry[2] += s.stiffness
    return sorted(
        (xi, *map(float, v[:3]), bool(v[3])) for xi, v in table.items() if xi > _SAME_STATION
    )


def auto_scale(column: Column, p: float, lam: complex) -> float:
    """Return the state scale r0 that balances the companion matrix at (p, lam).

    r0 is about the magnitude of the characteristic roots r of a r^4 + p r^2 + q = 0; with
    r0 >= 1 nothing changes for small loads and frequencies.
    """
    a = 1.0 + column.internal_damping * lam
    q = column.kappa + lam * lam + column.external_damping * lam
    if abs(a) < 1e-300:
        return 1.0
    return max(1.0, abs(q / a) ** 0.25, abs(p / a) ** 0.5)


def _condition_matrix(column: Column, p: float, lam: complex, r0: float) -> np.ndarray:
    """Return the square matrix whose determinant is the characteristic function.

    Columns: responses to the unknowns w''(0), w'''(0) and the reaction of each rigid support
    (in scaled state variables). Rows: w(xi_s) = 0 at each rigid support, then w''(1), w'''(1).
    """
    lam = complex(lam)
    a = 1.0 + column.internal_damping * lam
    if a == 0.0:
        # lam = -1/gamma: the bending term vanishes and the ODE is no longer fourth order.
        raise ZeroDivisionError('lam = -1/gamma is a singular point of the column ODE')
    q = column.kappa + lam * lam + column.external_damping * lam
    lam2 = lam * lam
    stations = _stations(column)
    n_rigid = sum(1 for st in stations if st[4])
    n = 2 + n_rigid
    # Balanced companion matrix of z = (w, w'/r0, w''/r0^2, w'''/r0^3): z' = r0 * A z.
    comp = np.zeros((4, 4), dtype=complex)
    comp[0, 1] = comp[1, 2] = comp[2, 3] = 1.0
    comp[3, 0] = -q / (a * r0**4)
    comp[3, 2] = -p / (a * r0**2)
    state = np.zeros((4, n), dtype=complex)
    state[2, 0] = 1.0
    state[3, 1] = 1.0
    rows = []
    xi_prev = 0.0
    k_rigid = 0
    for xi, mass, rotary, spring, rigid in stations:
        if xi > xi_prev:
            state = scipy.linalg.expm(comp * (r0 * (xi - xi_prev))) @ state
        xi_prev = xi
        # Jumps of the scaled state: [[w'']] = j lam^2 w' / a, [[w''']] = -(mu lam^2 + s) w / a.
        state[2] += rotary * lam2 / (a * r0) * state[1]
        state[3] -= (mass * lam2 + spring) / (a * r0**3) * state[0]
        if rigid:
            rows.append(state[0].copy())
            state[3, 2 + k_rigid] += 1.0
            k_rigid += 1
    if xi_prev < 1.0:
        state = scipy.linalg.expm(comp * (r0 * (1.0 - xi_prev))) @ state
    rows.append(state[2])
    rows.append(state[3])
    return np.array(rows)


def characteristic(column: Column, p: float, lam: complex, scale: float = 1.0) -> complex:
    """Return the characteristic determinant D(lam; p) of the column.

    Parameters
    ----------
    column : Column
        The column with its attachments.
    p : float
        Dimensionless follower load P L^2 / EI (negative for tension).
    lam : complex
        Exponent of the time dependence exp(lam tau); lam = i Omega for free vibration.
    scale : float
        Positive real state scale r0. ``scale = 1`` gives the raw determinant in the physical
        state (w, w', w'', w'''); any other value multiplies D by the positive constant
        r0^(3 n_rigid) (the scalings of w''(0), w'''(0) and of the tip rows cancel; each rigid
        reaction keeps r0^3) - the roots, and the sign of D on the real axis, are unchanged.
        Use :func:`auto_scale` for large |lam|, where the raw companion matrix is unbalanced.

    Returns
    -------
    complex
        D, an entire function of lam (for gamma = 0); its zeros are the exponents.
    """
    if not scale > 0.0:
        raise ValueError(f'scale must be positive, got {scale!r}')
    return complex(np.linalg.det(_condition_matrix(column, float(p), lam, float(scale))))


def normalised_characteristic(column: Column, p: float, lam: complex) -> complex:
    """Return D divided by a positive real normaliser, of order one at any |lam|.

    The state is balanced with :func:`auto_scale` and every column of the condition matrix is
    divided by its Euclidean norm, so the result is the determinant of unit columns (|D| <= 1).
    The normaliser is positive, hence the sign of D on the real axis is kept; it is not
    analytic in lam, so use it to scan, not for Newton steps in the complex plane.
    """
    r0 = auto_scale(column, float(p), lam)
    mat = _condition_matrix(column, float(p), lam, r0)
    norms = np.linalg.norm(mat, axis=0)
    return complex(np.linalg.det(mat / norms))


def _real_d(column: Column, p: float) -> Callable[[float], float]:
    """Return Omega -> normalised D(i Omega), real for an undamped column."""

    def d(omega: float) -> float:
        return normalised_characteristic(column, p, 1j * omega).real

    return d


def undamped_omegas(
    column: Column, p: float, count: int, step: float = 0.01, omega_max: float | None = None
) -> np.ndarray:
    """Return the lowest ``count`` real circular frequencies Omega of an undamped column.

    D(i Omega) is real for gamma = c = 0. It is scanned on a grid uniform in sqrt(Omega)
    (the bare beam's roots are about equally spaced in sqrt(Omega)), sign changes are
    bracketed and refined with brentq.

    Parameters
    ----------
    column : Column
        An undamped column.
    p : float
        Follower load.
    count : int
        Number of frequencies wanted.
    step : float
        Grid spacing in sqrt(Omega). Two roots closer than about one step (a pair just
        before a coalescence) can be missed.
    omega_max : float, optional
        Upper end of the scan; by default a generous bound from count, kappa, p and the
        number of supports.

    Returns
    -------
    ndarray
        Ascending frequencies; fewer than ``count`` if the scan ends first (as it does when
        p is past an instability and some Omega^2 are negative or complex).
    """
    if column.damped:
        raise ValueError('undamped_omegas needs an undamped column (gamma = c = 0)')
    if count < 1:
        return np.zeros(0)
    if omega_max is None:
        r_max = (count + 2 + len(column.supports)) * math.pi + column.kappa**0.25 + abs(p) ** 0.5
        omega_max = r_max**2
    d = _real_d(column, p)
    roots: list[float] = []
    r_lo = 1e-3
    f_lo = d(r_lo**2)
    r_top = math.sqrt(omega_max)
    while r_lo < r_top and len(roots) < count:
        r_hi = min(r_lo + step, r_top)
        f_hi = d(r_hi**2)
        if f_lo == 0.0:
            roots.append(r_lo**2)
        elif f_lo * f_hi < 0.0:
            roots.append(scipy.optimize.brentq(d, r_lo**2, r_hi**2, xtol=1e-13, rtol=1e-15))
        r_lo, f_lo = r_hi, f_hi
    return np.array(roots[:count])


def refine_exponent(
    column: Column,
    p: float,
    lam0: complex,
    tol: float = 1e-11,
    max_iter: int = 100,
    max_move: float | None = None,
) -> complex:
    """Polish an exponent: the zero of D(lam; p) in the complex plane nearest to ``lam0``.

    Muller's method on D with the state scale and a normaliser frozen at lam0, so the
    iterated function stays analytic (convergence is quadratic-like at a simple root and
    still linear at a double root, i.e. at a coalescence).

    Parameters
    ----------
    column : Column
        Any column, damped or not.
    p : float
        Follower load.
    lam0 : complex
        Starting guess, e.g. an FEM eigenvalue.
    tol : float
        Relative step tolerance, in units of max(1, |lam0|).
    max_iter : int
        Iteration budget.
    max_move : float, optional
        Largest allowed distance from lam0 to the root (default 0.2 * max(1, |lam0|));
        a root further away is reported as a failure rather than silently returned.

    Returns
    -------
    complex
        The refined exponent.

    Raises
    ------
    RuntimeError
        If the iteration does not converge or ends too far from lam0.
    """
    lam0 = complex(lam0)
    size = max(1.0, abs(lam0))
    if max_move is None:
        max_move = 0.2 * size
    r0 = auto_scale(column, float(p), lam0)
    mat0 = _condition_matrix(column, float(p), lam0, r0)
    norms = np.linalg.norm(mat0, axis=0)
    norm = float(np.prod(norms))

    def f(lam: complex) -> complex:
        return characteristic(column, p, lam, scale=r0) / norm

    # Muller's method from three points around lam0.
    h = 1e-3 * size
    x = [lam0 - h, lam0 + h, lam0]
    y = [f(v) for v in x]
    for _ in range(max_iter):
        x0, x1, x2 = x
        y0, y1, y2 = y
        if y2 == 0.0:
            break
        h1, h2 = x1 - x0, x2 - x1
        d1, d2 = (y1 - y0) / h1, (y2 - y1) / h2
        aa = (d2 - d1) / (h2 + h1)
        b = aa * h2 + d2
        disc = np.sqrt(b * b - 4.0 * y2 * aa + 0j)
        den = b + disc if abs(b + disc) >= abs(b - disc) else b - disc
        if den == 0.0:
            dx = h
        else:
            dx = -2.0 * y2 / den
        x3 = x2 + dx
        x = [x1, x2, x3]
        y = [y1, y2, f(x3)]
        if abs(dx) <= tol * size:
            break
    else:
        raise RuntimeError(f'refine_exponent did not converge from {lam0!r}')
    root = x[-1]
    if abs(root - lam0) > max_move:
        raise RuntimeError(f'refine_exponent went from {lam0!r} to a far root {root!r}')
    return complex(root)


def divergence_load(column: Column, p_lo: float, p_hi: float) -> float:
    """Return the load in [p_lo, p_hi] where D(lam = 0; p) changes sign (Omega^2 = 0).

    D(0; p) is real; the bracket must contain exactly one sign change.
    """

    def g(p: float) -> float:
        return normalised_characteristic(column, p, 0.0).real

    return float(scipy.optimize.brentq(g, p_lo, p_hi, xtol=1e-12, rtol=1e-15))


def _real_line(column: Column, p: float, axis: str) -> Callable[[float], float]:
    """Return t -> normalised D on a line where it is real for an undamped column.

    ``axis = 'imag'``: lam = i t (vibration, t = Omega); ``axis = 'real'``: lam = t (growth).
    """
    if axis == 'imag':
        return _real_d(column, p)
    if axis == 'real':
        return lambda t: normalised_characteristic(column, p, complex(t)).real
    raise ValueError(f"axis must be 'imag' or 'real', got {axis!r}")


def coalescence(
    column: Column,
    p_a: float,
    p_b: float,
    t_lo: float,
    t_hi: float,
    axis: str = 'imag',
    n_grid: int = 201,
) -> tuple[float, float]:
    """Return (p, t) where two real roots of D on a line merge, for an undamped column.

    At one of p_a, p_b the window t_lo <= t <= t_hi of the line (``axis = 'imag'``:
    lam = i t, two frequencies merging = flutter onset; ``axis = 'real'``: lam = t, two growth
    rates merging = the flutter-divergence switch) must hold exactly two simple roots and no
    other, at the other end none. Between the two roots D keeps one sign sigma; the extremum of
    sigma * D over the window is positive while the roots are real and negative once they have
    merged into a complex pair, so its zero in p is the double root. The normaliser is
    positive, so it does not move that zero. The double root is first sought directly as the
    solution of D = 0, dD/dt = 0 (fast); if that fails or leaves the bracket, brentq on the
    extremum is used (slow, robust). The window is sampled at ``n_grid``
    points, which must resolve the two roots at the reference end.

    Returns
    -------
    tuple of float
        The load p at the double root and the position t of the double root on the line.
    """
    if column.damped:
        raise ValueError('coalescence needs an undamped column (gamma = c = 0)')
    grid = np.linspace(t_lo, t_hi, n_grid)

    def signs(p: float) -> tuple[np.ndarray, np.ndarray]:
        d = _real_line(column, p, axis)
        vals = np.array([d(t) for t in grid])
        return vals, np.nonzero(vals[:-1] * vals[1:] < 0.0)[0]

    sigma = 0.0
    for p_ref, p_other in ((p_a, p_b), (p_b, p_a)):
        vals, changes = signs(p_ref)
        if len(changes) == 2 and len(signs(p_other)[1]) == 0:
            sigma = float(np.sign(vals[changes[0] + 1 : changes[1] + 1].mean()))
            break
    if sigma == 0.0:
        raise ValueError(
            'need two roots in the window at one end of [p_a, p_b] and none at the other'
        )

    # Fast path: the double root solves D = 0 and dD/dt = 0, a regular 2x2 system in (p, t),
    # with the state scale and the normaliser frozen at the guess so both are smooth.
    t_guess = 0.5 * (grid[changes[0]] + grid[changes[1] + 1])
    p_guess = 0.5 * (p_a + p_b)
    lam_of = (lambda t: 1j * t) if axis == 'imag' else (lambda t: complex(t))
    r0 = auto_scale(column, p_guess, lam_of(t_guess))
    norm = float(
        np.prod(np.linalg.norm(_condition_matrix(column, p_guess, lam_of(t_guess), r0), axis=0))
    )
    step = 1e-5 * max(1.0, abs(t_guess))

    def d_frozen(p: float, t: float) -> float:
        return characteristic(column, p, lam_of(t), scale=r0).real / norm

    def fold(x: np.ndarray) -> list[float]:
        p, t = float(x[0]), float(x[1])
        slope = (d_frozen(p, t + step) - d_frozen(p, t - step)) / (2.0 * step)
        return [d_frozen(p, t), slope * step]

    sol = scipy.optimize.root(fold, [p_guess, t_guess], method='hybr', options={'xtol': 1e-12})
    if sol.success and min(p_a, p_b) <= sol.x[0] <= max(p_a, p_b) and t_lo <= sol.x[1] <= t_hi:
        return float(sol.x[0]), float(sol.x[1])

    # Fallback: the extremum of sigma * D over the window changes sign at the double root.
    def extremum(p: float) -> tuple[float, float]:
        d = _real_line(column, p, axis)
        vals = np.array([sigma * d(t) for t in grid])
        k = int(np.argmax(vals))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        res = scipy.optimize.minimize_scalar(
            lambda t: -sigma * d(t), bounds=(lo, hi), method='bounded', options={'xatol': 1e-10}
        )
        return -float(res.fun), float(res.x)

    p_c = scipy.optimize.brentq(lambda p: extremum(p)[0], p_a, p_b, xtol=1e-10, rtol=1e-15)
    return float(p_c), extremum(p_c)[1]


def flutter_onset(
    column: Column, p_lo: float, p_hi: float, omega_lo: float, omega_hi: float
) -> tuple[float, float]:
    """Return (p, Omega) where two real frequencies in [omega_lo, omega_hi] coalesce.

    Shorthand for :func:`coalescence` on the imaginary axis: at p_lo the window holds two
    frequencies, at p_hi none.
    """
    return coalescence(column, p_lo, p_hi, omega_lo, omega_hi, axis='imag')


def axis_crossing(column: Column, p0: float, omega0: float) -> tuple[float, float]:
    """Return (p, Omega) where an exponent of a (damped) column crosses the imaginary axis.

    Solves D(i Omega; p) = 0 (real and imaginary parts) for the load and the frequency from
    the guess (p0, omega0), with the state scale and the normaliser frozen at the guess so the
    equations are smooth. Whether the exponent crosses from left to right there is for the
    caller to check, e.g. with :func:`refine_exponent` at p a little below and above.
    """
    lam0 = 1j * float(omega0)
    r0 = auto_scale(column, float(p0), lam0)
    norm = float(np.prod(np.linalg.norm(_condition_matrix(column, float(p0), lam0, r0), axis=0)))

    def eqs(x: np.ndarray) -> list[float]:
        d = characteristic(column, x[0], 1j * x[1], scale=r0) / norm
        return [d.real, d.imag]

    sol = scipy.optimize.root(
        eqs, [float(p0), float(omega0)], method='hybr', options={'xtol': 1e-13}
    )
    if not sol.success:
        raise RuntimeError(f'axis_crossing did not converge from {(p0, omega0)!r}: {sol.message}')
    return float(sol.x[0]), float(sol.x[1])
