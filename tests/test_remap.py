"""A2 and the convection operator against exact answers."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.core import stencils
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


def test_van_leer_derivative_exact_and_finite_at_tiny_differences():
    """Van Leer's slope 2ab / (a + b): its derivative (2 b^2 / (a + b)^2, 2 a^2 / (a + b)^2)
    against the closed form in float64, and finite in float32 for differences near 1e-19, where
    the quotient rule's cotangent times 1 / (a + b)^2 overflows (the float32 shear cell at
    phi = 89 deg: a NaN gradient)."""
    a = jnp.asarray([0.3, 2.0, -1.5, 1e-3, 4.0], jnp.float64)
    b = jnp.asarray([0.7, 0.5, -0.2, 5.0, -1.0], jnp.float64)
    da, db = jax.vmap(jax.grad(lambda a, b: advection.limited_slope(a, b, "vanleer"), (0, 1)))(a, b)
    same = a * b > 0
    np.testing.assert_allclose(da, np.where(same, 2 * b**2 / (a + b) ** 2, 0.0), rtol=1e-14)
    np.testing.assert_allclose(db, np.where(same, 2 * a**2 / (a + b) ** 2, 0.0), rtol=1e-14)
    np.testing.assert_allclose(advection.limited_slope(a, b, "vanleer"),
                               np.where(same, 2 * a * b / (a + b), 0.0), rtol=1e-14)
    tiny = jnp.asarray([2e-19, 1e-19], jnp.float32)
    g = jax.grad(lambda x: 1e3 * advection.limited_slope(x[0], x[1], "vanleer"))(tiny)
    assert bool(jnp.all(jnp.isfinite(g))) and float(g[0]) > 0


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


def _profile_mean(a, beta, nu):
    """Mean over [1 - nu, 1] of the rising tanh step of cell mean ``a``, by bisection for its
    centre and a 2e5-point midpoint rule (the reference for the closed form)."""
    xi = (np.arange(200000) + 0.5) / 200000
    lo_c, hi_c = -50.0, 50.0
    for _ in range(200):
        c = 0.5 * (lo_c + hi_c)
        mean = np.mean(0.5 * (1 + np.tanh(beta * (xi - c))))
        lo_c, hi_c = (c, hi_c) if mean > a else (lo_c, c)
    slab = 1 - nu + nu * xi
    return np.mean(0.5 * (1 + np.tanh(beta * (slab - c))))


@pytest.mark.parametrize("beta", [0.5, 3.5, 10.0])
def test_thinc_slab_mean_against_quadrature(beta):
    """The closed-form slab mean of the THINC step equals quadrature of the profile; over the
    whole cell (nu = 1) it is the cell mean itself, as nu -> 0 the profile's face value."""
    with jax.enable_x64(True):
        for a in (0.02, 0.3, 0.5, 0.77, 0.98):
            for nu in (1e-9, 1e-3, 0.25, 1.0):
                got = float(advection._tanh_slab_mean(jnp.float64(a), beta, jnp.float64(nu)))
                np.testing.assert_allclose(got, _profile_mean(a, beta, nu), rtol=0, atol=2e-9)
            np.testing.assert_allclose(float(advection._tanh_slab_mean(jnp.float64(a), beta, 1.0)), a,
                                       rtol=0, atol=1e-13)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_thinc_slab_mean_derivative_at_small_courant_numbers(dtype):
    """d(slab mean)/d(nu) tends to its limit -beta sech^2(A) / 4 as the slab shrinks, in both
    precisions, down to nu = 1e-30 (the quotient's derivative was 1.002 instead of -0.374 at
    nu = 1e-12 and -inf at 1e-22 in float32, a one-off check of the code before ab205db:
    cancellation, then overflow); the value is the
    same either side of the series' threshold eps^(1/3) / beta to round-off, and the
    derivatives there agree with float64 central differences of the exact formula."""
    with jax.enable_x64(True):
        dt, beta, a = jnp.dtype(dtype), 3.5, 0.3

        def mean(n, kind=dt):
            return advection._tanh_slab_mean(jnp.asarray(a, kind), jnp.asarray(beta, kind), n)

        f, grad = jax.jit(mean), jax.jit(jax.grad(mean))
        t = math.tanh(beta * (1 - a) + 0.5 * (math.log(math.expm1(2 * beta * a))
                                              - math.log(math.expm1(2 * beta * (1 - a)))))
        limit = -beta * (1 - t * t) / 4
        for nu in (1e-12, 1e-22, 1e-30):
            np.testing.assert_allclose(float(grad(jnp.asarray(nu, dt))), limit, rtol=1e-5)
        edge = float(jnp.finfo(dt).eps) ** (1 / 3) / beta
        below, above = f(jnp.asarray(edge * (1 - 1e-3), dt)), f(jnp.asarray(edge * (1 + 1e-3), dt))
        slope = float(grad(jnp.asarray(edge, dt)))
        np.testing.assert_allclose(float(above) - float(below), slope * 2e-3 * edge,
                                   atol=8 * float(jnp.finfo(dt).eps))
        for nu in (0.3 * edge, 3 * edge, 0.01, 0.2):
            h = 1e-4 * nu
            up, down = (float(mean(jnp.float64(nu + s * h), jnp.float64)) for s in (1, -1))
            fd = (up - down) / (2 * h)
            np.testing.assert_allclose(float(grad(jnp.asarray(nu, dt))), fd, rtol=2e-4)


