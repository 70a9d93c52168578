"""The axial problem of a long drum (VALIDATION C3, ``jg.scenes.axial_drum`` and
``jaxgran.analysis.axial``): what it compiles, the step's erfc answer at second order in dx,
the bed-mean shear rate as D_F V_F / V, and its input checks."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from jaxpr_names import name_stacks

import jaxgran as jg
from jaxgran.analysis import axial

D, CHI, D_P, T = 2e-6, 0.15, 2e-3, 100.0  # [m^2/s], [-], [m], [s]
PARAMS = jg.Params(chi=CHI, d_p=D_P, shear_rate=D / (CHI * D_P**2))


def test_the_axial_drum_compiles_only_diffusion():
    scene = jg.scenes.axial_drum(dx=4e-3)
    assert scene.effects == ("diffusion",) and scene.grid.dim == 1
    jaxpr = jax.make_jaxpr(lambda p: jg.simulate_pure(scene, p, 2 * scene.dt, scene.dt))(PARAMS)
    names = " ".join(name_stacks(jaxpr.jaxpr))
    assert "diffusion" in names
    for other in ("convection", "advection", "percolation", "cahn_hilliard", "lagrangian", "remap"):
        assert other not in names, other


def test_a_step_spreads_as_erfc_at_second_order_and_gives_its_diffusivity_back():
    errors = []
    for dx in (4e-3, 2e-3, 1e-3):
        scene = jg.scenes.axial_drum(length=0.2, dx=dx, dt=0.01, precision="float64")
        traj = jg.simulate(scene, PARAMS, T, T, progress=False)
        z = np.asarray(scene.grid.axis_coords(0, "cell"))
        c = np.asarray(traj.conc[-1][0])
        errors.append(np.abs(c - np.asarray(axial.step_profile(z, T, D))).max())
        assert abs(c.sum() * dx - 0.1) <= 1e-12  # the colour is conserved (c = 1 on z < 0 at t = 0)
        assert abs(axial.profile_diffusivity(c, dx, T) / D - 1) < 1e-3
    orders = np.log2(np.asarray(errors[:-1]) / np.asarray(errors[1:]))
    assert np.all(orders > 1.9), (errors, orders)


def test_the_bed_mean_shear_rate_is_the_layer_rate_times_its_share():
    """A bed of 100 cells, 30 of them flowing at 12 1/s, the rest still, and empty cells around:
    the bed mean is 12 x 0.3, and layer_share splits it back."""
    g = np.zeros(200)
    evf = np.zeros(200)
    evf[:100] = 1.0
    g[:30] = 12.0
    g[150:] = 50.0  # shear where there is no material counts for nothing
    assert abs(float(axial.axial_shear_rate(g, evf)) - 3.6) < 1e-12
    rate, share = axial.layer_share(g, evf)
    assert abs(rate - 12.0) < 1e-12 and abs(share - 0.3) < 1e-12


@pytest.mark.parametrize("kw, field", [({"length": -0.1}, "length"), ({"dx": 0.05}, "dx"),
                                       ({"split_at": 0.2}, "split_at")])
def test_bad_axial_drums_are_refused(kw, field):
    with pytest.raises(jg.ParameterError, match=field):
        jg.scenes.axial_drum(**kw)
