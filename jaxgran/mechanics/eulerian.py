"""Eulerian phase of the flow solver: carry the material and its state back to the fixed grid
after a Lagrangian step (Benson 1992, Comput. Methods Appl. Mech. Eng. 99, 235-394).

Cell fields (evf and, riding on the material volume, the concentrations, stress components and
plastic strain) are remapped by :func:`jaxgran.transport.advection.sweep` with the face velocities averaged
from the nodes. Nodal momentum is remapped on the dual grid: the mass flux through the dual face
of a node (at a cell centre) is the average of the element mass fluxes around it, which makes
the remapped nodal mass equal the lumped mass of the remapped cells exactly; momentum moves
with that flux times a limited nodal velocity, so it is conserved to round-off and a uniform
velocity stays uniform. Sweeps alternate their order with the step parity.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core import stencils
from ..core.grid import Grid
from ..core.smooth import vapour_weight, without_vapour_tangent
from ..transport import advection as remap
from .lagrangian import nodal_mass


@jax.named_call
def face_velocities(vel, grid: Grid):
    """Normal velocity [m/s] on every face: the mean of the face's nodes (2 in 2D, 4 in 3D)."""
    out = []
    for a in range(grid.dim):
        u = vel[..., a]
        for b in range(grid.dim):
            if b != a:
                n = grid.shape[b]
                u = 0.5 * (stencils.take(u, grid, b, 0, n) + stencils.take(u, grid, b, 1, n))
        out.append(u)
    return out


def _to_nodes(cell_field, grid: Grid, axis: int):
    """Average a field on the cells (or on faces normal to ``axis``) onto the node positions of
    the other axes: half of each neighbour, zero beyond a wall, wrapped on a periodic axis
    (which keeps its ``n`` distinct nodes)."""
    out = cell_field
    for b in range(grid.dim):
        if b == axis:
            continue
        if grid.periodic[b]:  # the n distinct nodes: node j between cells j - 1 and j
            out = 0.5 * (jnp.roll(out, 1, axis=b) + out)
        else:
            widths = [(0, 0)] * out.ndim
            widths[b] = (1, 1)
            padded = jnp.pad(out, widths)
            n = grid.shape[b]
            out = 0.5 * (stencils.take(padded, grid, b, 0, n + 1) + stencils.take(padded, grid, b, 1, n + 1))
    return out


def dual_flux(face_flux, grid: Grid, axis: int):
    """Flux through the dual faces of the nodes along ``axis`` (at the cell centres): the mean
    of each cell's two face fluxes, averaged onto the nodes of the other axes. Shape: the node
    shape with ``n + 2`` entries along ``axis`` (zero at the two wall ends) or, on a periodic
    axis, ``n + 1`` entries for the ``n`` distinct nodes (first = last)."""
    n = grid.shape[axis]
    centre = 0.5 * (stencils.take(face_flux, grid, axis, 0, n) + stencils.take(face_flux, grid, axis, 1, n))
    g = _to_nodes(centre, grid, axis)
    widths = [(0, 0)] * g.ndim
    if grid.periodic[axis]:
        return jnp.concatenate([stencils.take(g, grid, axis, n - 1, 1), g], axis=axis)
    widths[axis] = (1, 1)
    return jnp.pad(g, widths)


def _node_grid(grid: Grid) -> Grid:
    """The nodes as the cells of a grid (a periodic axis keeps its ``n`` distinct nodes)."""
    shape = tuple(n if p else n + 1 for n, p in zip(grid.shape, grid.periodic))
    return Grid(shape, grid.dx, periodic=grid.periodic)


def _distinct(x, grid: Grid):
    """Drop the repeated last node plane of periodic axes (spatial axes leading)."""
    for a in range(grid.dim):
        if grid.periodic[a]:
            x = jnp.take(x, jnp.arange(grid.shape[a]), axis=a)
    return x


def _close(x, grid: Grid):
    """Append the copy of node 0 as node n on periodic axes (spatial axes leading)."""
    for a in range(grid.dim):
        if grid.periodic[a]:
            x = jnp.concatenate([x, jnp.take(x, jnp.arange(1), axis=a)], axis=a)
    return x


