"""The smooth contact law and loose-fill corner (issue 16): the sharp law's guarantees kept, the
sharp law recovered as the widths go to 0, inputs checked, and gradients through the flow drum
that agree between forward mode, reverse mode and central differences."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import bed
from jaxgran.core.grid import Grid
from jaxgran.mechanics.contact import apply_contact
from jaxgran.mechanics.granular import GranularMechanics
from jaxgran.mechanics.lagrangian import loose_relaxation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import g1_gradient_check as g1  # noqa: E402  (G1's central-difference steps and sharp widths)

X_RANGE = (-0.02125, 0.02625)


def _floor_contact(vn, vt, mu, width):
    """Relative velocities (vt, vn) [m/s] of nodes on a floor (outward normal +y) after contact."""
    grid = Grid((1, len(vn) - 1), 1.0)
    vel = jnp.stack([vt, vn], axis=-1)[None]
    floor = lambda x: x[1] + 10.0  # noqa: E731  (every node within the band)
    new, _, _ = apply_contact(vel, jnp.ones(grid.node_shape), grid, floor, jnp.zeros_like(vel), mu, 1e-3,
                              band=1e9, approach_width=width, slip_width=width)
    return new[0, :, 0], new[0, :, 1]


def test_smooth_contact_keeps_coulomb_and_no_penetration_and_tends_to_the_sharp_law():
    rng = np.random.default_rng(0)
    vn = jnp.asarray(rng.normal(0.0, 2e-3, 400))
    vt = jnp.asarray(np.abs(rng.normal(0.0, 2e-3, 400)))
    vt_sharp, vn_sharp = _floor_contact(vn, vt, 0.3, 0.0)
    for w in (1e-3, 1e-4, 1e-5):
        vt_new, vn_new = _floor_contact(vn, vt, 0.3, w)
        dn = vn_new - vn
        assert float(vn_new.min()) >= -1e-15 and float(dn.min()) >= 0.0  # no penetration, no pull
        assert bool(jnp.all((vt_new >= 0) & (vt_new <= vt)))
        assert bool(jnp.all(vt - vt_new <= 0.3 * dn + 1e-14 * vt))  # Coulomb, to round-off
        assert float(jnp.abs(vn_new - vn_sharp).max()) <= w * np.log(2) * (1 + 1e-9)
        assert float(jnp.abs(vt_new - vt_sharp).max()) <= 2 * w


def test_smooth_contact_is_differentiable_at_the_switches():
    """At vn = 0 and at vt = mu |vn| the sharp law has a kink; the smooth one a finite, continuous
    slope (left and right derivatives equal)."""
    def vt_after(vt, vn):
        return _floor_contact(jnp.stack([vn, vn]), jnp.stack([vt, vt]), 0.3, 1e-3)[0][0]

    g = jax.grad(vt_after, argnums=(0, 1))
    for vt, vn in ((1e-3, 0.0), (3e-4, -1e-3)):
        left = np.asarray(g(vt - 1e-9, vn - 1e-9))
        right = np.asarray(g(vt + 1e-9, vn + 1e-9))
        assert np.all(np.isfinite(left)) and np.allclose(left, right, rtol=1e-4)


def test_loose_width_rounds_only_the_corner():
    m = jnp.asarray([0.0, 0.3, 0.5, 0.56, 0.7, 1.0])
    sharp = loose_relaxation(m, 1e-4, 12.0, 5e-3, 0.5)
    smooth = loose_relaxation(m, 1e-4, 12.0, 5e-3, 0.5, 5e-3)
    np.testing.assert_allclose(smooth[:2], sharp[:2], rtol=1e-6)
    assert float(smooth[4]) == 1.0 and float(smooth[5]) == 1.0  # a connected cell keeps its stress
    assert float(sharp[2]) == 1.0 > float(smooth[2])


@pytest.mark.parametrize("field", ["approach_width", "slip_width", "loose_width"])
def test_widths_refused_outside_their_range(field):
    with pytest.raises(jg.ParameterError, match=field):
        GranularMechanics(**{field: -1.0})


SMOOTH = {"approach_width": 5.0, "slip_width": 5.0, "loose_width": 5e-3}
WIDE = {"approach_width": 20.0, "slip_width": 20.0, "loose_width": 0.02}


def _angle(steps, names, widths=SMOOTH, with_mixing: bool = False, material: str = "mohr_coulomb"):
    """x -> final surface angle [deg] of the 5 mm drum (30 rpm) after ``steps`` flow steps from
    rest with ``base.names = x``, the contact widths ``widths`` (``with_mixing``: the stack of
    the angle and the final mixing index [-]); with x0 and the scene."""
    base = jg.Params(phi=25.0, rpm=30.0, E=1e5, mu=0.3, rho=930.0, fill=0.4)
    scene = jg.scenes.drum(dx=5e-3, effects=("mechanics", "convection"), precision="float64", params=base,
                           material=material)
    scene = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, **widths))
    solid = scene.motion.solid(scene.grid)
    t_end = steps * scene.dt

    def f(x):
        traj = jg.simulate_pure(scene, base.replace(**dict(zip(names, x))), t_end, t_end)
        angle = bed.repose_angle(traj.evf[-1], scene.grid, X_RANGE, solid)
        return jnp.stack([angle, jg.metrics.mixing_index(traj)[-1]]) if with_mixing else angle

    return f, jnp.asarray([float(getattr(base, n)) for n in names]), scene


@pytest.mark.heavy
def test_jvp_equals_grad_through_the_smooth_flow():
    """d(surface angle)/d(mu) through 200 flow steps of the drum (the smooth contact option):
    forward mode equals reverse mode to round-off."""
    f, x0, scene = _angle(200, ("mu",))
    assert scene.motion.slip_width > 0 and scene.motion.approach_width > 0
    g = float(jax.jit(jax.grad(f))(x0)[0])
    _, t = jax.jit(lambda x: jax.jvp(f, (x,), (jnp.ones_like(x),)))(x0)
    assert g != 0.0 and abs(float(t) - g) <= 1e-10 * abs(g)


@pytest.mark.heavy
@pytest.mark.parametrize("law,material,names", [
    ("sharp", "mohr_coulomb", ("phi", "mu", "rpm", "fill")),
    ("smooth", "mohr_coulomb", ("phi", "mu", "rpm", "fill")),
    ("sharp", "mu_i", ("mu_s", "mu_2", "I_0", "mu")),
])
def test_grad_of_the_angle_and_mixing_matches_central_differences_through_2000_steps(law, material, names):
    """Issue 16's check (docs/theory.md section 10.1, experiments/g1): the final surface angle
    and mixing index of the drum after 2000 flow steps from rest, their derivatives in every
    parameter by jax.grad within 1e-3 of central differences at h and 2h (G1's steps), with the
    default (sharp) contact law and the smooth one, Mohr-Coulomb and mu(I). Before the nodes'
    velocity ramps and the momentum remap's upwinding by the mass flux the outputs jumped
    where a node crossed a threshold (the Mohr-Coulomb angle by ~6e-7 deg a few 1e-6 above
    mu = 0.3, so that h = 1e-5 read 3.199 against jax.grad's 3.2295); ``python
    experiments/g1_gradient_check.py --step-scan 1 2 10 100 1000`` prints the differences
    over the steps."""
    f, x0, _ = _angle(2000, names, g1.SHARP if law == "sharp" else WIDE, with_mixing=True, material=material)
    grad = np.asarray(jax.jit(jax.jacrev(f))(x0))  # (output, name)
    for scale in (1.0, 2.0):
        h = jnp.asarray([g1.STEP[n] for n in names]) * scale
        steps = jnp.eye(len(names)) * h
        y = np.asarray(jax.jit(jax.vmap(f))(jnp.concatenate([x0 + steps, x0 - steps])))
        fd = ((y[:len(names)] - y[len(names):]) / (2 * np.asarray(h))[:, None]).T
        np.testing.assert_allclose(grad, fd, rtol=1e-3)

