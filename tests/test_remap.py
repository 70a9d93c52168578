"""A2 and the convection operator against exact answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.core.grid import Grid
from jaxgran.core.state import Kinematics
from jaxgran.transport import advection

LIMITERS = ("upwind", "minmod", "vanleer", "superbee")


@pytest.mark.parametrize("limiter", LIMITERS[1:])
def test_limiters_in_sweby_region(limiter):
    r = jnp.linspace(-2.0, 6.0, 161)
    phi = advection.limited_slope(r, jnp.ones_like(r), limiter)  # phi(r) for a unit downwind slope
    assert bool(jnp.all(phi[r <= 0] == 0.0))
    pos = r > 0
    assert bool(jnp.all(phi[pos] <= 2 * r[pos] + 1e-14)) and bool(jnp.all(phi <= 2.0 + 1e-14))
    np.testing.assert_allclose(advection.limited_slope(1.0, 1.0, limiter), 1.0)  # phi(1) = 1


def _translate(limiter, n, turns=1.0):
    g = Grid((n,), 1.0 / n, periodic=(True,))
    x = g.axis_coords(0)
    c0 = 0.5 + 0.4 * np.sin(2 * np.pi * x)
    kin = Kinematics((jnp.ones(n + 1),), jnp.zeros(n), jnp.zeros(n, bool))
    f = jax.jit(lambda e, c, p: advection.convection(e, c, kin, g, 0.1, p, limiter=limiter, cfl=0.25,
                                                 dilatation=True, max_substeps=64))
    e, c = jnp.ones(n), jnp.asarray(c0)[None]
    for s in range(int(10 * turns)):
        e, c, _ = f(e, c, s)
    return float(np.mean(np.abs(np.asarray(c[0]) - c0)))


@pytest.mark.parametrize("limiter,order", [("upwind", 0.8), ("minmod", 1.6), ("vanleer", 1.9)])
def test_smooth_translation_order(limiter, order):
    """A sine carried once round a periodic line returns to itself; L1 error order."""
    ns = np.array([32, 64, 128])
    errs = np.array([_translate(limiter, n) for n in ns])
    slope = np.polyfit(np.log(1.0 / ns), np.log(errs), 1)[0]
    assert slope >= order, (errs, slope)


@pytest.fixture(scope="module")
def zalesak_runs():
    out = {}
    for limiter in LIMITERS:
        # the finest mesh only where test_zalesak_accuracy compares at it (a third of the cost)
        for n in (50, 100, 200) if limiter in ("upwind", "minmod", "superbee") else (50, 100):
            scene = jg.scenes.zalesak(n=n, limiter=limiter, precision="float64")
            traj = jax.jit(lambda p: jg.simulate_pure(scene, p, 1.0, 0.25))(jg.Params(rpm=60.0))
            out[limiter, n] = (scene, traj)
    return out


@pytest.mark.parametrize("limiter", LIMITERS)
def test_zalesak_conservation_and_bounds(zalesak_runs, limiter):
    for n in (50, 100, 200):
        if (limiter, n) not in zalesak_runs:
            continue
        scene, traj = zalesak_runs[limiter, n]
        spec = jnp.sum(traj.evf * traj.conc[:, 0], axis=(1, 2))
        np.testing.assert_allclose(spec, spec[0], rtol=1e-12, atol=0)
        np.testing.assert_allclose(jnp.sum(traj.evf, axis=(1, 2)), n * n, rtol=1e-12)
        assert float(traj.conc.min()) >= -1e-14 and float(traj.conc.max()) <= 1 + 1e-14
        assert float(jnp.abs(traj.evf - 1).max()) < 1e-13


def test_zalesak_accuracy(zalesak_runs):
    """L1 error after one turn falls with resolution; limited MUSCL beats upwind by >= 1.5x."""
    l1 = {}
    for (limiter, n), (scene, traj) in zalesak_runs.items():
        l1[limiter, n] = float(jnp.sum(jnp.abs(traj.conc[-1, 0] - traj.conc[0, 0]))) * scene.grid.dx**2
    for limiter in LIMITERS:
        ns = [n for n in (50, 100, 200) if (limiter, n) in l1]
        errs = [l1[limiter, n] for n in ns]
        assert errs == sorted(errs, reverse=True) and len(set(errs)) == len(errs), (limiter, errs)
        finest = ns[-1]  # against upwind on the same mesh
        if limiter != "upwind":
            assert l1["upwind", finest] >= 1.5 * l1[limiter, finest], l1
    # the one-turn disk is exactly where it started: the error is smearing, bounded by the disk
    assert l1["superbee", 200] < 0.15 * 0.0582


def test_no_flux_through_bodies():
    """A solid cell in the middle of a uniform stream keeps evf = 0 and nothing leaks in."""
    n = 16
    g = Grid((n, n), 1.0 / n, periodic=(True, True))
    solid = jnp.zeros((n, n), bool).at[8, 8].set(True)
    evf = jnp.where(solid, 0.0, 1.0)
    kin = Kinematics((jnp.ones((n + 1, n)), jnp.ones((n, n + 1)) * 0.5), jnp.zeros((n, n)), solid)
    conc = jnp.full((1, n, n), 0.3)
    e, c, _ = advection.convection(evf, conc, kin, g, 0.2, 0, limiter="vanleer", cfl=0.25,
                               dilatation=False, max_substeps=64)
    assert float(e[8, 8]) == 0.0
    np.testing.assert_allclose(jnp.sum(e * c[0]), jnp.sum(evf * conc[0]), rtol=1e-14)
