"""Passive tracers carried by a computed velocity field: the mixing a flow does with no diffusion.

The Eulerian transport of a colour field always adds some numerical diffusion, and a mixing
index sampled on bins (``M = 1 - sigma / sigma_0``, Lacey) also rises as a sharp interface is
stretched across the bins, diffusion or not. Tracers advected through the same velocity field
separate the two: their colours never blur, so ``M`` of the tracers binned as a DEM's particles
are binned is the flow's own stretching, the floor that any diffusion (physical or numerical)
adds to. With about as many tracers per bin as a DEM has particles, the binned tracers also carry
the DEM's finite-sample variance ``P (1 - P) / n``.

2D, nodal velocities of the fixed grid (``MechanicsState.vel`` layout), classical RK4 in time.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..core.grid import Grid


def nodal_velocity_at(vel_nodes: Float[Array, "nx ny ..."], grid: Grid, pts: Float[Array, "n 2"]):
    """Bilinear interpolation of a nodal field (velocities [m/s], or any trailing components)
    at points ``pts`` [m]; points outside the grid take the nearest boundary values."""
    u = (pts - jnp.asarray(grid.origin, pts.dtype)[None]) / grid.dx
    n = jnp.asarray(grid.shape)
    u = jnp.clip(u, 0.0, n.astype(pts.dtype))
    i0 = jnp.clip(jnp.floor(u).astype(int), 0, n - 1)
    w = u - i0
    tail = (1,) * (vel_nodes.ndim - 2)
    out = jnp.zeros((pts.shape[0],) + vel_nodes.shape[2:], vel_nodes.dtype)
    for di in (0, 1):
        for dj in (0, 1):
            wt = (w[:, 0] if di else 1 - w[:, 0]) * (w[:, 1] if dj else 1 - w[:, 1])
            out = out + wt.reshape((-1,) + tail) * vel_nodes[i0[:, 0] + di, i0[:, 1] + dj]
    return out


def rk4_step(pts: Float[Array, "n 2"], vel_nodes: Float[Array, "nx ny 2"], grid: Grid, dt,
             center=(0.0, 0.0), radius: float = np.inf):
    """One classical RK4 step of ``dt`` [s] of tracer positions ``(n, 2)`` [m] in the steady
    nodal velocity field ``vel_nodes``. A tracer that the (time-averaged, so not exactly
    divergence-free) field carries beyond ``radius`` [m] of ``center`` is put back on that
    circle (the drum wall)."""
    c = jnp.asarray(center, pts.dtype)

    def f(p):
        return nodal_velocity_at(vel_nodes, grid, p)

    k1 = f(pts)
    k2 = f(pts + 0.5 * dt * k1)
    k3 = f(pts + 0.5 * dt * k2)
    k4 = f(pts + dt * k3)
    p = pts + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    r = jnp.linalg.norm(p - c, axis=1, keepdims=True)
    return jnp.where(r > radius, c + (p - c) * radius / jnp.where(r > 0, r, 1.0), p)


@partial(jax.jit, static_argnames=("grid", "steps"))
def advect(pts: Float[Array, "n 2"], vel_nodes: Float[Array, "nx ny 2"], grid: Grid, dt: float,
           steps: int, center=(0.0, 0.0), radius: float = np.inf):
    """Tracer positions ``(n, 2)`` [m] after ``steps`` :func:`rk4_step` steps of ``dt`` [s] in
    the steady nodal velocity field ``vel_nodes`` (wall at ``radius`` [m] of ``center``)."""

    def step(p, _):
        return rk4_step(p, vel_nodes, grid, dt, center, radius), None

    return jax.lax.scan(step, pts, None, length=steps)[0]


def seed(evf, grid: Grid, per_cell: int, rng: np.random.Generator, threshold: float = 0.5):
    """``per_cell`` random tracer positions [m] in every cell with ``evf > threshold``."""
    cells = np.argwhere(np.asarray(evf) > threshold)
    corner = np.asarray(grid.origin)[None] + cells * grid.dx
    pts = corner[:, None, :] + rng.uniform(size=(len(cells), per_cell, 2)) * grid.dx
    return pts.reshape(-1, 2)


def binned_mixing_index(pts_t, red, h: float, min_count: int = 3):
    """M(t) = 1 - sigma_P / sigma_P(t0) of tracers binned as the DEM post-processing bins its
    particles: square bins of side ``h`` [m] with edges on multiples of ``h``, bins holding at
    least ``min_count`` tracers, the red fraction per bin, sigma about the global red fraction P
    (unweighted over bins). ``pts_t``: positions ``(n_times, n, 2)`` [m]; ``red``: bool ``(n,)``."""
    red = np.asarray(red, float)
    P = red.mean()
    sigmas = []
    for pts in np.asarray(pts_t):
        ij = np.floor(pts / h + 1e-9).astype(int)
        keys, inverse = np.unique(ij, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        count = np.bincount(inverse, minlength=len(keys))
        frac = np.bincount(inverse, weights=red, minlength=len(keys)) / np.maximum(count, 1)
        ok = count >= min_count
        sigmas.append(np.sqrt(np.mean((frac[ok] - P) ** 2)))
    sig = np.asarray(sigmas)
    return 1.0 - sig / sig[0]
