"""Tracer concentration with a random walk (jaxgran.transport.tracer_mixing): diffusion law, Ito
drift, the bed's reflecting edge, the chi = 0 limit, forward-mode derivatives, percolation flux,
the random-mixture floor."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.analysis import tracers
from jaxgran.analysis.tracers import binned_mixing_index
from jaxgran.transport import tracer_mixing as tm

BOX = jg.Grid((20, 20), 1e-3, origin=(-0.01, -0.01))


def still_flow(gamma_dot, evf=None, radius=np.inf):
    vel = jnp.zeros(BOX.node_shape + (2,))
    evf = jnp.ones(BOX.shape) if evf is None else evf
    return tm.FrozenFlow(vel, jnp.asarray(gamma_dot, float), evf, BOX, (0.0, 0.0), radius)


def test_uniform_diffusion_spreads_with_variance_2Dt_per_axis():
    """D = chi gamma_dot d_p^2 = 1e-5 m^2/s from a point for 0.05 s: variance 2 D t = 1e-6 m^2
    per axis (sigma 1 mm, far from the walls); the sample variance of n tracers has relative
    sampling error sqrt(2 / n) = 1 % at n = 20000, so 5 % is 5 sigma."""
    flow = still_flow(jnp.full(BOX.shape, 10.0))
    n, dt, steps = 20000, 5e-4, 100
    pts = jnp.zeros((n, 2))
    out = tm.run(pts, flow, jax.random.PRNGKey(0), dt, steps, 1, 1.0, 1e-3)[-1]
    var = np.asarray(jnp.var(out, axis=0))
    assert np.all(np.abs(var / (2 * 1e-5 * dt * steps) - 1) < 0.05), var


def test_a_mixture_diffuses_with_its_local_mean_diameter():
    """Equal volumes of 1 and 2 mm tracers (volumes 1 : 8) from a point in gamma_dot = 10 1/s,
    chi = 1: both sizes spread with D = chi gamma_dot dbar^2, dbar = 1.5 mm the volume-weighted
    mean (Fan et al. 2014), i.e. 2.25x the small size's; one diameter for all tracers reproduces
    the scalar d_p run to round-off."""
    flow = still_flow(jnp.full(BOX.shape, 10.0))
    n_large, dt, steps = 2500, 5e-4, 50
    small = jnp.arange(9 * n_large) >= n_large
    vol, d = jnp.where(small, 1.0, 8.0), jnp.where(small, 1e-3, 2e-3)
    pts = jnp.zeros((9 * n_large, 2))
    key = jax.random.PRNGKey(3)
    out = np.asarray(tm.run(pts, flow, key, dt, steps, 1, 1.0, d, 0.0, None, vol)[-1])
    expected = 2 * 1.0 * 10.0 * 1.5e-3**2 * dt * steps
    for group in (np.asarray(small), ~np.asarray(small)):
        var = out[group].var(axis=0)
        assert np.all(np.abs(var / expected - 1) < 5 * np.sqrt(2 / group.sum())), (var, expected)
    same = tm.run(pts, flow, key, dt, 10, 1, 1.0, jnp.full(9 * n_large, 1e-3), 0.0, None, vol)[-1]
    np.testing.assert_allclose(np.asarray(same), np.asarray(tm.run(pts, flow, key, dt, 10, 1, 1.0, 1e-3)[-1]),
                               rtol=0, atol=1e-15)


def test_uniform_density_stays_uniform_where_D_varies():
    """gamma_dot = 10 (1 + 0.9 cos(2 pi x / 10 mm)) [1/s], D 20x larger on the crests than in
    the troughs. Without the Ito drift grad D a uniform density would grow like
    d rho / dt = rho lap(D), by about 30 % in the troughs (x = +-5 mm) over this run; with it,
    the counts in 8 strips across (and 5 along) stay within 4 binomial sigma (5 %)."""
    x = np.asarray(BOX.cell_centers()[0])
    flow = still_flow(10.0 * (1.0 + 0.9 * np.cos(2 * np.pi * x / 0.01)))
    n = 40000
    pts = jnp.asarray(np.random.default_rng(1).uniform(-0.01, 0.01, (n, 2)))
    out = np.asarray(tm.run(pts, flow, jax.random.PRNGKey(1), 2e-4, 250, 1, 2.0, 1e-3)[-1])
    for axis, strips in ((0, 8), (1, 5)):
        p = 1.0 / strips
        counts = np.histogram(out[:, axis], bins=strips, range=(-0.01, 0.01))[0]
        assert np.all(np.abs(counts - n * p) < 4 * np.sqrt(n * p * (1 - p))), (axis, counts)


def test_reflecting_edge_keeps_every_tracer_in_the_bed():
    """Bed = the lower half of a disc of radius 9 mm (evf 0 above y = 0): large random steps
    (sqrt(2 D dt) ~ 0.6 mm) for 400 steps never leave it, and every tracer moved."""
    x, y = (np.asarray(c) for c in BOX.cell_centers())
    evf = jnp.asarray((y < 0).astype(float))
    flow = still_flow(jnp.full(BOX.shape, 50.0), evf, radius=0.009)
    pts = jnp.asarray(tm.seed_bed(flow, 2000, np.random.default_rng(2)))
    traj = tm.run(pts, flow, jax.random.PRNGKey(2), 1e-3, 10, 40, 1.0, 2e-3)
    inside = jax.vmap(lambda p: tm.inside_bed(flow, p))(traj)
    assert bool(jnp.all(inside))
    assert bool(jnp.all(jnp.linalg.norm(traj, axis=-1) <= 0.009))
    assert bool(jnp.all(jnp.any(traj[-1] != traj[0], axis=-1)))


def test_chi_zero_is_passive_rk4_advection():
    """chi = 0: the tracer run is analysis.tracers.advect (same RK4 and wall) to round-off (the
    two compile to differently fused code)."""
    xn, yn = (np.asarray(c) for c in BOX.nodes())
    vel = jnp.asarray(np.stack([-2.0 * yn + 0.5 * xn, 2.0 * xn - 0.5 * yn], -1))
    flow = tm.FrozenFlow(vel, tm.shear_rate(vel, BOX), jnp.ones(BOX.shape), BOX, (0.0, 0.0), 0.009)
    pts = jnp.asarray(np.random.default_rng(3).uniform(-0.006, 0.006, (500, 2)))
    ours = tm.run(pts, flow, jax.random.PRNGKey(3), 0.01, 30, 1, 0.0, 2e-3)[-1]
    ref = tracers.advect(pts, vel, BOX, 0.01, 30, (0.0, 0.0), 0.009)
    assert float(jnp.max(jnp.abs(ours - ref))) < 1e-15


def test_shear_rate_of_simple_shear_and_rotation():
    """u = (g y, 0): gamma_dot = g; rigid rotation: 0."""
    xn, yn = (np.asarray(c) for c in BOX.nodes())
    shear = jnp.asarray(np.stack([3.0 * yn, 0 * yn], -1))
    rot = jnp.asarray(np.stack([-yn, xn], -1))
    assert np.allclose(tm.shear_rate(shear, BOX), 3.0, rtol=1e-12)
    assert np.allclose(tm.shear_rate(rot, BOX), 0.0, atol=1e-12)


@pytest.mark.heavy
def test_forward_derivatives_of_the_soft_indices_match_central_differences():
    """experiments/g2_transport_gradients.py (b): simple shear with D = chi g d_p^2, soft M
    (colours x < 0) in chi and soft I (volumes 1 : 8, percolating) in l_seg on 2 mm bins after
    40 tracer steps: jax.jvp equals the central difference with the same noise (1e-4)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from g2_transport_gradients import tracer_rows

    for r in tracer_rows():
        assert r["rel_h"] < 1e-4 and r["rel_h10"] < 1e-4, r


