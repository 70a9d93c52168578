"""Nonlocal granular fluidity (material "nonlocal": jaxgran.material.nonlocal_return, the
neighbour coupling jaxgran.mechanics.lagrangian.fluidity_neighbours): A = 0 is the mu(I) return,
the fluidity equation's steady solution for a step in g_loc against the analytic one (second order
in dx), the maximum principle, creep below yield, zero-flux boundaries, a flow run and its
gradient in A_nl."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.core.grid import Grid
from jaxgran.mechanics import lagrangian
from jaxgran.mechanics import material as mat

MU_S, MU_2, I_0, D_P, RHO_S = 0.382, 0.643, 0.279, 2e-3, 1500.0
K, G = mat.elastic_moduli(1e5, 0.3)
DT = 1e-4


def _stress(p, ratio):
    """Plane-strain stored stress with pressure p [Pa] and tau / p = ratio (pure xy shear)."""
    p, ratio = np.broadcast_arrays(np.asarray(p, float), np.asarray(ratio, float))
    out = np.zeros(p.shape + (4,))
    out[..., :3] = -p[..., None]
    out[..., 3] = ratio * p
    return jnp.asarray(out)


def _nonlocal(stress, A, dx, g_sum, n_nb):
    return mat.nonlocal_return(stress, K, G, DT, MU_S, MU_2, I_0, D_P, RHO_S, A, dx, g_sum, n_nb)


def test_zero_amplitude_is_the_mu_i_return():
    rng = np.random.default_rng(3)
    trial = jnp.asarray(rng.normal(size=(500, 4)) * 100.0 - 150.0 * np.array([1, 1, 1, 0]))
    trial = trial.at[0].set(0.0)  # zero stress: elastic, unchanged
    local = mat.mu_i_return(trial, K, G, DT, MU_S, MU_2, I_0, D_P, RHO_S)
    # neighbours' fluidity must not matter at A = 0
    out = _nonlocal(trial, 0.0, D_P, jnp.full(500, 37.0), jnp.full(500, 4.0))
    scale = float(jnp.max(jnp.abs(trial)))
    np.testing.assert_allclose(out.stress, local.stress, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(out.gamma_dot_p, local.gamma_dot_p, rtol=1e-12, atol=1e-12)
    assert np.array_equal(out.region, local.region)
    assert bool(jnp.any(local.region == mat.PLANE)) and bool(jnp.any(local.region == mat.APEX))


def _steady_fluidity(trial, A, grid, live, sweeps):
    """The fluidity equation solved by repeating the solver's own Jacobi sweep on fixed trials."""
    def sweep(g, _):
        g_sum, n_nb = lagrangian.fluidity_neighbours(g, live, grid)
        return _nonlocal(trial, A, grid.dx, g_sum, n_nb).fluidity, None
    g, _ = jax.lax.scan(sweep, jnp.zeros(grid.shape), None, length=sweeps)
    return g


def _step_case(n_cells, length=0.2, A=0.48):
    """1D column (n, 1) of length [m] (18 xi: the zero-flux ends are e^-9 away): flowing (mu
    above mu_s) in x < 0, below mu_s by the same |mu - mu_s| in x > 0, so xi is uniform and
    g = g0 (1 - e^(x/xi) / 2) for x < 0, g0 e^(-x/xi) / 2 for x > 0."""
    dx = length / n_cells
    grid = Grid((n_cells, 1), dx, origin=(-length / 2, 0.0))
    x = grid.axis_coords(0)
    p = 200.0
    left = _stress(p, 0.55)
    loc = mat.mu_i_return(left, K, G, DT, MU_S, MU_2, I_0, D_P, RHO_S)
    p_l, tau_l = -float(jnp.sum(loc.stress[:3])) / 3, abs(float(loc.stress[3]))
    mu_loc = tau_l / p_l
    g0 = float(loc.gamma_dot_p) / mu_loc
    right = _stress(p, 2 * MU_S - mu_loc)
    trial = jnp.where((x < 0)[:, None, None], left, right)
    xi = A * D_P / np.sqrt(mu_loc - MU_S)
    exact = np.where(x < 0, g0 * (1 - 0.5 * np.exp(x / xi)), 0.5 * g0 * np.exp(-x / xi))
    return trial, grid, exact, g0, xi


