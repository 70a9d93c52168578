"""Eulerian phase: remap of cell fields and of nodal momentum on the dual grid."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgran.core.grid import Grid
from jaxgran.core.state import Kinematics
from jaxgran.mechanics.eulerian import face_velocities, remap_step
from jaxgran.mechanics.lagrangian import nodal_mass
from jaxgran.transport import advection

RHO = 1500.0


def _random(shape, seed, lo=0.0, hi=1.0):
    return jnp.asarray(np.random.default_rng(seed).uniform(lo, hi, shape))


@pytest.mark.parametrize("periodic", [(False, False), (True, False), (True, True)])
def test_mass_and_momentum_conserved_nodal_mass_consistent(periodic):
    grid = Grid((12, 10), 0.01, periodic=periodic)
    evf = _random(grid.shape, 0, 0.2, 1.0)
    vel = _random(grid.node_shape + (2,), 1, -0.5, 0.5)
    for a, p in enumerate(periodic):  # periodic copies agree; walls hold no normal velocity
        idx = [slice(None)] * 2
        if p:
            idx[a] = -1
            src = [slice(None)] * 2
            src[a] = 0
            vel = vel.at[tuple(idx)].set(vel[tuple(src)])
        else:
            for end in (0, -1):
                idx[a] = end
                vel = vel.at[tuple(idx) + (a,)].set(0.0)
    fields = _random((3,) + grid.shape, 2)
    dt = 0.004  # Courant <= 0.2
    new_vel, new_evf, new_fields, fluxes = remap_step(vel, evf, fields, grid, dt, RHO, 0)
    # the returned material fluxes are the ones evf moved with (what sub-cycled transport sums)
    from jaxgran.core.stencils import divergence
    np.testing.assert_allclose(np.asarray(evf - sum(divergence(f, grid, a) for a, f in enumerate(fluxes))),
                               np.asarray(new_evf), atol=1e-14)

    def distinct(x):
        for a, p in enumerate(periodic):
            if p:
                x = jnp.take(x, jnp.arange(grid.shape[a]), axis=a)
        return x

    m0, m1 = distinct(nodal_mass(evf, RHO, grid)), distinct(nodal_mass(new_evf, RHO, grid))
    np.testing.assert_allclose(jnp.sum(new_evf), jnp.sum(evf), rtol=1e-13)
    np.testing.assert_allclose(jnp.sum(new_evf * new_fields, axis=(1, 2)),
                               jnp.sum(evf * fields, axis=(1, 2)), rtol=1e-13)
    p0 = jnp.sum(m0[..., None] * distinct(vel), axis=(0, 1))
    p1 = jnp.sum(m1[..., None] * distinct(new_vel), axis=(0, 1))
    np.testing.assert_allclose(p1, p0, atol=1e-13 * float(jnp.sum(m0)))
    assert float(new_fields.min()) >= -1e-14 and float(new_fields.max()) <= 1 + 1e-14


def test_uniform_translation_keeps_velocity_and_matches_cell_remap():
    """A uniform velocity in a periodic domain stays uniform, and the cell fields move exactly as
    the transport remap moves them with the same face velocities."""
    grid = Grid((16, 12), 0.01, periodic=(True, True))
    vel = jnp.zeros(grid.node_shape + (2,)).at[..., 0].set(0.3).at[..., 1].set(-0.2)
    evf = _random(grid.shape, 3, 0.0, 1.0)
    fields = _random((2,) + grid.shape, 4)
    dt = 0.005
    new_vel, new_evf, new_fields, _ = remap_step(vel, evf, fields, grid, dt, RHO, 0)
    np.testing.assert_allclose(new_vel[new_vel[..., 0] != 0], vel[new_vel[..., 0] != 0], rtol=1e-12)
    kin = Kinematics(tuple(face_velocities(vel, grid)), jnp.zeros(grid.shape), jnp.zeros(grid.shape, bool))
    e, c, _ = advection.convection(evf, fields, kin, grid, dt, 0, limiter="vanleer", cfl=0.5,
                               dilatation=False, max_substeps=1)
    np.testing.assert_allclose(new_evf, e, atol=1e-14)
    np.testing.assert_allclose(new_fields, c, atol=1e-13)


def test_remap_is_differentiable():
    grid = Grid((8, 8), 0.01)
    evf = _random(grid.shape, 5, 0.5, 1.0)
    vel = _random(grid.node_shape + (2,), 6, -0.2, 0.2).at[0].set(0.0).at[-1].set(0.0)
    vel = vel.at[:, 0].set(0.0).at[:, -1].set(0.0)
    fields = _random((1,) + grid.shape, 7)
    g = jax.grad(lambda s: jnp.sum(remap_step(s * vel, evf, fields, grid, 0.01, RHO, 1)[2] ** 2))(1.0)
    assert np.isfinite(float(g))


def test_vapour_fill_keeps_the_velocity_and_scales_its_derivative():
    """With ``vapour_fill`` the remapped nodal velocity is the exact one, to the bit, and its
    forward- and reverse-mode derivatives are scaled by x^4 / (1 + x^4), x = nodal mass over
    vapour_fill of a full node's: 0.9999 at 10 vapour_fill, 1e-4 at 0.1, half at 1."""
    from jaxgran.mechanics.eulerian import _velocity

    full = RHO * 1e-4
    share = jnp.asarray([10.0, 1.0, 0.1]) * 1e-3
    w = np.array([1e4 / (1 + 1e4), 0.5, 1e-4 / (1 + 1e-4)])

    def v_of(s, floor):
        mass = share * full
        return _velocity(mass[:, None] * jnp.asarray([[0.3, -0.2]]) * s, mass, 1e-12 * full, floor, full)

    exact, v = v_of(1.0, 0.0), v_of(1.0, 1e-3)
    assert np.array_equal(np.asarray(exact), np.asarray(v))
    tangent = jax.jvp(lambda s: v_of(s, 1e-3), (1.0,), (1.0,))[1]
    np.testing.assert_allclose(np.asarray(tangent[:, 0]), 0.3 * w, rtol=1e-12)
    np.testing.assert_allclose(jax.grad(lambda s: v_of(s, 1e-3)[:, 0].sum())(1.0), 0.3 * w.sum(), rtol=1e-12)
    # the remap's values do not depend on it
    grid = Grid((16, 12), 0.01, periodic=(True, True))
    vel = jnp.zeros(grid.node_shape + (2,)).at[..., 0].set(0.3)
    evf = _random(grid.shape, 3, 0.0, 1.0).at[2:5].set(1e-5)
    fields = _random((2,) + grid.shape, 4)
    a = remap_step(vel, evf, fields, grid, 0.005, RHO, 0)
    b = remap_step(vel, evf, fields, grid, 0.005, RHO, 0, vapour_fill=1e-3)
    for x, y in zip(a[:3], b[:3]):
        assert np.array_equal(np.asarray(x), np.asarray(y))


