"""Covariance-driven stochastic subspace identification (SSI-cov) of output-only records.

For a stationary response y (samples x sensors) the output correlations R_k = E[y_{t+k} y_t^T]
of a linear system x_{t+1} = A x_t + w_t, y_t = C x_t + v_t factor as R_k = C A^(k-1) G, so
the block Hankel matrix of R_1 ... R_{2i-1} is the product of the observability matrix and a
controllability matrix. Its SVD gives the observability matrix O of each model order n; A
follows from the shift invariance of O, C from its first block row, and A's eigenvalues mu
give the continuous-time roots s = ln(mu) * fs, so the natural frequency |s| / (2 pi), the
damping ratio -Re s / |s| and the mode shape C psi (Peeters & De Roeck, Mech. Syst. Signal
Process. 13(6), 1999).

The Hankel matrix is weighted by canonical variate analysis (CVA): H -> L+^-1 H L-^-T, L+ and
L- the Cholesky factors of the covariances of the stacked future and past outputs, so that
its singular values are the canonical correlations between past and future (Van Overschee &
De Moor, Subspace Identification for Linear Systems, 1996, ch. 3; Peeters & De Roeck 1999).
Unweighted, the singular values follow each mode's share of the signal power; a hull's
accelerations are dominated by its higher modes (a mode's acceleration variance grows as
omega^3 / zeta), so a heavily damped lowest mode holding a percent of the power falls below
the noise of the others' and is lost. CVA weighs each mode by how predictable it is, not by
its power.

The model tells where to look: each target mode (a frequency and a shape at the sensors) is
matched by the poles, over the orders of the stabilisation diagram, within a frequency window
around it and with the best MAC, and the estimate is the median of that cluster. Uncertainty is
a delete-one jackknife over sub-records: the correlations are sums over blocks of the record,
so leaving one block out and identifying again costs one SVD (Efron & Stein, Ann. Stat. 9(3),
1981).

``doc/identification.md`` says why this is written here rather than taken from pyOMA2.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft

# Block rows of the Hankel matrix: lags up to 2 i - 1 samples. The correlation of the lowest
# mode must span a good part of a period; more rows cost an SVD of (i * sensors)^2.
MIN_BLOCK_ROWS = 24
MAX_BLOCK_ROWS = 64
# Model orders of the stabilisation diagram: 2 ... MAX_ORDER, every other one.
MAX_ORDER = 40
# Sub-records of the jackknife.
JACKKNIFE_BLOCKS = 10
# A pole is stable (for the diagram) when the order below has a pole within these: relative
# frequency, relative damping, and MAC above STABLE_MAC.
STABLE_FREQUENCY = 0.01
STABLE_DAMPING = 0.05
STABLE_MAC = 0.98
# Poles counted as a mode: damping ratio in (0, MAX_DAMPING).
MAX_DAMPING = 0.5
# Poles in a target's cluster lie within this relative frequency of the cluster's median.
CLUSTER_WIDTH = 0.01
# A cluster needs poles at this many orders at least to count as identified.
MIN_CLUSTER = 3


def mac(a: np.ndarray, b: np.ndarray) -> float:
    """Modal assurance criterion |a^H b|^2 / (|a|^2 |b|^2) of two complex shapes, 0 to 1."""
    num = abs(np.vdot(a, b)) ** 2
    den = float(np.vdot(a, a).real * np.vdot(b, b).real)
    return float(num / den) if den > 0.0 else 0.0


@dataclass(frozen=True)
class Target:
    """Where to look for a mode: the model's frequency (Hz), its search window (Hz) and its
    shape at the sensors."""

    frequency_hz: float
    window_hz: float
    shape: np.ndarray


@dataclass(frozen=True)
class IdentifiedMode:
    """A mode identified from a record, with its jackknife standard deviations.

    ``frequency_hz`` and ``damping_ratio`` are NaN when the mode was not found (``reason``
    says why); ``mac`` is the MAC of its shape with the model's.
    """

    frequency_hz: float
    damping_ratio: float
    shape: np.ndarray
    mac: float
    frequency_std: float
    damping_std: float
    replicates: np.ndarray
    reason: str = ''

    @property
    def found(self) -> bool:
        return not self.reason

    @property
    def decay_rate(self) -> float:
        """-Re s = zeta omega_n, 1/s."""
        return self.damping_ratio * 2.0 * math.pi * self.frequency_hz


@dataclass(frozen=True)
class Poles:
    """The stabilisation diagram: each pole's order, frequency (Hz), damping ratio and
    whether it is stable against the order below."""

    order: np.ndarray
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    stable: np.ndarray


def block_rows(rate_hz: float, lowest_hz: float, sensors: int) -> int:
    """Hankel block rows for a record at ``rate_hz`` whose lowest target is ``lowest_hz``:
    lags to about one period of it, within MIN/MAX_BLOCK_ROWS and enough for MAX_ORDER."""
    rows = int(math.ceil(rate_hz / max(lowest_hz, 1e-9)))
    need = int(math.ceil((MAX_ORDER + 2) / sensors))
    return max(min(rows, MAX_BLOCK_ROWS), MIN_BLOCK_ROWS, need)


def _block_sums(y: np.ndarray, lags: int, blocks: int) -> tuple[np.ndarray, np.ndarray]:
    """Lagged product sums sum_t y_{t+k} y_t^T of each block, and their sample counts."""
    n, _ = y.shape
    edges = np.linspace(0, n, blocks + 1).astype(int)
    sums, counts = [], []
    for a, b in zip(edges, edges[1:]):
        part = y[a:b]
        size = next_fast_len(2 * len(part))
        spectrum = rfft(part, size, axis=0)
        cross = irfft(spectrum[:, :, None] * np.conj(spectrum[:, None, :]), size, axis=0)
        sums.append(cross[: lags + 1])
        counts.append(np.maximum(len(part) - np.arange(lags + 1), 1))
    return np.array(sums), np.array(counts, dtype=float)


def _hankel(r: np.ndarray, rows: int) -> np.ndarray:
    """Block Hankel matrix [R_{a+b+1}]_{a,b < rows}, R of shape (lags + 1, l, l)."""
    size = r.shape[1]
    h = np.empty((rows * size, rows * size))
    for a in range(rows):
        for b in range(rows):
            h[a * size : (a + 1) * size, b * size : (b + 1) * size] = r[a + b + 1]
    return h


def _toeplitz(r: np.ndarray, rows: int, future: bool) -> np.ndarray:
    """Covariance of the stacked future (y_t ... y_{t+rows-1}) or past (y_{t-1} ...
    y_{t-rows}) outputs, from R of shape (lags + 1, l, l)."""
    size = r.shape[1]
    t = np.empty((rows * size, rows * size))
    for a in range(rows):
        for b in range(rows):
            k = a - b if future else b - a
            block = r[k] if k >= 0 else r[-k].T
            t[a * size : (a + 1) * size, b * size : (b + 1) * size] = block
    return t


def _cholesky(t: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a covariance estimate. The correlations are normalised by
    their sample counts (unbiased), which does not guarantee a positive definite Toeplitz
    matrix: a vanishing eigenvalue is lifted by a jitter relative to its trace."""
    jitter = 0.0
    scale = float(np.trace(t)) / len(t)
    for _ in range(8):
        try:
            return np.linalg.cholesky(t + jitter * scale * np.eye(len(t)))
        except np.linalg.LinAlgError:
            jitter = 1e-10 if jitter == 0.0 else 100.0 * jitter
    raise np.linalg.LinAlgError('the output covariance is not positive definite')


