"""The flow solver's remap every k steps (GranularMechanics.remap_every): refusals, the pending
motion is the summed face displacement and the remap moves by exactly it, conservation and the
save-time flush, the k -> 1 limit (first order in the lag), the Courant guard, derivatives and
vmap through it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flow_checks import assert_conserved_and_bounded

import jaxgran as jg
from jaxgran.core.errors import InstabilityError, ParameterError
from jaxgran.mechanics.eulerian import remap_step
from jaxgran.mechanics.granular import GranularMechanics
from jaxgran.mechanics.lagrangian import stable_dt
from jaxgran.run.driver import setup

DX = 5e-3
E = 1e5
PARAMS = jg.Params(E=E, rpm=15.0, phi=25.0, chi=0.1)


def _drum(k: int, **motion):
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, DX, 0.5))
    scene = jg.scenes.drum(dx=DX, effects=("mechanics", "convection", "diffusion"), dt=dt,
                           precision="float64", remap_every=k)
    return dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, **motion))


@pytest.mark.parametrize("bad", [0, 65, 1.5, True, "4", None])
def test_refuses_a_remap_interval_outside_1_to_64_steps(bad):
    with pytest.raises(ParameterError, match="remap_every"):
        GranularMechanics(remap_every=bad)
    if bad is not None:  # the drum's None is its default, 1 (or a preset's)
        with pytest.raises(ParameterError, match="remap_every"):
            jg.scenes.drum(remap_every=bad)


def test_pending_motion_is_the_summed_face_displacement_and_the_remap_moves_by_it():
    """Step by hand with k = 4 from the set-up state: for three steps the material stays put
    and the pending displacement is the sum of the steps' face velocities times dt (to
    round-off); the fourth step's material is the remap of the initial material by that sum plus the
    fourth step's, exactly, and nothing is pending after it."""
    scene = _drum(4)
    motion, grid, dt = scene.motion, scene.grid, scene.dt
    kin, state = setup(scene, PARAMS)
    params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), PARAMS)
    advance = jax.jit(lambda s, k: motion.advance(s, params, k, grid, dt))
    advect = jax.jit(lambda s, k: motion.advect(s, params, k, grid, dt, scene.scheme))
    m0, vel_before = state.mechanics.m, None
    total = [jnp.zeros(grid.face_shape(a)) for a in range(grid.dim)]
    for n in range(4):
        state, kin = advance(state, kin)
        total = [t + u * dt for t, u in zip(total, kin.face_vel)]
        vel_before = state.mechanics.vel
        state, ratio = advect(state, kin)
        pending = state.mechanics.remap
        if n < 3:
            np.testing.assert_array_equal(np.asarray(state.mechanics.m), np.asarray(m0))
            for d, t in zip(pending.disp, total):  # to round-off (XLA may fuse a multiply-add)
                np.testing.assert_allclose(np.asarray(d), np.asarray(t), rtol=1e-14, atol=1e-22)
            assert int(pending.steps) == n + 1
            np.testing.assert_allclose(float(pending.time), (n + 1) * dt, rtol=1e-14)
    assert int(pending.steps) == 0
    assert all(float(jnp.abs(d).max()) == 0.0 for d in pending.disp)
    span = 4 * dt
    fields = jnp.concatenate([state.conc[:0], jnp.zeros((5,) + grid.shape)])  # m does not see them
    _, m_expect, _, _ = remap_step(vel_before, m0, fields, grid, span, params.rho, 0,
                                   limiter=scene.scheme.limiter, field_limiter=motion.field_limiter,
                                   thinc=scene.scheme.thinc, face_u=[t / span for t in total])
    np.testing.assert_allclose(np.asarray(state.mechanics.m), np.asarray(m_expect), rtol=0, atol=1e-15)
    assert float(jnp.abs(state.mechanics.m - m0).max()) > 1e-6  # it did move
    cr = max(float(jnp.abs(t).max()) for t in total) / (grid.dx * scene.scheme.cfl)
    np.testing.assert_allclose(float(ratio), cr, rtol=1e-12)


def test_conserves_material_and_species_and_flushes_at_every_save(tmp_path):
    """1000 coupled steps of the spinning-up drum at k = 4 in saves of 250 steps (not a multiple
    of 4, so every save flushes a part interval): material and species to 1e-12 relative,
    0 <= c <= 1, nothing pending at the end; and the run resumed from its file after two saves
    ends bit-identical to the uninterrupted one."""
    scene = _drum(4)
    t_end = 1000 * scene.dt
    traj = jg.simulate(scene, PARAMS, t_end, t_end / 4, progress=False)
    assert_conserved_and_bounded(traj, c_tol=0.0)  # c exactly in [0, 1]
    final = traj.final.mechanics.remap
    assert int(final.steps) == 0 and float(final.time) == 0.0
    out = str(tmp_path / "k4.h5")
    jg.simulate(scene, PARAMS, t_end / 2, t_end / 4, progress=False, out=out)
    resumed = jg.simulate(scene, PARAMS, t_end, t_end / 4, progress=False, out=out, resume=True)
    for name in ("m", "vel", "stress"):
        np.testing.assert_array_equal(np.asarray(getattr(resumed.mechanics, name)),
                                      np.asarray(getattr(traj.mechanics, name)))
    np.testing.assert_array_equal(np.asarray(resumed.conc), np.asarray(traj.conc))


