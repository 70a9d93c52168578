"""Drums of other cross-sections (ellipse, square) and the initial colourings of drum beds."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.core.errors import ParameterError
from jaxgran.run.driver import setup
from jaxgran.setup import initial

FLOW = ("mechanics", "convection")


def _bed(shape, aspect, split="left_right", fill=0.4, **kw):
    scene = jg.scenes.drum(diameter=0.1, dx=5e-3, shape=shape, aspect=aspect, split=split,
                           effects=FLOW, precision="float64", **kw)
    return scene, setup(scene, jg.Params(fill=fill))[1]


@pytest.mark.parametrize("shape,aspect", [("ellipse", 0.6), ("square", 1.0), ("square", 0.7)])
def test_shaped_bed_fills_its_fraction_of_the_cross_section_exactly(shape, aspect):
    scene, state = _bed(shape, aspect)
    inside = scene.initial.inside(scene.grid, jnp.float64)
    # the interior on the grid is the shape's area to the sub-sampling's accuracy
    area = {"ellipse": np.pi * 0.05 * 0.05 * aspect, "square": 0.1 * 0.1 * aspect}[shape]
    assert float(jnp.sum(inside)) * scene.grid.dx**2 == pytest.approx(area, rel=2e-3)
    assert float(jnp.sum(state.evf) / jnp.sum(inside)) == pytest.approx(0.4, rel=1e-12)
    # the level is solved implicitly: d(bed volume)/d(fill) is the interior's volume
    grad = jax.grad(lambda f: jnp.sum(setup(scene, jg.Params(fill=f))[1].evf))(0.4)
    assert float(grad) == pytest.approx(float(jnp.sum(inside)), rel=1e-9)
    # the surface is level: every full cell lies below every empty interior cell
    y = scene.grid.cell_centers(jnp.float64)[1]
    top_full = float(jnp.max(jnp.where(state.evf > 0.999, y, -1.0)))
    low_empty = float(jnp.min(jnp.where((state.evf < 1e-3) & (inside > 0.999), y, 1.0)))
    assert top_full < low_empty


def test_colourings():
    scene, bed = _bed("ellipse", 0.6, split="layered")
    amount = float(jnp.sum(bed.evf))
    assert float(jnp.sum(bed.evf * bed.conc[0])) == pytest.approx(0.5 * amount, rel=1e-10)
    y = scene.grid.cell_centers(jnp.float64)[1]
    assert float(jnp.max(jnp.where(bed.conc[0] > 0.999, y, -1.0))) < float(
        jnp.min(jnp.where((bed.conc[0] < 1e-3) & (bed.evf > 0), y, 1.0)))  # a level interface
    _, r0 = _bed("square", 1.0, split="random")
    _, r0b = _bed("square", 1.0, split="random")
    _, r1 = _bed("square", 1.0, split="random", seed=1)
    c = np.asarray(r0.conc[0])
    assert np.array_equal(c, np.asarray(r0b.conc[0])) and not np.array_equal(c, np.asarray(r1.conc[0]))
    assert 0.5 - initial.RANDOM_NOISE <= c.min() and c.max() <= 0.5 + initial.RANDOM_NOISE
    assert abs(c.mean() - 0.5) < 3 * initial.RANDOM_NOISE / np.sqrt(c.size)
    # the circular drum's colours are those it always had
    sc, lr = _bed("circle", 1.0)
    x = sc.grid.cell_centers(jnp.float64)[0]
    np.testing.assert_array_equal(lr.conc[0], jnp.clip(0.5 - x / sc.grid.dx, 0.0, 1.0))


def test_bad_shapes_are_refused_with_the_field():
    with pytest.raises(ParameterError, match="shape"):
        jg.scenes.drum(shape="hexagon")
    with pytest.raises(ParameterError, match="aspect"):
        jg.scenes.drum(shape="circle", aspect=0.5)
    with pytest.raises(ParameterError, match="aspect"):
        jg.scenes.drum(shape="ellipse", aspect=1.5)
    with pytest.raises(ParameterError, match="dx"):  # the minor axis needs 12 cells too
        jg.scenes.drum(diameter=0.1, dx=5e-3, shape="ellipse", aspect=0.5)
    with pytest.raises(ParameterError, match="split"):
        jg.scenes.drum(split="checkerboard")


def test_elliptic_drum_turns_its_bed_and_conserves_it():
    """A sixteenth of a revolution of the flow-solver drum with an elliptic wall that turns with it:
    the material is conserved to round-off, stays within about half a cell of the turning wall
    (the grid contact's penetration, as in the circular drum: 4-5 % of the bed sits in cells
    whose centre is half a cell inside the wall), and is carried up the rising side."""
    p = jg.Params(fill=0.4, E=1e5, rpm=15.0, phi=25.0, mu=0.3, rho=930.0)
    scene = jg.scenes.drum(diameter=0.1, dx=5e-3, shape="ellipse", aspect=0.6, effects=FLOW,
                           precision="float64", params=p)
    traj = jg.simulate_pure(scene, p, 0.25, 0.125)
    m = jnp.sum(traj.mechanics.m, axis=(1, 2))
    np.testing.assert_allclose(m, m[0], rtol=1e-12)
    wall = scene.motion.bodies[0]
    x = scene.grid.cell_centers(jnp.float64)
    deep = wall.distance(x, traj.t[-1], p) < -0.5 * scene.grid.dx  # inside the turned wall
    assert float(jnp.sum(traj.evf[-1] * deep) / jnp.sum(traj.evf[-1])) < 0.1
    com = float(jnp.sum(traj.evf[-1] * x[0]) / jnp.sum(traj.evf[-1]))
    assert com > 1e-3  # counter-clockwise: the bed rides up on the +x side (5.6 mm at 0.25 s)


def test_scene_file_names_the_shape():
    scene, _, _ = jg.load_scene_file("drum", ['scene.shape="square"', "scene.aspect=0.8"])
    assert type(scene.initial).__name__ == "ShapedBed" and scene.motion.bodies[0].moves_shape