def test_step_in_local_fluidity_matches_the_analytic_profile_at_second_order():
    errors = []
    for n in (120, 240, 480):
        trial, grid, exact, g0, xi = _step_case(n)
        live = jnp.ones(grid.shape, bool)
        sweeps = int(600 * (xi / grid.dx) ** 2) + 200  # converged to round-off
        g = _steady_fluidity(trial, 0.48, grid, live, sweeps)[:, 0]
        errors.append(float(np.max(np.abs(np.asarray(g) - exact))) / g0)
    orders = np.log2(np.asarray(errors[:-1]) / np.asarray(errors[1:]))
    assert errors[-1] < 5e-4, errors
    assert np.all(orders > 1.75) and orders[-1] > 1.9, (errors, orders)


def test_maximum_principle_and_zero_flux_boundary():
    """g stays in [0, max g_loc]; a region cut off by dead cells keeps a uniform g_loc exactly
    (zero flux through the faces to the dead cells and to the grid edge)."""
    grid = Grid((12, 9), 2e-3)
    rng = np.random.default_rng(5)
    trial = _stress(rng.uniform(50, 500, grid.shape), rng.uniform(0.1, 0.6, grid.shape))
    live = jnp.asarray(rng.uniform(size=grid.shape) > 0.2)
    g = _steady_fluidity(trial, 0.48, grid, live, 2000)
    local = mat.mu_i_return(trial, K, G, DT, MU_S, MU_2, I_0, D_P, RHO_S)
    mu = np.abs(np.asarray(local.stress[..., 3])) / np.asarray(-local.stress[..., 0])
    g_loc = np.where(np.asarray(local.region) == mat.PLANE, np.asarray(local.gamma_dot_p) / mu, 0.0)
    assert float(jnp.min(g)) >= 0.0 and float(jnp.max(g)) <= g_loc.max() * (1 + 1e-12)
    # uniform flowing state on the live cells: g = g_loc there whatever the dead cells hold
    one = _stress(200.0, 0.55)
    loc = mat.mu_i_return(one, K, G, DT, MU_S, MU_2, I_0, D_P, RHO_S)
    ref = float(loc.gamma_dot_p) * 200.0 / abs(float(loc.stress[3]))  # g_loc = gamma_dot / mu
    g_u = _steady_fluidity(jnp.broadcast_to(one, grid.shape + (4,)), 0.48, grid, live, 2000)
    np.testing.assert_allclose(np.asarray(g_u)[np.asarray(live)], ref, rtol=1e-12)


def test_periodic_neighbours_wrap():
    grid = Grid((5, 4), 1e-3, periodic=(True, False))
    g = jnp.arange(20.0).reshape(5, 4)
    total, count = lagrangian.fluidity_neighbours(g, jnp.ones((5, 4), bool), grid)
    # cell (0, 0): x-neighbours 4 (wrapped) and 1, y-neighbour (0, 1); y is a wall below
    assert float(count[0, 0]) == 3.0 and float(total[0, 0]) == float(g[4, 0] + g[1, 0] + g[0, 1])
    assert float(count[2, 1]) == 4.0


def test_creep_below_yield():
    """A cell below mu_s with fluid neighbours creeps: its deviatoric stress relaxes at fixed p and
    its plastic shear rate is g mu with the g of the sweep."""
    trial = _stress(300.0, 0.2)
    out = _nonlocal(trial, 0.48, D_P, jnp.asarray(4 * 20.0), jnp.asarray(4.0))
    a, w = 0.48**2, MU_S - 0.2
    g = 4 * a * 20.0 / (4 * a + w)
    np.testing.assert_allclose(float(out.fluidity), g, rtol=1e-12)
    tau = 0.2 * 300.0 / (1 + G * DT * g / 300.0)
    np.testing.assert_allclose(float(out.stress[3]), tau, rtol=1e-12)
    np.testing.assert_allclose(float(jnp.sum(out.stress[:3])), -900.0, rtol=1e-14)
    np.testing.assert_allclose(float(out.gamma_dot_p), g * tau / 300.0, rtol=1e-12)
    assert int(out.region) == mat.PLANE
    # without fluid neighbours it stays elastic, bitwise
    still = _nonlocal(trial, 0.48, D_P, jnp.asarray(0.0), jnp.asarray(4.0))
    assert np.array_equal(np.asarray(still.stress), np.asarray(trial)) and int(still.region) == mat.ELASTIC


