"""Indices against hand-computed values (VALIDATION.md section D)."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgran import metrics
from jaxgran.core.grid import Grid


class _Traj:
    """Minimal stand-in carrying what the metrics read: conc, evf and a scene with a grid."""

    def __init__(self, conc, evf, grid):
        self.conc, self.evf = jnp.asarray(conc), jnp.asarray(evf)
        self.scene = type("S", (), {"grid": grid})()


def test_mixing_and_segregation_indices():
    g = Grid((2, 2), 1.0)
    seg = np.array([[1.0, 1.0], [0.0, 0.0]])  # fully segregated, cbar = 0.5
    half = np.array([[0.75, 0.75], [0.25, 0.25]])  # sigma halved
    mixed = np.full((2, 2), 0.5)
    conc = np.stack([seg, half, mixed])[:, None]
    traj = _Traj(conc, np.ones((3, 2, 2)), g)
    np.testing.assert_allclose(metrics.mixing_index(traj), [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(metrics.segregation_index(traj), [1.0, 0.5, 0.0], atol=1e-15)


def test_weights_exclude_void_and_weight_partial_cells():
    c = jnp.array([1.0, 0.0, 0.9])
    evf = jnp.array([1.0, 0.5, 0.0])  # third cell empty: its c does not count
    np.testing.assert_allclose(metrics.weighted_mean(c, metrics.occupancy_weights(evf), 1), 2 / 3)
    std = metrics.weighted_std(c, metrics.occupancy_weights(evf), 1)
    np.testing.assert_allclose(std, np.sqrt((1 * (1 / 3) ** 2 + 0.5 * (2 / 3) ** 2) / 1.5))


def test_lacey_limits():
    P = 0.3
    n = 50
    rng = np.random.default_rng(0)
    seg = jnp.asarray(rng.permutation(np.r_[np.ones(300), np.zeros(700)]))
    w = jnp.ones(1000)
    np.testing.assert_allclose(metrics.lacey_index(seg, w, 1, n), 0.0, atol=1e-12)
    # a random mixture's sample variance is sr^2 = P(1-P)/n: Lacey index 1
    samples = jnp.asarray(rng.binomial(n, P, size=200_000) / n)
    np.testing.assert_allclose(metrics.lacey_index(samples, jnp.ones_like(samples), 1, n), 1.0,
                               atol=0.01)


def test_interface_cells():
    g = Grid((4,), 1.0)
    traj = _Traj(jnp.array([[[0.5, 0.495, 0.2, 0.505]]]), jnp.array([[1.0, 1.0, 1.0, 0.0]]), g)
    assert metrics.interface_cells(traj).tolist() == [2]


@pytest.mark.parametrize("M0,N0,k", [(0.9, -0.85, 0.6), (0.5, -0.5, 3.0)])
def test_mixing_rate_fit_recovers(M0, N0, k):
    t = np.linspace(0.5, 12.0, 80)
    M = M0 + N0 * np.exp(-k * t)
    fit = metrics.fit_mixing_rate(t, M)
    np.testing.assert_allclose(fit, (M0, N0, k), rtol=1e-6)


def test_velocity_pdf_of_rigid_rotation():
    """Nodes of a disk turning rigidly: f(v) = 2 v / (omega^2 R^2) (VALIDATION B2)."""
    g = Grid.box([-1, -1], [1, 1], 0.002)
    x, y = (np.asarray(a) for a in g.nodes())
    R, omega = 0.9, 2.0
    inside = x**2 + y**2 < R**2
    speed = omega * np.sqrt(x**2 + y**2)
    v, f = metrics.velocity_pdf(speed, inside, 0.05, v_max=omega * R - 1e-9)
    centre = v + 0.025
    np.testing.assert_allclose(f[1:-1], 2 * centre[1:-1] / (omega * R) ** 2, rtol=0.01)
    np.testing.assert_allclose(np.sum(f) * 0.05, 1.0, rtol=0.01)


def test_coarse_grain_bins_on_multiples_of_h():
    g = Grid((4, 4), 0.5, origin=(0.0, 0.0))  # bins of h = 1 hold 2 x 2 cells
    c = jnp.arange(16.0).reshape(4, 4) / 16
    evf = jnp.ones((4, 4)).at[0, 0].set(0.0)
    c_bin, occ = metrics.coarse_grain(c[None], evf[None], g, 1.0)
    assert c_bin.shape == (1, 4)
    expect0 = (c[0, 1] + c[1, 0] + c[1, 1]) / 3
    np.testing.assert_allclose(c_bin[0, 0], expect0)
    np.testing.assert_allclose(c_bin[0, 3], jnp.mean(c[2:, 2:]))
    assert occ.tolist() == [[1.0, 1.0, 1.0, 1.0]]


def test_time_mean_flow_weights_velocity_by_mass():
    from jaxgran.analysis import bed as bedm

    grid = Grid((2, 2), 1.0)
    vel = np.zeros((2, 3, 3, 2))
    vel[:, :, :, 0] = 0.3  # every node moves at 0.3 m/s along x whenever it holds material
    m = np.ones((2, 2, 2))
    m[1, 1, 1] = 0.0  # the top-right cell empties in the second frame
    vel[1, 2, 2] = 0.0  # so its corner node, alone in it, is at rest (empty) then
    v, nodal_m, evf = bedm.time_mean_flow(vel, m, m, grid)
    np.testing.assert_allclose(v[..., 0], 0.3)  # the unweighted mean would give 0.15 at that node
    assert np.asarray(vel).mean(0)[2, 2, 0] == 0.15
    assert nodal_m[2, 2] == 0.125 and nodal_m[1, 1] == 0.875 and evf[1, 1] == 0.5  # (1 + 3/4) / 2


def _ramp_bed(slope, icept, width, u_top, shear):
    """A bed below ``y = slope x + icept`` on a 1 mm grid: evf ramps linearly through 1/2 on the
    line over ``width`` [m]; downslope speed ``u_top - shear * depth`` everywhere."""
    grid = Grid((40, 40), 1e-3, (-0.02, -0.02))
    beta = np.arctan(slope)
    down = -np.array([np.cos(beta), np.sin(beta)])
    xc, yc = (np.asarray(c) for c in grid.cell_centers())
    evf = np.clip(0.5 + (slope * xc + icept - yc) * np.cos(beta) / width, 0.0, 1.0)
    x, y = (np.asarray(c) for c in grid.nodes())
    u = u_top - shear * (slope * x + icept - y) * np.cos(beta)
    return grid, np.stack([u * down[0], u * down[1]], -1), np.ones(x.shape), evf


def test_normal_profile_finds_the_half_fill_surface_and_bins_a_linear_profile_exactly():
    from jaxgran.analysis import bed as bedm

    slope, icept = 0.5, 1e-3
    grid, vel, nodal_m, evf = _ramp_bed(slope, icept, 6e-3, 0.2, 10.0)
    depth, u, fill = bedm.normal_profile(vel, nodal_m, evf, grid, slope, above=2e-3, depth_max=8e-3)
    np.testing.assert_allclose(depth, np.arange(-1.5e-3, 8e-3, 1e-3), atol=1e-12)
    # bilinear interpolation of linear fields is exact; depth 0 is the evf = 1/2 line
    np.testing.assert_allclose(u, 0.2 - 10.0 * depth, atol=1e-12)
    ramp = np.abs(depth) <= 1.5e-3  # bins whose samples lie where the evf ramp is not clipped
    np.testing.assert_allclose(fill[ramp], 0.5 + depth[ramp] / 6e-3, atol=1e-9)
    # a constant shift of the evf ramp moves the origin with it, not the velocities' values
    grid, vel, nodal_m, evf = _ramp_bed(slope, icept, 6e-3, 0.2, 10.0)
    d2, u2, _ = bedm.normal_profile(vel, nodal_m, np.clip(evf + 0.1, 0, 1), grid, slope, above=2e-3,
                                    depth_max=8e-3)
    shift = 0.1 * 6e-3  # the 1/2 level moves up by 0.1 of the ramp width
    np.testing.assert_allclose(u2, 0.2 - 10.0 * (d2 - shift), atol=1e-9)


def test_cell_mean_velocity_is_the_mass_weighted_mean_of_each_square():
    """A linear velocity field under uniform mass averages over a square to its centre value
    (bilinear interpolation is exact, the sub-points symmetric); a uniform velocity with empty
    nodes reads that velocity wherever the square holds any mass (the unweighted cell average
    reads less at the surface); a square without material reads NaN."""
    from jaxgran.analysis import bed as bedm

    grid = Grid((20, 20), 1e-3, (-0.01, -0.01))
    x, y = (np.asarray(c) for c in grid.nodes())
    vel = np.stack([0.1 + 3.0 * x - 2.0 * y, -0.05 + 1.5 * y], -1)
    centres = np.array([[0.0, 0.0], [-3.3e-3, 2.1e-3], [4.0e-3, -5.5e-3]])
    got = bedm.cell_mean_velocity(vel, np.ones(x.shape), grid, centres, 2.5e-3)
    want = np.stack([0.1 + 3.0 * centres[:, 0] - 2.0 * centres[:, 1], -0.05 + 1.5 * centres[:, 1]], -1)
    np.testing.assert_allclose(got, want, atol=1e-12)
    m = (y <= 0.0).astype(float)  # material below y = 0 only; the nodes above are empty
    uniform = np.broadcast_to([0.2, -0.1], x.shape + (2,)) * m[..., None]
    got = bedm.cell_mean_velocity(uniform, m, grid, np.array([[0.0, -0.2e-3], [0.0, 5e-3]]), 2.5e-3)
    np.testing.assert_allclose(got[0], [0.2, -0.1], atol=1e-12)
    assert np.isnan(got[1]).all()
    cell = bedm.cell_velocity(uniform)  # the unweighted cell average, for contrast
    assert cell[10, 9, 0] == pytest.approx(0.2) and cell[10, 10, 0] == pytest.approx(0.1)


def test_layer_and_top_speed_skip_thin_bins_and_interpolate_the_sign_change():
    from jaxgran.analysis import bed as bedm

    depth = np.arange(-2.5, 10.0) * 1e-3
    u = 0.1 - 0.02e3 * depth  # zero at 5 mm
    fill = np.ones_like(depth)
    fill[0] = 0.01  # a nearly empty bin above the surface: not counted, however fast
    u[0] = 5.0
    thick, top = bedm.layer_and_top_speed(depth, u, fill, min_fill=0.05)
    assert abs(thick - 5e-3) < 1e-12
    assert abs(top - (0.1 + 0.02e3 * 1.5e-3)) < 1e-12
    assert np.isnan(bedm.layer_and_top_speed(depth, np.abs(u), fill, 0.05)[0])  # no sign change


def test_the_profile_measure_takes_its_floor_and_origin_from_the_dem_profile():
    """b1_drum.DEM_MIN_FILL is drum40's 20-sample floor over its bulk bin count, and the DEM's
    line of top-most particle centres sits where its particle density is half the bulk's (the
    continuum measure's depth 0 is its mean evf's 1/2 level)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from b1_drum import DEM_MIN_FILL, dem_surface_reference

    ref = dem_surface_reference()
    if ref is None:
        pytest.skip("shared/dem/drum40 not present")
    assert abs(ref["min_fill"] - DEM_MIN_FILL) < 1e-12
    assert abs(ref["half_density_depth_m"]) < 0.2e-3


