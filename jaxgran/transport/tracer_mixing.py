"""Concentration carried by Lagrangian tracers with a random walk, on a frozen (time-averaged) flow.

Why: on practical meshes the Eulerian remap of a colour field diffuses numerically more than the
flow mixes (drum40 at dx = 3.5 mm: M = 0.25 / 0.47 / 0.58 after 1 / 2 / 3 revolutions with
chi = 0, tracers with no diffusion 0.11 / 0.14 / 0.16), so a chi fitted through the remap
measures the scheme. Tracers have no numerical diffusion, and binned with as many tracers per bin
as the DEM has particles they carry the DEM's finite-sample variance ``P (1 - P) / n``: they are
sampled exactly as the DEM's particles are.

The model, per step of ``dt`` [s] (operator splitting, advection then the random part):

1. advection: :func:`jaxgran.analysis.tracers.rk4_step` through the frozen nodal velocity
   (tracers carried beyond the drum radius are put back on the wall);
2. a displacement relative to the bulk, ``(grad D + w e_up) dt + sqrt(2 D dt) xi``, with
   ``D = chi gamma_dot(x) d_p^2`` [m^2/s] (shear diffusion, Savage / Hsiau & Hunt; for a
   mixture ``d_p`` is the local volume-weighted mean diameter, as in Fan et al. 2014,
   J. Fluid Mech. 741, 252: :func:`mixture_diameter`), ``grad D``
   the Ito drift (without it tracers would collect where D is small; with it the density
   obeys ``d rho / dt = div(D grad rho)``, so a uniform density stays uniform), ``xi`` standard
   normal from a fixed key (common random numbers: the same noise for every chi, so a loss is a
   continuous function of chi; its pathwise derivatives match central differences over short
   runs, but over revolutions of a drum single-tracer tangents grow and the loss is rough on
   small scales, so fits there take central differences of a finite step), and ``w`` the
   percolation velocity of a bidisperse mixture (``-l_seg gamma_dot (1 - c_s)`` for small,
   ``+l_seg gamma_dot c_s`` for large tracers, so ``c_s w_s + c_l w_l = 0``, as in
   :func:`jaxgran.transport.diffusion.percolation`);
3. boundary: a displacement of step 2 that would end outside the bed (the bilinear evf below
   1/2, above the free surface, or beyond the drum radius) is mirrored back across the surface
   (:func:`reflect_into_bed`): the reflecting (zero-flux) wall of the diffusion, exact for a
   plane surface, and continuous in the displacement, so derivatives of a run are those of
   its trajectories (a rejection rule, "stay where a step would leave", has jumps whose
   effect no pathwise derivative sees).

Fields are 2D, on the flow's grid: nodal velocity, cell-centred gamma_dot and evf. Cell-centred
fields are read at tracers by bilinear interpolation between cell centres (clamped at the grid
edge), and tracer volumes are deposited onto cells with the transpose of the same weights
(cloud-in-cell), so the percolation's volume flux balances exactly.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..analysis.tracers import rk4_step
from ..core.errors import require
from ..core.grid import Grid


class FrozenFlow(eqx.Module):
    """A steady flow for tracers (a pytree; the arrays are traced leaves).

    Attributes:
        vel: time-averaged nodal velocity [m/s], ``(*grid.node_shape, 2)``.
        gamma_dot: shear rate of the averaged velocity at cell centres [1/s], ``grid.shape``.
        evf: time-averaged material volume fraction [-], ``grid.shape``.
        grid: the flow's grid (static); center, radius: the drum wall [m] (static).
    """

    vel: Float[Array, "nx1 ny1 2"]
    gamma_dot: Float[Array, "nx ny"]
    evf: Float[Array, "nx ny"]
    grid: Grid = eqx.field(static=True)
    center: tuple = eqx.field(static=True, default=(0.0, 0.0))
    radius: float = eqx.field(static=True, default=float("inf"))


def _safe_sqrt(x):
    """sqrt(x) for x > 0, else 0, with finite gradients on both branches."""
    ok = x > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def _safe_ratio(a, b):
    """a / b where b > 0, else 0 (both branches finite)."""
    ok = b > 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def shear_rate(vel_nodes: Float[Array, "nx1 ny1 2"], grid: Grid):
    """gamma_dot = sqrt(2 D':D') [1/s] at cell centres of the nodal velocity ``vel_nodes``:
    D the symmetric part of the cell's velocity gradient (mean of its edge differences), D' its
    plane-strain deviator ``D - tr(D)/3 I`` (D_zz = 0, as the solver's plastic shear rate,
    :func:`jaxgran.mechanics.material.shear_rate`)."""
    v = jnp.asarray(vel_nodes)
    dvdx = 0.5 * (v[1:, 1:] + v[1:, :-1] - v[:-1, 1:] - v[:-1, :-1]) / grid.dx  # (..., comp)
    dvdy = 0.5 * (v[1:, 1:] + v[:-1, 1:] - v[1:, :-1] - v[:-1, :-1]) / grid.dx
    dxx, dyy = dvdx[..., 0], dvdy[..., 1]
    dxy = 0.5 * (dvdy[..., 0] + dvdx[..., 1])
    m = (dxx + dyy) / 3.0
    dd = (dxx - m) ** 2 + (dyy - m) ** 2 + m**2 + 2.0 * dxy**2
    return _safe_sqrt(2.0 * dd)


def frozen_flow(traj, window: float, radius: float = float("inf"), center=(0.0, 0.0)) -> FrozenFlow:
    """The flow of the saves in the last ``window`` [s] of a mechanics run ``traj``: the mean
    nodal velocity, the shear rate of that mean (:func:`shear_rate`: the coarse-grained
    kinematics of the averaged field, not the mean of the solver's plastic shear rate, which
    also counts the elastic-plastic flicker of a rolling bed) and the mean evf. ``radius`` [m]:
    the drum wall about ``center``."""
    t = jnp.asarray(traj.t)
    w = (t >= t[-1] - window + 1e-9 * window).astype(t.dtype)
    w = w / jnp.sum(w)
    vel = jnp.tensordot(w, traj.mechanics.vel, axes=1)
    evf = jnp.tensordot(w, traj.evf, axes=1)
    grid = traj.scene.grid
    return FrozenFlow(vel, shear_rate(vel, grid), evf, grid, tuple(float(c) for c in center),
                      float(radius))


def cell_weights(grid: Grid, pts: Float[Array, "n 2"]):
    """Bilinear weights between cell centres: flat cell indices ``(n, 4)``, weights ``(n, 4)``
    (summing to 1) and their gradients in x ``(n, 4, 2)`` [1/m]. Points within half a cell of
    the grid edge take the edge values (clamped, zero gradient across)."""
    n = np.asarray(grid.shape)
    u = (pts - jnp.asarray(grid.origin, pts.dtype)[None]) / grid.dx - 0.5
    inside = (u > 0) & (u < (n - 1)[None])
    u = jnp.clip(u, 0.0, (n - 1).astype(float))
    i0 = jnp.clip(jnp.floor(u).astype(int), 0, n - 2)
    f = u - i0
    slope = jnp.where(inside, 1.0 / grid.dx, 0.0)
    idx, wt, grad = [], [], []
    for di in (0, 1):
        for dj in (0, 1):
            wx, wy = (f[:, 0] if di else 1 - f[:, 0]), (f[:, 1] if dj else 1 - f[:, 1])
            sx, sy = (1 if di else -1) * slope[:, 0], (1 if dj else -1) * slope[:, 1]
            idx.append((i0[:, 0] + di) * n[1] + i0[:, 1] + dj)
            wt.append(wx * wy)
            grad.append(jnp.stack([sx * wy, wx * sy], -1))
    return jnp.stack(idx, 1), jnp.stack(wt, 1), jnp.stack(grad, 1)


def gather(field: Float[Array, "nx ny"], grid: Grid, pts: Float[Array, "n 2"]):
    """A cell-centred ``field`` at ``pts`` [m] (bilinear) and its gradient ``(n, 2)`` [field/m]."""
    idx, wt, grad = cell_weights(grid, pts)
    vals = field.reshape(-1)[idx]
    return jnp.sum(wt * vals, 1), jnp.sum(grad * vals[..., None], 1)


def deposit(values: Float[Array, " n"], grid: Grid, pts: Float[Array, "n 2"]):
    """Cloud-in-cell sums of per-tracer ``values`` onto cells (the transpose of :func:`gather`)."""
    idx, wt, _ = cell_weights(grid, pts)
    out = jnp.zeros(grid.n_cells, values.dtype).at[idx.reshape(-1)].add((wt * values[:, None]).reshape(-1))
    return out.reshape(grid.shape)


def percolation_velocity(flow: FrozenFlow, pts, small, volume, l_seg):
    """Upward velocity [m/s] of each tracer relative to the bulk: ``-l_seg gamma_dot (1 - c_s)``
    for small tracers (``small`` True), ``+l_seg gamma_dot c_s`` for large ones, with ``c_s``
    the small volume fraction of the cloud-in-cell deposit of the tracer ``volume`` (any unit)
    on the flow's cells. The cell values are gathered with the deposit's weights, so the
    tracers' net volume flux ``sum volume * w`` is zero to round-off."""
    v_small = deposit(jnp.where(small, volume, 0.0), flow.grid, pts)
    c_s = _safe_ratio(v_small, deposit(volume, flow.grid, pts))
    a = l_seg * flow.gamma_dot
    down, _ = gather(a * (1.0 - c_s), flow.grid, pts)
    up, _ = gather(a * c_s, flow.grid, pts)
    return jnp.where(small, -down, up)