def test_percolation_has_zero_net_volume_flux():
    """Bidisperse tracers (volumes 1 and 8) on a random shear-rate field: sum volume * w = 0 to
    round-off; small tracers move down (w <= 0), large ones up (w >= 0)."""
    rng = np.random.default_rng(5)
    flow = still_flow(jnp.asarray(rng.uniform(0, 20, BOX.shape)))
    n = 3000
    pts = jnp.asarray(rng.uniform(-0.0095, 0.0095, (n, 2)))
    small = jnp.asarray(rng.uniform(size=n) < 0.9)
    vol = jnp.where(small, 1.0, 8.0)
    w = tm.percolation_velocity(flow, pts, small, vol, 1e-3)
    assert abs(float(jnp.sum(vol * w))) < 1e-12 * float(jnp.sum(vol * jnp.abs(w)))
    assert bool(jnp.all(jnp.where(small, w <= 0, w >= 0)))
    assert float(jnp.sum(jnp.abs(w))) > 0


def test_soft_index_with_narrow_edges_approaches_the_hard_bins():
    """Soft bins with edge 1e-9 m are the hard bins: M and I equal the DEM-like hard indices."""
    rng = np.random.default_rng(6)
    pts_t = jnp.asarray(rng.uniform(-0.02, 0.02, (3, 4000, 2)))
    red = np.asarray(pts_t[0, :, 0] < 0.003)
    hard = binned_mixing_index(pts_t, red, 5e-3)
    soft = tm.soft_mixing_index(pts_t, red, 5e-3, edge=1e-9, n_bins=10)
    assert np.allclose(hard, soft, atol=1e-9)
    small = rng.uniform(size=4000) < 0.9
    vol = np.where(small, 1.0, 8.0)
    hard_i = tm.hard_segregation_index(pts_t, small, vol, 5e-3)
    soft_i = tm.soft_segregation_index(pts_t, jnp.asarray(small), jnp.asarray(vol), 5e-3, 1e-9, 10)
    assert np.allclose(hard_i, soft_i, atol=1e-9)


