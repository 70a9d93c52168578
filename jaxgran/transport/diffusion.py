"""Shear-driven diffusion and percolation of the concentrations (explicit, sub-stepped).

Both act on the species volume ``evf * c`` through fluxes on the faces between cells, weighted
by the open fraction ``min(evf_lo, evf_hi)`` of each face, so no flux crosses the free surface,
a wall or a body, and the totals are conserved to round-off. Each operator chooses its own
sub-steps from its own explicit stability limit.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core import stencils
from ..core.substeps import n_substeps, substep


def face_weight(evf, solid, grid, axis: int):
    """Open fraction of each face: ``min(evf)`` of its two cells, 0 on walls and solid faces."""
    lo, hi = stencils.face_neighbours(evf, grid, axis)
    return jnp.minimum(lo, hi) * stencils.open_faces(solid, grid, axis, evf.dtype)


def face_mean(q, grid, axis: int):
    """Arithmetic mean of a cell field on the faces normal to ``axis``."""
    lo, hi = stencils.face_neighbours(q, grid, axis)
    return 0.5 * (lo + hi)


def diffusivity(gamma_dot, chi, d_p):
    """Shear-induced diffusivity D = chi * gamma_dot * d_p^2 [m^2/s] (Savage 1993; Liu et al. 2013)."""
    return chi * gamma_dot * d_p**2


def _update_conc(evf, conc, net_outflow):
    """New concentrations after removing ``net_outflow`` of species volume from each cell."""
    return stencils.concentration(evf * conc - net_outflow, evf, conc)


def diffusion_dt(D, grid, safety: float):
    """Largest stable explicit diffusion sub-step [s]: ``safety dx^2 / (2 dim max D)``."""
    return safety * grid.dx**2 / (2 * grid.dim * jnp.max(D))


@jax.named_call
def diffusion(evf, conc, kin, grid, dt, D, *, safety: float, max_substeps: int):
    """Diffuse every concentration with the cell diffusivity ``D`` [m^2/s] over ``dt`` [s].

    Second-order central fluxes ``-D_f w_f (c_hi - c_lo) / dx`` with the face mean ``D_f``;
    forward Euler sub-steps below ``dx^2 / (2 dim max D)``. Returns (conc, substep_ratio).
    """
    dtype = evf.dtype
    D = jnp.broadcast_to(jnp.asarray(D, dtype), grid.shape)
    coef = [face_weight(evf, kin.solid, grid, a) * face_mean(D, grid, a) for a in range(grid.dim)]
    n, ratio = n_substeps(dt, diffusion_dt(D, grid, safety), max_substeps)

    def update(c, k, h):
        out = 0.0
        for a in range(grid.dim):
            lo, hi = stencils.face_neighbours(c, grid, a)
            flux = -coef[a] * (hi - lo) * (h / grid.dx**2)
            out = out + stencils.divergence(flux, grid, a)
        return _update_conc(evf, c, out)

    return substep(update, conc, dt, n, max_substeps), ratio


def percolation_flux(c_lo, c_hi, a_f):
    """Upward flux of the small species through a face: ``-a_f c_hi (1 - c_lo)``.

    The continuous flux is ``c w_s = -a c (1 - c)`` with ``a = l_seg gamma_dot``; taking ``c``
    from the cell above and ``1 - c`` from the cell below gives a monotone two-point flux that
    vanishes when the small species above is exhausted or the cell below is full of it.
    """
    return -a_f * c_hi * (1.0 - c_lo)


def percolation_dt(a_cell, grid, safety: float):
    """Largest stable percolation sub-step [s]: ``safety dx / max(l_seg gamma_dot)``."""
    return safety * grid.dx / jnp.max(a_cell)


@jax.named_call
def percolation(evf, conc, kin, grid, dt, l_seg, *, up_axis: int, safety: float,
                max_substeps: int):
    """Percolate the small species (``conc[0]`` of a binary mixture) down along gravity.

    Segregation velocity ``w_s = -l_seg gamma_dot (1 - c_s)`` (Fan, Schlick, Umbanhowar,
    Ottino & Lueptow 2014) relative to the bulk, along ``-up_axis``. Zero flux through the free
    surface, walls and bodies (open-fraction weights). Sub-steps below ``dx / max(l_seg gamma_dot)``.
    Returns (conc, substep_ratio).
    """
    a_cell = l_seg * kin.gamma_dot.astype(evf.dtype)
    a_f = face_weight(evf, kin.solid, grid, up_axis) * face_mean(a_cell, grid, up_axis)
    n, ratio = n_substeps(dt, percolation_dt(a_cell, grid, safety), max_substeps)

    def update(c, k, h):
        lo, hi = stencils.face_neighbours(c[0], grid, up_axis)
        flux = percolation_flux(lo, hi, a_f) * (h / grid.dx)
        c_s = _update_conc(evf, c[0], stencils.divergence(flux, grid, up_axis))
        return c.at[0].set(c_s)

    return substep(update, conc, dt, n, max_substeps), ratio