def mixture_diameter(flow: FrozenFlow, pts, volume, diameter):
    """Local mean diameter [m] per cell of a mixture, ``sum V d / sum V`` over the cloud-in-cell
    deposits of the tracers' ``volume`` (any unit) and ``diameter`` [m] (both ``(n,)``); cells
    no tracer reaches take the whole cloud's mean."""
    v = deposit(volume, flow.grid, pts)
    mean = jnp.sum(volume * diameter) / jnp.sum(volume)
    return jnp.where(v > 0, _safe_ratio(deposit(volume * diameter, flow.grid, pts), v), mean)


def unsteady_flow(traj, start: float, window: float, radius: float = float("inf"),
                  center=(0.0, 0.0)) -> FrozenFlow:
    """The flow of a mechanics run ``traj`` as it evolves: one :class:`FrozenFlow` per save
    interval from the save at ``start`` [s] on (leaves stacked along a leading axis, for
    :func:`run`), each the running mean of the saves within ``window`` [s] centred on the
    interval's start (so the shear rate is coarse-grained in time as :func:`frozen_flow`'s,
    over a window much shorter than its half revolution). The last save has no interval."""
    return flow_series(traj.t, traj.mechanics.vel, traj.evf, traj.scene.grid, start, window, radius, center)


def flow_series(t, vel, evf, grid: Grid, start: float, window: float, radius: float = float("inf"),
                center=(0.0, 0.0)) -> FrozenFlow:
    """:func:`unsteady_flow` of saved arrays: save times ``t`` [s] ``(n,)``, nodal velocities
    ``vel`` [m/s] ``(n, *grid.node_shape, 2)`` and ``evf`` ``(n, *grid.shape)`` (one run of a
    :func:`jaxgran.sweep`'s outputs, say)."""
    t = np.asarray(t)
    first = int(np.searchsorted(t, start - 1e-9 * max(abs(start), 1.0)))
    half = 0.5 * window + 1e-9 * window
    near = np.array([[float(abs(ti - tk) <= half) for ti in t] for tk in t[first:-1]])
    w = jnp.asarray(near / near.sum(1, keepdims=True), jnp.asarray(evf).dtype)
    vel = jnp.tensordot(w, jnp.asarray(vel), axes=1)
    evf = jnp.tensordot(w, jnp.asarray(evf), axes=1)
    return FrozenFlow(vel, jax.vmap(lambda v: shear_rate(v, grid))(vel), evf, grid,
                      tuple(float(c) for c in center), float(radius))