def test_unsteady_flow_uses_snapshot_k_in_save_interval_k():
    """A time-stacked flow: uniform 0.01 m/s along +x during the first save interval, along
    +y during the second, no diffusion: after each interval the tracers have moved 0.1 s x
    0.01 m/s = 1 mm along that axis (RK4 is exact for a uniform field); a stack of one
    snapshot repeated is the steady run."""
    still = still_flow(jnp.zeros(BOX.shape))
    snapshot = [still.vel.at[..., a].set(0.01) for a in (0, 1)]
    stacked = tm.FrozenFlow(jnp.stack(snapshot), jnp.zeros((2,) + BOX.shape), jnp.ones((2,) + BOX.shape),
                            BOX, (0.0, 0.0), np.inf)
    pts = jnp.asarray(np.random.default_rng(5).uniform(-0.005, 0.005, (50, 2)))
    traj = np.asarray(tm.run(pts, stacked, jax.random.PRNGKey(0), 0.01, 10, 2, 0.0, 1e-3))
    np.testing.assert_allclose(traj[1] - traj[0], np.tile([1e-3, 0.0], (50, 1)), atol=1e-12)
    np.testing.assert_allclose(traj[2] - traj[1], np.tile([0.0, 1e-3], (50, 1)), atol=1e-12)
    steady = tm.FrozenFlow(snapshot[0], still.gamma_dot, still.evf, BOX, (0.0, 0.0), np.inf)
    repeated = jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), steady)
    def run(flow):
        return np.asarray(tm.run(pts, flow, jax.random.PRNGKey(0), 0.01, 10, 2, 0.0, 1e-3))

    np.testing.assert_array_equal(run(repeated), run(steady))


def test_unsteady_flow_of_a_run_averages_a_window_per_interval():
    """unsteady_flow of a stand-in trajectory (six saves 0.05 s apart, velocity k at save k):
    one snapshot per save interval from ``start`` on, each the mean of the saves within the
    window centred on its first save."""
    from types import SimpleNamespace

    t = jnp.arange(6) * 0.05
    vel = jnp.arange(6.0)[:, None, None, None] * jnp.ones((6,) + BOX.node_shape + (2,))
    traj = SimpleNamespace(t=t, evf=jnp.ones((6,) + BOX.shape), scene=SimpleNamespace(grid=BOX),
                           mechanics=SimpleNamespace(vel=vel))
    flow = tm.unsteady_flow(traj, 0.05, 0.1)
    assert flow.vel.shape[0] == 4  # intervals starting at saves 1..4
    np.testing.assert_allclose(np.asarray(flow.vel[:, 0, 0, 0]), [1.0, 2.0, 3.0, 4.0])  # (k-1, k, k+1) / 3