def _velocity(mom, mass, tiny, vapour_fill: float, full_mass):
    """Nodal velocity ``mom / mass`` at nodes holding more than ``2 tiny`` [kg], 0 at nodes
    holding no more than ``tiny``, and between them ``mom / mass`` times a ramp ``mass / tiny -
    1``: continuous in the mass, so a node crossing the threshold does not switch its velocity
    on from 0 (a jump the derivative cannot see, G1); the reverse pass's ``1 / mass^2`` stays
    below ``1 / tiny^2``. With ``vapour_fill`` > 0 [-] its derivative is scaled by
    :func:`vapour_weight` of the node's fill (``mass / full_mass``, ``full_mass`` [kg] a full
    node's), the value unchanged."""
    share = jnp.clip(mass / tiny - 1.0, 0.0, 1.0)
    v = (share / jnp.maximum(mass, tiny))[..., None] * mom
    if vapour_fill > 0:
        v = without_vapour_tangent(v, vapour_weight(mass / full_mass, vapour_fill)[..., None])
    return v


@jax.named_call
def remap_step(vel, evf, fields, grid: Grid, dt, rho, parity, *, limiter: str = "vanleer",
               field_limiter: str | None = None, vapour_fill: float = 0.0, thinc: float = 0.0,
               face_u=None):
    """Remap one Lagrangian step's motion ``dt`` [s] back onto the grid.

    Args:
        vel: nodal velocity [m/s] ``(*node_shape, dim)``; evf: ``shape``; fields: per-material
            cell fields ``(k, *shape)`` (concentrations, stress components, plastic strain);
            rho: material density [kg/m^3] (uniform); limiter: for evf (the material interface);
            field_limiter: for the cell fields and the nodal velocity (default ``limiter``);
            vapour_fill: nodes holding less than about this share of a full node [-] carry
            no derivative of their velocity (:func:`_velocity`; 0: exact derivatives);
            thinc: steepness of evf's THINC face values (``advection.sweep``; 0: the limiter).
            face_u: the normal velocity [m/s] on the faces of each axis that carries the cell
            fields (default: :func:`face_velocities` of ``vel``; the mechanics pass theirs, held
            out of moving bodies by :func:`jaxgran.mechanics.contact.face_contact`).
    Returns (vel, evf, fields, the material flux through the faces of each axis [-] (cell-volume
    fractions, positive towards +axis), with ``evf_new = evf - sum_a div(flux[a])``).
    """
    ngrid = _node_grid(grid)
    mass_n = _distinct(nodal_mass(evf, rho, grid), grid)
    mom = mass_n[..., None] * _distinct(vel, grid)
    fl = field_limiter or limiter
    tiny = 1e-12 * jnp.max(mass_n)
    full_mass = rho * grid.cell_volume
    face_u = face_velocities(vel, grid) if face_u is None else list(face_u)
    axes = list(range(grid.dim))

    def run(order):
        def go(carry):
            evf_, fields_, mass_, mom_, fluxes = carry
            fluxes = list(fluxes)
            for a in order:
                courant = face_u[a] * (dt / grid.dx) * stencils.wall_mask(grid, a, evf_.dtype)
                evf_, fields_, vol_flux = remap.sweep(evf_, fields_, courant, None, None, grid, a,
                                                      limiter, dilatation=False, field_limiter=fl,
                                                      thinc=thinc)
                fluxes[a] = vol_flux
                mass_flux = rho * grid.cell_volume * dual_flux(vol_flux, grid, a)
                dual_cr = dual_flux(courant, grid, a)
                # nodes with next to no mass have no velocity to carry (and 1/mass^2 in the
                # reverse pass would overflow): the same relative threshold as the final velocity
                v = _velocity(mom_, mass_, tiny, vapour_fill, full_mass)
                # upwind along the mass flux that carries the momentum, not along the dual
                # Courant number: the two differ in sign where neighbouring faces' fluxes
                # disagree, and there the face value, hence the momentum flux, jumped
                upwind_cr = jnp.where(mass_flux >= 0, 1.0, -1.0) * jnp.abs(dual_cr)
                v_face = remap.face_values(jnp.moveaxis(v, -1, 0), upwind_cr, ngrid, a, fl)
                mom_ = mom_ - jnp.moveaxis(stencils.divergence(mass_flux * v_face, ngrid, a), 0, -1)
                mass_ = mass_ - stencils.divergence(mass_flux, ngrid, a)
            return evf_, fields_, mass_, mom_, tuple(fluxes)
        return go

    zero = tuple(jnp.zeros(grid.face_shape(a), evf.dtype) for a in axes)
    carry = (evf, fields, mass_n, mom, zero)
    if grid.dim == 1:
        carry = run(axes)(carry)
    else:
        carry = jax.lax.cond(parity % 2 == 0, run(axes), run(axes[::-1]), carry)
    evf, fields, mass_n, mom, fluxes = carry
    vel = _velocity(mom, mass_n, tiny, vapour_fill, full_mass)
    return _close(vel, grid), evf, fields, fluxes