def _translate_step(thinc, courant, cells=20.0, n=64):
    """A 1D step (1 on a third of a periodic line) carried ``cells`` cells by ``advection.sweep``."""
    g = Grid((n,), 1.0, periodic=(True,))
    e0 = jnp.asarray((np.arange(n) < n // 3).astype(float))
    cr = jnp.full(n + 1, courant)
    conc = jnp.zeros((1, n))

    def step(e, _):
        e, _, _ = advection.sweep(e, conc, cr, None, None, g, 0, "superbee", False, thinc=thinc)
        return e, None

    return np.asarray(jax.jit(lambda e: jax.lax.scan(step, e, None, int(round(cells / courant)))[0])(e0)), e0


@pytest.mark.parametrize("courant", [0.3, 0.01])
def test_thinc_keeps_a_carried_step_within_two_cells(courant):
    """Carried 20 cells, a step stays bounded and conserved; with THINC each of its two fronts
    holds at most 2 cells between 1e-3 and 1 - 1e-3, where superbee spreads it over more."""
    with jax.enable_x64(True):
        width = {}
        for thinc in (0.0, 3.5):
            e, e0 = _translate_step(thinc, courant)
            assert e.min() >= -1e-15 and e.max() <= 1 + 1e-15
            np.testing.assert_allclose(e.sum(), float(e0.sum()), rtol=1e-13)
            width[thinc] = int(((e > 1e-3) & (e < 1 - 1e-3)).sum())
        assert width[3.5] <= 4 < width[0.0], width


def test_thinc_sharpens_an_inclined_front_and_stays_differentiable():
    """A plane front at 29 deg to the x axis carried diagonally across a periodic square in
    float64: THINC holds fewer partly filled cells than superbee, within [0, 1], mass to
    round-off; its derivative with respect to the flow speed is finite and matches central
    differences."""
    with jax.enable_x64(True):
        n = 48
        g = Grid((n, n), 1.0 / n, periodic=(True, True))
        x = (np.arange(n) + 0.5) / n
        X, Y = np.meshgrid(x, x, indexing="ij")
        e0 = jnp.asarray((np.abs(Y - 0.5 - 0.55 * (X - 0.5) * (np.abs(X - 0.5) < 0.4)) < 0.2).astype(float))
        conc = jnp.zeros((1, n, n))

        def run(thinc, speed, steps=400):
            def step(e, _):
                e, _, _ = advection.sweep(e, conc, jnp.full((n + 1, n), speed), None, None, g, 0,
                                          "superbee", False, thinc=thinc)
                e, _, _ = advection.sweep(e, conc, jnp.full((n, n + 1), 0.4 * speed), None, None, g, 1,
                                          "superbee", False, thinc=thinc)
                return e, None
            return jax.lax.scan(step, e0, None, steps)[0]

        partial = {}
        for thinc in (0.0, 3.5):
            e = np.asarray(jax.jit(run, static_argnums=0)(thinc, 0.1))
            assert e.min() >= -1e-15 and e.max() <= 1 + 1e-15
            np.testing.assert_allclose(e.sum(), float(e0.sum()), rtol=1e-13)
            partial[thinc] = int(((e > 1e-3) & (e < 1 - 1e-3)).sum())
        assert partial[3.5] < 0.7 * partial[0.0], partial
        loss = jax.jit(lambda s: jnp.sum(run(3.5, s, 40) ** 2))
        grad = float(jax.grad(loss)(0.1))
        fd = (float(loss(0.1 + 1e-6)) - float(loss(0.1 - 1e-6))) / 2e-6
        assert np.isfinite(grad) and abs(grad - fd) <= 1e-5 * abs(fd), (grad, fd)


def test_thinc_leaves_small_jumps_to_the_limiter_and_blends_continuously():
    """Below ``THINC_JUMP`` (a compressed bulk's m - 1 ~ 1e-3) the face values are the limiter's
    bit for bit; above it THINC's; across it the face value of a scaled step is continuous in
    the step's size (no switch for central differences to straddle)."""
    with jax.enable_x64(True):
        n = 16
        g = Grid((n,), 1.0, periodic=(True,))
        x = np.arange(n)
        cr = jnp.full(n + 1, 0.2)
        profile = jnp.asarray(np.clip((x - 5.6) / 2.0, 0.0, 1.0))  # a front two cells wide
        thinc = lambda q: advection.interface_face_values(q, cr, g, 0, "superbee", 3.5)  # noqa: E731
        tvd = lambda q: advection.face_values(q, cr, g, 0, "superbee")  # noqa: E731
        small = 1.0 + 4e-3 * profile
        np.testing.assert_array_equal(np.asarray(thinc(small)), np.asarray(tvd(small)))
        big = 0.5 * profile
        assert float(jnp.max(jnp.abs(thinc(big) - tvd(big)))) > 1e-2
        sizes = np.linspace(0.0, 0.15, 301)
        faces = np.array([np.asarray(thinc(s * profile)) / max(s, 1e-300) for s in sizes[1:]])
        assert np.max(np.abs(np.diff(faces, axis=0))) < 0.02, np.max(np.abs(np.diff(faces, axis=0)))


def test_unit_interval_clips_values_and_passes_derivatives():
    """The flow remap's concentrations: round-off past [0, 1] is clipped in value, while the
    derivative stays the update's (the clip corrects round-off, not the scheme)."""
    c = jnp.array([-3e-5, 0.0, 0.3, 1.0, 1.0 + 3e-5])
    np.testing.assert_array_equal(np.asarray(stencils.unit_interval(c)), [0.0, 0.0, 0.3, 1.0, 1.0])
    g = jax.grad(lambda x: jnp.sum(jnp.arange(1.0, 6.0) * stencils.unit_interval(x)))(c)
    np.testing.assert_array_equal(np.asarray(g), np.arange(1.0, 6.0))