def _poles(
    hankel: np.ndarray,
    sensors: int,
    rate_hz: float,
    scale: np.ndarray,
    weights: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """(order, frequencies Hz, damping ratios, shapes) of each order of the diagram."""
    if weights is None:
        u, s, _ = np.linalg.svd(hankel)
    else:
        lf, lp = weights
        # Canonical correlations: L+^-1 H L-^-T; the observability matrix is then L+ U S^1/2.
        u, s, _ = np.linalg.svd(np.linalg.solve(lf, np.linalg.solve(lp, hankel.T).T))
        u = lf @ u
    out = []
    top = min(MAX_ORDER, len(s) - sensors)
    for order in range(2, top + 1, 2):
        o = u[:, :order] * np.sqrt(s[:order])
        a = np.linalg.lstsq(o[:-sensors], o[sensors:], rcond=None)[0]
        c = o[:sensors] * scale[:, None]
        mu, psi = np.linalg.eig(a)
        keep = mu.imag > 0.0
        mu, psi = mu[keep], psi[:, keep]
        root = np.log(mu) * rate_hz
        frequency = np.abs(root) / (2.0 * math.pi)
        damping = -root.real / np.abs(root)
        good = (damping > 0.0) & (damping < MAX_DAMPING) & (frequency < 0.5 * rate_hz * 0.98)
        out.append((order, frequency[good], damping[good], (c @ psi)[:, good]))
    return out


def _select(
    diagram: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]], target: Target
) -> tuple[float, float, np.ndarray, float] | str:
    """The cluster of poles matching ``target``: (frequency, damping, shape, MAC), or why
    none matches."""
    cand = []
    for order, f, z, shapes in diagram:
        near = np.flatnonzero(np.abs(f - target.frequency_hz) <= target.window_hz)
        for k in near:
            cand.append((f[k], z[k], shapes[:, k], mac(shapes[:, k], target.shape), order))
    if not cand:
        return (
            f"no pole within {target.window_hz:.3g} Hz of the model's {target.frequency_hz:.4g} Hz"
        )
    macs = np.array([c[3] for c in cand])
    best = macs >= max(0.8 * macs.max(), macs.max() - 0.1)
    freq = np.array([c[0] for c in cand])
    # The densest frequency among the well-matching poles: a mode stands at every order.
    centre = float(np.median(freq[best]))
    for _ in range(3):
        inside = best & (np.abs(freq - centre) <= CLUSTER_WIDTH * centre)
        if inside.sum() == 0:
            break
        centre = float(np.median(freq[inside]))
    inside = best & (np.abs(freq - centre) <= CLUSTER_WIDTH * centre)
    orders = {cand[k][4] for k in np.flatnonzero(inside)}
    if len(orders) < MIN_CLUSTER:
        return (
            f"no stable pole near the model's {target.frequency_hz:.4g} Hz (found at "
            f'{len(orders)} orders, at least {MIN_CLUSTER} needed)'
        )
    index = np.flatnonzero(inside)
    damping = float(np.median([cand[k][1] for k in index]))
    nearest = index[np.argmin(np.abs(freq[index] - centre))]
    return centre, damping, cand[nearest][2], float(macs[nearest])


