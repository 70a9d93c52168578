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


def downslope_profile(vel_nodes, evf, grid: Grid, angle_deg: float, through=(0.0, 0.0),
                      step: float | None = None):
    """Downslope velocity [m/s] against depth below the free surface [m] along the surface
    normal through ``through`` [m] (2D, one save): returns (depth, u_down), sampled every
    ``step`` (default dx/2) by bilinear interpolation of the cell-centre velocity, from the
    surface (evf = 1/2 on the line) into the bed."""
    v = cell_velocity(vel_nodes)
    evf = np.asarray(evf)
    beta = np.deg2rad(angle_deg)
    down = np.array([-np.cos(beta), -np.sin(beta)])  # downslope when the surface rises towards +x
    normal = np.array([-np.sin(beta), np.cos(beta)])  # out of the bed
    step = 0.5 * grid.dx if step is None else step
    s = np.arange(-grid.lengths[0], grid.lengths[0], step)
    pts = np.asarray(through)[None] + s[:, None] * normal[None]
    e = _bilinear(evf, grid, pts)
    inside = np.nonzero(e >= 0.5)[0]
    if inside.size == 0:
        return np.zeros(0), np.zeros(0)
    top = inside.max()
    if top + 1 < len(s):  # interpolate the evf = 1/2 crossing
        s_surf = s[top] + step * (e[top] - 0.5) / max(e[top] - e[top + 1], 1e-12)
    else:
        s_surf = s[top]
    keep = (s <= s_surf) & (e > 0.25)
    u = _bilinear(v[..., 0], grid, pts) * down[0] + _bilinear(v[..., 1], grid, pts) * down[1]
    return (s_surf - s[keep])[::-1], u[keep][::-1]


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


def mass_weighted_velocity(vel_nodes, m, grid: Grid) -> np.ndarray:
    """Time mean of the nodal velocities ``(T, *node_shape, dim)`` [m/s] weighted by the nodal
    mass from the cells' mass fractions ``m`` ``(T, *shape)`` (2D): the continuum's form of
    the DEM's particle-number-weighted mean velocity. An unweighted mean counts a node at the
    free surface as at rest whenever it is empty, which drags the surface speed down."""
    m = np.asarray(m)
    pad = np.pad(m, ((0, 0), (1, 1), (1, 1)))
    nodal = 0.25 * (pad[:, :-1, :-1] + pad[:, 1:, :-1] + pad[:, :-1, 1:] + pad[:, 1:, 1:])
    total = nodal.sum(0)
    v = (nodal[..., None] * np.asarray(vel_nodes)).sum(0)
    return np.where(total[..., None] > 0, v / np.where(total > 0, total, 1.0)[..., None], 0.0)


def profile_below_line(vel_nodes, grid: Grid, slope: float, intercept: float, depth_max: float,
                       step: float | None = None):
    """Downslope velocity [m/s] against depth [m] below the surface line ``y = slope x +
    intercept`` on its normal through the origin (the drum axis), as the DEM's profile is
    taken: bilinear in the nodal velocities ``(*node_shape, 2)``, every ``step`` (default
    dx / 2) from the line to ``depth_max``. Returns (depth, u_down)."""
    beta = np.arctan(slope)
    down = np.array([-np.cos(beta), -np.sin(beta)])
    normal = np.array([-np.sin(beta), np.cos(beta)])
    foot = np.array([-slope * intercept, intercept]) / (1.0 + slope**2)
    step = 0.5 * grid.dx if step is None else step
    depth = np.arange(0.0, depth_max + 1e-12, step)
    pts = foot[None] - depth[:, None] * normal[None]
    v = np.asarray(vel_nodes)
    out = np.asarray(nodal_velocity_at(jnp.asarray(v), grid, jnp.asarray(pts, v.dtype)))
    return depth, out @ down


def layer_thickness(depth, u_down) -> float:
    """Depth [m] where the downslope velocity first changes sign below the surface (the
    flowing layer over the counter-moving bed), interpolated; NaN without a sign change."""
    depth, u = np.asarray(depth), np.asarray(u_down)
    neg = np.nonzero(u <= 0)[0]
    if neg.size == 0 or neg[0] == 0:
        return float("nan")
    i = neg[0]
    return float(depth[i - 1] + (depth[i] - depth[i - 1]) * u[i - 1] / (u[i - 1] - u[i]))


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