def test_momentum_remap_is_continuous_where_the_dual_courant_number_changes_sign():
    """A node pair converging on a cell that holds 0.1 of material beside a full one: the dual
    Courant number at that cell's centre is (u4 + u5) / 2, ~0 and changing sign with eps, while
    the mass flux there stays positive (the full side pushes more material). The momentum is
    upwinded along the mass flux, so the new velocities move by O(eps), not by a jump of the
    face value from one node's velocity to the other's as eps crosses 0."""
    grid = Grid((8,), 0.01)
    evf = jnp.asarray([1.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 0.1])
    fields = jnp.zeros((1,) + grid.shape)

    def new_vel(eps):
        vel = jnp.zeros(grid.node_shape + (1,)).at[4, 0].set(0.2).at[5, 0].set(-0.2 * (1.0 + eps))
        return remap_step(vel, evf, fields, grid, 0.005, RHO, 0)[0][..., 0]

    lo, hi = (np.asarray(new_vel(e)) for e in (-1e-9, 1e-9))
    assert np.max(np.abs(hi - lo)) < 1e-8


def test_nodal_velocity_ramps_in_continuously_above_the_empty_node_threshold():
    """``mom / mass`` above 2 tiny, 0 at or below tiny, a linear ramp between: no jump where a
    node's mass crosses the threshold (the cut to 0 it replaced jumped by the whole velocity)."""
    from jaxgran.mechanics.eulerian import _velocity

    tiny, v = 1e-12, 0.3
    mass = jnp.asarray([0.0, 0.5, 1.0, 1.0 + 1e-9, 1.5, 2.0 - 1e-9, 2.0, 3.0]) * tiny
    out = np.asarray(_velocity((mass * v)[:, None], mass, tiny, 0.0, 1.0)[:, 0])
    share = np.clip(np.asarray(mass) / tiny - 1.0, 0.0, 1.0)
    np.testing.assert_allclose(out, share * v, rtol=1e-12, atol=1e-15)
    assert abs(out[3] - out[2]) < 1e-8 and abs(out[6] - out[5]) < 1e-8