def _drum(material, precision="float64"):
    return jg.scenes.drum(dx=5e-3, effects=("mechanics", "convection"), material=material,
                          precision=precision, params=jg.Params(E=1e5))


@pytest.mark.parametrize("precision", ["float64", pytest.param("float32", marks=pytest.mark.heavy)])
def test_flow_drum_zero_amplitude_is_mu_i_and_the_fluidity_spreads(precision):
    """The 5 mm drum over 100 steps at 30 rpm: A_nl = 0 gives the "mu_i" run (float64 1e-8,
    float32 5e-3 of the largest speed: the two paths differ in round-off, which 100 steps of
    the limited remap amplify; with THINC's jump threshold 3.2e-9 and 1.06e-3 in one node of
    722, and since the momentum remap's upwinding by the mass flux (9f5ccad) 3.3e-3 in two
    nodes of 722 in float32, the failure message of the old tolerance), A_nl = 0.48 makes more cells flow."""
    base = jg.Params(E=1e5, rpm=30.0)
    t_end = 100 * _drum("mu_i").dt
    local = jg.simulate_pure(_drum("mu_i", precision), base, t_end, t_end).final.mechanics
    scene = _drum("nonlocal", precision)
    run = jax.jit(lambda p: jg.simulate_pure(scene, p, t_end, t_end).final.mechanics)
    zero = run(base.replace(A_nl=0.0))
    tol = 1e-8 if precision == "float64" else 5e-3
    scale = float(jnp.max(jnp.abs(local.vel)))
    np.testing.assert_allclose(zero.vel, local.vel, rtol=0, atol=tol * scale)
    assert float(jnp.max(zero.fluidity)) > 0.0 and float(jnp.max(local.fluidity)) == 0.0
    spread = run(base)
    assert bool(jnp.all(jnp.isfinite(spread.stress)))
    flowing = lambda mech: int(jnp.sum(mech.gamma_dot > 1e-2))  # noqa: E731
    assert flowing(spread) > flowing(local), (flowing(spread), flowing(local))


@pytest.mark.heavy
def test_gradient_in_the_amplitude_matches_central_differences():
    """jax.grad of the kinetic energy after 150 steps (5 mm drum, float64) in A_nl."""
    scene = _drum("nonlocal")
    base = jg.Params(E=1e5, rpm=30.0)
    t_end = 150 * scene.dt

    def kinetic(A):
        mech = jg.simulate_pure(scene, base.replace(A_nl=A), t_end, t_end).final.mechanics
        return jnp.sum(mech.vel**2)

    f = jax.jit(kinetic)
    ad = float(jax.jit(jax.grad(kinetic))(0.48))
    # a small step: at h = 1e-4 some cell's switch (connected, live neighbour) moves inside
    # [A - h, A + h] and the difference quotient reads -0.057 against -0.0283 (h = 1e-5, 1e-6,
    # superbee fields); with the van Leer fields (86c204d) h = 1e-6 / 1e-7 are round-off bound
    # (2.3e-4 / 8.3e-4 from jax.grad's -0.0111555) and h = 1e-5 gives 2.7e-5. At ab205db the
    # derivative is -6.565e-4 by jax.grad (which change since 86c204d moved it is not
    # bisected) and the quotient scatters by 2e-4 of it over h: -6.6037 / -6.5682 / -6.5670 /
    # -6.5682 / -6.5793e-4 at h = 1e-4 / 3e-5 / 1e-5 / 3e-6 / 1e-6 (a one-off scan): 5e-4
    h = 1e-5
    fd = (float(f(0.48 + h)) - float(f(0.48 - h))) / (2 * h)
    assert abs(fd) > 0
    assert abs(ad - fd) <= 5e-4 * abs(fd), (ad, fd)
