"""The sub-cycled concentration transport of GranularMechanics (conc_transport="subcycled"):
the accumulated-flux sweeps on their own, and in the coupled drum: species conserved, bounds
without clipping, uniform stays uniform, the k = 1 limit and gradients through it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flow_checks import assert_conserved_and_bounded

import jaxgran as jg
from jaxgran.core import stencils
from jaxgran.mechanics.lagrangian import stable_dt
from jaxgran.run.driver import setup
from jaxgran.transport import advection

DX = 5e-3
E = 1e5


def _drum(**motion):
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, DX, 0.5))
    scene = jg.scenes.drum(dx=DX, effects=("mechanics", "convection", "diffusion"), dt=dt,
                           precision="float64")
    return dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, **motion))


def _fluxes(m, grid, key, courant):
    """Material fluxes of one upwind sweep per axis with random face Courant numbers up to
    ``courant`` (zero on the walls)."""
    out = []
    for a in range(grid.dim):
        key, sub = jax.random.split(key)
        cr = courant * jax.random.uniform(sub, grid.face_shape(a), minval=-1.0, maxval=1.0)
        cr = cr * stencils.wall_mask(grid, a, m.dtype)
        lo, hi = stencils.face_neighbours(m, grid, a)
        out.append(cr * jnp.where(cr >= 0, lo, hi))
    return tuple(out)


@pytest.mark.parametrize("limiter", ["vanleer", "mc", "superbee"])
def test_flux_sweeps_conserve_and_stay_bounded(limiter):
    """Random material (empty cells included), random sharp concentrations, random fluxes with
    material Courant number <= 1: species to 1e-12 relative, c in [0, 1] with no clipping, and
    the material after the sweeps is m - div(fluxes)."""
    grid = jg.Grid((14, 11), 1e-3)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(3), 3)
    m = jnp.where(jax.random.uniform(k1, grid.shape) < 0.2, 0.0, jax.random.uniform(k2, grid.shape))
    c = (jax.random.uniform(k3, (2,) + grid.shape) < 0.5).astype(jnp.float64)
    fluxes = _fluxes(m, grid, jax.random.PRNGKey(4), 0.2)
    for parity in (0, 1):
        r = float(advection.outflow_ratio(m, fluxes, grid, parity))
        assert r <= 1.0
        m_new, c_new = advection.flux_sweeps(m, c, fluxes, grid, parity, limiter)
        expect = m - sum(stencils.divergence(f, grid, a) for a, f in enumerate(fluxes))
        np.testing.assert_allclose(np.asarray(m_new), np.asarray(expect), atol=1e-15)
        before, after = np.asarray((m * c).sum((1, 2))), np.asarray((m_new * c_new).sum((1, 2)))
        assert np.max(np.abs(after / before - 1)) <= 1e-12
        assert float(c_new.min()) >= 0.0 and float(c_new.max()) <= 1.0
        uniform = advection.flux_sweeps(m, jnp.full_like(c, 0.37), fluxes, grid, parity, limiter)[1]
        np.testing.assert_allclose(np.asarray(uniform), 0.37, rtol=1e-14)


def test_spinning_drum_conserves_species_and_keeps_c_bounded():
    """3000 steps of the coupled drum from rest (it spins up and the bed starts to roll) with
    diffusion: material and species to 1e-12 relative at every save, 0 <= c <= 1, uniform c
    stays uniform, and the concentrations moved far less often than every step."""
    scene = _drum(conc_transport="subcycled")
    params = jg.Params(E=E, rpm=15.0, phi=25.0, chi=0.1)
    t_end = 3000 * scene.dt
    traj = jg.simulate(scene, params, t_end, t_end / 3, progress=False)
    assert_conserved_and_bounded(traj, c_tol=0.0)  # c exactly in [0, 1]
    moves = int(traj.final.mechanics.conc_moves)
    assert 0 < moves < int(traj.final.step) / 3

    _, s0 = setup(scene, params)
    flat = dataclasses.replace(s0, conc=jnp.full_like(s0.conc, 0.3))
    out = jg.simulate(scene, params, t_end / 3, t_end / 3, progress=False, initial_state=flat)
    np.testing.assert_allclose(np.asarray(out.conc), 0.3, rtol=1e-13)


@pytest.mark.heavy
def test_moving_every_step_is_the_every_step_remap_to_first_order_in_the_courant_number():
    """With conc_courant so small that the concentrations move in every step (k = 1), the
    sub-cycled transport sweeps each step's own fluxes in the remap's order from the remap's
    amounts: it differs from the every-step remap only in the face value's ``(1 - nu) / 2``
    factor, nu the material Courant number |F| / m_up instead of the velocity one |u| dt / dx
    (the fluxes are all it keeps), an O(1e-3) relative change of each face value at the
    elastic step. So after 1500 steps the two agree to a small fraction of what changed."""
    params = jg.Params(E=E, rpm=15.0, phi=25.0)
    t_end = 1500 * _drum().dt
    every = jg.simulate(_drum(field_limiter="mc"), params, t_end, t_end, progress=False)
    scene = _drum(field_limiter="mc", conc_transport="subcycled", conc_courant=1e-30, conc_limiter="mc")
    sub = jg.simulate(scene, params, t_end, t_end, progress=False)
    assert int(sub.final.mechanics.conc_moves) >= int(sub.final.step)  # moved every step
    # the same mechanics (to round-off: XLA fuses the remap of fewer fields differently)
    np.testing.assert_allclose(np.asarray(sub.mechanics.m), np.asarray(every.mechanics.m), atol=1e-13)
    c0, ce, cs = (np.asarray(x) for x in (every.conc[0], every.conc[-1], sub.conc[-1]))
    changed = np.abs(ce - c0).max()
    assert changed > 0.1
    assert np.abs(cs - ce).max() <= 0.02 * changed


@pytest.mark.heavy
def test_grad_of_segregation_index_wrt_chi_and_l_seg_matches_central_differences():
    """experiments/g2_transport_gradients.py (a), the calibration parameters of the Eulerian
    transport: d(final segregation index)/d(chi) and d/d(l_seg) by jax.grad through 2000
    sub-cycled coupled steps of a random bidisperse drum (diffusion + percolation, float64)
    against central differences with steps h and h / 10: 1e-4 relative, on the flow scenes' THINC
    surface (l_seg's h is 1e-7: g2's docstring shows why larger steps straddle limiter kinks)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from g2_transport_gradients import subcycled_rows

    for r in subcycled_rows(2000):
        assert r["rel_h"] < 1e-4 and r["rel_h10"] < 1e-4, r


@pytest.mark.heavy
def test_grad_of_mixing_index_wrt_chi_and_phi_finite():
    """d(final mixing index)/d(chi) and d/d(phi) through 600 sub-cycled coupled steps: finite,
    and chi matters."""
    scene = _drum(conc_transport="subcycled")
    t_end = 600 * scene.dt

    def mixing(chi, phi):
        traj = jg.simulate_pure(scene, jg.Params(E=E, rpm=15.0, phi=phi, chi=chi, d_p=2e-3), t_end, t_end / 2)
        return jg.metrics.mixing_index(traj)[-1]

    g = jax.jit(jax.grad(mixing, argnums=(0, 1)))(0.1, 25.0)
    assert all(np.isfinite(float(x)) for x in g)
    assert float(g[0]) != 0.0
