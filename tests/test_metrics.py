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


def test_mass_weighted_velocity_ignores_the_frames_a_node_is_empty():
    from jaxgran.analysis import bed as bedm

    grid = Grid((2, 2), 1.0)
    vel = np.zeros((2, 3, 3, 2))
    vel[:, :, :, 0] = 0.3  # every node moves at 0.3 m/s along x whenever it holds material
    m = np.ones((2, 2, 2))
    m[1, 1, 1] = 0.0  # the top-right cell empties in the second frame
    vel[1, 2, 2] = 0.0  # so its corner node, alone in it, is at rest (empty) then
    v = bedm.mass_weighted_velocity(vel, m, grid)
    np.testing.assert_allclose(v[..., 0], 0.3)  # the unweighted mean would give 0.15 at that node
    assert np.asarray(vel).mean(0)[2, 2, 0] == 0.15


def test_profile_below_a_line_is_exact_for_a_linear_field():
    from jaxgran.analysis import bed as bedm

    grid = Grid((20, 20), 1e-3, (-0.01, -0.01))
    x, y = (np.asarray(c) for c in grid.nodes())
    slope, icept = 0.5, 1e-3
    beta = np.arctan(slope)
    down = np.array([-np.cos(beta), -np.sin(beta)])
    depth_of = (slope * x + icept - y) * np.cos(beta)  # distance below the line
    u = 0.2 - 10.0 * depth_of  # downslope speed falling linearly with depth
    vel = np.stack([u * down[0], u * down[1]], axis=-1)
    depth, u_down = bedm.profile_below_line(vel, grid, slope, icept, 5e-3)
    np.testing.assert_allclose(u_down, 0.2 - 10.0 * depth, atol=1e-12)
    assert depth[0] == 0.0 and abs(depth[-1] - 5e-3) < 1e-12
