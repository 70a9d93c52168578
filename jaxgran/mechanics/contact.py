"""Grid contact between the material and rigid bodies, on the nodes (as in MPM codes:
Bardenhagen, Brackbill & Sulsky 2000; York, Sulsky & Schreyer 2000).

A node is in contact with a body where the body's signed distance at the node is below
``band`` [m]. There the velocity relative to the body loses any component into the body (no
penetration, separation allowed) and its tangential part is reduced by Coulomb friction: by at
most ``mu`` times the normal velocity change (stick if that suffices). The impulse this takes,
times the nodal mass, is the contact force on the material; its reaction and moment about the
body's centre are returned for the body (torque on a drum or a blade shaft).

Both switches of this law, approaching / separating (the sign of the normal velocity) and
stick / slip (the tangential speed against ``mu`` times the normal velocity change), may be
regularised over a velocity width (:func:`apply_contact`'s ``approach_width`` and
``slip_width`` [m/s]), so that the velocities, and gradients through many steps, are smooth
in the parameters; docs/theory.md gives the law and the widths' measured effect.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.grid import Grid
from ..core.smooth import smooth_relu


@jax.named_call
def _normals(sdf, x):
    """Unit outward normals of the body (grad of its SDF) at points ``x`` (tuple of arrays)."""
    grad = jax.grad(lambda *p: sdf(p), argnums=tuple(range(len(x))))
    g = jax.vmap(grad)(*(xi.ravel() for xi in x))
    g = jnp.stack(g, axis=-1).reshape(x[0].shape + (len(x),))
    n2 = jnp.sum(g**2, axis=-1, keepdims=True)
    norm = jnp.where(n2 > 0, jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)), 1.0)
    return g / norm


@jax.named_call
def apply_contact(vel, mass, grid: Grid, sdf, body_vel, mu, dt, band: float | None = None,
                  also=None, stick: bool = False, approach_width: float = 0.0,
                  slip_width: float = 0.0):
    """Enforce no penetration and Coulomb friction ``mu`` [-] against one rigid body.

    Args:
        vel: trial nodal velocities [m/s], ``(*node_shape, dim)``; mass: nodal mass.
        sdf: the body's signed distance (negative inside) as a function of the node coordinates
            in the current configuration; body_vel: the body's velocity at the nodes, same
            shape as ``vel``.
        band: contact distance [m] (default half a cell).
        also: boolean ``node_shape``, nodes in contact whatever their distance (the corners
            of the cells a fixed body's staircase blocks: at a convex step of the staircase a
            node of the material's boundary lies up to 0.7 dx inside the body's surface and
            would otherwise never touch it).
        stick: no-slip (``mu = inf``): a touching node takes the body's tangential velocity,
            separating or not; the normal part still only loses its approach.
        approach_width: width w_n [m/s] of the approaching / separating switch: the normal
            relative velocity ``vn`` gains ``dn = r(-vn)`` (:func:`jaxgran.core.smooth.smooth_relu`
            over w_n), so it ends at ``r(vn) >= max(vn, 0)``: no penetration, never pulled to the body,
            at most ``w_n ln 2`` away from it at ``vn = 0``; 0: sharp.
        slip_width: width w_t [m/s] of the stick / slip switch: the tangential speed ``vt``
            ends at ``vt r(vt - mu dn) / r(vt)`` (:func:`jaxgran.core.smooth.smooth_relu` over
            w_t), never
            negative, never above ``vt``, taking at most ``mu dn`` of it (Coulomb holds
            exactly) and within ``w_t ln 2`` of the sharp ``max(vt - mu dn, 0)``; 0: sharp.
    Returns:
        (velocity, force on the body [N per unit depth in 2D] per node, contact mask: the
        touching nodes that approach the body, ``vn < 0``).
    """
    band = 0.5 * grid.dx if band is None else band
    x = grid.nodes(vel.dtype)
    n = _normals(sdf, x)
    touching = sdf(x) < band
    touching = (touching | also if also is not None else touching)[..., None]
    rel = vel - body_vel
    vn = jnp.sum(rel * n, axis=-1, keepdims=True)
    rel_t = rel - vn * n
    # normal velocity change: the approach removed, never pulling the node towards the body
    dn = smooth_relu(-vn, approach_width)
    if stick:
        new_rel = jnp.where(touching, (vn + dn) * n, rel)
    else:
        vt2 = jnp.sum(rel_t**2, axis=-1, keepdims=True)
        vt = jnp.where(vt2 > 0, jnp.sqrt(jnp.where(vt2 > 0, vt2, 1.0)), 0.0)  # safe for AD at vt = 0
        # the tangential speed left after friction removes at most mu dn of it; r(vt) >= vt,
        # so the ratio keeps it in [0, vt] (double-where: r(0) = 0 in the sharp law)
        r_vt = smooth_relu(vt, slip_width)
        left = smooth_relu(vt - mu * dn, slip_width)
        keep = jnp.where(r_vt > 0, left / jnp.where(r_vt > 0, r_vt, 1.0), 0.0)
        new_rel = jnp.where(touching, keep * rel_t + (vn + dn) * n, rel)
    new = body_vel + new_rel
    force_on_body = -mass[..., None] * (new - vel) / dt
    return new, force_on_body, (touching & (vn < 0))[..., 0]


@jax.named_call
def torque(force, grid: Grid, center, axis: int = 2):
    """Moment [N m (per unit depth in 2D)] of nodal forces about ``center``, about +z in 2D
    (or about ``axis`` in 3D)."""
    x = grid.nodes(force.dtype)
    a, b = [(1, 2), (2, 0), (0, 1)][axis] if grid.dim == 3 else (0, 1)
    return jnp.sum((x[a] - center[a]) * force[..., b] - (x[b] - center[b]) * force[..., a])


def _neighbours(cells, grid: Grid, axis: int):
    """The cells on the low and the high side of every face normal to ``axis`` (face shape):
    False beyond a wall, wrapped on a periodic axis."""
    n = grid.shape[axis]
    if grid.periodic[axis]:
        padded = jnp.concatenate([jnp.take(cells, jnp.arange(n - 1, n), axis=axis), cells,
                                  jnp.take(cells, jnp.arange(1), axis=axis)], axis=axis)
    else:
        widths = [(0, 0)] * cells.ndim
        widths[axis] = (1, 1)
        padded = jnp.pad(cells, widths)
    low = jnp.take(padded, jnp.arange(n + 1), axis=axis)
    high = jnp.take(padded, jnp.arange(1, n + 2), axis=axis)
    return low, high


@jax.named_call
def face_contact(face_u, grid: Grid, covered, body_face_u):
    """The remap's face velocities held out of a body's cells: no penetration on the faces
    (for the bodies with ``MovingBody.face_contact``).

    Node contact (:func:`apply_contact`) projects each node with one normal, so a node on a
    body's edge or corner (the SDF's bisector normal) keeps a velocity into one of its faces,
    and the face velocities averaged from the nodes carry material into the body's cells
    (through a still blade's edges, ``tests/test_bladed_mixer.py``). Here the normal velocity
    of a face between a cell the body covers and one it does not is kept from entering the
    body faster than the body's own normal velocity there, separation allowed (the face form of
    the contact condition u_n >= u_body,n): ``min(u, u_b)`` with the body on the face's high
    side, ``max(u, u_b)`` on its low side; ``u_b`` on faces between two covered cells.

    Args:
        face_u: normal velocity [m/s] per face of each axis (as :func:`face_velocities`).
        covered: boolean ``grid.shape``, the cells whose centre lies inside the body.
        body_face_u: the body's velocity component [m/s] along each axis at that axis's face
            centres.
    """
    out = []
    for a, (u, ub) in enumerate(zip(face_u, body_face_u)):
        low, high = _neighbours(covered, grid, a)
        u = jnp.where(high & ~low, jnp.minimum(u, ub), u)
        u = jnp.where(low & ~high, jnp.maximum(u, ub), u)
        out.append(jnp.where(low & high, ub, u))
    return out
