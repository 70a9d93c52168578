"""The prescribed rolling drum: geometry, kinematics and a bounded, conservative run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.run.driver import setup
from jaxgran.setup.prescribed import segment_angle

R = 0.035


@pytest.mark.parametrize("fill", [0.05, 0.2, 0.4, 0.5, 0.75, 0.95])
def test_segment_angle(fill):
    theta = float(segment_angle(fill))
    np.testing.assert_allclose(theta - np.sin(theta), 2 * np.pi * fill, rtol=1e-13)


def test_surface_height_matches_dem_chord():
    """At 40 % fill the chord lies 5.52 mm below the axis (shared/dem/drum40: yc_m)."""
    scene = jg.scenes.prescribed_drum(precision="float64")
    _, _, h_s, _, _ = scene.motion.frame(jg.Params(fill=0.4), 0.0, 0.0)
    np.testing.assert_allclose(float(h_s), -0.005520766783007452, rtol=1e-9)


@pytest.fixture(scope="module")
def drum():
    scene = jg.scenes.prescribed_drum(dx=1e-3, precision="float64")
    params = jg.Params(fill=0.4, rpm=15.0, repose=29.0, layer_depth=9.5e-3, chi=0.1)
    kin, state = setup(scene, params)
    return scene, params, kin, state


def test_fill_volume(drum):
    scene, params, kin, state = drum
    vol = float(jnp.sum(state.evf)) * scene.grid.dx**2
    np.testing.assert_allclose(vol, 0.4 * np.pi * R**2, rtol=0.01)


def test_discretely_divergence_free_and_walls_closed(drum):
    scene, params, kin, state = drum
    u, v = kin.face_vel
    div = (u[1:] - u[:-1]) + (v[:, 1:] - v[:, :-1])
    assert float(jnp.abs(div).max()) < 1e-15
    solid = kin.solid
    x_wall = solid[1:] | solid[:-1]  # interior x-faces touching a solid cell
    assert float(jnp.abs(u[1:-1][x_wall]).max()) == 0.0
    y_wall = solid[:, 1:] | solid[:, :-1]
    assert float(jnp.abs(v[:, 1:-1][y_wall]).max()) == 0.0


def test_bed_turns_as_solid_body(drum):
    """Deep in the bed (outside the layer) u = -omega y, v = omega x on the faces."""
    scene, params, kin, state = drum
    omega = float(params.omega)
    fx, fy = scene.grid.face_centers(0)
    xs, ys, *_ = scene.motion.frame(params, fx, fy)
    deep = (ys < -0.015) & (fx**2 + fy**2 < (R - 3e-3) ** 2)
    np.testing.assert_allclose(kin.face_vel[0][deep], -omega * fy[deep], atol=1e-12)
    gx, gy = scene.grid.face_centers(1)
    xs, ys, *_ = scene.motion.frame(params, gx, gy)
    deep = (ys < -0.015) & (gx**2 + gy**2 < (R - 3e-3) ** 2)
    np.testing.assert_allclose(kin.face_vel[1][deep], omega * gx[deep], atol=1e-12)
    cx, cy = scene.grid.cell_centers()
    _, ys_cell, *_ = scene.motion.frame(params, cx, cy)
    assert float(jnp.max(jnp.where(ys_cell < -0.015, kin.gamma_dot, 0.0))) == 0.0  # no bed shear
    assert float(jnp.max(jnp.where(ys_cell > 0.0, kin.gamma_dot, 0.0))) == 0.0  # nor in the air


def test_layer_flux_balances_bed(drum):
    """Mass balance (Khakhar et al. 1997): the downslope flux of the layer at the chord centre
    equals the flux the rotating bed carries up beneath it, omega (R^2 - (h_s - delta0)^2) / 2;
    the total flux through the section is zero."""
    scene, params, kin, state = drum
    _, _, h_s, _, beta = scene.motion.frame(params, 0.0, 0.0)
    d0, omega = float(params.layer_depth), float(params.omega)
    s = np.linspace(-R, R, 4001)  # section through the axis, normal to the surface
    ds = s[1] - s[0]
    nx, ny = -np.sin(float(beta)), np.cos(float(beta))
    x, y = s * nx, s * ny
    psi = np.asarray(scene.motion.stream_function(params, jnp.asarray(x), jnp.asarray(y)))
    # flux between two points of the section = difference of the stream function
    layer_bottom = int(np.argmin(np.abs(s - (float(h_s) - d0))))
    surface = int(np.argmin(np.abs(s - float(h_s))))
    q_layer = psi[surface] - psi[layer_bottom]
    q_bed = 0.5 * omega * (R**2 - (float(h_s) - d0) ** 2)
    np.testing.assert_allclose(abs(q_layer), q_bed, rtol=2 * ds / d0)
    np.testing.assert_allclose(psi[0], psi[-1], atol=1e-15)
    gd = np.asarray(scene.motion.shear_rate(params, jnp.asarray(x), jnp.asarray(y)))
    np.testing.assert_allclose(gd[(s < float(h_s) - 1e-4) & (s > float(h_s) - d0 + 1e-4)],
                               2 * q_bed / d0**2, rtol=1e-12)


def test_one_revolution_bounded_and_conservative():
    scene = jg.scenes.prescribed_drum(dx=2e-3, effects=("diffusion", "convection"),
                                      precision="float64")
    params = jg.Params(chi=0.1)
    traj = jax.jit(lambda p: jg.simulate_pure(scene, p, 4.0, 0.5))(params)
    vol = jnp.sum(traj.evf, axis=(1, 2))
    spec = jnp.sum(traj.evf * traj.conc[:, 0], axis=(1, 2))
    np.testing.assert_allclose(vol, vol[0], rtol=1e-13)
    np.testing.assert_allclose(spec, spec[0], rtol=1e-12)
    assert float(traj.evf.max()) <= 1 + 1e-12 and float(traj.evf.min()) >= -1e-14
    occ = traj.evf > 1e-6
    c = traj.conc[:, 0]
    assert float(jnp.where(occ, c, 0.5).min()) >= -1e-12
    assert float(jnp.where(occ, c, 0.5).max()) <= 1 + 1e-12
    M = jg.metrics.mixing_index(traj)
    assert float(M[0]) == 0.0 and bool(jnp.all(jnp.diff(M) > 0))


@pytest.mark.heavy
def test_3d_drum_is_the_2d_drum_in_every_layer():
    """The quasi-2D drum extruded along a periodic axis carries each z-layer exactly as 2D."""
    params = jg.Params(chi=0.1)
    flat = jg.scenes.prescribed_drum(dx=3.5e-3, effects=("convection",), precision="float64")
    deep = jg.scenes.prescribed_drum(dx=3.5e-3, effects=("convection",), length=4 * 3.5e-3,
                                     precision="float64")
    a = jg.simulate_pure(flat, params, 1.0, 0.5)
    b = jg.simulate_pure(deep, params, 1.0, 0.5)
    assert b.conc.shape[-1] == 4
    for k in range(4):
        np.testing.assert_allclose(b.conc[..., k], a.conc, atol=1e-13)
        np.testing.assert_allclose(b.evf[..., k], a.evf, atol=1e-13)


@pytest.mark.heavy
def test_float32_run_stays_float32_and_agrees():
    """A float32 scene keeps float32 arrays even with x64 on, and matches float64 to ~1e-4 in
    every cell holding material (evf > 1e-3) and in the species amount evf c of every cell.
    (A cell the remap has all but drained, evf ~ 1e-6, computes its c = species / evf from two
    float32 differences of order-one fluxes: c there carries float32 round-off over evf, while
    its species amount, which conservation needs, stays exact to round-off.)"""
    out, evf = {}, {}
    for precision in ("float32", "float64"):
        scene = jg.scenes.prescribed_drum(dx=3.5e-3, effects=("percolation", "diffusion", "convection"),
                                          precision=precision)
        traj = jg.simulate_pure(scene, jg.Params(chi=0.1, l_seg=1e-4), 2.0, 1.0)
        assert traj.conc.dtype == traj.final.t.dtype == jnp.dtype(precision)
        out[precision], evf[precision] = np.asarray(traj.conc, float), np.asarray(traj.evf, float)[:, None]
    held = evf["float64"] > 1e-3
    assert np.abs(np.where(held, out["float32"] - out["float64"], 0.0)).max() < 1e-4
    assert np.abs(evf["float32"] * out["float32"] - evf["float64"] * out["float64"]).max() < 1e-4