def test_the_lag_is_first_order_in_k():
    """The same 1200 steps (the bed spinning up) with k = 1, 2, 4, 8: the material's RMS
    difference from k = 1 grows as the lag k - 1 steps (ratios 3 and 7/3, within 25 %), and
    k = 2 stays within 3 % of what the flow changed. (The nodal velocities differ more
    erratically: the elastic ringing's phase, 10-35 % of their RMS at the end, not a trend.)"""
    t_end = 1200 * _drum(1).dt
    final = {k: np.asarray(jg.simulate(_drum(k), PARAMS, t_end, t_end, progress=False).mechanics.m)
             for k in (1, 2, 4, 8)}
    changed = np.abs(final[1][-1] - final[1][0]).max()
    diff = {k: float(np.sqrt(np.mean((m[-1] - final[1][-1]) ** 2))) for k, m in final.items() if k > 1}
    assert np.abs(final[2][-1] - final[1][-1]).max() <= 0.03 * changed
    for lo, hi in ((2, 4), (4, 8)):
        lag = (hi - 1) / (lo - 1)
        assert 0.75 * lag <= diff[hi] / diff[lo] <= 1.25 * lag, diff


def test_a_remap_interval_past_the_courant_limit_at_the_walls_is_refused_before_compiling():
    """A fast shear cell (plates at 0.66 m/s, dx 1 mm, E 1e6: Courant ~0.008 per step) with
    k = 64 would sum ~0.5 of a cell per remap at the plates, past Scheme.cfl = 0.25: refused
    before compiling, naming remap_every and the largest k allowed (32); k = 8 runs."""
    params = jg.Params(E=1e6, phi=25.0)
    scene = jg.scenes.shear_cell(effects=("mechanics", "convection"), params=params, precision="float64")
    fast = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, remap_every=64))
    with pytest.raises(ParameterError, match=r"remap_every = 64.*remap_every <= 32: .*scheme.cfl = 0.25"):
        jg.simulate(fast, params, 2000 * scene.dt, 500 * scene.dt, progress=False)
    ok = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, remap_every=8))
    traj = jg.simulate(ok, params, 500 * scene.dt, 500 * scene.dt, progress=False)
    assert np.isfinite(np.asarray(traj.mechanics.vel)).all()


def test_a_remap_interval_past_the_courant_limit_in_the_flow_stops_the_run_by_name():
    """A collapsing column has no moving wall to refuse it by, but its front runs at ~0.5 m/s:
    with k = 64 (dx 4 mm, E 1e6: ~0.45 of a cell per remap at that speed) the driver stops the
    run at the save where the summed Courant number passed Scheme.cfl and names remap_every."""
    scene = jg.scenes.column_collapse(width=0.02, height=0.04, length=0.1, dx=4e-3, precision="float64")
    fast = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, remap_every=64))
    with pytest.raises(InstabilityError, match="remap_every"):
        jg.simulate(fast, jg.Params(phi=25.0), 0.15, 0.025, progress=False)


@pytest.mark.heavy
def test_gradient_and_vmap_through_a_remap_every_4_steps():
    """d(sum of the final x-velocity)/d(phi) through 400 steps at k = 4 against central
    differences of step 1e-4 deg (2e-4 relative; k = 1 agrees as closely, and a step of 1e-3
    leaves both ~1e-3 off, the difference quotient's own curvature error), and a vmap over
    two phi equals the two runs."""
    scene = _drum(4)
    t_end = 400 * scene.dt

    def out(phi):
        traj = jg.simulate_pure(scene, PARAMS.replace(phi=phi), t_end, t_end)
        return jnp.sum(traj.mechanics.vel[-1][..., 0])

    g = float(jax.jit(jax.grad(out))(jnp.float64(25.0)))
    h = 1e-4
    fd = (float(out(25.0 + h)) - float(out(25.0 - h))) / (2 * h)
    assert np.isfinite(g) and abs(g) > 0
    np.testing.assert_allclose(g, fd, rtol=2e-4)
    both = jax.jit(jax.vmap(out))(jnp.array([24.0, 26.0]))
    np.testing.assert_allclose(np.asarray(both), [float(out(24.0)), float(out(26.0))], rtol=1e-10)
