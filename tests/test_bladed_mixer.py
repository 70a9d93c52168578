"""The 3D bladed mixer (B3 / B4, ``scenes.bladed_mixer``): its geometry, its refusals, a bed at
rest that stays at rest on the frictional floor, and blades that build a heap ahead of them
and feel the bed's resistance as a negative shaft torque (a small vessel, float64)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.core.errors import ParameterError
from jaxgran.mechanics.lagrangian import nodal_mass
from jaxgran.run.driver import setup

SMALL = dict(diameter=0.1, shaft=0.016, blade_height=0.02, blade_thickness=0.01, fill_height=0.02, dx=5e-3,
             precision="float64")


def test_default_geometry_is_validations_b3():
    scene = jg.scenes.bladed_mixer()
    grid, (floor, wall, rotor) = scene.grid, scene.motion.bodies
    assert grid.dim == 3 and grid.dx == 5e-3 and scene.up_axis == 2
    assert grid.shape[2] * grid.dx == pytest.approx(2 * 0.04 + 2 * 5e-3)  # twice the blade top, + 2 dx
    # on a circle at mid-radius and mid-blade height the rotor's SDF changes sign at each blade face
    r, z = 0.5 * (0.016 + 0.249) / 2, 0.02
    th = np.linspace(0.0, 2 * np.pi, 3601)[:-1]
    x = (jnp.asarray(r * np.cos(th)), jnp.asarray(r * np.sin(th)), jnp.full(th.shape, z))
    inside = np.asarray(rotor.distance(x, 0.0, jg.Params())) < 0
    assert np.count_nonzero(inside != np.roll(inside, 1)) == 4  # two blades
    width = np.count_nonzero(inside) / 2 * (th[1] - th[0]) * r  # arc length per blade
    assert width == pytest.approx(0.01, rel=0.05)  # 10 mm thick
    # the blade tips are tip_gap short of the wall; blade top at 40 mm
    assert float(rotor.distance((jnp.asarray([0.1245 - 0.005 - 1e-4]), jnp.asarray([0.0]),
                                 jnp.asarray([0.02])), 0.0, jg.Params())[0]) < 0
    assert float(rotor.distance((jnp.asarray([0.1245 - 0.005 + 1e-4]), jnp.asarray([0.0]),
                                 jnp.asarray([0.02])), 0.0, jg.Params())[0]) > 0
    assert float(rotor.distance((jnp.asarray([0.06]), jnp.asarray([0.0]), jnp.asarray([0.0401])),
                                0.0, jg.Params())[0]) > 0
    # the rotor turns with params.rpm about +z: tip speed omega r along +y at the +x blade
    p = jg.Params(rpm=60.0 / (2 * math.pi))  # 1 rad/s
    v = np.asarray(rotor.velocity((jnp.asarray([0.1]), jnp.asarray([0.0]), jnp.asarray([0.02])), 0.0, p))
    np.testing.assert_allclose(v[0], [0.0, 0.1, 0.0], atol=1e-15)
    assert (floor.spin_with_rpm, wall.spin_with_rpm, rotor.spin_with_rpm) == (False, False, True)


def test_bed_volume_is_the_vessel_less_the_rotor():
    scene = jg.scenes.bladed_mixer(**SMALL)
    _, state = setup(scene, jg.Params())
    volume = float(jnp.sum(state.evf)) * scene.grid.dx**3
    R, h = 0.05, 0.02
    rotor = math.pi * 0.008**2 * h + 2 * 0.01 * h * (R - 0.005 - 0.008)  # shaft + blades outside it
    assert volume == pytest.approx(math.pi * R**2 * h - rotor, rel=0.03)  # 2x2x2 sub-samples per cell


@pytest.mark.parametrize("change, field", [
    ({"blades": 0}, "blades"), ({"blades": 2.0}, "blades"), ({"blades": 9}, "blades"),
    ({"tip_gap": 0.05}, "tip_gap"), ({"bottom_gap": -1e-3}, "bottom_gap"), ({"rake_deg": 90.0}, "rake_deg"),
    ({"height": 0.025}, "height"), ({"split": "layered"}, "split"), ({"dx": 6e-3}, "dx"),
    ({"shaft": 0.06}, "shaft"), ({"bevel_deg": 10.0}, "bevel_deg"),
])
def test_bad_geometry_is_refused_by_name(change, field):
    with pytest.raises(ParameterError, match=field):
        jg.scenes.bladed_mixer(**{**SMALL, **change})


def test_face_contact_is_for_bodies_whose_shape_moves():
    from jaxgran.geometry.rigid import MovingBody, RigidMotion
    from jaxgran.geometry.shapes import Circle

    assert jg.scenes.bladed_mixer(**SMALL).motion.bodies[2].face_contact
    with pytest.raises(ParameterError, match="face_contact"):
        MovingBody(Circle((0.0, 0.0), 0.1), RigidMotion((0.0, 0.0)), moves_shape=False, face_contact=True)


def _run(scene, params, steps):
    run = jg.simulate_pure(scene, params, steps * scene.dt, steps * scene.dt)
    return run, run.final.mechanics


def test_a_bed_at_rest_stays_at_rest_and_keeps_its_material():
    """300 steps (0.07 s) with the rotor still: the bulk (nodes over half full, more than a
    cell from the rotor) stays below 1 cm/s (4.6 mm/s), the material is conserved to round-off, and none
    enters the blades' cells. Nodes on a blade's edges take the SDF's bisector normal and keep
    a velocity into one face after node contact (~2 cm/s here, the nodes next to them ~1 cm/s:
    a known defect, bounded here); before ``contact.face_contact`` held the remap's face
    velocities out of the blades, that carried 0.27 % of the bed into them in these steps."""
    params = jg.Params(E=1e5, rho=1500.0, phi=15.0, psi=0.1, rpm=0.0)
    scene = jg.scenes.bladed_mixer(**SMALL, params=params)
    run, mech = _run(scene, params, 300)
    mass = np.asarray(nodal_mass(mech.m, params.rho, scene.grid))
    speed = np.linalg.norm(np.asarray(mech.vel), axis=-1)
    rotor = scene.motion.bodies[2]
    near = np.asarray(rotor.distance(scene.grid.nodes(np.float64), 0.0, params)) <= scene.grid.dx
    bulk = mass > 0.5 * mass.max()
    assert speed[bulk & ~near].max() < 1e-2 and speed[mass > 0.1 * mass.max()].max() < 3e-2  # m/s
    m0, m1 = float(jnp.sum(run.mechanics.m[0])), float(jnp.sum(mech.m))
    assert abs(m1 - m0) <= 1e-12 * m0
    x, y, z = (np.asarray(a) for a in scene.grid.cell_centers(np.float64))
    r = np.hypot(x, y)
    blade = (np.abs(y) < 0.005) & (r >= 0.008) & (r < 0.045) & (z < 0.02)  # cells inside the still blades
    assert blade.sum() == 2 * 2 * 7 * 4 and float(jnp.sum(run.evf[0][blade])) == 0.0
    assert float(jnp.sum(run.evf[-1][blade])) == 0.0


def test_turning_blades_heap_the_bed_ahead_and_feel_its_resistance():
    """At 2 rad/s for 0.2 s (23 deg), in the frame of the blade at azimuth 0: the bed ahead of a
    blade (its leading face, +y side) stands higher than behind it, the material there moves
    forward, and the torque on the rotor about +z is negative (the drive does the work)."""
    params = jg.Params(E=1e5, rho=1500.0, phi=25.0, psi=0.1, rpm=120.0 / (2 * math.pi))
    scene = jg.scenes.bladed_mixer(**SMALL, params=params)
    steps = int(round(0.2 / scene.dt))
    run, mech = _run(scene, params, steps)
    grid, t = scene.grid, float(run.t[-1])
    turned = 2.0 * t  # rad
    xc, yc, _ = (np.asarray(a) for a in grid.cell_centers(np.float64))
    r = np.hypot(xc, yc)[..., 0]
    rel = (np.arctan2(yc, xc)[..., 0] - turned + np.pi) % (2 * np.pi) - np.pi  # azimuth from blade 0
    depth = np.asarray(run.evf[-1]).sum(axis=2) * grid.dx  # bed height per column [m]
    ring = (r > 0.02) & (r < 0.04)
    ahead = ring & (rel > 0.12) & (rel < 0.5)
    behind = ring & (rel < -0.12) & (rel > -0.5)
    assert depth[ahead].mean() > 0.02 + 0.1 * grid.dx > depth[behind].mean()
    v = np.asarray(mech.vel)
    vn = 0.125 * sum(v[i:i + grid.shape[0], j:j + grid.shape[1], k:k + grid.shape[2]]
                     for i in (0, 1) for j in (0, 1) for k in (0, 1))  # cell means
    th = np.arctan2(yc, xc)
    v_t = -np.sin(th) * vn[..., 0] + np.cos(th) * vn[..., 1]
    front = np.broadcast_to(ahead[..., None], v_t.shape) & (np.asarray(run.evf[-1]) > 0.5)
    assert v_t[front].mean() > 0.1 * 2.0 * 0.03  # moving forward at > 10 % of the blade speed there
    assert float(mech.torque[2]) < 0


def test_mixed_and_random_colourings():
    """"mixed": c = 1/2 in every bed cell; "random": 1/2 plus noise within RANDOM_NOISE, the same
    for the same seed and another for another seed."""
    from jaxgran.setup.initial import RANDOM_NOISE

    params = jg.Params()
    _, mixed = setup(jg.scenes.bladed_mixer(**SMALL, split="mixed"), params)
    bed = np.asarray(mixed.evf) > 0
    np.testing.assert_array_equal(np.asarray(mixed.conc[0])[bed], 0.5)
    c = [np.asarray(setup(jg.scenes.bladed_mixer(**SMALL, split="random", seed=s), params)[1].conc[0])[bed]
         for s in (0, 0, 1)]
    assert np.abs(c[0] - 0.5).max() <= RANDOM_NOISE and np.std(c[0]) > 0.5 * RANDOM_NOISE / math.sqrt(3)
    np.testing.assert_array_equal(c[0], c[1])
    assert np.abs(c[0] - c[2]).max() > 0.5 * RANDOM_NOISE


def test_percolation_in_the_stirred_bed_sinks_the_small_species():
    """C7 in brief: a well-mixed bed stirred at 2 rad/s for 0.15 s with percolation (l_seg = 2 mm,
    chi = 0.1): the small species' centre of mass (conc[0]) drops below the large one's (by 0.5 mm
    in a one-off run), the species amounts (cell mass times c, rotor cells included) stay conserved to
    round-off."""
    params = jg.Params(E=1e5, rho=1500.0, phi=25.0, psi=0.1, rpm=120.0 / (2 * math.pi), chi=0.1, d_p=1e-3,
                       l_seg=2e-3)
    scene = jg.scenes.bladed_mixer(**SMALL, params=params, split="random",
                                   effects=("mechanics", "convection", "diffusion", "percolation"))
    run = jg.simulate_pure(scene, params, 0.15, 0.15)
    z = np.asarray(scene.grid.cell_centers(np.float64)[2])

    def heights(k):
        m, c = np.asarray(run.mechanics.m[k], np.float64), np.asarray(run.conc[k][0])
        return (m * c * z).sum() / (m * c).sum(), (m * (1 - c) * z).sum() / (m * (1 - c)).sum(), (m * c).sum()

    (s0, l0, a0), (s1, l1, a1) = heights(0), heights(-1)
    assert abs(s0 - l0) < 2e-4  # m: mixed at the start
    assert l1 - s1 > 1e-4 + (l0 - s0)  # the small species below the large one
    assert abs(a1 - a0) <= 1e-12 * a0
