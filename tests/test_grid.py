import jax.numpy as jnp
import numpy as np
import pytest

from jaxgran import ParameterError
from jaxgran.core.grid import Grid, nodes_touching, solid_cells
from jaxgran.geometry.shapes import Box, Circle, Complement


def test_coordinates_and_shapes():
    g = Grid((4, 3), 0.5, origin=(-1.0, 0.0))
    assert g.dim == 2 and g.n_cells == 12 and g.node_shape == (5, 4)
    assert g.face_shape(0) == (5, 3) and g.face_shape(1) == (4, 4)
    np.testing.assert_allclose(g.axis_coords(0), [-0.75, -0.25, 0.25, 0.75])
    np.testing.assert_allclose(g.axis_coords(1, "node"), [0.0, 0.5, 1.0, 1.5])
    x, y = g.cell_centers()
    assert x.shape == (4, 3) and float(x[1, 2]) == -0.25 and float(y[1, 2]) == 1.25
    fx, fy = g.face_centers(0)
    assert fx.shape == (5, 3) and float(fx[0, 0]) == -1.0 and float(fy[0, 0]) == 0.25
    assert g.cell_volume == 0.25


def test_box_is_centred():
    g = Grid.box([-0.1, -0.1], [0.1, 0.1], 0.03)
    assert g.shape == (7, 7)
    np.testing.assert_allclose(np.mean(g.axis_coords(0)), 0.0, atol=1e-15)


@pytest.mark.parametrize("bad", [dict(shape=(0, 3), dx=1.0), dict(shape=(3,), dx=-1.0),
                                 dict(shape=(1, 1, 1, 1), dx=1.0)])
def test_bad_grid_is_refused(bad):
    with pytest.raises(ParameterError):
        Grid(**bad)


def test_solid_mask_and_nodes():
    g = Grid.box([-1, -1], [1, 1], 0.1)
    wall = solid_cells(g, Complement(Circle((0.0, 0.0), 0.8)))
    x, y = g.cell_centers()
    np.testing.assert_array_equal(wall, x**2 + y**2 > 0.64)
    nodes = nodes_touching(jnp.zeros((3, 3), bool).at[1, 1].set(True))
    expect = np.zeros((4, 4), bool)
    expect[1:3, 1:3] = True
    np.testing.assert_array_equal(nodes, expect)


def test_box_sdf_exact():
    box = Box((0.0, 0.0), (1.0, 2.0))
    pts = (jnp.array([0.5, 2.0, 0.5, 2.0]), jnp.array([1.0, 1.0, 3.0, 4.0]))
    np.testing.assert_allclose(box(pts), [-0.5, 1.0, 1.0, np.sqrt(5.0)])