def flow_at(flow: FrozenFlow, k) -> FrozenFlow:
    """Snapshot ``k`` of a time-stacked flow (:func:`unsteady_flow`)."""
    return jax.tree_util.tree_map(lambda a: a[k], flow)


def bed_level(flow: FrozenFlow, pts):
    """The bed's level function ``evf - 1/2`` [-] at ``pts`` [m] (bilinear between cell centres,
    :func:`gather`; the bed is where it is >= 0) and its gradient ``(n, 2)`` [1/m]."""
    return gather(flow.evf - 0.5, flow.grid, pts)


def inside_bed(flow: FrozenFlow, pts):
    """Whether ``pts`` [m] lie on the grid, in the bed (:func:`bed_level` >= 0) and within the
    drum radius."""
    lo = jnp.asarray(flow.grid.origin, pts.dtype)
    hi = lo + jnp.asarray(flow.grid.lengths, pts.dtype)
    on_grid = jnp.all((pts >= lo[None]) & (pts < hi[None]), 1)
    r = jnp.linalg.norm(pts - jnp.asarray(flow.center, pts.dtype)[None], axis=1)
    return on_grid & (bed_level(flow, pts)[0] >= 0.0) & (r <= flow.radius)


def reflect_into_bed(flow: FrozenFlow, p, q):
    """Positions ``q`` [m] that left the bed, mirrored back into it: radially at the drum wall
    (``r -> 2 R - r``), then across the zero of :func:`bed_level` (``q - 2 phi grad phi /
    |grad phi|^2``, the mirror image across a plane surface). Where that is still outside (a
    step longer than the surface's curvature radius, a corner): ``p``, the start of the step.

    The mirror map is continuous in ``q`` (the surface is its fixed set), so a parameter that
    moves a tracer across the surface moves its reflected position continuously: the pathwise
    (forward- or reverse-mode) derivative of a run sees the walls. A rejection (stay where a
    step would leave) jumps by a whole step there, and its derivative misses every such jump
    (on seg40, where percolation presses the species onto the surface and the bottom, the slope
    of the fit's loss came out 30 times too large, or of the wrong sign)."""
    c = jnp.asarray(flow.center, q.dtype)[None]
    if np.isfinite(flow.radius):
        r = jnp.linalg.norm(q - c, axis=1)
        out = r > flow.radius
        ratio = (2.0 * flow.radius - r) / jnp.where(out, r, 1.0)
        q = jnp.where(out[:, None], c + (q - c) * ratio[:, None], q)
    phi, grad = bed_level(flow, q)
    g2 = jnp.sum(grad * grad, 1)
    out = (phi < 0.0) & (g2 > 0.0)
    q = q - jnp.where(out, 2.0 * phi / jnp.where(out, g2, 1.0), 0.0)[:, None] * grad
    return jnp.where(inside_bed(flow, q)[:, None], q, p)