def test_the_dem_fill_holds_the_dem_mass_at_the_bulk_density():
    """common.dem_fill: the DEM's particle volume over 0.62 of its drum volume; drum40's 2136
    spheres of 2 mm in a 10 mm slice of a 70 mm drum give 0.375 by hand, and the fallback
    constants equal what the files give."""
    import math
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from common import DEM_FILL, dem_fill, shared_dir

    by_hand = 2136 * math.pi * 0.002**3 / 6 / (0.62 * math.pi * 0.035**2 * 0.01)
    assert abs(DEM_FILL["drum40"] - by_hand) < 1e-12
    from predict_drum import mass_fill  # predict_drum.py --grains: the same rule

    assert abs(mass_fill(2136, 0.07, 0.01, 2e-3) - by_hand) < 1e-12
    # --seg: 900 grains are 800 of 2 mm and 100 of 4 mm, equal volumes
    assert abs(mass_fill(900, 0.07, 0.01, 2e-3, 4e-3) - 2 * 800 * math.pi * 0.002**3 / 6
               / (0.62 * math.pi * 0.035**2 * 0.01)) < 1e-12
    if not (shared_dir() / "dem" / "seg40").is_dir():
        pytest.skip("shared/dem not present")
    for case in ("drum40", "seg40"):
        assert abs(dem_fill(case) - DEM_FILL[case]) < 1e-12


