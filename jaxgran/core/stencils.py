"""Shared finite-volume stencil pieces on the cell-centred grid (faces, ghosts, divergence).

Arrays may carry leading batch axes (e.g. species); ``axis`` always counts the spatial axes
of the grid, from the left, and is mapped onto the trailing axes of the array.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _ax(x, grid, axis: int) -> int:
    return x.ndim - grid.dim + axis


def pad(x, grid, axis: int, width: int):
    """``width`` ghost cells on both sides of ``axis``: wrapped if periodic, copied otherwise."""
    widths = [(0, 0)] * x.ndim
    widths[_ax(x, grid, axis)] = (width, width)
    return jnp.pad(x, widths, mode="wrap" if grid.periodic[axis] else "edge")


def take(x, grid, axis: int, start: int, length: int):
    """Slice ``[start, start + length)`` along spatial ``axis``."""
    idx = [slice(None)] * x.ndim
    idx[_ax(x, grid, axis)] = slice(start, start + length)
    return x[tuple(idx)]


def face_neighbours(x, grid, axis: int, width: int = 1):
    """Cell values around every face normal to ``axis``.

    Returns ``2 * width`` arrays of face shape: cells ``f - width .. f + width - 1`` around face
    ``f`` (so for width 1: the cell below and the cell above the face).
    """
    n = grid.shape[axis]
    xp = pad(x, grid, axis, width)
    if WRITE_PADS:
        xp = jax.lax.optimization_barrier(xp)
    return [take(xp, grid, axis, k, n + 1) for k in range(2 * width)]


WRITE_PADS = True
"""Whether :func:`face_neighbours` writes the padded array once (behind
``lax.optimization_barrier``) before slicing it. Without it XLA's CPU backend fuses the
padding's concatenate into every consumer of the slices, and those fused loops cost more than
the copy: ``python benchmarks/padding.py`` times the flow step both ways (the written pads were
1.07-1.45x faster on the 2D drum, 1.32x on a 3D box and 1.00-1.13x in the B4 mixer in three
runs on an idle machine; docs/performance.md)."""


def wall_mask(grid, axis: int, dtype) -> jnp.ndarray:
    """1 on interior faces, 0 on the two boundary faces of a non-periodic axis (face shape)."""
    n = grid.shape[axis]
    m = jnp.ones(n + 1, dtype)
    if not grid.periodic[axis]:
        m = m.at[0].set(0.0).at[n].set(0.0)
    shape = [1] * grid.dim
    shape[axis] = n + 1
    return m.reshape(shape)


def open_faces(solid, grid, axis: int, dtype) -> jnp.ndarray:
    """1 on faces that material may cross: not a wall, no solid cell on either side."""
    lo, hi = face_neighbours(solid, grid, axis)
    return wall_mask(grid, axis, dtype) * (~(lo | hi)).astype(dtype)


def divergence(flux, grid, axis: int):
    """Net outflow per cell, ``flux[f + 1] - flux[f]`` along ``axis`` (cell shape)."""
    n = grid.shape[axis]
    return take(flux, grid, axis, 1, n) - take(flux, grid, axis, 0, n)


def concentration(species, material, old):
    """c = ``species / material`` per cell [-]. Exact where the cell holds more than 1e3 eps
    of material; clipped to [0, 1] below that, where c is float round-off over a nearly drained
    cell (the species amount, which conservation needs, then changes by at most 1e3 eps times
    the clip: 1e-9 of a cell in float32); the ``old`` c in cells holding less than
    1e3 sqrt(smallest normal) (empty: the reverse pass's 1 / material^2 stays finite there).
    Why not keep the old c below 1e3 eps, as before: that is 1.2e-4 in float32, and every
    free-surface cell the remap drained below it created or lost species (3e-4 of the species
    per drum revolution). The flow remap passes its stress and plastic strain through here
    too: in such cells their ratio is round-off as well, and the clip leaves a stress in [0, 1]
    Pa, near the free surface's zero (docs/theory.md, section 10)."""
    info = jnp.finfo(material.dtype)
    c = ratio_or_keep(species, material, old, 1e3 * jnp.sqrt(info.tiny))
    return jnp.where(material > 1e3 * info.eps, c, jnp.clip(c, 0.0, 1.0))


def unit_interval(c):
    """``c`` [-] clipped to [0, 1] in value, its derivative passed through unchanged: for
    concentrations whose update is a convex combination in exact arithmetic, so the clip only
    removes round-off. Over tens of thousands of remap steps the ratio ``species / material``,
    an ulp per step, random-walks a concentration near 1 past 1 until the scheme's own smoothing
    balances it (1 + 3e-5 in float32 at 95 % fill, 2e-15 in float64); only the global bounds
    are clipped, not each cell's local ones, because a local clip acts at every extremum and
    drifts the species amount one way (1.4e-5 of it in that run)."""
    return c + jax.lax.stop_gradient(jnp.clip(c, 0.0, 1.0) - c)


def ratio_or_keep(num, den, keep, tiny):
    """``num / den`` where ``den > tiny``, else ``keep`` (safe for AD: double-where)."""
    ok = den > tiny
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), keep)