def step(pts, xi, flow: FrozenFlow, dt, chi, d_p, l_seg=0.0, small=None, volume=None, up_axis: int = 1):
    """One tracer step of ``dt`` [s] (module docstring): RK4 advection, then the random walk
    with ``D = chi gamma_dot d_p^2`` and its Ito drift, plus the percolation velocity when
    ``small`` (bool ``(n,)``) is given, mirrored back where it would leave the bed
    (:func:`reflect_into_bed`). ``d_p`` [m]: one
    diameter, or one per tracer ``(n,)`` (with ``volume``): then ``D`` takes the local mean
    diameter (:func:`mixture_diameter`) and ``grad D`` its gradient too. ``xi``: standard normal
    ``(n, 2)``. Pure; differentiable in chi, d_p, l_seg and the flow."""
    p = rk4_step(pts, flow.vel, flow.grid, dt, flow.center, flow.radius)
    if jnp.ndim(d_p) == 0:
        g, grad_g = gather(flow.gamma_dot, flow.grid, p)
        D, grad_D = chi * d_p**2 * g, chi * d_p**2 * grad_g
    else:
        require(volume is not None, "volume", "None", "per-tracer volumes with per-tracer d_p")
        D, grad_D = gather(chi * flow.gamma_dot * mixture_diameter(flow, p, volume, d_p) ** 2, flow.grid, p)
    move = grad_D * dt + _safe_sqrt(2.0 * D * dt)[:, None] * xi
    if small is not None:
        w = percolation_velocity(flow, p, small, volume, l_seg)
        move = move.at[:, up_axis].add(w * dt)
    return reflect_into_bed(flow, p, p + move)


def run(pts, flow: FrozenFlow, key, dt: float, steps_per_save: int, n_saves: int, chi, d_p,
        l_seg=0.0, small=None, volume=None, up_axis: int = 1):
    """Tracer positions ``(n_saves + 1, n, 2)`` [m] at ``t = k steps_per_save dt``, k = 0 ...
    n_saves, from ``pts`` by :func:`step`, in a steady ``flow`` or, for a time-stacked one
    (:func:`unsteady_flow`, at least ``n_saves`` snapshots), in snapshot k during save interval
    k. The noise of step s is drawn from ``jax.random.fold_in(key, s)``: the same for every
    parameter value (common random numbers). Pure (jit, vmap and jvp it whole)."""
    unsteady = flow.vel.ndim == 4
    if unsteady:
        require(flow.vel.shape[0] >= n_saves, "flow", f"{flow.vel.shape[0]} snapshots",
                f"an unsteady flow of at least n_saves = {n_saves} snapshots")

    def save(p, k):
        f = flow_at(flow, k) if unsteady else flow

        def one(p, s):
            xi = jax.random.normal(jax.random.fold_in(key, s), p.shape, p.dtype)
            return step(p, xi, f, dt, chi, d_p, l_seg, small, volume, up_axis), None

        p = jax.lax.scan(one, p, k * steps_per_save + jnp.arange(steps_per_save))[0]
        return p, p

    out = jax.lax.scan(save, pts, jnp.arange(n_saves))[1]
    return jnp.concatenate([pts[None], out])


