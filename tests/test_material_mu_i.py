"""mu(I) elasto-viscoplastic update (jaxgran.material.mu_i_return / mu_i_update, material "mu_i"):
steady simple shear on mu(I), elastic below yield, the rate-independent limit (= Drucker-Prager with
psi = 0, c = 0), the discrete consistency of the plastic shear rate, AD vs finite differences and
finite gradients at degenerate states, jit/vmap equivalence, Params validation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.core.grid import Grid
from jaxgran.mechanics import lagrangian
from jaxgran.mechanics import material as mat
from jaxgran.mechanics.principal import deviator

MU_S, MU_2, I_0 = 0.382, 0.643, 0.279  # Jop, Forterre & Pouliquen (2006), glass beads
D_P, RHO_S = 1e-3, 2500.0
ret = jax.jit(mat.mu_i_return)


def _mu_ref(inertial, mu_s=MU_S, mu_2=MU_2, I_0=I_0):
    """mu(I), written out independently (Jop et al. 2006, eq. 2)."""
    return mu_s + (mu_2 - mu_s) / (1.0 + I_0 / inertial)


def _p_tau(s):
    """(p, tau) = (-tr s / 3, sqrt(J2)) of stored stresses, numpy."""
    s = np.asarray(s)
    p = -s[..., :3].sum(-1) / 3
    dev = s.copy()
    dev[..., :3] += p[..., None]
    return p, np.sqrt(0.5 * ((dev[..., :3] ** 2).sum(-1) + 2 * (dev[..., 3:] ** 2).sum(-1)))


def _trials(rng, size, n, ratio):
    """Trial stresses with pressure p (log-uniform 10 Pa .. 1 MPa) and tau / p = ratio (array)."""
    p = 10 ** rng.uniform(1, 6, size)
    dev = rng.normal(size=(size, n))
    if n == 4:
        dev[:, 2] = rng.normal(size=size)
    dev[:, :3] -= dev[:, :3].mean(-1, keepdims=True)
    tau = np.sqrt(0.5 * ((dev[:, :3] ** 2).sum(-1) + 2 * (dev[:, 3:] ** 2).sum(-1)))
    dev *= (ratio * p / tau)[:, None]
    dev[:, :3] -= p[:, None]
    return dev, p


@pytest.mark.parametrize("dim", [2, 3])
def test_steady_simple_shear_follows_mu_of_I(dim):
    """(a) Simple shear at imposed gamma_dot and pressure p through lagrangian.constitutive: after 400 steps
    tau / p = mu(I), I = gamma_dot d / sqrt(p / rho_s), to 1e-6 for I = 1e-3 .. 1 and p = 1e2 .. 1e4 Pa.
    (The exact steady plastic rate is gamma_dot sqrt(1 - (tau / G)^2), the Jaumann rotation tilting
    the stress; G / p ~ 4e4 here, so that offset is ~1e-10.)"""
    params = jg.Params(E=1e8, nu=0.3, mu_s=MU_S, mu_2=MU_2, I_0=I_0, d_p=D_P, rho_s=RHO_S)
    inertial = np.array([1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0])
    p0 = np.array([1e2, 1e3, 1e4])
    I_, p_ = (a.ravel() for a in np.meshgrid(inertial, p0))
    gd = I_ * np.sqrt(p_ / RHO_S) / D_P
    dt = 1e-4

    def final(gd, p):
        L = jnp.zeros((dim, dim)).at[0, 1].set(gd)
        s0 = jnp.zeros(4 if dim == 2 else 6).at[:3].set(-p)

        def body(s, _):
            s, deps_eq, g = lagrangian.constitutive(s, L, dt, params, "mu_i")
            return s, g

        s, g = jax.lax.scan(body, s0, None, length=400)
        return s, g[-1]

    s, g = jax.jit(jax.vmap(final))(jnp.asarray(gd), jnp.asarray(p_))
    p, tau = _p_tau(s)
    np.testing.assert_allclose(p, p_, rtol=1e-13)  # the return is deviatoric, Jaumann keeps tr
    np.testing.assert_allclose(tau / p, _mu_ref(I_), rtol=1e-6)
    np.testing.assert_allclose(g, gd, rtol=1e-6)  # the plastic rate takes up the imposed one
    worst = np.max(np.abs(tau / p / _mu_ref(I_) - 1))
    print(f"dim={dim}: max |tau/p / mu(I) - 1| = {worst:.1e} over I = {inertial.tolist()}, p = {p0.tolist()}")


@pytest.mark.parametrize("n", [4, 6])
def test_below_yield_is_purely_elastic(n):
    """(b) tau_tr < mu_s p: the trial stress comes back bitwise, no plastic strain, rate 0; and the
    whole update equals the elastic one for a small strain increment."""
    rng = np.random.default_rng(1)
    trial, _ = _trials(rng, 500, n, rng.uniform(0, 0.999, 500) * MU_S)
    K, G = mat.elastic_moduli(1e7, 0.3)
    out = ret(trial, K, G, 1e-4, MU_S, MU_2, I_0, D_P, RHO_S)
    np.testing.assert_array_equal(out.stress, trial)
    np.testing.assert_array_equal(out.region, mat.ELASTIC)
    assert float(jnp.max(jnp.abs(out.deps_p))) == 0.0 and float(jnp.max(out.gamma_dot_p)) == 0.0
    assert float(jnp.max(out.deps_eq)) == 0.0
    params = jg.Params(E=1e7, nu=0.3)
    s0 = jnp.array([-1e4, -1.2e4, -1.1e4, 1e3])
    L = jnp.array([[1e-2, 3e-2], [-1e-2, 0.0]])
    for material in ("elastic", "mu_i"):
        out = lagrangian.constitutive(s0, L, 1e-4, params, material)
        if material == "elastic":
            ref = out
    for a, b in zip(out, ref):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n", [4, 6])
def test_rate_independent_limit_is_drucker_prager(n):
    """(c) mu_2 = mu_s: tau = mu_s p on return (radial, p kept) for any rate, equal to the existing
    Drucker-Prager return with psi = 0, c = 0, sin(phi) = mu_s -- including tension (both stress-free)
    and zero stress."""
    rng = np.random.default_rng(2)
    trial, p = _trials(rng, 2000, n, rng.uniform(0, 5, 2000) * MU_S)
    trial[:100] *= -1  # tension
    trial[100:110] = 0.0
    K, G = mat.elastic_moduli(1e7, 0.3)
    for I_0_ in (I_0, 1e-6, 1e6):
        out = ret(trial, K, G, 1e-4, MU_S, MU_S, I_0_, D_P, RHO_S)
        dp = mat.return_mapping(
            trial, K, G, np.degrees(np.arcsin(MU_S)), 0.0, 0.0, yield_surface="drucker_prager"
        )
        scale = np.abs(trial).max(-1, keepdims=True) + 1e-300
        assert np.all(np.abs(np.asarray(out.stress - dp.stress)) <= 1e-13 * scale)
        assert np.all(np.abs(np.asarray(out.deps_p - dp.deps_p)) <= 1e-13 * scale / G)
        np.testing.assert_array_equal(out.region, dp.region)  # ELASTIC, PLANE (the cone), APEX
    plastic = np.asarray(out.region) == mat.PLANE
    assert plastic.sum() > 1000 and (np.asarray(out.region) == mat.APEX).sum() >= 100
    p_new, tau = _p_tau(out.stress)
    np.testing.assert_allclose(p_new[plastic], p[plastic], rtol=1e-13)
    np.testing.assert_allclose(tau[plastic], MU_S * p[plastic], rtol=1e-12)
    np.testing.assert_array_equal(out.stress[:100], 0.0)


@pytest.mark.parametrize("n", [4, 6])
def test_plastic_shear_rate_solves_the_return(n):
    """(d) tau_tr - G dt gamma_dot_p = p mu(I(gamma_dot_p)) to round-off of tau_tr, over trial ratios
    just above mu_s to 1e3 mu_s and G dt over 6 decades (I from ~1e-12 to ~1e7); the stress keeps its
    pressure and deviatoric direction, and gamma_dot_p = sqrt(2 e_p : e_p) / dt."""
    rng = np.random.default_rng(3)
    size = 4000
    G = 10 ** rng.uniform(5, 8, size)
    dt = 10 ** rng.uniform(-6, -3, size)
    mu_s = rng.uniform(0, 0.6, size)
    mu_2 = mu_s + rng.uniform(0, 0.6, size)
    trial, p = _trials(rng, size, n, mu_s * (1 + 10 ** rng.uniform(-12, 3, size)) + 1e-9)
    out = ret(trial, 2 * G, G, dt, mu_s, mu_2, I_0, D_P, RHO_S)
    assert np.all(np.asarray(out.region) == mat.PLANE)
    g = np.asarray(out.gamma_dot_p)
    _, tau_tr = _p_tau(trial)
    i_num = g * D_P / np.sqrt(p / RHO_S)
    resid = tau_tr - G * dt * g - p * _mu_ref(i_num, mu_s, mu_2)
    assert np.max(np.abs(resid) / tau_tr) < 1e-12
    p_new, tau = _p_tau(out.stress)
    np.testing.assert_allclose(p_new, p, rtol=1e-13)
    # round-off of tau extracted from the stored stress is relative to p (mu_s may be ~0)
    assert np.all(np.abs(tau - p * _mu_ref(i_num, mu_s, mu_2)) <= 1e-12 * (tau + p))
    assert np.all(tau >= mu_s * p * (1 - 1e-14)) and np.all(tau <= mu_2 * p * (1 + 1e-14))
    dev_tr, dev = np.asarray(deviator(trial)), np.asarray(deviator(out.stress))
    np.testing.assert_allclose(
        dev, dev_tr * (tau / tau_tr)[:, None], rtol=1e-12, atol=1e-13 * np.abs(trial).max()
    )
    # from deps_p = C (trial - returned): cancellation, so round-off relative to the stress scale
    assert np.all(np.abs(mat.shear_rate(out.deps_p, dt) - g) <= 1e-12 * (p + tau_tr) / (G * dt))
    print(
        f"n={n}: I in [{i_num.min():.1e}, {i_num.max():.1e}], max |residual| / tau_tr = "
        f"{np.max(np.abs(resid) / tau_tr):.1e}"
    )


def test_helpers_and_disconnected_cells():
    """inertial_number / friction_mu_i at the ends; p <= 0 (unless the stress is zero) gives zero
    stress, APEX, rate tau_tr / (G dt)."""
    np.testing.assert_allclose(mat.inertial_number(2.0, 1e3, 1e-3, 2500.0), 2e-3 * np.sqrt(2.5), rtol=1e-14)
    assert float(mat.inertial_number(1.0, 0.0, 1e-3, 2500.0)) == np.inf
    np.testing.assert_allclose(
        mat.friction_mu_i(jnp.array([0.0, I_0, jnp.inf]), MU_S, MU_2, I_0),
        [MU_S, 0.5 * (MU_S + MU_2), MU_2],
        rtol=1e-14,
    )
    K, G = mat.elastic_moduli(1e6, 0.3)
    trial = jnp.array([[1e3, -1e3, 0.0, 5e2], [2e2, 1e2, 3e2, 0.0], [0.0, 0.0, 0.0, 0.0]])
    out = ret(trial, K, G, 1e-4, MU_S, MU_2, I_0, D_P, RHO_S)
    np.testing.assert_array_equal(out.stress, 0.0)
    np.testing.assert_array_equal(out.region, [mat.APEX, mat.APEX, mat.ELASTIC])  # zero stress: elastic
    _, tau_tr = _p_tau(trial)
    np.testing.assert_allclose(out.gamma_dot_p, tau_tr / (G * 1e-4), rtol=1e-12)
    np.testing.assert_allclose(mat.shear_rate(out.deps_p, 1e-4), out.gamma_dot_p, rtol=1e-12)


FRICTION = ("mu_s", "mu_2", "I_0", "d_p", "rho_s", "E")


def _sheared(values, L, s0, steps=30, dt=1e-4):
    """Stress after ``steps`` mu(I) updates under the velocity gradient L from s0; values: the
    FRICTION parameters (traced)."""
    params = jg.Params(nu=0.3, **dict(zip(FRICTION, values)))

    def body(s, _):
        return lagrangian.constitutive(s, L, dt, params, "mu_i")[0], None

    return jax.lax.scan(body, s0, None, length=steps)[0]


BASE = np.array([MU_S, MU_2, I_0, D_P, RHO_S, 1e7])
SHEAR = jnp.array([[0.0, 20.0], [0.0, 0.0]])  # gamma_dot = 20 1/s: I ~ 0.03 at p = 1 kPa


GRAD_CASES = {  # (E [Pa], dt [s], steps, initial stress [Pa])
    "steady flow": (1e7, 1e-4, 30, [-1e3, -1e3, -1e3, 0.0]),
    "elastic, then yield (transient)": (1e6, 1e-5, 6, [-1.1e3, -9e2, -1e3, 3e2]),
}


@pytest.mark.parametrize("case", list(GRAD_CASES))
def test_gradients_match_finite_differences(case):
    """(e) d(stress after a few steps) / d(mu_s, mu_2, I_0, d_p, rho_s, E), forward and reverse, equal
    central differences to 1e-6 (relative to the largest component of each column), in steady flow
    and in the transient from an elastic state through yield."""
    E, dt, steps, s0 = GRAD_CASES[case]
    base, s0 = BASE.copy(), jnp.asarray(s0)
    base[-1] = E
    fn = lambda v: _sheared(v, SHEAR, s0, steps, dt)  # noqa: E731
    f = jax.jit(fn)
    rev = jax.jit(jax.jacrev(fn))(jnp.asarray(base))
    fwd = jax.jit(jax.jacfwd(fn))(jnp.asarray(base))
    np.testing.assert_allclose(rev, fwd, rtol=1e-10, atol=1e-10 * float(jnp.abs(fwd).max()))
    worst = {}
    for k, name in enumerate(FRICTION):
        h = 1e-6 * base[k]
        e = np.zeros(len(base))
        e[k] = h
        fd = np.asarray(f(jnp.asarray(base + e)) - f(jnp.asarray(base - e))) / (2 * h)
        col = np.asarray(fwd[:, k])
        assert np.abs(col).max() > 0, name
        worst[name] = float(np.max(np.abs(col - fd)) / np.abs(col).max())
        # plus the round-off of a central difference (in steady flow d sigma / d E is ~1e-10 relative)
        noise = 1e3 * np.finfo(float).eps * float(np.abs(f(jnp.asarray(base))).max()) / h
        np.testing.assert_allclose(col, fd, rtol=1e-6, atol=1e-6 * np.abs(col).max() + noise, err_msg=name)
    print(
        f"{case}: max |AD - FD| / max |AD| per parameter: "
        + ", ".join(f"{k} {v:.0e}" for k, v in worst.items())
    )


DEGENERATE = {  # (initial stored stress [Pa], velocity gradient [1/s])
    "zero stress, at rest": ([0.0, 0.0, 0.0, 0.0], [[0.0, 0.0], [0.0, 0.0]]),
    "zero stress, sheared (p = 0)": ([0.0, 0.0, 0.0, 0.0], [[0.0, 20.0], [0.0, 0.0]]),
    "hydrostatic, zero shear rate": ([-1e3, -1e3, -1e3, 0.0], [[0.0, 0.0], [0.0, 0.0]]),
    "pure shear stress, p = 0": ([0.0, 0.0, 0.0, 4e2], [[0.0, 0.0], [0.0, 0.0]]),
    "tension": ([2e2, 1e2, 1.5e2, 0.0], [[1.0, 0.0], [0.0, 0.0]]),
    "at the static yield": ([-1e3, -1e3, -1e3, 1e3 * MU_S], [[0.0, 0.0], [0.0, 0.0]]),
    "flowing": ([-1e3, -1e3, -1e3, 0.0], [[0.0, 20.0], [0.0, 0.0]]),
}


def test_gradients_finite_at_degenerate_states():
    """(e) jacrev / jacfwd of one update's outputs w.r.t. every Params leaf (mu_s, mu_2, I_0, phi,
    ...) and the old stress are finite at zero stress, zero shear rate, p = 0, tension and yield."""

    def outputs(s, params, L):
        return jnp.concatenate([jnp.ravel(x) for x in lagrangian.constitutive(s, L, 1e-4, params, "mu_i")])

    params = jax.tree.map(jnp.asarray, jg.Params(E=1e7, sigma_t=1e3))
    rev = jax.jit(jax.jacrev(outputs, (0, 1)))
    fwd = jax.jit(jax.jacfwd(outputs, (0, 1)))
    for name, (s, L) in DEGENERATE.items():
        s, L = jnp.asarray(s), jnp.asarray(L)
        for jac in (rev, fwd):
            leaves = jax.tree.leaves(jac(s, params, L))
            assert all(bool(jnp.all(jnp.isfinite(a))) for a in leaves), name
    # zero stress at rest: the stress stays zero whatever the friction parameters
    g = jax.grad(lambda v: jnp.sum(_sheared(v, jnp.zeros((2, 2)), jnp.zeros(4)) ** 2))(jnp.asarray(BASE))
    np.testing.assert_array_equal(g, 0.0)


def test_jit_vmap_over_parameters_match_a_loop():
    """(f) vmap over (mu_s, mu_2, I_0) == jit per value == eager per value; per-cell parameter arrays
    over a grid of cells == cell-by-cell calls."""
    s0 = jnp.array([-1e3, -1e3, -1e3, 0.0])
    rng = np.random.default_rng(4)
    mu_s = rng.uniform(0.1, 0.5, 8)
    mu_2 = mu_s + rng.uniform(0.0, 0.4, 8)
    i0 = 10 ** rng.uniform(-2, 0, 8)

    def run(ms, m2, i):
        return _sheared(jnp.stack([ms, m2, i, *BASE[3:]]), SHEAR, s0, steps=10)

    mapped = jax.jit(jax.vmap(run))(mu_s, mu_2, i0)
    jitted = jax.jit(run)
    for k in range(8):
        one = jitted(mu_s[k], mu_2[k], i0[k])
        np.testing.assert_allclose(mapped[k], one, rtol=1e-13, atol=1e-10)
        if k < 2:
            np.testing.assert_allclose(run(mu_s[k], mu_2[k], i0[k]), one, rtol=1e-12, atol=1e-9)
    # per-cell material constants broadcast over cells
    trial, _ = _trials(rng, 6, 4, rng.uniform(0.2, 3.0, 6))
    K, G = mat.elastic_moduli(1e7, 0.3)
    cells = ret(
        trial.reshape(2, 3, 4),
        K,
        G,
        1e-4,
        mu_s[:6].reshape(2, 3),
        mu_2[:6].reshape(2, 3),
        i0[:6].reshape(2, 3),
        D_P,
        RHO_S,
    )
    for k in range(6):
        one = ret(trial[k], K, G, 1e-4, mu_s[k], mu_2[k], i0[k], D_P, RHO_S)
        np.testing.assert_allclose(cells.stress.reshape(6, 4)[k], one.stress, rtol=1e-13, atol=1e-10)
        np.testing.assert_allclose(cells.gamma_dot_p.reshape(6)[k], one.gamma_dot_p, rtol=1e-13)


def test_lagrangian_step_accepts_mu_i():
    """The material is selected like the others (static string), and a short settling run is finite."""
    assert "mu_i" in lagrangian.MATERIALS
    grid = Grid((4, 6), 5e-3)
    fixed = np.zeros(grid.node_shape + (2,), bool)
    fixed[0, :, 0] = fixed[-1, :, 0] = fixed[:, 0, :] = True
    params = jg.Params(E=1e5, nu=0.3)
    dt = float(lagrangian.stable_dt(1e5, 0.3, float(params.rho), grid.dx))
    evf = jnp.ones(grid.shape)

    def body(s, _):
        s, g = lagrangian.lagrangian_step(
            s, evf, grid, dt, params, (0.0, -9.81), jnp.asarray(fixed), material="mu_i", damping=0.02
        )
        return s, g

    s, g = jax.jit(lambda s: jax.lax.scan(body, s, None, length=200))(
        lagrangian.MechanicsState.at_rest(grid, jnp.float64)
    )
    assert all(bool(jnp.all(jnp.isfinite(a))) for a in (s.vel, s.stress, s.eps_p, g))
    assert float(jnp.min(s.stress[..., 1])) < 0  # the column carries its weight


def test_params_fields_defaults_and_validation():
    p = jg.Params()
    assert (float(p.mu_s), float(p.mu_2), float(p.I_0), float(p.rho_s)) == (0.382, 0.643, 0.279, 1500.0)
    np.testing.assert_allclose([p.mu_s, p.mu_2], np.tan(np.deg2rad([20.9, 32.76])), atol=5e-4)
    jg.Params(mu_s=0.5, mu_2=0.5)  # the rate-independent limit is allowed
    for kw, field in [
        ({"mu_s": -0.1}, "mu_s"),
        ({"mu_2": -0.1}, "mu_2"),
        ({"I_0": 0.0}, "I_0"),
        ({"rho_s": 0.0}, "rho_s"),
        ({"I_0": float("nan")}, "I_0"),
        ({"mu_s": 0.7}, "mu_s"),
        ({"mu_2": 0.3}, "mu_2"),
        ({"mu_s": 0.5, "mu_2": 0.4}, "mu_2"),
        ({"mu_s": [0.3, 0.7]}, "mu_s"),
        ({"mu_s": [0.3, 0.4], "mu_2": [0.5, 0.6, 0.7]}, "mu_2"),
    ]:
        with pytest.raises(jg.ParameterError) as e:
            jg.Params(**kw)
        unit = "[kg/m^3]" if field == "rho_s" else "[-]"
        assert e.value.field == field and f"{field} = " in str(e.value), (kw, str(e.value))
        assert unit in e.value.allowed and field in e.value.allowed, (kw, str(e.value))
    with pytest.raises(jg.ParameterError, match="need mu_s <= mu_2 .here mu_2 = 0.643"):
        jg.Params(mu_s=0.7)
    with pytest.raises(jg.ParameterError, match="mu_2"):
        p.replace(mu_2=0.1)
    names = {f.name for f in dataclasses.fields(jg.Params)}
    assert {"mu_s", "mu_2", "I_0", "rho_s", "d_p"} <= names
    # traced: a vmap over the new fields builds Params from tracers without validation errors
    out = jax.vmap(lambda m: p.replace(mu_2=m).mu_2 * 2)(jnp.array([0.5, 0.6]))
    np.testing.assert_allclose(out, [1.0, 1.2])


def test_float32_steady_shear_and_finite_gradients():
    """float32 (the default precision): steady simple shear on mu(I) to 1e-6, outputs and their
    jacobians finite at the degenerate states and at p near the smallest normal number."""
    f32 = jnp.float32
    params = jax.tree.map(lambda x: jnp.asarray(x, f32), jg.Params(E=1e7, nu=0.3, d_p=D_P, rho_s=RHO_S))
    inertial = np.array([1e-3, 1e-2, 0.1, 1.0])
    gd = inertial * np.sqrt(1e3 / RHO_S) / D_P

    def final(gd):
        L = jnp.zeros((2, 2), f32).at[0, 1].set(gd)
        step = lambda s, _: (lagrangian.constitutive(s, L, f32(1e-4), params, "mu_i")[0], None)  # noqa: E731
        return jax.lax.scan(step, jnp.array([-1e3, -1e3, -1e3, 0.0], f32), None, length=400)[0]

    s = jax.jit(jax.vmap(final))(jnp.asarray(gd, f32))
    assert s.dtype == f32
    p, tau = _p_tau(np.asarray(s, float))
    np.testing.assert_allclose(
        tau / p, _mu_ref(inertial, float(params.mu_s), float(params.mu_2), float(params.I_0)), rtol=1e-6
    )

    def outputs(s, params, L):
        out = lagrangian.constitutive(s, L, f32(1e-4), params, "mu_i")
        return jnp.concatenate([jnp.ravel(x) for x in out])

    tiny = float(jnp.finfo(f32).tiny)
    cases = list(DEGENERATE.values()) + [
        ([-tiny] * 3 + [0.0], [[0.0, 20.0], [0.0, 0.0]]),
        ([-1e-30] * 3 + [0.0], [[0.0, 20.0], [0.0, 0.0]]),
    ]
    rev, fwd = jax.jit(jax.jacrev(outputs, (0, 1))), jax.jit(jax.jacfwd(outputs, (0, 1)))
    for s, L in cases:
        s, L = jnp.asarray(s, f32), jnp.asarray(L, f32)
        assert bool(jnp.all(jnp.isfinite(outputs(s, params, L)))), s
        for jac in (rev, fwd):
            assert all(bool(jnp.all(jnp.isfinite(a))) for a in jax.tree.leaves(jac(s, params, L))), s