def test_derivative_through_the_reflecting_surface_matches_central_differences():
    """Percolation (l_seg = 0.2 mm, gamma_dot = 20 1/s) presses 3000 bidisperse tracers onto the
    free surface (y = 4 mm) and the disc wall (R = 9 mm) for 500 steps: the small ones sink by
    about 1 mm. The forward-mode derivative of their mean height in l_seg matches central
    differences (h = 2e-5 and 5e-6 m, common random numbers) to 3 %: the mirror at the walls is
    continuous in the step (with the rejection rule it replaced, the derivative was -7.6 against
    the differences' -5.0)."""
    with jax.enable_x64(True):
        y = np.asarray(BOX.cell_centers()[1])
        flow = still_flow(jnp.full(BOX.shape, 20.0), jnp.asarray((y < 0.004).astype(float)), radius=0.009)
        pts = jnp.asarray(tm.seed_bed(flow, 3000, np.random.default_rng(4)))
        small = jnp.asarray(np.arange(3000) % 9 != 0)
        vol = jnp.where(small, 1.0, 8.0)

        def height(l_seg):
            end = tm.run(pts, flow, jax.random.PRNGKey(5), 2e-3, 500, 1, 0.5, 1e-3, l_seg, small, vol)[-1]
            return jnp.sum(jnp.where(small, end[:, 1], 0.0)) / jnp.sum(small)

        f = jax.jit(height)
        l0 = 2e-4
        assert float(f(l0)) - float(f(0.0)) < -5e-4
        ad = float(jax.jit(lambda x: jax.jvp(height, (x,), (jnp.ones_like(x),))[1])(jnp.asarray(l0)))
        for h in (2e-5, 5e-6):
            fd = (float(f(l0 + h)) - float(f(l0 - h))) / (2 * h)
            assert abs(ad / fd - 1) < 0.03, (ad, fd, h)


def test_uniform_density_stays_uniform_at_the_mirroring_surface():
    """A reflecting free surface is a zero-flux wall: a uniform density below y = 0 (evf 1 there,
    0 above) with D = 2e-5 m^2/s (steps of 0.09 mm, 250 of them: each tracer near the surface
    meets it many times) keeps its counts in 10 strips across the depth, the top one at the
    surface included, within 4 binomial sigma."""
    y = np.asarray(BOX.cell_centers()[1])
    flow = still_flow(jnp.full(BOX.shape, 20.0), jnp.asarray((y < 0).astype(float)))
    n = 40000
    pts = jnp.asarray(np.random.default_rng(6).uniform((-0.01, -0.01), (0.01, 0.0), (n, 2)))
    out = np.asarray(tm.run(pts, flow, jax.random.PRNGKey(6), 2e-4, 250, 1, 1.0, 1e-3)[-1])
    assert out[:, 1].max() <= 0.0
    counts = np.histogram(out[:, 1], bins=10, range=(-0.01, 0.0))[0]
    assert np.all(np.abs(counts - n / 10) < 4 * np.sqrt(n * 0.1 * 0.9)), counts


def test_random_mixture_floor_is_the_binomial_variance_of_the_bins():
    """Equal-volume tracers labelled small with probability P, placed at random: each bin's
    small fraction is binomial, so E[I^2] = (1 - 1/B) mean_i 1/n_i over the B counted bins
    (bins of n_i tracers, variance about the mean over bins); the ensemble floor matches it, and
    the corrected index swaps the tracers' floor for the DEM's in variance."""
    flow = still_flow(jnp.zeros(BOX.shape))
    rng = np.random.default_rng(11)
    n = 1600
    small = rng.uniform(size=n) < 0.3
    vol = np.ones(n)
    placements = tm.random_placements(flow, n, rng)
    assert placements.shape == (tm.RANDOM_DRAWS, n, 2)
    h = 2e-3  # 100 bins of ~16 tracers
    expected = []
    for pts in placements:
        _, cnt = np.unique(np.floor(pts / h).astype(int), axis=0, return_counts=True)
        cnt = cnt[cnt >= 3]
        expected.append((1 - 1 / len(cnt)) * np.mean(1 / cnt))
    floor = tm.random_mixture_index(placements, small, vol, h)
    assert floor == pytest.approx(np.sqrt(np.mean(expected)), rel=0.02)  # 1 / mean(n) would be 3 % off
    index = np.array([0.2, floor, 0.8])
    same = np.asarray(tm.floor_corrected(index, floor, floor))
    assert np.allclose(same, index)
    swapped = np.asarray(tm.floor_corrected(index, floor, 0.3))
    assert np.allclose(swapped**2, np.clip(index**2 - floor**2 + 0.09, 0.0, None))
    assert np.asarray(tm.floor_corrected(0.1, 0.5, 0.2)) == 0.0  # below the floor: 0, not NaN
    with pytest.raises(jg.ParameterError, match="draws"):
        tm.random_placements(flow, n, rng, draws=0)