def seed_bed(flow: FrozenFlow, n: int, rng: np.random.Generator):
    """``n`` positions [m] uniformly random over the bed (:func:`inside_bed`), by rejection."""
    grid = flow.grid
    lo = np.asarray(grid.origin)
    hi = lo + np.asarray(grid.lengths)
    out = np.zeros((0, 2))
    while len(out) < n:
        cand = rng.uniform(lo, hi, (4 * n, 2))
        out = np.concatenate([out, cand[np.asarray(inside_bed(flow, jnp.asarray(cand)))]])
    return out[:n]


def bed_area(flow: FrozenFlow) -> float:
    """Area [m^2] of the bed: cells with evf >= 1/2 within the drum radius (by centre)."""
    x, y = flow.grid.cell_centers()
    pts = jnp.stack([x.ravel(), y.ravel()], -1)
    return float(jnp.sum(inside_bed(flow, pts))) * flow.grid.dx**2


# ---- DEM-like indices ---------------------------------------------------------------------
# Hard bins (reporting): exactly the DEM post-processing (shared/dem/*/postproc.py): square bins
# of side h with edges on multiples of h, bins holding >= 3 tracers, per-bin volume fractions.
# Soft bins (gradients): each tracer's membership of a bin is a product over axes of ramps of
# width `edge` [m] across the bin edges (a partition of unity); edge = h is the cloud-in-cell
# tent on the bins, edge -> 0 the hard bins. Bins count when their soft tracer count >= 3.


def _hard_bin_sums(pts, weights, h):
    ij = np.floor(np.asarray(pts) / h).astype(np.int64)
    _, inv = np.unique(ij, axis=0, return_inverse=True)
    inv = inv.ravel()
    return np.bincount(inv), [np.bincount(inv, weights=w) for w in weights]


def hard_segregation_index(pts_t, small, volume, h: float = 5e-3, min_count: int = 3):
    """I(t) = sigma / sqrt(cbar (1 - cbar)) on hard bins (reporting), as seg40's postproc:
    c_i the small volume fraction of bin i (``volume`` per tracer), cbar = mean_i c_i,
    unweighted over bins with >= ``min_count`` tracers. NumPy."""
    vol = np.asarray(volume, float)
    vs = vol * np.asarray(small, float)
    out = []
    for pts in np.asarray(pts_t):
        cnt, (vt, vsm) = _hard_bin_sums(pts, [vol, vs], h)
        ok = cnt >= min_count
        c = vsm[ok] / vt[ok]
        cbar = c.mean()
        out.append(np.sqrt(np.mean((c - cbar) ** 2) / (cbar * (1 - cbar))))
    return np.asarray(out)


def _ramp(x, edge):
    return jnp.clip(x / edge + 0.5, 0.0, 1.0)


def soft_bin_sums(pts, weights, h: float, edge: float, n_bins: int):
    """Soft-bin sums of per-tracer ``weights`` (a tuple of ``(n,)``) and the soft tracer count on
    the ``n_bins x n_bins`` bins of side ``h`` [m] centred on the origin (edges on multiples of
    h; ``n_bins`` even). ``edge`` in (0, h]. Differentiable in ``pts``."""
    half = n_bins // 2
    k0 = jnp.floor(pts / h).astype(int)  # the hard bin; the soft weight reaches one neighbour
    cols = []
    for dk in (-1, 0, 1):
        k = k0 + dk
        lo = pts - k * h
        cols.append((k, _ramp(lo, edge) - _ramp(lo - h, edge)))  # (n, 2) each
    count = jnp.zeros(n_bins * n_bins, pts.dtype)
    sums = [jnp.zeros(n_bins * n_bins, pts.dtype) for _ in weights]
    for kx, wx in cols:
        for ky, wy in cols:
            ix, iy = kx[:, 0] + half, ky[:, 1] + half
            ok = (ix >= 0) & (ix < n_bins) & (iy >= 0) & (iy < n_bins)
            flat = jnp.where(ok, ix * n_bins + iy, 0)
            m = jnp.where(ok, wx[:, 0] * wy[:, 1], 0.0)
            count = count.at[flat].add(m)
            sums = [s.at[flat].add(m * w) for s, w in zip(sums, weights)]
    return count, sums


