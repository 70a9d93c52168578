"""Material lines (jaxgran.transport.material_line) against exact stretching in analytic flows."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxgran.core.errors import ParameterError
from jaxgran.core.grid import Grid
from jaxgran.transport.material_line import advect_line, polyline_length, refine
from jaxgran.transport.tracer_mixing import FrozenFlow


def flow_of(grid, field):
    """A steady FrozenFlow of the nodal velocity ``field(x, y) -> (u, v)``, the whole grid bed."""
    x, y = grid.nodes(jnp.float64)[:2]
    u, v = field(x, y)
    return FrozenFlow(jnp.stack([u, v], -1), jnp.zeros(grid.shape), jnp.ones(grid.shape), grid)


def order(errors, ratio=2.0):
    e = np.abs(np.asarray(errors))
    return np.log(e[:-1] / e[1:]) / np.log(ratio)


def test_refine_splits_long_segments_on_the_chord():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.25], [1.0, 2.0]])
    out = refine(pts, 0.3)
    seg = np.hypot(*np.diff(out, axis=0).T)
    assert seg.max() <= 0.3 + 1e-15
    assert polyline_length(out) == pytest.approx(polyline_length(pts), rel=1e-15)
    for p in pts:  # every original point is kept, in order
        assert np.min(np.hypot(*(out - p).T)) == 0.0
    assert len(out) == 4 + 1 + 6 + 1  # ceil(1 / 0.3) + ceil(0.25 / 0.3) + ceil(1.75 / 0.3) parts, + 1
    assert np.array_equal(refine(out, 0.3), out)  # refined lines are left alone


def test_simple_shear_stretches_a_line_linearly_and_exactly():
    """u = (g y, 0): a vertical line of height H has length H sqrt(1 + (g t)^2), exactly (RK4 and
    bilinear interpolation are exact for a linear field, the line stays straight)."""
    g, H = 2.0, 0.4
    grid = Grid.box((-2.0, -1.0), (2.0, 1.0), 0.1)
    flow = flow_of(grid, lambda x, y: (g * y, 0.0 * x))
    line = np.array([[0.0, -0.5 * H], [0.0, 0.5 * H]])
    hist = advect_line(line, flow, 0.1, 15, 4, 0.05)
    np.testing.assert_allclose(hist.length, H * np.sqrt(1 + (g * hist.t) ** 2), rtol=1e-12)
    assert not hist.truncated and hist.points[-1] > hist.points[0]


def test_extensional_flow_stretches_exponentially_at_fourth_order_in_dt():
    """u = (a x, -a y): a line on the x axis grows as exp(a t); the error falls as dt^4 (RK4)."""
    a, half = 1.0, 0.1
    grid = Grid.box((-1.0, -0.2), (1.0, 0.2), 0.05)
    flow = flow_of(grid, lambda x, y: (a * x, -a * y))
    line = np.array([[-half, 0.0], [half, 0.0]])
    errors = []
    for steps in (2, 4, 8):
        hist = advect_line(line, flow, 0.4, 5, steps, 0.02)
        assert hist.points[-1] > 5 * hist.points[0]  # refined as it grows (e^2 = 7.4x longer)
        errors.append(hist.length[-1] / (2 * half * np.exp(a * hist.t[-1])) - 1.0)
    assert abs(errors[-1]) < 2e-7
    assert np.all(order(errors) > 3.8), (errors, order(errors))


R, W0 = 1.0, 2 * np.pi  # the twist flow: rotation rate w0 (1 - r^2 / R^2) [1/s]
TIP = 0.999 * R


def twist(x, y):
    om = W0 * (1 - (x * x + y * y) / R**2)
    return -om * y, om * x


def twist_length(t):
    """Exact length of the radial line [0, TIP] after t: r exp(i w(r) t) has
    ds / dr = sqrt(1 + (r w'(r) t)^2), r w' = -2 w0 r^2 / R^2 (Gauss-Legendre, 400 points)."""
    xg, wg = np.polynomial.legendre.leggauss(400)
    r = 0.5 * TIP * (xg + 1)
    return 0.5 * TIP * np.sum(wg * np.sqrt(1 + (2 * W0 * t * r**2 / R**2) ** 2))


def twist_run(dx, spacing):
    grid = Grid.box((-1.2, -1.2), (1.2, 1.2), dx)
    line = np.array([[0.0, 0.0], [TIP, 0.0]])
    return advect_line(line, flow_of(grid, twist), 0.05, 20, 20, spacing).length[-1]


def test_twist_flow_length_converges_at_second_order_in_dx_and_spacing():
    """A differential rotation winds a radial line into a spiral (4.5x longer after 1 s): against
    the exact length, second order in the grid (bilinear velocity) at a fine spacing; the
    chords' error is second order in the spacing (successive differences on a fine grid)."""
    exact = twist_length(1.0)
    in_dx = [twist_run(dx, 0.005) / exact - 1 for dx in (0.1, 0.05, 0.025)]
    assert np.all(order(in_dx) > 1.8), (in_dx, order(in_dx))
    by_spacing = [twist_run(0.0125, s) for s in (0.04, 0.02, 0.01)]
    assert np.all(order(np.diff(by_spacing)) > 1.8), (by_spacing, order(np.diff(by_spacing)))
    assert abs(by_spacing[-1] / exact - 1) < 2e-4


def test_a_line_stays_in_the_bed_and_inputs_are_checked():
    """The bed's edge (evf = 1/2) mirrors points back: a line swept towards it stays inside."""
    grid = Grid.box((0.0, 0.0), (1.0, 1.0), 0.05)
    x, _ = grid.cell_centers(jnp.float64)
    flow = flow_of(grid, lambda x, y: (1.0 + 0.0 * x, 0.0 * y))
    flow = FrozenFlow(flow.vel, flow.gamma_dot, jnp.where(x < 0.6, 1.0, 0.0), grid)
    hist = advect_line(np.array([[0.1, 0.3], [0.1, 0.7]]), flow, 0.1, 10, 5, 0.05)
    assert np.all(hist.final[:, 0] <= 0.6 + 1e-12)
    with pytest.raises(ParameterError, match="spacing"):
        advect_line(np.zeros((2, 2)), flow, 0.1, 1, 1, 0.0)
    stacked = FrozenFlow(flow.vel[None], flow.gamma_dot[None], flow.evf[None], grid)
    with pytest.raises(ParameterError, match="n_saves = 2"):
        advect_line(np.zeros((2, 2)), stacked, 0.1, 2, 1, 0.1)


def test_max_points_stops_the_run_and_says_so():
    grid = Grid.box((-1.0, -0.2), (1.0, 0.2), 0.05)
    flow = flow_of(grid, lambda x, y: (x, -y))
    hist = advect_line(np.array([[-0.1, 0.0], [0.1, 0.0]]), flow, 0.4, 5, 2, 0.01, max_points=60)
    assert hist.truncated and len(hist.t) < 6 and hist.points[-1] <= 60
