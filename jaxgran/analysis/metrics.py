"""Mixing and segregation indices, interface count, mixing-rate fit and velocity PDFs.

Definitions follow ../shared/VALIDATION.md section D. Every index is a differentiable JAX
function of the concentrations and volume fractions (so calibration can use it), except the
rate fit and the PDF, which are post-processing in NumPy. Array arguments may carry leading
(time) axes; the last ``dim`` axes are space.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core.grid import occupied


def _safe_sqrt(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def occupancy_weights(evf, threshold: float = 1e-3):
    """Weights of the occupied cells: ``evf`` where ``evf > threshold``, else 0."""
    return jnp.where(occupied(evf, threshold), evf, 0.0)


def weighted_mean(c, w, dim: int):
    axes = tuple(range(-dim, 0))
    return jnp.sum(w * c, axes) / jnp.sum(w, axes)


def weighted_std(c, w, dim: int, around=None):
    """sqrt(mean_w (c - ref)^2) over the last ``dim`` axes; ``ref`` = the weighted mean of ``c``
    unless ``around`` is given."""
    axes = tuple(range(-dim, 0))
    ref = weighted_mean(c, w, dim) if around is None else jnp.asarray(around)
    ref = jnp.expand_dims(ref, axes) if jnp.ndim(ref) else ref
    return _safe_sqrt(jnp.sum(w * (c - ref) ** 2, axes) / jnp.sum(w, axes))


def _fields(traj, species: int):
    return traj.conc[:, species], traj.evf, traj.scene.grid.dim


def mixing_index(traj, species: int = 0, threshold: float = 1e-3):
    """M(t) = 1 - sigma / sigma_max, sigma the evf-weighted standard deviation of ``c`` about
    its mean over the occupied cells, sigma_max the largest sigma of the run."""
    c, evf, dim = _fields(traj, species)
    sigma = weighted_std(c, occupancy_weights(evf, threshold), dim)
    return 1.0 - sigma / jnp.max(sigma)


def segregation_index(traj, species: int = 0, threshold: float = 1e-3):
    """I(t) = sigma / sigma0, with sigma about the current mean cbar and sigma0^2 = cbar(1-cbar)."""
    c, evf, dim = _fields(traj, species)
    w = occupancy_weights(evf, threshold)
    cbar = weighted_mean(c, w, dim)
    return weighted_std(c, w, dim) / _safe_sqrt(cbar * (1 - cbar))


def lacey_index(c, w, dim: int, n_per_sample):
    """Lacey index (s0^2 - s^2) / (s0^2 - sr^2) of samples ``c`` with weights ``w``:
    s0^2 = P(1-P), sr^2 = P(1-P)/n, P the weighted mean, n particles per sample."""
    P = weighted_mean(c, w, dim)
    s2 = weighted_std(c, w, dim) ** 2
    s0 = P * (1 - P)
    return (s0 - s2) / (s0 - s0 / n_per_sample)


def interface_cells(traj, species: int = 0, lo: float = 0.49, hi: float = 0.51,
                    threshold: float = 1e-3):
    """Number of occupied cells with ``lo < c < hi`` at every save (the interface nodes)."""
    c, evf, dim = _fields(traj, species)
    inside = (c > lo) & (c < hi) & occupied(evf, threshold)
    return jnp.sum(inside, tuple(range(-dim, 0)))


def coarse_grain(c, evf, grid, h: float, min_fill: float = 0.25):
    """Sample ``c`` on square (cubic) bins of side ``h`` [m] with edges on multiples of ``h``,
    as the DEM post-processing does.

    Returns (c_bin, occupied) with bins along a flat last axis: ``c_bin`` the material-weighted
    mean concentration of each bin, ``occupied`` 1.0 for bins at least ``min_fill`` full.
    """
    ids = []
    for a in range(grid.dim):
        ids.append(np.floor(grid.axis_coords(a) / h + 1e-9).astype(int))
    mesh = np.meshgrid(*ids, indexing="ij")
    extent = tuple(int(m.max() - m.min() + 1) for m in mesh)
    flat = np.ravel_multi_index(tuple(m - m.min() for m in mesh), extent)
    uniq, inverse = np.unique(flat.ravel(), return_inverse=True)
    n_bins = len(uniq)
    lead = c.shape[: c.ndim - grid.dim]
    ef = jnp.broadcast_to(evf, c.shape).reshape((-1, grid.n_cells)).T  # (cells, lead)
    cf = c.reshape((-1, grid.n_cells)).T
    bin_ids = jnp.asarray(inverse)
    vol = jax.ops.segment_sum(ef, bin_ids, n_bins).T.reshape(lead + (n_bins,))
    spec = jax.ops.segment_sum(ef * cf, bin_ids, n_bins).T.reshape(lead + (n_bins,))
    cells_per_bin = np.bincount(inverse, minlength=n_bins)
    occupied = (vol >= min_fill * cells_per_bin).astype(c.dtype)
    c_bin = spec / jnp.where(vol > 0, vol, 1.0)
    return c_bin, occupied


def fit_mixing_rate(t, M):
    """Least-squares fit of M(t) = M0 + N0 exp(-k t); returns (M0, N0, k [1/s]).

    Variable projection: (M0, N0) are linear for a given k, and k is found by golden-section
    search on log k over [1e-4, 1e3] / (t_end - t_0).
    """
    t, M = np.asarray(t, float), np.asarray(M, float)
    span = max(t[-1] - t[0], 1e-300)

    def solve(logk):
        A = np.stack([np.ones_like(t), np.exp(-np.exp(logk) * (t - t[0]))], axis=1)
        coef, *_ = np.linalg.lstsq(A, M, rcond=None)
        return float(np.sum((A @ coef - M) ** 2)), coef

    grid = np.linspace(np.log(1e-4 / span), np.log(1e3 / span), 200)
    errs = [solve(g)[0] for g in grid]
    i = int(np.argmin(errs))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    g = (np.sqrt(5) - 1) / 2
    for _ in range(80):
        c1, c2 = b - g * (b - a), a + g * (b - a)
        if solve(c1)[0] < solve(c2)[0]:
            b = c2
        else:
            a = c1
    logk = 0.5 * (a + b)
    _, (m0, n0) = solve(logk)
    k = float(np.exp(logk))
    return float(m0), float(n0 * np.exp(k * t[0])), k


def velocity_pdf(speed, mask, bin_width: float, v_max: float | None = None):
    """f(V) = (nodes with V in [V, V + dV)) / (occupied nodes) / dV.

    Args:
        speed: node speeds [m/s]; mask: occupied nodes (boolean, same shape); bin_width: dV [m/s].
    Returns (bin lower edges [m/s], f [s/m]); f integrates to 1.
    """
    v = np.asarray(speed)[np.asarray(mask, bool)]
    top = v_max if v_max is not None else (v.max() if v.size else 0.0) + bin_width
    edges = np.arange(0.0, top + bin_width, bin_width)
    counts, _ = np.histogram(v, bins=edges)
    return edges[:-1], counts / max(v.size, 1) / bin_width