def test_passive_bed_reads_one_for_solid_body_rotation():
    """b1_drum.passive_bed on a drum state turned into exact solid-body rotation (omega of a
    15 rpm period, every save the same) gives v_t / (omega r) = 1 in every band, and the plastic
    shear rate it is handed."""
    import dataclasses
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
    from b1_drum import passive_bed

    import jaxgran as jg

    params = jg.Params(E=1e5, rho=930.0, fill=0.4)
    scene = jg.scenes.drum(dx=5e-3, effects=("mechanics", "convection"), precision="float64", params=params)
    traj = jg.simulate_pure(scene, params, scene.dt, scene.dt)
    period = 4.0
    omega = 2 * np.pi / period
    x, y = scene.grid.nodes(jnp.float64)
    vel = jnp.stack([-omega * y, omega * x], -1)
    mech = traj.mechanics
    n = mech.vel.shape[0]
    mech = dataclasses.replace(mech, vel=jnp.broadcast_to(vel, (n,) + vel.shape),
                               gamma_dot=jnp.full_like(mech.gamma_dot, 0.25),
                               m=jnp.broadcast_to(mech.m[:1], mech.m.shape))
    traj = dataclasses.replace(traj, mechanics=mech, evf=jnp.broadcast_to(traj.evf[:1], traj.evf.shape),
                               t=jnp.asarray([0.0, period]))
    rows = passive_bed(scene, traj, period)
    assert len(rows) >= 2
    for lo, hi, ratio, rate, nodes in rows:
        assert abs(ratio - 1.0) < 1e-12 and abs(rate - 0.25) < 1e-12 and nodes > 0, (lo, hi, ratio, rate)
