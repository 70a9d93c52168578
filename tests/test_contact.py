"""Grid contact with rigid bodies: no penetration, Coulomb friction, reaction force and torque."""

import jax.numpy as jnp
import numpy as np

from jaxgran.core.grid import Grid
from jaxgran.geometry.rigid import RigidMotion
from jaxgran.geometry.shapes import Circle, Complement, RoundedBox
from jaxgran.mechanics.contact import apply_contact, torque


def _wall(grid):
    """A floor below y = 0.05 m (half-space as a big box)."""
    return RoundedBox((0.5, -1.0), (10.0, 1.05))


def test_normal_velocity_into_body_removed_friction_limited():
    grid = Grid((10, 10), 0.01)
    wall = _wall(grid)
    vel = jnp.zeros(grid.node_shape + (2,)).at[..., 0].set(1.0).at[..., 1].set(-0.2)
    mass = jnp.ones(grid.node_shape)
    body = jnp.zeros_like(vel)
    for mu, expect_vt in ((0.0, 1.0), (1.0, 0.8), (10.0, 0.0)):
        new, f, touching = apply_contact(vel, mass, grid, wall, body, mu, 1e-3)
        y = grid.nodes()[1]
        near = np.asarray(touching)
        assert near.any() and not near[:, -1].any() and np.all(np.asarray(y)[near] < 0.05 + 0.005 + 1e-12)
        np.testing.assert_allclose(new[..., 1][near], 0.0, atol=1e-12)  # no penetration
        np.testing.assert_allclose(new[..., 0][near], expect_vt, atol=1e-12)  # Coulomb
        np.testing.assert_allclose(new[~near], vel[~near])  # free nodes untouched
        # the floor is pushed down and (with friction) dragged along +x
        np.testing.assert_allclose(f[..., 1].sum(), -near.sum() * 0.2 / 1e-3)
        np.testing.assert_allclose(f[..., 0].sum(), near.sum() * (1.0 - expect_vt) / 1e-3)


def test_separating_nodes_are_free():
    grid = Grid((6, 6), 0.01)
    vel = jnp.zeros(grid.node_shape + (2,)).at[..., 1].set(0.3)
    new, f, touching = apply_contact(vel, jnp.ones(grid.node_shape), grid, _wall(grid),
                                     jnp.zeros_like(vel), 0.5, 1e-3)
    np.testing.assert_array_equal(new, vel)
    assert not bool(touching.any()) and float(jnp.abs(f).max()) == 0.0


def test_rotating_drum_wall_drags_material_and_torque():
    """Material at rest against a drum wall turning at omega: a sticking wall sets it moving
    with the wall, and the torque on the drum opposes its rotation."""
    grid = Grid.box([-0.05, -0.05], [0.05, 0.05], 0.005)
    drum = Complement(Circle((0.0, 0.0), 0.04))
    motion = RigidMotion(center=(0.0, 0.0), omega=2.0)
    x = grid.nodes()
    vb = jnp.stack(motion.velocity_at(x, 0.0), axis=-1)
    vel = jnp.zeros(grid.node_shape + (2,)).at[..., 1].set(-0.01)  # falling onto the wall
    mass = jnp.ones(grid.node_shape)
    new, f, touching = apply_contact(vel, mass, grid, drum, vb, 100.0, 1e-3)
    t = float(torque(f, grid, (0.0, 0.0)))
    lower = np.asarray(touching) & (np.asarray(x[1]) < -0.03)
    np.testing.assert_allclose(new[lower], vb[lower], atol=1e-12)  # stuck to the wall
    assert t < 0  # the material resists the counter-clockwise drum


def test_rigid_motion_maps_back_to_body_frame():
    motion = RigidMotion(center=(1.0, 0.0), omega=np.pi / 2, velocity=(0.5, 0.0))
    p = motion.to_body((jnp.array(1.5), jnp.array(1.0)), 1.0)  # after a quarter turn, moved 0.5
    np.testing.assert_allclose([float(p[0]), float(p[1])], [2.0, 0.0], atol=1e-12)
    v = motion.velocity_at((jnp.array(2.0), jnp.array(0.0)), 0.0)
    np.testing.assert_allclose([float(v[0]), float(v[1])], [0.5, np.pi / 2], atol=1e-12)


def test_stick_takes_the_body_tangential_velocity_even_when_separating():
    """No-slip (stick=True): touching nodes lose their tangential slip whether they approach
    (normal part removed) or separate (normal part kept); far nodes are untouched."""
    grid = Grid((10, 10), 0.01)
    wall = _wall(grid)
    mass = jnp.ones(grid.node_shape)
    body = jnp.zeros(grid.node_shape + (2,)).at[..., 0].set(0.3)
    for vy in (-0.2, 0.2):
        vel = jnp.zeros(grid.node_shape + (2,)).at[..., 0].set(1.0).at[..., 1].set(vy)
        new, _, _ = apply_contact(vel, mass, grid, wall, body, 0.0, 1e-3, stick=True)
        near = np.asarray(wall(grid.nodes()) < 0.005)
        assert near.any()
        np.testing.assert_allclose(np.asarray(new[..., 0])[near], 0.3, atol=1e-12)
        np.testing.assert_allclose(np.asarray(new[..., 1])[near], max(vy, 0.0), atol=1e-12)
        np.testing.assert_allclose(np.asarray(new)[~near], np.asarray(vel)[~near])


def test_face_contact_holds_face_velocities_out_of_covered_cells():
    """On faces between a covered and a free cell the velocity may not enter the body faster
    than the body's own normal velocity (separation allowed); faces inside the body take the
    body's velocity; other faces are untouched; a periodic axis wraps."""
    from jaxgran.mechanics.contact import face_contact

    grid = Grid((4, 1), 1.0, periodic=(False, True))
    covered = jnp.asarray([[False], [True], [True], [False]])
    u = [jnp.asarray([[0.5], [0.5], [0.5], [-0.5], [-0.5]]), jnp.zeros((4, 2))]
    ub = [jnp.full((5, 1), 0.1), jnp.zeros((4, 2))]
    out = face_contact(u, grid, covered, ub)
    # faces 0 (wall), 1 (free | covered: min), 2 (inside: body), 3 (covered | free: max), 4 (wall)
    np.testing.assert_allclose(np.asarray(out[0])[:, 0], [0.5, 0.1, 0.1, 0.1, -0.5])
    away = [jnp.asarray([[-0.5], [-0.5], [0.5], [0.5], [0.5]]), u[1]]  # leaving the body: kept
    np.testing.assert_allclose(np.asarray(face_contact(away, grid, covered, ub)[0])[:, 0],
                               [-0.5, -0.5, 0.1, 0.5, 0.5])
    # periodic axis: face 0 (= face n) lies between the last cell and the first
    grid_p = Grid((3,), 1.0, periodic=(True,))
    out = face_contact([jnp.asarray([0.3, 0.3, 0.3, 0.3])], grid_p, jnp.asarray([True, False, False]),
                       [jnp.zeros(4)])
    np.testing.assert_allclose(np.asarray(out[0]), [0.0, 0.3, 0.3, 0.0])  # faces 0 = 3 enter cell 0
