"""The planar Couette shear cell (VALIDATION B5, ``jg.scenes.shear_cell``): what it compiles, that
the moving plate drags the layer without letting it through, and its input checks."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from jaxpr_names import name_stacks

import jaxgran as jg

PARAMS = jg.Params(E=1e5, rho=930.0, chi=0.1, d_p=2e-3, phi=25.0)


# the name each transport operator leaves in the jaxpr's name stacks (the flow's convection is
# the mechanics remap, ``remap_step``)
MARKERS = {"convection": "remap_step", "diffusion": "diffusion", "percolation": "percolation",
           "cahn_hilliard": "cahn_hilliard"}


def _traced(scene):
    jaxpr = jax.make_jaxpr(lambda p: jg.simulate_pure(scene, p, 2 * scene.dt, scene.dt))(PARAMS)
    names = " ".join(name_stacks(jaxpr.jaxpr))
    return {op for op, marker in MARKERS.items() if marker in names}


def test_the_shear_cell_compiles_only_its_effects():
    full = jg.scenes.shear_cell(dx=2e-3, params=PARAMS)
    assert full.effects == ("mechanics", "convection", "diffusion")
    assert _traced(full) == {"convection", "diffusion"}
    bare = jg.scenes.shear_cell(dx=2e-3, params=PARAMS, effects=("mechanics", "convection"))
    assert _traced(bare) == {"convection"}


def test_the_moving_plate_drags_the_layer_and_nothing_leaks():
    """Bottom plate at 0.66 m/s, 600 flow steps (45 ms) from rest (float64, 2 mm cells,
    Mohr-Coulomb): the friction the plate transmits drags the whole layer along +x, faster at
    the bottom than at the top and slower than the plate (it is still spinning up); material
    stays between the plates and is conserved, colours stay bounded and conserved."""
    speed = 0.66
    scene = jg.scenes.shear_cell(dx=2e-3, wall_speed=speed, params=PARAMS, precision="float64")
    traj = jg.simulate_pure(scene, PARAMS, 600 * scene.dt, 300 * scene.dt)
    m = np.asarray(traj.mechanics.m)
    assert abs(m[-1].sum() / m[0].sum() - 1) <= 1e-12
    species = (np.asarray(traj.conc)[:, 0] * m).sum((1, 2))
    assert abs(species[-1] / species[0] - 1) <= 1e-12
    c = np.asarray(traj.conc)[-1, 0]
    assert c.min() >= -1e-12 and c.max() <= 1 + 1e-12
    y = np.asarray(scene.grid.axis_coords(1, "cell"))
    outside = (y < -0.5 * scene.grid.dx) | (y > 0.02 + 0.5 * scene.grid.dx)
    assert m[-1][:, outside].max() <= 1e-3  # nothing gets past the plates
    u = np.asarray(traj.mechanics.vel)[-1, :, :, 0].mean(axis=0)  # nodal u_x averaged along x
    yn = np.asarray(scene.grid.axis_coords(1, "node"))
    near_bottom = u[np.argmin(np.abs(yn - 2e-3))]
    near_top = u[np.argmin(np.abs(yn - 0.018))]
    assert 0.0 < near_top < near_bottom < speed


def test_the_plates_hold_the_confining_pressure():
    """The layer starts at its at-rest stress plus the isotropic ``pressure``, and the rigid
    plates keep it compressed (mean normal stress after 300 steps within 5 % of the start)."""
    scene = jg.scenes.shear_cell(dx=2e-3, pressure=2e3, params=PARAMS, precision="float64")
    traj = jg.simulate_pure(scene, PARAMS, 300 * scene.dt, 300 * scene.dt)
    stress = np.asarray(traj.mechanics.stress)
    m = np.asarray(traj.mechanics.m)
    full = m[0] > 0.99
    p0 = -stress[0][full][:, :3].mean(-1)
    p1 = -stress[-1][full][:, :3].mean(-1)
    depth_head = 930.0 * 9.81 * 0.02  # [Pa], the most gravity adds
    assert p0.min() >= 2e3 and p0.max() <= 2e3 + depth_head
    assert abs(p1.mean() / p0.mean() - 1) <= 0.05


@pytest.mark.parametrize("kw, field", [({"wall_speed": 0.0}, "wall_speed"), ({"dx": 0.004}, "dx"),
                                        ({"height": -0.02}, "height"), ({"pressure": -1.0}, "pressure")])
def test_bad_shear_cells_are_refused(kw, field):
    with pytest.raises(jg.ParameterError, match=field):
        jg.scenes.shear_cell(**kw)


def test_a_plate_faster_than_the_scaled_stiffness_carries_is_refused_before_running():
    """A plate above half the P-wave speed (6.0 m/s at E = 1e5 Pa) would stop the run at its first
    save; it is refused up front, naming the body speed and the limit."""
    scene = jg.scenes.shear_cell(dx=2e-3, wall_speed=10.0, params=PARAMS)
    with pytest.raises(jg.ParameterError, match=r"body speed = '10 m/s' is not allowed: need .* <= 6.0"):
        jg.simulate(scene, PARAMS, 10 * scene.dt, 5 * scene.dt, progress=False)
