"""The coupled flow solver (GranularMechanics + remap + transport) through the driver: conservation,
bounds, resume, input checks and the gradient of the surface angle with respect to phi."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest
from flow_checks import assert_conserved_and_bounded

import jaxgran as jg
from jaxgran import bed
from jaxgran.mechanics.granular import GranularMechanics
from jaxgran.mechanics.lagrangian import MECHANICS_FIELDS, stable_dt
from jaxgran.setup.scenes import Scene

DX = 5e-3


def _drum(E=1e6, effects=("mechanics", "convection", "diffusion")):
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, DX, 0.5))
    return jg.scenes.drum(dx=DX, effects=effects, dt=dt, precision="float64")


def test_mass_conserved_and_evf_bounded_over_1e4_steps():
    """Sum of rho m V and of the species conserved to round-off (1e-12 relative in float64),
    0 <= evf <= 1 + 1e-6, 0 <= c <= 1, through 1e4 flow steps of a spinning drum with
    diffusion."""
    scene = _drum()
    params = jg.Params(chi=0.1, rpm=15.0)
    t_end = 1e4 * scene.dt
    traj = jg.simulate(scene, params, t_end, t_end / 4, progress=False)
    assert int(traj.final.step) >= 10_000
    assert_conserved_and_bounded(traj)  # the wall has set the bed moving, too


def test_column_collapse_resumed_equals_uninterrupted(tmp_path):
    scene = jg.scenes.column_collapse(width=0.02, height=0.02, length=0.06, dx=4e-3, precision="float64")
    params = jg.Params(phi=25.0)
    full = jg.simulate(scene, params, 0.02, 0.005, progress=False)
    out = str(tmp_path / "col.h5")
    jg.simulate(scene, params, 0.01, 0.005, progress=False, out=out)
    resumed = jg.simulate(scene, params, 0.02, 0.005, progress=False, out=out, resume=True)
    np.testing.assert_array_equal(np.asarray(resumed.evf), np.asarray(full.evf))
    np.testing.assert_array_equal(np.asarray(resumed.mechanics.vel), np.asarray(full.mechanics.vel))
    np.testing.assert_array_equal(np.asarray(resumed.mechanics.stress), np.asarray(full.mechanics.stress))
    saved = jg.io.load(out)
    assert len(saved["t"]) == 5


def test_column_collapses_and_spreads():
    scene = jg.scenes.column_collapse(width=0.02, height=0.04, length=0.1, dx=4e-3, precision="float64")
    traj = jg.simulate(scene, jg.Params(phi=25.0), 0.1, 0.05, progress=False)
    h = np.asarray(bed.surface_height(traj.evf, scene.grid, scene.motion.solid(scene.grid)))
    assert h[-1, 0] < 0.9 * h[0, 0]  # the column has dropped
    assert bed.run_out(h[-1], scene.grid) > bed.run_out(h[0], scene.grid) + 0.005  # and spread


def test_flow_inputs_refused_before_compile():
    scene = _drum()
    with pytest.raises(jg.ParameterError, match="effects"):
        dataclasses.replace(scene, effects=("convection", "diffusion"))
    with pytest.raises(jg.ParameterError, match="'mechanics' first"):
        dataclasses.replace(scene, effects=("convection", "mechanics"))
    with pytest.raises(jg.ParameterError, match="gravity"):
        dataclasses.replace(scene, motion=GranularMechanics(gravity=(0.0, 0.0, -9.81)))
    with pytest.raises(jg.ParameterError, match="effects"):
        jg.scenes.prescribed_drum(effects=("mechanics", "convection"))
    with pytest.raises(jg.ParameterError, match="material"):
        GranularMechanics(material="clay")
    with pytest.raises(jg.ParameterError, match=r"dt <= .* mechanics step"):  # E = 1e7 needs a shorter step
        jg.simulate(scene, jg.Params(E=1e7), 10 * scene.dt, 10 * scene.dt, progress=False)


@pytest.mark.heavy
def test_grad_of_surface_angle_wrt_phi_matches_fd_through_2000_steps():
    """d(final surface angle)/d(phi) through 2000 flow steps of a drum at 30 rpm (the bed turns
    past its angle of repose and fails), jax.grad vs a central difference: within 5 %
    (measured 0.1 %)."""
    scene = _drum(E=1e5, effects=("mechanics", "convection"))
    solid = scene.motion.solid(scene.grid)
    t_end = 2000 * scene.dt

    def angle(phi):
        traj = jg.simulate_pure(scene, jg.Params(phi=phi, rpm=30.0, E=1e5), t_end, t_end / 4)
        return bed.repose_angle(traj.evf[-1], scene.grid, (-0.02125, 0.02625), solid)

    g = float(jax.jit(jax.grad(angle))(20.0))
    f = jax.jit(angle)
    h = 0.05
    fd = (float(f(20.0 + h)) - float(f(20.0 - h))) / (2 * h)
    assert np.isfinite(g) and abs(fd) > 0.1  # phi matters here
    assert abs(g - fd) <= 0.05 * abs(fd)


def test_3d_block_collapses_with_mass_conserved():
    """A 3D block (8 x 8 x 10 cells box, one axis periodic) slumps under gravity: mass to
    round-off, evf <= 1, finite fields, material moving down."""
    from jaxgran.geometry.shapes import Box
    from jaxgran.setup.initial import Region

    dx = 5e-3
    grid = jg.Grid((8, 4, 10), dx, periodic=(False, True, False))
    flow = GranularMechanics(gravity=(0.0, 0.0, -9.81), walls="stick")
    region = Region(Box((-1.0, -1.0, -1.0), (0.02, 1.0, 0.03)), split_axis=2, split_at=0.015)
    scene = Scene("block3d", grid, flow, region, ("mechanics", "convection"),
                  0.9 * float(stable_dt(1e6, 0.3, 930.0, dx, 0.5)), up_axis=2, precision="float64")
    traj = jg.simulate(scene, jg.Params(phi=20.0), 300 * scene.dt, 100 * scene.dt, progress=False)
    m = np.asarray(traj.mechanics.m).sum(axis=(1, 2, 3))
    assert np.max(np.abs(m / m[0] - 1)) < 1e-12
    assert np.asarray(traj.evf).max() <= 1 + 1e-6
    v = np.asarray(traj.mechanics.vel)
    assert np.isfinite(v).all() and np.asarray(traj.mechanics.stress).shape[-1] == 6
    assert v[-1, ..., 2].min() < -0.01  # slumping


def test_flow_series_read_back_from_hdf5(tmp_path):
    scene = jg.scenes.column_collapse(width=0.02, height=0.02, length=0.06, dx=4e-3, precision="float64")
    out = str(tmp_path / "c.h5")
    traj = jg.simulate(scene, jg.Params(), 0.01, 0.005, progress=False, out=out)
    run = jg.io.load(out, as_trajectory=True)
    for name in MECHANICS_FIELDS:
        np.testing.assert_array_equal(run.mechanics[name], np.asarray(getattr(traj.mechanics, name)))
    assert run.mechanics["torque"].shape == (3, 1)
    # a file written before the nonlocal material has no fluidity series: read as zero
    import h5py

    with h5py.File(out, "a") as f:
        del f["mechanics/fluidity"]
    old = jg.io.load(out, as_trajectory=True)
    assert old.mechanics["fluidity"].shape == run.mechanics["fluidity"].shape
    assert not np.any(old.mechanics["fluidity"])


def test_blow_up_of_the_flow_stops_with_field_and_node(tmp_path, monkeypatch):
    """A flow whose nodal speed runs away past half the wave speed stops the run with the step,
    time, field "vel" and the node; the good saves stay in the file."""
    from jaxgran.mechanics import granular

    good = granular.GranularMechanics.advance

    def runaway(self, state, params, kin, grid, dt):
        new, kin = good(self, state, params, kin, grid, dt)
        vel = jax.numpy.where(state.t > 0.006, 30.0, new.mechanics.vel)
        return dataclasses.replace(new, mechanics=dataclasses.replace(new.mechanics, vel=vel)), kin

    monkeypatch.setattr(granular.GranularMechanics, "advance", runaway)
    scene = jg.scenes.column_collapse(width=0.02, height=0.02, length=0.05, dx=5e-3, dt=1.9e-5,
                                      precision="float64")
    out = str(tmp_path / "bad.h5")
    with pytest.raises(jg.InstabilityError) as e:
        jg.simulate(scene, jg.Params(), 0.01, 0.002, progress=False, out=out, chunk_saves=5)
    assert e.value.field == "vel" and "node" in str(e.value)
    assert 0.006 < e.value.time <= 0.008 + 1e-9
    assert len(jg.io.load(out)["t"]) == 4  # t = 0 .. 0.006


@pytest.mark.heavy
def test_grad_wrt_rpm_finite_with_a_still_node_on_the_axis():
    """The drum axis node is empty and still (wall speed omega r = 0 there): the contact's
    tangential speed is 0 and its square root must not poison d/d(rpm) (it gave NaN)."""
    from jaxgran.fit import targets

    scene = _drum(E=1e5, effects=("mechanics", "convection"))
    dt = scene.dt

    def angle(rpm):
        traj = jg.simulate_pure(scene, jg.Params(E=1e5, rpm=rpm), 200 * dt, 100 * dt)
        return targets.surface_angle(traj)[-1]

    assert np.isfinite(float(jax.jit(jax.grad(angle))(15.0)))


def test_still_partly_filled_cells_keep_their_stress_over_1000_steps():
    """A box uniformly filled at m = 0.7 (partly filled, connected: above loose_fill) under a
    uniform compressive stress, no gravity, at rest: nothing moves, so after 1000 mechanics +
    remap steps the stored stress is what it was (to round-off). The old loose_fill rescaled the
    stress of cells below 0.5 by m / 0.5 on every remap, a decay that depended on the step
    count, hence on dt and E (its dt-independence is the next test)."""
    from jaxgran.run.step import compose
    from jaxgran.setup.initial import Uniform

    dx = 5e-3
    grid = jg.Grid((6, 5), dx)
    flow = GranularMechanics(gravity=(0.0, 0.0), walls="slip", geostatic=False)
    dt = 0.9 * float(stable_dt(1e6, 0.3, 930.0, dx, 0.5))
    scene = Scene("still_box", grid, flow, Uniform(), ("mechanics", "convection"), dt,
                  precision="float64")
    params = jg.Params(phi=25.0)
    kin = flow.kinematics(params, grid, np.float64)
    evf = jax.numpy.full(grid.shape, 0.7, np.float64)
    state = jg.State.create(evf, jax.numpy.full(grid.shape, 0.5, np.float64))
    fs = flow.initial(params, grid, state).mechanics
    sigma = jax.numpy.broadcast_to(jax.numpy.asarray([-200.0, -300.0, -250.0, 0.0]), fs.stress.shape)
    state = dataclasses.replace(state, mechanics=dataclasses.replace(fs, stress=sigma))
    step = compose(scene)
    body = lambda s, _: (step(s, params, kin, dt), None)  # noqa: E731
    run = jax.jit(lambda s: jax.lax.scan(body, s, None, length=1000)[0])
    out = run(state)
    assert int(out.step) == 1000
    np.testing.assert_allclose(np.asarray(out.mechanics.stress), np.asarray(sigma), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(np.asarray(out.mechanics.m), 0.7, rtol=1e-12)
    assert np.abs(np.asarray(out.mechanics.vel)).max() < 1e-12


def test_time_from_the_step_count_does_not_drift_in_float32():
    """t after 1e5 float32 steps of dt = 1e-4 s is (step) dt to one rounding, where t += dt
    drifts by ~1e-4 relative; a run started at t = 1 s keeps its offset (and the old drift)."""
    import jax.numpy as jnp

    from jaxgran.run.step import advance_time

    dt = 1e-4

    def run(t, n):
        def body(c, _):
            t, k = c
            return (advance_time(t, k, dt), k + 1), None
        return jax.lax.scan(body, (jnp.float32(t), jnp.int32(0)), None, length=n)[0][0]

    t = float(jax.jit(run, static_argnums=1)(0.0, 100_000))
    assert abs(t - 10.0) <= 2e-6
    naive = float(jax.lax.fori_loop(0, 100_000, lambda i, t: t + jnp.float32(dt), jnp.float32(0.0)))
    assert abs(naive - 10.0) > 1e-4  # what it replaces
    # off the step grid (started at t = 1 s) it falls back to t += dt, as before
    assert abs(float(jax.jit(run, static_argnums=1)(1.0, 10_000)) - 2.0) <= 1e-3
    # the flow step's remap relaxes a loose cell's stress at a rate: dt in one or ten pieces
    from jaxgran.mechanics.lagrangian import loose_relaxation

    m = jnp.asarray([0.1, 0.3, 0.5, 0.9])
    one = loose_relaxation(m, 1e-4, 10.0, 5e-3, 0.5)
    ten = loose_relaxation(m, 1e-5, 10.0, 5e-3, 0.5) ** 10
    np.testing.assert_allclose(np.asarray(one), np.asarray(ten), rtol=1e-6)
    assert float(one[2]) == 1.0 and float(one[3]) == 1.0


@pytest.mark.heavy
@pytest.mark.parametrize("precision", ["float32", pytest.param("float64", marks=pytest.mark.slow)])
def test_mu_i_drum_gradients_are_finite(precision):
    """A drum of the rate-dependent friction material "mu_i" spinning for 300 mechanics steps:
    finite, nonzero jax.grad of the final surface angle w.r.t. mu_s, mu_2, I_0 and the wall
    friction mu, in float32 (the default precision; float64 with -m slow); mass conserved to
    round-off."""
    scene = jg.scenes.drum(dx=5e-3, effects=("mechanics", "convection"), material="mu_i", precision=precision,
                           params=jg.Params(E=1e5))
    solid = scene.motion.solid(scene.grid)
    t_end = 300 * scene.dt
    base = jg.Params(E=1e5, rpm=30.0)

    def angle(x):
        p = base.replace(mu_s=x[0], mu_2=x[1], I_0=x[2], mu=x[3])
        traj = jg.simulate_pure(scene, p, t_end, t_end)
        return bed.repose_angle(traj.evf[-1], scene.grid, (-0.02125, 0.02625), solid), traj.mechanics.m

    dtype = np.float32 if precision == "float32" else np.float64
    x0 = np.asarray([base.mu_s, base.mu_2, base.I_0, base.mu], dtype)
    (value, m), g = jax.jit(jax.value_and_grad(angle, has_aux=True))(x0)
    assert np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(g))), g
    assert np.abs(np.asarray(g)).max() > 0
    m = np.asarray(m, float)
    assert abs(m[-1].sum() / m[0].sum() - 1) <= (1e-5 if precision == "float32" else 1e-12)


def test_drum_regression_band_at_5mm():
    """The drum40 set-up at dx = 5 mm, E = 1e5 Pa, phi = 25 deg, one revolution from rest
    (``python experiments/b1_convergence.py --quick``: 27.6 deg, 11.0 mm, 0.163 m/s, 0.98; with
    the superbee free surface before THINC it was 31.4 deg, 13.6 mm, 0.087 m/s, 0.91),
    measured as the DEM README defines it, stays inside bands of +-1 deg, +-15 % and +-0.05:
    a change of the flow solver that moves the drum beyond them must say so."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from b1_fidelity_probe import probe

    r = probe(5e-3, 1e5, 1.0, 25.0, 0.3)
    assert abs(r["angle_deg"] - 27.6) <= 1.0, r["angle_deg"]
    assert abs(r["layer_m"] / 11.0e-3 - 1) <= 0.15, r["layer_m"]
    assert abs(r["u_top_m_s"] / 0.163 - 1) <= 0.15, r["u_top_m_s"]
    assert abs(r["bed_rotation_ratio"] - 0.98) <= 0.05, r["bed_rotation_ratio"]
    assert r["mass_error"] <= 1e-12


@pytest.mark.heavy
def test_converged_drum_regression_band():
    """The converged setting (mu(I) with Jop et al.'s glass beads at dx = d_p = 2 mm, E = 1e5 Pa,
    2 revolutions from rest: the row of ``python experiments/b1_convergence.py --dx 2e-3 --E 1e5
    --E-coarsest --materials mu_i``, 27.0 deg, 10.7 mm, 0.177 m/s, bed ratio 1.00 with the THINC
    free surface (28.2, 11.9, 0.133, 0.96 before it), measured as the DEM README defines them)
    stays inside +-1 deg, +-15 % and +-0.05."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from b1_fidelity_probe import probe

    r = probe(2e-3, 1e5, 2.0, 25.0, 0.3, material="mu_i")
    assert abs(r["angle_deg"] - 27.0) <= 1.0, r["angle_deg"]
    assert abs(r["layer_m"] / 10.7e-3 - 1) <= 0.15, r["layer_m"]
    assert abs(r["u_top_m_s"] / 0.177 - 1) <= 0.15, r["u_top_m_s"]
    assert abs(r["bed_rotation_ratio"] - 1.00) <= 0.05, r["bed_rotation_ratio"]
    assert r["mass_error"] <= 1e-12
