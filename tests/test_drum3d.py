"""The 3D flow drum between end walls (``jg.scenes.drum(length=...)``, ``Params.mu_end``)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.mechanics.lagrangian import nodal_mass

KW = dict(diameter=0.07, dx=5e-3, effects=("mechanics", "convection"), precision="float64",
          params=jg.Params(E=1e5))
STEPS = 300


def _final(scene, params):
    t_end = STEPS * scene.dt
    return jg.simulate_pure(scene, params, t_end, t_end).final


@pytest.fixture(scope="module")
def runs():
    flat = jg.scenes.drum(**KW)
    drum3d = jg.scenes.drum(length=0.02, **KW)
    p = jg.Params(E=1e5, rpm=30.0)
    ends = [_final(drum3d, p.replace(mu_end=mu)) for mu in (0.0, 0.6)]
    return flat, drum3d, _final(flat, p), *ends


def test_frictionless_end_walls_give_the_quasi_2d_drum(runs):
    """With mu_end = 0 the 3D bed flows as the quasi-2D one in every node plane (the flow is
    plane strain, which the 2D drum assumes): 1e-4 of the top speed after 300 steps on the
    nodes holding over 1 % of the fullest node's mass (measured 5.1e-5; the hourglass
    control's 3D coefficient is what makes this hold), no axial velocity beyond 1e-4 of it
    (measured 1.4e-5; ``experiments/b1e_end_walls.py --check-only`` prints both)."""
    flat, drum3d, f2, f3, _ = runs
    v2, v3 = np.asarray(f2.mechanics.vel), np.asarray(f3.mechanics.vel)
    m2 = np.asarray(nodal_mass(f2.mechanics.m, 930.0, flat.grid))
    m3 = np.asarray(nodal_mass(f3.mechanics.m, 930.0, drum3d.grid))
    heavy, heavy3 = m2 > 1e-2 * m2.max(), m3 > 1e-2 * m3.max()
    top = np.abs(v2[heavy]).max()
    assert top > 0.05
    for k in range(v3.shape[2]):
        np.testing.assert_allclose(v3[:, :, k, :2][heavy], v2[heavy], rtol=0, atol=1e-4 * top)
    assert np.abs(v3[..., 2][heavy3]).max() < 1e-4 * top
    np.testing.assert_allclose(float(jnp.sum(f3.mechanics.m)), float(jnp.sum(drum3d.initial.state(
        jg.Params(), drum3d.grid, None, jnp.float64).evf)), rtol=1e-12)


def test_end_wall_friction_drags_the_bed_near_the_ends(runs):
    """mu_end = 0.6: the end walls turn with the drum and their friction changes the flow most
    in the end planes (on the nodes holding over 1 % of the fullest node's mass: 0.018 m/s
    there, 0.002 in the middle of this four-cell drum after 300 steps); the end planes stay
    mirror images of each other (the drum is symmetric about its middle; 1e-8 m/s apart, the
    remap's alternating sweep order)."""
    flat, drum3d, f2, f3, f3f = runs
    v0, v = np.asarray(f3.mechanics.vel), np.asarray(f3f.mechanics.vel)
    m = np.asarray(nodal_mass(f3f.mechanics.m, 930.0, drum3d.grid))
    heavy = (m > 1e-2 * m.max()).all(axis=2)
    change = [np.abs(v[:, :, k] - v0[:, :, k])[heavy].max() for k in range(v.shape[2])]
    assert change[0] > 3 * change[2] and change[0] > 1e-2, change
    np.testing.assert_allclose(v[:, :, 0, :2][heavy], v[:, :, -1, :2][heavy], rtol=0, atol=1e-6)


def test_3d_drum_inputs_refused_by_name():
    with pytest.raises(jg.ParameterError, match="length"):
        jg.scenes.drum(length=0.0123, **KW)  # not a whole number of cells
    with pytest.raises(jg.ParameterError, match="length"):
        jg.scenes.drum(length=0.02, shape="square", **KW)
    with pytest.raises(jg.ParameterError, match="mu_end"):
        jg.Params(mu_end=-0.1)
    with pytest.raises(jg.ParameterError, match="friction"):
        jg.geometry.rigid.MovingBody(None, jg.geometry.rigid.RigidMotion((0.0, 0.0)), friction="phi")
    from jaxgran.mechanics.granular import GranularMechanics

    with pytest.raises(jg.ParameterError, match="gravity"):  # checked before end_wall_axes reads it
        GranularMechanics(gravity=9.81, end_wall_axes=(2,))
    with pytest.raises(jg.ParameterError, match="end_wall_axes"):
        GranularMechanics(gravity=(0.0, -9.81), end_wall_axes=(2,))


def test_axial_split_colours_the_near_half_of_the_drum_and_needs_3d():
    """``split="axial"`` (C3's colour step): c = 1 in the planes z < length / 2, 0 beyond, the
    same over every cross-section; a quasi-2D drum refuses it by name."""
    scene = jg.scenes.drum(length=0.03, split="axial", **KW)
    _, state = jg.run.driver.setup(scene, jg.Params(E=1e5))
    c, evf = np.asarray(state.conc[0]), np.asarray(state.evf)
    bed = evf > 0
    np.testing.assert_allclose(c[..., :3][bed[..., :3]], 1.0, atol=1e-12)
    np.testing.assert_allclose(c[..., 3:][bed[..., 3:]], 0.0, atol=1e-12)
    with pytest.raises(jg.ParameterError, match="split = 'axial'.*3D drum"):
        jg.scenes.drum(split="axial", **KW)
    with pytest.raises(jg.ParameterError, match="split = 'axial'.*3D drum"):
        jg.scenes.prescribed_drum(split="axial")