def _stable_flags(diagram) -> Poles:
    orders, freqs, damps, stable = [], [], [], []
    previous = None
    for order, f, z, shapes in diagram:
        for k in range(len(f)):
            ok = False
            if previous is not None and len(previous[1]):
                pf, pz, ps = previous[1], previous[2], previous[3]
                j = int(np.argmin(np.abs(pf - f[k])))
                ok = (
                    abs(pf[j] - f[k]) <= STABLE_FREQUENCY * f[k]
                    and abs(pz[j] - z[k]) <= STABLE_DAMPING * z[k]
                    and mac(ps[:, j], shapes[:, k]) >= STABLE_MAC
                )
            orders.append(order)
            freqs.append(f[k])
            damps.append(z[k])
            stable.append(ok)
        previous = (order, f, z, shapes)
    return Poles(np.array(orders), np.array(freqs), np.array(damps), np.array(stable, bool))


@dataclass(frozen=True)
class SegmentModes:
    """The modes identified in one piece of record, in the order of the targets."""

    modes: tuple[IdentifiedMode, ...]
    poles: Poles
    block_rows: int


def identify_modes(
    accel: np.ndarray,
    rate_hz: float,
    targets: list[Target],
    *,
    blocks: int = JACKKNIFE_BLOCKS,
    weighting: str = 'cva',
) -> SegmentModes:
    """SSI-cov identification of ``targets`` in ``accel`` (samples x sensors) at ``rate_hz``.

    Parameters
    ----------
    accel : ndarray
        Accelerations, samples x sensors (any unit: each channel is scaled by its RMS).
    rate_hz : float
        Sampling rate, Hz.
    targets : list of Target
        Where the model puts the modes.
    blocks : int
        Sub-records of the jackknife.
    weighting : {'cva', 'none'}
        'cva': canonical variate weighting of the Hankel matrix (see the module docstring);
        'none': the plain Hankel matrix.

    Returns
    -------
    SegmentModes
        The modes with jackknife standard deviations over ``blocks`` sub-records.
    """
    if weighting not in ('cva', 'none'):
        raise ValueError(f"weighting must be 'cva' or 'none', got {weighting!r}")
    y = np.asarray(accel, dtype=float)
    y = y - y.mean(axis=0)
    scale = y.std(axis=0)
    y = y / np.where(scale > 0.0, scale, 1.0)
    sensors = y.shape[1]
    lowest = min(t.frequency_hz for t in targets)
    rows = block_rows(rate_hz, lowest, sensors)
    sums, counts = _block_sums(y, 2 * rows, blocks)
    total_sum, total_count = sums.sum(axis=0), counts.sum(axis=0)

    def run(s: np.ndarray, c: np.ndarray):
        r = s / c[:, None, None]
        weights = None
        if weighting == 'cva':
            weights = (
                _cholesky(_toeplitz(r, rows, True)),
                _cholesky(_toeplitz(r, rows, False)),
            )
        diagram = _poles(_hankel(r, rows), sensors, rate_hz, scale, weights)
        return diagram, [_select(diagram, t) for t in targets]

    diagram, chosen = run(total_sum, total_count)
    replicates = []
    for j in range(blocks):
        _, picked = run(total_sum - sums[j], total_count - counts[j])
        replicates.append(
            [(p[0], p[1]) if not isinstance(p, str) else (math.nan, math.nan) for p in picked]
        )
    rep = np.array(replicates)  # (blocks, targets, 2)
    modes = []
    for k, pick in enumerate(chosen):
        values = rep[:, k]
        ok = np.isfinite(values[:, 0])
        if not isinstance(pick, str) and ok.sum() < blocks // 2 + 1:
            # A pole that most sub-records (each the record less a tenth) lose is not a
            # property of the hull (noise makes such poles): not identified, rather than a
            # value whose deviation is unknown.
            pick = (
                f"a pole near the model's {targets[k].frequency_hz:.4g} Hz in the whole record "
                f'but in only {int(ok.sum())} of its {blocks} jackknife sub-records'
            )
        if isinstance(pick, str):
            modes.append(
                IdentifiedMode(
                    math.nan,
                    math.nan,
                    np.zeros(sensors),
                    math.nan,
                    math.nan,
                    math.nan,
                    values,
                    pick,
                )
            )
            continue
        v = values[ok]
        factor = (len(v) - 1) / len(v)
        std_f = math.sqrt(factor * np.sum((v[:, 0] - v[:, 0].mean()) ** 2))
        std_z = math.sqrt(factor * np.sum((v[:, 1] - v[:, 1].mean()) ** 2))
        modes.append(IdentifiedMode(pick[0], pick[1], pick[2], pick[3], std_f, std_z, values))
    return SegmentModes(tuple(modes), _stable_flags(diagram), rows)
