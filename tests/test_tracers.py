"""Passive tracers: RK4 through a nodal velocity field, and the DEM-like binned mixing index."""

import numpy as np

import jaxgran as jg
from jaxgran.analysis import tracers


def test_solid_rotation_returns_tracers_to_their_start_at_fourth_order():
    """Rigid rotation at omega (bilinear interpolation is exact for a linear field): after one
    turn every tracer is back, with an RK4 error falling ~16x per halving of dt; and a rotated
    sharp colour pattern keeps M = 0 at whole turns (the tracers do not mix)."""
    grid = jg.Grid((40, 40), 0.002, origin=(-0.04, -0.04))
    x, y = (np.asarray(a) for a in grid.nodes())
    omega = 1.5
    vel = np.stack([-omega * y, omega * x], -1)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.02, 0.02, (500, 2))
    errors = []
    for n in (50, 100, 200):
        end = np.asarray(tracers.advect(pts, vel, grid, 2 * np.pi / omega / n, n))
        errors.append(np.abs(end - pts).max())
    assert errors[-1] < 1e-8
    assert 12 < errors[0] / errors[1] < 20 and 12 < errors[1] / errors[2] < 20
    red = pts[:, 0] < 0
    M = tracers.binned_mixing_index(np.stack([pts, end]), red, 5e-3)
    assert abs(M[1]) < 1e-12


def test_binned_index_of_a_random_mixture_is_the_finite_sample_floor():
    """Tracers on n per bin, red in whole bins at t0 (sigma_0^2 = P (1 - P)), then shuffled
    among the same positions (a perfect random mixture): sigma^2 = P (1 - P) / n over the bins,
    the DEM's random-mixture floor, so M = 1 - 1 / sqrt(n) to sampling error."""
    rng = np.random.default_rng(1)
    n_per_bin, h = 16, 5e-3
    centers = (np.arange(40) + 0.5) * h
    bins = np.stack(np.meshgrid(centers, centers, indexing="ij"), -1).reshape(-1, 2)
    pts = np.repeat(bins, n_per_bin, 0) + rng.uniform(-0.45 * h, 0.45 * h, (len(bins) * n_per_bin, 2))
    red = pts[:, 0] < 0.1  # bins edges on multiples of h: 20 whole columns of bins are red
    shuffled = pts[rng.permutation(len(pts))]
    M = tracers.binned_mixing_index(np.stack([pts, shuffled]), red, h)
    assert M[0] == 0.0
    assert abs(M[1] - (1 - 1 / np.sqrt(n_per_bin))) < 0.02