def soft_mixing_index(pts_t, red, h: float = 5e-3, edge: float = 5e-3, n_bins: int = 20,
                      min_count: float = 3.0):
    """Smooth M(t) (for gradients): :func:`jaxgran.analysis.tracers.binned_mixing_index` on
    soft bins (module comment), sigma_P about the global red fraction, over bins with soft
    count >= ``min_count``. JAX."""
    red = jnp.asarray(red, pts_t.dtype)
    P = jnp.mean(red)

    def sigma(pts):
        cnt, (r,) = soft_bin_sums(pts, (red,), h, edge, n_bins)
        ok = cnt >= min_count
        dev = jnp.where(ok, _safe_ratio(r, cnt) - P, 0.0)
        return _safe_sqrt(jnp.sum(dev**2) / jnp.sum(ok))

    s = jax.vmap(sigma)(pts_t)
    return 1.0 - s / s[0]


def soft_segregation_index(pts_t, small, volume, h: float = 5e-3, edge: float = 5e-3,
                           n_bins: int = 20, min_count: float = 3.0):
    """Smooth I(t) (for gradients): :func:`hard_segregation_index` on soft bins. JAX."""
    vol = jnp.asarray(volume, pts_t.dtype)
    vs = jnp.where(small, vol, 0.0)

    def index(pts):
        cnt, (vt, vsm) = soft_bin_sums(pts, (vol, vs), h, edge, n_bins)
        ok = cnt >= min_count
        c = jnp.where(ok, _safe_ratio(vsm, vt), 0.0)
        nb = jnp.sum(ok)
        cbar = jnp.sum(c) / nb
        var = jnp.sum(jnp.where(ok, (c - cbar) ** 2, 0.0)) / nb
        return _safe_sqrt(var / (cbar * (1.0 - cbar)))

    return jax.vmap(index)(pts_t)


# ---- a random mixture's index (the finite-sample floor) -------------------------------------
# A random mixture of n tracers per bin has a per-bin variance ~ P (1 - P) / n that a DEM bed
# of packed spheres has too, but smaller (sub-Poisson counts). Sampling noise and segregation add
# in variance, so a tracer I is compared with the DEM's as sqrt(I^2 - (I_r^2 - I_r,DEM^2)), with
# I_r^2 the tracers' expected random-mixture I^2 (an ensemble mean: one placement's I scatters
# by 8 % on seg40's 73 bins, experiments/c1d_tracer_fit.py's "random_spread") and I_r,DEM the DEM's.


RANDOM_DRAWS = 64  # placements averaged for the random-mixture floor (8 % / sqrt(64): its I to 1 %)


def random_placements(flow: FrozenFlow, n: int, rng: np.random.Generator, draws: int = RANDOM_DRAWS):
    """``draws`` independent uniform placements of ``n`` tracers on the bed, ``(draws, n, 2)`` [m]."""
    require(draws >= 1, "draws", draws, "an integer >= 1")
    return np.stack([seed_bed(flow, n, rng) for _ in range(draws)])


def random_mixture_index(placements, small, volume, h: float = 5e-3) -> float:
    """The tracers' random-mixture segregation index sqrt(E[I^2]) on hard bins of side ``h`` [m]:
    :func:`hard_segregation_index` averaged in square over independent ``placements`` ``(draws,
    n, 2)`` (:func:`random_placements`) of the labelled tracers (``small``, ``volume``)."""
    return float(np.sqrt(np.mean(hard_segregation_index(placements, small, volume, h) ** 2)))


def floor_corrected(index, tracer_floor: float, dem_floor: float):
    """The tracers' I with the DEM's random-mixture variance in place of their own:
    ``sqrt(max(I^2 - (tracer_floor^2 - dem_floor^2), 0))`` (module comment above). NumPy or JAX."""
    i2 = jnp.asarray(index) ** 2 - (tracer_floor**2 - dem_floor**2)
    return _safe_sqrt(i2)
