"""The bed's free surface: height profile, angle of repose, flowing-layer thickness, run-out.

``surface_height`` and ``repose_angle`` are differentiable JAX functions of the volume fraction
(so an angle can be a calibration target); the layer thickness and run-out are NumPy
post-processing. Heights are along ``up_axis`` (against gravity), profiles along ``axis``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..core.grid import Grid
from .tracers import nodal_velocity_at


def surface_height(evf, grid: Grid, solid=None, up_axis: int = 1):
    """Free-surface height [m] of every column along ``up_axis``: the lower face of the
    column's lowest open cell plus ``dx`` times the material in the column (the bed packed
    from its floor), so it is smooth in ``evf``. Leading axes of ``evf`` are kept; the column
    axes are the remaining spatial axes. Columns with no open cell get NaN."""
    open_ = jnp.ones(grid.shape, bool) if solid is None else ~jnp.asarray(solid)
    z = jnp.asarray(grid.axis_coords(up_axis, "cell"), evf.dtype) - 0.5 * grid.dx
    shape = [1] * grid.dim
    shape[up_axis] = grid.shape[up_axis]
    floor = jnp.min(jnp.where(open_, z.reshape(shape), jnp.inf), axis=up_axis)
    depth = grid.dx * jnp.sum(jnp.where(open_, evf, 0.0), axis=up_axis - grid.dim)
    return jnp.where(jnp.isfinite(floor), floor + depth, jnp.nan)


def repose_angle(evf, grid: Grid, x_range, solid=None, up_axis: int = 1, axis: int = 0):
    """Angle [deg] of the least-squares line through the surface heights of the columns whose
    centres lie in ``x_range`` = (lo, hi) [m] along ``axis`` (2D grids); positive when the
    surface rises towards +x."""
    h = surface_height(evf, grid, solid, up_axis)
    x = np.asarray(grid.axis_coords(axis, "cell"))
    sel = np.nonzero((x >= x_range[0]) & (x <= x_range[1]))[0]
    xs = jnp.asarray(x[sel] - x[sel].mean(), evf.dtype)
    hs = jnp.take(h, jnp.asarray(sel), axis=-1)
    slope = jnp.sum(xs * (hs - jnp.mean(hs, -1, keepdims=True)), -1) / jnp.sum(xs**2)
    return jnp.rad2deg(jnp.arctan(slope))


def cell_velocity(vel_nodes) -> np.ndarray:
    """Nodal velocities ``(..., *node_shape, dim)`` averaged to the cell centres (2D)."""
    v = np.asarray(vel_nodes)
    return 0.25 * (v[..., :-1, :-1, :] + v[..., 1:, :-1, :] + v[..., :-1, 1:, :] + v[..., 1:, 1:, :])


def wall_rotation_ratio(vel_nodes, grid: Grid, angle_deg: float, omega: float, radius: float,
                        center=(0.0, 0.0), band=(2e-3, 6e-3)) -> float:
    """Bed rotation near the wall over the solid body's (a slip indicator; 1 = no slip), as
    ``shared/dem/README.md`` defines it: the downslope velocity on the normal to the free
    surface through the drum axis, at heights ``band`` [m] above the wall (below the axis),
    divided by the solid-body value ``-omega rho`` there (``rho`` the distance from the axis),
    averaged over the band. ``vel_nodes``: a (time-averaged) nodal velocity [m/s];
    ``angle_deg``: the surface angle (rising towards +x); ``omega`` [rad/s], ``radius`` [m]."""
    v = cell_velocity(vel_nodes)
    beta = np.deg2rad(angle_deg)
    down = np.array([-np.cos(beta), -np.sin(beta)])
    normal = np.array([-np.sin(beta), np.cos(beta)])
    rho = radius - np.linspace(band[0], band[1], 9)  # distances from the axis, below it
    pts = np.asarray(center)[None] - rho[:, None] * normal[None]
    u = _bilinear(v[..., 0], grid, pts) * down[0] + _bilinear(v[..., 1], grid, pts) * down[1]
    return float(np.mean(u / (-omega * rho)))


def time_mean_flow(vel_nodes, m, evf, grid: Grid):
    """Time means of a 2D flow series ``vel_nodes (T, *node_shape, 2)`` [m/s], ``m (T, *shape)``
    and ``evf (T, *shape)``, as a particle average sees them: (mass-weighted nodal velocity,
    mean nodal mass fraction (*node_shape), mean evf (*shape)). The DEM averages particles, so
    a node counts only while it holds material; an unweighted mean would count an empty
    surface node as at rest and drag the surface speed down."""
    m = np.asarray(m)
    pad = np.pad(m, ((0, 0), (1, 1), (1, 1)))
    nodal = 0.25 * (pad[:, :-1, :-1] + pad[:, 1:, :-1] + pad[:, :-1, 1:] + pad[:, 1:, 1:])
    total = nodal.sum(0)
    v = (nodal[..., None] * np.asarray(vel_nodes)).sum(0)
    vel = np.where(total[..., None] > 0, v / np.where(total > 0, total, 1.0)[..., None], 0.0)
    return vel, nodal.mean(0), np.asarray(evf).mean(0)


def normal_profile(vel_w, nodal_m, evf, grid: Grid, slope: float, center=(0.0, 0.0),
                   halfwidth: float = 2.5e-3, bin_width: float = 1e-3, above: float = 4e-3,
                   depth_max: float = 0.07):
    """Downslope velocity against depth on the normal to a surface of ``slope`` through
    ``center`` [m] (the drum axis), binned as ``shared/dem/README.md`` bins particles: a strip
    of half-width ``halfwidth`` [m] along the surface, depth bins of ``bin_width`` [m] from
    ``above`` [m] above the surface to ``depth_max`` below it. Inputs are :func:`time_mean_flow`'s.
    The bin velocity is mass-weighted (the integral of nodal momentum over the bin's samples
    over that of nodal mass); the depth origin is where the strip's mean evf falls through 1/2,
    which is where the DEM's line of top-most particle centres sits in its own particle
    density (half the bed's within 0.1 mm on drum40). Returns (bin-centre depths [m],
    u_down [m/s], mean evf [-]); bins without material get u_down NaN."""
    beta = np.arctan(slope)
    t = np.array([np.cos(beta), np.sin(beta)])
    n_up = np.array([-np.sin(beta), np.cos(beta)])
    down = -t if slope > 0 else t
    step = min(grid.dx, bin_width) / 4
    s = np.linspace(-halfwidth, halfwidth, max(3, int(round(2 * halfwidth / step)) + 1))
    z = np.arange(-max(grid.lengths), max(grid.lengths), step)  # height along n_up from the centre
    pts = (np.asarray(center)[None, None] + s[None, :, None] * t + z[:, None, None] * n_up).reshape(-1, 2)
    fill = _bilinear(evf, grid, pts).reshape(len(z), len(s)).mean(1)
    inside = np.nonzero(fill >= 0.5)[0]
    if inside.size == 0:
        nan = np.full(1, np.nan)
        return nan, nan, nan
    k = inside.max()  # the top-most crossing, interpolated
    z_surf = z[k] if k + 1 >= len(z) else z[k] + step * (fill[k] - 0.5) / max(fill[k] - fill[k + 1], 1e-12)
    edges = np.arange(-above, depth_max + 0.5 * bin_width, bin_width)
    centres = 0.5 * (edges[1:] + edges[:-1])
    n_sub = max(2, int(np.ceil(bin_width / step)))
    sub = ((np.arange(n_sub) + 0.5) / n_sub - 0.5) * bin_width  # symmetric in each bin
    zb = z_surf - (centres[:, None] + sub[None])
    pts = (np.asarray(center)[None, None, None] + s[None, None, :, None] * t
           + zb[:, :, None, None] * n_up).reshape(-1, 2)
    mass, mom = _mass_and_momentum(vel_w, nodal_m, grid, pts, len(centres))
    fill_b = _bilinear(evf, grid, pts).reshape(len(centres), -1).mean(1)
    u = np.where(mass > 0, (mom @ down) / np.where(mass > 0, mass, 1.0), np.nan)
    return centres, u, fill_b


def cell_mean_velocity(vel_w, nodal_m, grid: Grid, centres, h: float, n_sub: int = 4) -> np.ndarray:
    """Mass-weighted mean velocity [m/s] of the material in squares of side ``h`` [m] centred at
    ``centres (n, 2)`` [m], as a particle code's mean per cell: ``int m v / int m`` over
    ``n_sub^2`` points per square, mass and momentum bilinear in the nodes (inputs are
    :func:`time_mean_flow`'s). ``(n, 2)``; NaN for a square without material. Averaging the
    nodal velocities unweighted would count empty nodes above the surface as at rest."""
    c = np.asarray(centres, float)
    sub = ((np.arange(n_sub) + 0.5) / n_sub - 0.5) * h
    offsets = np.stack(np.meshgrid(sub, sub, indexing="ij"), -1).reshape(-1, 2)
    pts = (c[:, None, :] + offsets[None]).reshape(-1, 2)
    mass, mom = _mass_and_momentum(vel_w, nodal_m, grid, pts, len(c))
    return np.where(mass[:, None] > 0, mom / np.where(mass > 0, mass, 1.0)[:, None], np.nan)


def _mass_and_momentum(vel_w, nodal_m, grid: Grid, pts, n_groups: int):
    """Sums over consecutive equal groups of ``pts`` of the nodal mass and momentum, bilinear
    in the nodes: ``(mass (n_groups,), momentum (n_groups, 2))``."""
    m = np.asarray(nodal_m)[..., None]
    fields = np.concatenate([m, m * np.asarray(vel_w)], -1)
    mp = np.asarray(nodal_velocity_at(jnp.asarray(fields), grid, jnp.asarray(pts, fields.dtype)))
    mp = mp.reshape(n_groups, -1, 3).sum(1)
    return mp[:, 0], mp[:, 1:]


def layer_and_top_speed(depth, u_down, fill, min_fill: float) -> tuple[float, float]:
    """The DEM README's flowing-layer thickness [m] and top speed [m/s] from a binned profile
    (:func:`normal_profile`), counting only bins whose mean evf reaches ``min_fill`` (the DEM
    counts bins with >= 20 particle samples): the depth where u_down first changes sign from
    + to - below the first downslope bin (interpolated; NaN without one) and the largest
    u_down."""
    depth, u = np.asarray(depth), np.asarray(u_down)
    valid = np.nonzero((np.asarray(fill) >= min_fill) & np.isfinite(u))[0]
    if valid.size == 0:
        return float("nan"), float("nan")
    top = float(np.max(u[valid]))
    pos = valid[u[valid] > 0]
    thick = float("nan")
    if pos.size:
        later = valid[valid > pos[0]]
        for j, i in zip(np.concatenate([[pos[0]], later[:-1]]), later):
            if u[i] <= 0 < u[j]:
                thick = float(depth[j] + (depth[i] - depth[j]) * u[j] / (u[j] - u[i]))
                break
    return thick, top


def run_out(heights, grid: Grid, threshold: float | None = None, axis: int = 0) -> float:
    """Largest column centre [m] along ``axis`` whose surface height exceeds ``threshold``
    (default half a cell above the floor) — the front of a collapsed column."""
    h = np.asarray(heights)
    x = grid.axis_coords(axis, "cell")
    floor = np.nanmin(h)
    thr = floor + 0.5 * grid.dx if threshold is None else threshold
    idx = np.nonzero(np.nan_to_num(h, nan=-np.inf) > thr)[0]
    return float(x[idx.max()]) if idx.size else float("nan")


def _bilinear(f, grid: Grid, pts):
    """Cell-centred field ``f`` (2D) at points ``pts (n, 2)`` [m]; 0 outside the grid."""
    f = np.asarray(f)
    u = (pts - np.asarray(grid.origin)[None]) / grid.dx - 0.5
    i0 = np.floor(u).astype(int)
    w = u - i0
    out = np.zeros(len(pts))
    for di in (0, 1):
        for dj in (0, 1):
            i, j = i0[:, 0] + di, i0[:, 1] + dj
            ok = (i >= 0) & (i < f.shape[0]) & (j >= 0) & (j < f.shape[1])
            wt = (w[:, 0] if di else 1 - w[:, 0]) * (w[:, 1] if dj else 1 - w[:, 1])
            out += np.where(ok, wt * f[np.clip(i, 0, f.shape[0] - 1), np.clip(j, 0, f.shape[1] - 1)], 0.0)
    return out
