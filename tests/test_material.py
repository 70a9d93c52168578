"""Mohr-Coulomb / Drucker-Prager stress update (VALIDATION.md A5): return on the surface, elastic
states untouched, cut-off and apex, Tresca limit, co-axiality, the discrete flow rule (KKT), the
region tiling, plane-strain DP match, and finite and correct gradients at degenerate states."""

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from scipy.optimize import nnls

from jaxgran.mechanics import material as mat
from jaxgran.mechanics.principal import from_tensor, to_tensor

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True, database=None)
ret = jax.jit(mat.return_mapping, static_argnames="yield_surface")


def _stored(p, Q, n):
    """Stored tensor with principal values p (..., 3) along the columns of Q (..., 3, 3)."""
    return from_tensor(jnp.einsum("...ik,...k,...jk->...ij", Q, p, Q), n)


_INDEX = {4: ((0, 0), (1, 1), (2, 2), (0, 1)), 6: ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))}


def _np_stored(p, Q, n):
    t = np.einsum("...ik,...k,...jk->...ij", Q, p, Q)
    return np.stack([0.5 * (t[..., i, j] + t[..., j, i]) for i, j in _INDEX[n]], -1)


def _np_tensor(v):
    out = np.zeros(v.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(_INDEX[v.shape[-1]]):
        out[..., i, j] = out[..., j, i] = v[..., k]
    return out


def _rotations(rng, size, n):
    if n == 4:  # in-plane rotation: zz stays principal
        a = rng.uniform(0, 2 * np.pi, size)
        Q = np.zeros((size, 3, 3))
        Q[:, 0, 0], Q[:, 0, 1], Q[:, 1, 0], Q[:, 1, 1], Q[:, 2, 2] = (
            np.cos(a),
            -np.sin(a),
            np.sin(a),
            np.cos(a),
            1,
        )
        return Q
    return np.linalg.qr(rng.normal(size=(size, 3, 3)))[0]


def _random_states(rng, size, n, cutoff):
    """Trial stresses (principal values, in random order and frame) and material constants."""
    phi = np.where(rng.uniform(size=size) < 0.1, 0.0, rng.uniform(0, 50, size))
    psi = np.where(rng.uniform(size=size) < 0.2, 0.0, phi * rng.uniform(size=size))
    c = np.where(rng.uniform(size=size) < 0.3, 0.0, 10 ** rng.uniform(1, 4.5, size))
    K, G = mat.elastic_moduli(10 ** rng.uniform(5, 8, size), rng.uniform(0, 0.45, size))
    scale = 10 ** rng.uniform(2, 5, size)
    p = rng.normal(size=(size, 3)) * scale[:, None] + rng.normal(size=(size, 1)) * scale[:, None]
    sigma_t = np.full(size, np.inf)  # inf: the apex (one compiled program for both cases)
    if cutoff:
        sigma_t = rng.uniform(-0.5, 1.0, size) * np.maximum(c, 0.1 * scale)
    return p, _rotations(rng, size, n), (K, G, phi, psi, c, sigma_t)


def _mc_planes(sig, phi, c, st):
    """All nine planes at principal values sig (3,): 6 Mohr-Coulomb (i, j) and 3 cut-off."""
    sf, cf = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(phi))
    planes = [
        ((1 + sf) * sig[i] - (1 - sf) * sig[j] - 2 * c * cf, ("mc", i, j)) for i in range(3) for j in range(3)
    ]
    return [q for q in planes if q[1][1] != q[1][2]] + [(sig[i] - st, ("t", i)) for i in range(3)]


def _flow(kind, psi):
    sg = np.sin(np.deg2rad(psi))
    b = np.zeros(3)
    if kind[0] == "mc":
        b[kind[1]], b[kind[2]] = 1 + sg, -(1 - sg)
    else:
        b[kind[1]] = 1.0
    return b


def _dp_reference(phi, psi):
    """(eta, xi) of the plane-strain DP match, written out independently of the package."""
    sf, cf, sg = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(phi)), np.sin(np.deg2rad(psi))
    eta_g = np.sqrt(3.0) * sg / np.sqrt(3.0 + sg**2)
    # in-plane MC match: eta / ((1 - eta eta_g / 3) / sqrt(1 - eta_g^2 / 3)) = sin(phi)
    root = np.sqrt(1 - eta_g**2 / 3)
    eta = sf / (root + sf * eta_g / 3)
    return eta, cf * (1 - eta * eta_g / 3) / root


def _check_state(p, Q, params, trial_v, out, *, yield_surface="mohr_coulomb"):
    """Every A5 property of one returned state (numpy in, ``out`` = (stress, deps_p, deps_eq, region));
    returns |F| / max(p, c) where the stress is on the Mohr-Coulomb surface, else 0."""
    K, G, phi, psi, c, sigma_t = (float(x) if x is not None else None for x in params)
    stress_v, deps_v, deps_eq, region = out
    trial, new, deps = _np_tensor(trial_v), _np_tensor(stress_v), _np_tensor(deps_v)
    # the stress scale of the check: trial and returned magnitudes (a cut-off below zero returns a
    # zero trial to a finite apex) plus the cohesion
    size = np.abs(p).max() + np.abs(new).max() + c + 1e-300
    region = int(region)
    if region == mat.ELASTIC:
        assert np.array_equal(stress_v, trial_v)
        assert deps_eq == 0.0
    # co-axiality: the returned stress and the plastic strain are diagonal in the trial's frame
    new_p, deps_p = Q.T @ new @ Q, Q.T @ deps @ Q
    off = lambda a: np.abs(a - np.diag(np.diag(a))).max()  # noqa: E731
    assert off(new_p) <= 1e-10 * size and off(deps_p) <= 1e-10 * np.abs(deps_p).max() + 1e-13 * size / G
    np.testing.assert_allclose(np.linalg.norm(trial @ new - new @ trial), 0, atol=1e-10 * size**2)
    sig, d = np.diag(new_p), np.diag(deps_p)
    np.testing.assert_allclose(deps_eq, np.sqrt(2 / 3 * np.sum(deps * deps)), rtol=1e-12, atol=1e-300)
    if yield_surface == "drucker_prager":
        eta, xi = _dp_reference(phi, psi)
        s = new - np.trace(new) / 3 * np.eye(3)
        f = np.sqrt(0.5 * np.sum(s * s)) + eta * np.trace(new) / 3 - xi * c
        assert f <= 1e-10 * size and (region == mat.ELASTIC or abs(f) <= 1e-10 * size)
        return 0.0
    sf = np.sin(np.deg2rad(phi))
    apex = c * np.cos(np.deg2rad(phi)) / max(sf, np.sqrt(np.finfo(float).eps))
    st_eff = apex if sigma_t is None else min(sigma_t, apex)
    planes = _mc_planes(sig, phi, c, st_eff)
    assert max(f for f, _ in planes) <= 1e-10 * size  # admissible: on or inside, never beyond cut-off
    assert sig.max() <= st_eff + 1e-10 * size
    # discrete flow rule: the plastic strain lies in the cone of the flow directions of the active planes
    active = [kind for f, kind in planes if f >= -1e-9 * size]
    if region != mat.ELASTIC:
        B = np.stack([_flow(kind, psi) for kind in active], -1)
        lam, res = nnls(B, d)
        assert res <= 1e-8 * np.abs(d).max() + 1e-13 * size / G, (active, d)
    if region == mat.PLANE:  # stress correction parallel to D b (main plane)
        order = np.argsort(-sig)
        ds = (np.diag(Q.T @ trial @ Q) - sig)[order]
        sg = np.sin(np.deg2rad(psi))
        db = (K - 2 * G / 3) * 2 * sg + 2 * G * np.array([1 + sg, 0.0, -(1 - sg)])
        assert np.linalg.norm(np.cross(ds, db)) <= (
            1e-9 * np.linalg.norm(ds) + 1e-12 * size
        ) * np.linalg.norm(db)
    if any(kind[0] == "mc" for kind in active) and region != mat.ELASTIC:
        s1, s3 = sig.max(), sig.min()
        sf, cf = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(phi))
        F = (s1 - s3) + (s1 + s3) * sf - 2 * c * cf
        return abs(F) / max(abs(sig.mean()), c, 1e-6 * size)  # floor: the cohesionless apex is 0
    return 0.0


@st.composite
def states(draw, n):
    """One trial state: principal values (with forced repeats), frame and material constants."""
    scale = 10 ** draw(st.floats(2, 5))
    # unit draws below 1e-12 are exact zeros: hypothesis also draws values like 3e-256, whose
    # squares underflow in any float64 code (a stress of 1e-254 Pa is round-off of zero, and
    # the zero-stress cases are drawn as exact zeros and ties)
    unit = st.floats(-1, 1).map(lambda x: 0.0 if abs(x) < 1e-12 else x)
    p = np.array([draw(unit) for _ in range(3)]) * scale + draw(unit) * scale
    tie = draw(st.sampled_from(["none", "none", "12", "23", "13", "all"]))
    if tie == "12":
        p[1] = p[0]
    elif tie == "23":
        p[2] = p[1]
    elif tie == "13":
        p[2] = p[0]
    elif tie == "all":
        p[:] = p[0]
    Q = _rotations(np.random.default_rng(draw(st.integers(0, 2**31))), 1, n)[0]
    phi = draw(st.sampled_from([0.0, 15.0, 30.0]) | st.floats(0, 50))
    psi = phi * draw(st.sampled_from([0.0, 1.0]) | st.floats(0, 1))
    c = draw(st.sampled_from([0.0]) | st.floats(10, 3e4))
    K, G = mat.elastic_moduli(10 ** draw(st.floats(5, 8)), draw(st.floats(0, 0.45)))
    cut = draw(st.sampled_from([None, None, "frac"]))
    sigma_t = None if cut is None else draw(st.floats(-0.5, 1.0)) * max(c, 0.1 * scale)
    return p, Q, (K, G, phi, psi, c, sigma_t)


@pytest.mark.parametrize("n", [4, 6])
@pytest.mark.parametrize("yield_surface", ["mohr_coulomb", "drucker_prager"])
def test_return_properties_hypothesis(n, yield_surface):
    """A5 properties over hypothesis-drawn states (200 per case), with repeated principal values."""

    @SETTINGS
    @given(states(n))
    def check(state):
        p, Q, params = state
        if yield_surface == "drucker_prager":
            params = params[:5] + (None,)
        trial = _np_stored(p, Q, n)
        out = [np.asarray(a) for a in jax.tree.leaves(ret(trial, *params, yield_surface=yield_surface))]
        worst.append(_check_state(p, Q, params, trial, out, yield_surface=yield_surface))
        assert worst[-1] < 1e-8

    worst = []
    check()
    print(f"{yield_surface} n={n}: {len(worst)} examples, max |F|/max(p, c) = {max(worst):.2e}")


@pytest.mark.parametrize("n", [4, 6])
@pytest.mark.parametrize("cutoff", [False, True])
def test_return_properties_batch(n, cutoff):
    """The same checks on 20000 seeded random states in one batched call; |F| / max(p, c) < 1e-8."""
    rng = np.random.default_rng(1 + n + cutoff)
    p, Q, params = _random_states(rng, 20000, n, cutoff)
    trial = _np_stored(p, Q, n)
    out = ret(trial, *params)
    leaves = [np.asarray(a) for a in jax.tree.leaves(out)]
    regions = np.bincount(leaves[3], minlength=10)
    assert np.all(regions[list(range(10)) if cutoff else [0, 1, 2, 3, 9]] > 0)  # every region visited
    for i in range(0, 20000, 4000):  # the broadcast call equals cell-by-cell calls
        par = tuple(None if x is None else float(x[i]) for x in params)
        np.testing.assert_allclose(
            ret(trial[i], *par).stress, leaves[0][i], rtol=1e-13, atol=1e-9 * np.abs(p[i]).max()
        )
    worst = 0.0
    for i in range(0, 20000, 20):  # the KKT check is per state (NNLS): a 5 % subsample
        par = tuple(None if x is None else x[i] for x in params)
        worst = max(worst, _check_state(p[i], Q[i], par, trial[i], [a[i] for a in leaves]))
    # on the Mohr-Coulomb surface for every state: vectorised
    sig = np.sort(np.linalg.eigvalsh(_np_tensor(leaves[0])), -1)
    K, G, phi, psi, c, sigma_t = params
    sf, cf = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(phi))
    F = (sig[:, 2] - sig[:, 0]) + (sig[:, 2] + sig[:, 0]) * sf - 2 * c * cf
    on_mc = ~np.isin(leaves[3], [mat.ELASTIC, mat.TENSION, mat.TENSION_EDGE])
    on_mc &= ~((leaves[3] == mat.APEX) & cutoff)
    denom = np.maximum(np.maximum(np.abs(sig[on_mc].mean(-1)), c[on_mc]), 1e-6 * np.abs(p[on_mc]).max(-1))
    worst = max(worst, np.max(np.abs(F[on_mc]) / denom))
    print(f"n={n} cutoff={cutoff}: max |F|/max(p, c) = {worst:.2e}, regions {regions.tolist()}")
    assert worst < 1e-8


@pytest.mark.parametrize("cutoff", [False, True])
def test_regions_tile_principal_space(cutoff):
    """Exactly one candidate return is valid for each of 100000 random trial states."""
    rng = np.random.default_rng(7)
    p, _, params = _random_states(rng, 100000, 6, cutoff)
    s = np.sort(p, -1)[:, ::-1]
    args = tuple(jnp.asarray(np.inf if x is None else x) for x in params)
    cands = jax.jit(mat._mc_candidates)(jnp.asarray(s), args)
    count = sum(np.asarray(valid).astype(int) for valid, *_ in cands)
    assert np.all(count == 1), np.bincount(count)


def _eye(n, value):
    return jnp.zeros(n).at[:3].set(value)


@pytest.mark.parametrize("n", [4, 6])
@pytest.mark.parametrize("psi", [0.0, 10.0, 30.0])
def test_apex_and_cutoff_points(n, psi):
    K, G = mat.elastic_moduli(1e6, 0.3)
    apex = 1e3 / np.tan(np.deg2rad(30.0))
    for extra in (1.0, 1e4):  # hydrostatic tension beyond the apex -> the apex point
        out = ret(_eye(n, apex + extra), K, G, 30.0, psi, 1e3, None)
        np.testing.assert_allclose(out.stress, _eye(n, apex), rtol=1e-14)
        assert int(out.region) == mat.APEX
    out = ret(_eye(n, 50.0), K, G, 30.0, psi, 0.0, None)  # cohesionless: no tension at all
    np.testing.assert_array_equal(out.stress, jnp.zeros(n))
    out = ret(_eye(n, apex), K, G, 30.0, psi, 1e3, 500.0)  # explicit cut-off below the apex
    np.testing.assert_allclose(out.stress, _eye(n, 500.0), rtol=1e-14)
    s = _eye(n, jnp.array([2e3, 100.0, -50.0]))  # uniaxial tension beyond the cut-off
    out = ret(s, K, G, 30.0, psi, 1e3, 500.0)
    assert int(out.region) == mat.TENSION and abs(float(out.stress[0]) - 500.0) < 1e-10
    # the cut-off plane is associated: lateral stresses drop by lambda / (lambda + 2G) of the excess
    lam = K - 2 * G / 3
    np.testing.assert_allclose(out.stress[1], 100.0 - lam / (lam + 2 * G) * 1500.0, rtol=1e-12)


@pytest.mark.parametrize("n", [4, 6])
def test_tresca_limit(n):
    """phi = psi = 0: s1 - s3 = 2c on return, the mean stress is unchanged (no dilation)."""
    K, G = mat.elastic_moduli(1e7, 0.25)
    rng, size = np.random.default_rng(3), 20000  # the batch shape of test_return_properties_batch
    p = rng.normal(size=(size, 3)) * 3e4 - 1e4
    p[:500, 1] = p[:500, 0]  # some exact edge states
    full = lambda x: np.full(size, x)  # noqa: E731
    out = ret(
        _np_stored(p, _rotations(rng, size, n), n),
        full(K),
        full(G),
        full(0.0),
        full(0.0),
        full(1e4),
        full(np.inf),
    )
    sig = np.linalg.eigvalsh(np.asarray(to_tensor(out.stress)))
    plastic = np.asarray(out.region) != mat.ELASTIC
    assert plastic.sum() > 0.6 * size
    np.testing.assert_allclose(sig[plastic, 2] - sig[plastic, 0], 2e4, rtol=1e-12)
    np.testing.assert_allclose(sig.mean(-1), p.mean(-1), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("psi", [0.0, 25.0])
@pytest.mark.parametrize("yield_surface", ["mohr_coulomb", "drucker_prager"])
def test_plane_strain_steady_shear_matches_mohr_coulomb(psi, yield_surface):
    """Plane-strain simple shear at constant sigma_xx, sigma_yy to steady flow: the in-plane stresses
    meet the MC criterion, no out-of-plane plastic strain, dilatancy ratio sin(psi) -- the plane-strain
    match of Drucker-Prager, and a check of Mohr-Coulomb itself."""
    phi, c, target = 25.0, 2e3, jnp.array([-1e5, -1.4e5])
    K, G = mat.elastic_moduli(1e7, 0.3)
    lam = K - 2 * G / 3
    C2 = jnp.linalg.inv(jnp.array([[lam + 2 * G, lam], [lam, lam + 2 * G]]))

    def step(carry, _):
        s, de_n = carry
        de = jnp.concatenate([de_n, jnp.array([0.0, 1e-5])])
        out = mat.return_mapping(
            mat.elastic_trial(s, de, K, G), K, G, phi, psi, c, yield_surface=yield_surface
        )
        return (out.stress, C2 @ (target - out.stress[:2])), out.deps_p  # servo on sigma_xx, sigma_yy

    s0 = jnp.array([-1e5, -1.4e5, -1.2e5, 0.0])
    (s, _), deps = jax.jit(lambda c0: jax.lax.scan(step, c0, None, length=6000))((s0, jnp.zeros(2)))
    np.testing.assert_allclose(s[:2], target, rtol=5e-3)  # the servo lags by about one step
    m, r = 0.5 * (s[0] + s[1]), jnp.hypot(0.5 * (s[0] - s[1]), s[3])
    sf, cf = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(phi))
    np.testing.assert_allclose(r + m * sf, c * cf, rtol=1e-4)
    e = deps[-1]
    r_p = jnp.hypot(0.5 * (e[0] - e[1]), e[3])
    assert abs(float(e[2])) < 1e-3 * float(r_p)  # no out-of-plane plastic strain
    np.testing.assert_allclose((e[0] + e[1] + e[2]) / (2 * r_p), np.sin(np.deg2rad(psi)), atol=1e-3)


def _outputs(s, m, yield_surface):
    """(stress, deps_p, deps_eq) of one trial; m = (phi, psi, c, E, nu, sigma_t)."""
    K, G = mat.elastic_moduli(m[3], m[4])
    cut = m[5] if yield_surface == "mohr_coulomb" else None
    out = mat.return_mapping(s, K, G, m[0], m[1], m[2], cut, yield_surface=yield_surface)
    return jnp.concatenate([out.stress, out.deps_p, out.deps_eq[None]])


PAD = 192  # every batched call below is padded to this many rows: one compile per (n, surface)


def _padded(fn):
    # test-only: LLVM backend optimisation off halves the compile time of these derivative programs on
    # the shared 2-core CPU (XLA's HLO passes still run; the numerics are IEEE either way)
    fast = {"xla_backend_optimization_level": 0}
    batched = jax.jit(jax.vmap(fn, (0, 0, None)), static_argnums=2, compiler_options=fast)

    def call(s, m, yield_surface):
        k = s.shape[0]
        pad = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], PAD - k, 0)])  # noqa: E731
        return jax.tree.map(lambda a: a[:k], batched(pad(s), pad(m), yield_surface))

    return call


_value = _padded(_outputs)
_jacobians = _padded(
    lambda s, m, ys: (jax.jacrev(_outputs, (0, 1))(s, m, ys), jax.jacfwd(_outputs, (0, 1))(s, m, ys))
)

DEGENERATE = {  # principal values [Pa] for phi = 30 deg, c = 1 kPa
    "zero": [0.0, 0.0, 0.0],
    "hydrostatic compression": [-1e4, -1e4, -1e4],
    "at apex": [1e3 / np.tan(np.deg2rad(30))] * 3,
    "beyond apex": [5e3, 5e3, 5e3],
    "s1 = s2 beyond yield": [-1e3, -1e3, -6e4],
    "s2 = s3 beyond yield": [-1e3, -6e4, -6e4],
    "s1 = s2 elastic": [-2e4, -2e4, -3e4],
    "cut-off, s2 = s3": [3e3, -2e2, -2e2],
    "cut-off edge, s1 = s2": [3e3, 3e3, -2e2],
}
KINKS = ("at apex",)  # on a region boundary: one-sided derivatives differ, only finiteness is checked


@pytest.mark.parametrize("n", [4, 6])
@pytest.mark.parametrize("yield_surface", ["mohr_coulomb", "drucker_prager"])
def test_gradients_finite_at_degenerate_states(n, yield_surface):
    """jacrev and jacfwd w.r.t. the trial stress and (phi, psi, c, E, nu, sigma_t) are finite at zero
    stress, the apex and repeated principal values (axis-aligned and rotated), and agree off kinks."""
    Q = jnp.asarray(_rotations(np.random.default_rng(0), 1, n)[0])
    cuts = (np.inf, 800.0) if yield_surface == "mohr_coulomb" else (np.inf,)
    rows = [
        (name, s, jnp.array([30.0, 10.0, 1e3, 1e6, 0.3, cut]))
        for name, p in DEGENERATE.items()
        for s in (_eye(n, jnp.array(p)), _stored(jnp.array(p)[jnp.array([1, 0, 2])], Q, n))
        for cut in cuts
    ]
    s, m = jnp.stack([r[1] for r in rows]), jnp.stack([r[2] for r in rows])
    rev, fwd = _jacobians(s, m, yield_surface)
    for a in (*rev, *fwd):
        assert bool(jnp.all(jnp.isfinite(a)))
    for i, (name, _, _) in enumerate(rows):
        if name not in KINKS:
            for a, b in zip(rev, fwd):
                np.testing.assert_allclose(
                    a[i], b[i], rtol=1e-9, atol=1e-9 * float(jnp.abs(b[i]).max()), err_msg=name
                )


FD_STATES = {  # (principal values [Pa], sigma_t [Pa]) on smooth parts of the return map
    "main plane": ([-1e3, -2.5e4, -6e4], np.inf),
    "edge s1 = s2 (tie)": ([-1e3, -1e3, -6e4], np.inf),
    "edge s2 = s3 (tie)": ([-1e3, -5e4, -5e4], np.inf),
    "elastic, zero stress": ([0.0, 0.0, 0.0], np.inf),
    "cut-off plane, s2 = s3 (tie)": ([3e3, -2e2, -2e2], 800.0),
    "cut-off edge": ([3e3, 2.5e3, -1e3], 800.0),
    "plane meets cut-off": ([2e3, -1e3, -4e3], 800.0),
}


@pytest.mark.parametrize("n", [4, 6])
@pytest.mark.parametrize("yield_surface", ["mohr_coulomb", "drucker_prager"])
def test_ad_matches_finite_differences(n, yield_surface):
    """d(stress, deps_p) / d(trial stress, phi, psi, c, E, nu) by AD (forward and reverse) equal central
    differences on smooth parts of the map, including 3D states with a repeated principal value."""
    Q = jnp.asarray(_rotations(np.random.default_rng(5), 1, n)[0])
    m0 = jnp.array([30.0, 8.0, 1e3, 1e6, 0.3, np.inf])
    h_m = np.array([1e-5, 1e-5, 1e-3, 1.0, 1e-7])
    states = [(_stored(jnp.array(p), Q, n), m0.at[5].set(cut)) for p, cut in FD_STATES.values()]
    rows, steps = [], []  # base point, then +-h along each stress component and parameter
    for s, m in states:
        rows.append((s, m))
        for k in range(n + 5):
            e = jnp.zeros(n + 6).at[k].set(1e-2 if k < n else h_m[k - n])
            rows += [(s + e[:n], m + e[n:]), (s - e[:n], m - e[n:])]
            steps.append(float(e[k]))
    s, m = jnp.stack([r[0] for r in rows]), jnp.stack([r[1] for r in rows])
    vals = _value(s, m, yield_surface)
    base = jnp.stack([r[0] for r in states]), jnp.stack([r[1] for r in states])
    rev, fwd = _jacobians(*base, yield_surface)
    stride = 1 + 2 * (n + 5)
    for i, name in enumerate(FD_STATES):
        v = vals[i * stride]
        fd = [
            (vals[i * stride + 1 + 2 * k] - vals[i * stride + 2 + 2 * k]) / (2 * steps[i * (n + 5) + k])
            for k in range(n + 5)
        ]
        ad = jnp.concatenate([fwd[0][i], fwd[1][i][:, :5]], -1)
        np.testing.assert_allclose(
            ad, jnp.concatenate([rev[0][i], rev[1][i][:, :5]], -1), rtol=1e-9, atol=1e-15
        )
        for k in range(n + 5):
            noise = 1e3 * np.finfo(float).eps * float(jnp.abs(v).max()) / steps[i * (n + 5) + k]
            np.testing.assert_allclose(
                ad[:, k],
                fd[k],
                rtol=1e-6,
                atol=1e-6 * float(jnp.abs(fd[k]).max()) + noise,
                err_msg=f"{name}, input {k}",
            )


def test_vmap_matches_cell_by_cell_calls():
    """vmap over cells with per-cell constants (E, nu, phi, psi, c, sigma_t) == cell-by-cell calls."""
    rng = np.random.default_rng(11)
    p, Q, (K, G, phi, psi, c, sigma_t) = _random_states(rng, 32, 6, True)
    E, nu = 10 ** rng.uniform(5, 8, 32), rng.uniform(0, 0.45, 32)
    s = _np_stored(p, Q, 6)
    mapped = _value(jnp.asarray(s), jnp.stack([phi, psi, c, E, nu, sigma_t], -1), "mohr_coulomb")
    for i in range(32):
        one = ret(
            s[i],
            *mat.elastic_moduli(float(E[i]), float(nu[i])),
            float(phi[i]),
            float(psi[i]),
            float(c[i]),
            float(sigma_t[i]),
        )
        np.testing.assert_allclose(mapped[i, :6], one.stress, rtol=1e-13, atol=1e-9 * np.abs(p[i]).max())


@pytest.mark.parametrize("n", [4, 6])
def test_yield_function(n):
    """F of returned stresses is 0 (MC main plane, DP cone); grad F finite at zero and hydrostatic stress."""
    K, G = mat.elastic_moduli(1e6, 0.3)
    Q = _rotations(np.random.default_rng(2), 1, n)[0]
    s = _np_stored(np.array([-1e3, -2.5e4, -6e4]), Q, n)
    F = jax.jit(mat.yield_function, static_argnames="yield_surface")
    for surface in mat.SURFACES:
        out = ret(s, K, G, 30.0, 8.0, 1e3, None, yield_surface=surface)
        assert int(out.region) == mat.PLANE
        assert abs(float(F(out.stress, 30.0, 8.0, 1e3, yield_surface=surface))) < 1e-10 * 6e4
        assert float(F(s, 30.0, 8.0, 1e3, yield_surface=surface)) > 0
        grad = jax.jit(jax.grad(mat.yield_function, (0, 1, 3)), static_argnames="yield_surface")
        for p in ([0.0] * 3, [-1e4] * 3, [-1e3, -1e3, -6e4]):
            for g in grad(_np_stored(np.array(p), Q, n), 30.0, 8.0, 1e3, yield_surface=surface):
                assert bool(jnp.all(jnp.isfinite(g)))


def test_drucker_prager_match_formulas():
    phi = np.array([0.0, 10.0, 25.0, 30.0, 45.0])
    for psi in (0 * phi, 0.3 * phi, phi):
        eta, eta_g, xi = (np.asarray(x) for x in mat.drucker_prager_parameters(phi, psi))
        ref = [_dp_reference(a, b) for a, b in zip(phi, psi)]
        np.testing.assert_allclose(eta, [r[0] for r in ref], rtol=1e-14, atol=1e-16)
        np.testing.assert_allclose(xi, [r[1] for r in ref], rtol=1e-14)
    tan = np.tan(np.deg2rad(phi))  # associated: the classical plane-strain match (Drucker & Prager 1952)
    eta, eta_g, xi = (np.asarray(x) for x in mat.drucker_prager_parameters(phi, phi))
    np.testing.assert_allclose(eta, 3 * tan / np.sqrt(9 + 12 * tan**2), rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(eta_g, eta, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(xi, 3 / np.sqrt(9 + 12 * tan**2), rtol=1e-14)


def test_elastic_parts():
    K, G = mat.elastic_moduli(2.6e6, 0.3)
    np.testing.assert_allclose((K, G), (2.6e6 / 1.2, 1e6), rtol=1e-14)
    de = jnp.array([1e-4, -2e-4, 0.0, 5e-5])
    s = mat.elastic_trial(jnp.zeros(4), de, K, G)
    np.testing.assert_allclose(s[2], (K - 2 * G / 3) * (-1e-4), rtol=1e-12)  # plane strain sigma_zz
    np.testing.assert_allclose(s[3], 2 * G * 5e-5, rtol=1e-12)
    np.testing.assert_allclose(mat.compliance(s, K, G), de, atol=1e-18)
    rate, spin = mat.rate_and_spin(jnp.array([[0.0, 2.0], [0.0, 0.0]]))  # simple shear
    np.testing.assert_allclose(rate, [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(spin, [[0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_allclose(mat.shear_rate(jnp.array([0.0, 0.0, 0.0, 0.5e-3]), 1e-3), 1.0, rtol=1e-14)


def test_jaumann_rotation_is_objective():
    s3 = jnp.array([-1e4, -3e4, -2e4, 5e3, 1e3, -2e3])
    w = jnp.array([[0.0, 0.3, -0.2], [-0.3, 0.0, 0.1], [0.2, -0.1, 0.0]])
    np.testing.assert_allclose(
        mat.jaumann_rotation(_eye(6, -5.0), w, 0.1), _eye(6, -5.0)
    )  # isotropic: unchanged
    out = mat.jaumann_rotation(s3, w, 1e-3)
    np.testing.assert_allclose(jnp.sum(out[:3]), jnp.sum(s3[:3]), rtol=1e-14)
    # many small steps of constant spin approach the rigid rotation R s R^T, R = expm(W t)
    n = 2000
    s = jax.jit(lambda s: jax.lax.fori_loop(0, n, lambda i, s: mat.jaumann_rotation(s, w, 1.0 / n), s))(s3)
    R = jax.scipy.linalg.expm(w)
    np.testing.assert_allclose(to_tensor(s), R @ to_tensor(s3) @ R.T, atol=2e-3 * 3e4)
    # plane strain equals 3D with an in-plane spin
    s2 = jnp.array([-1e4, -3e4, -2e4, 5e3])
    w2 = jnp.array([[0.0, 0.3], [-0.3, 0.0]])
    w3 = jnp.zeros((3, 3)).at[:2, :2].set(w2)
    np.testing.assert_allclose(
        mat.jaumann_rotation(s2, w2, 0.1), mat.jaumann_rotation(_eye(6, 0) + jnp.pad(s2, (0, 2)), w3, 0.1)[:4]
    )


def test_plane_strain_rate_spin_and_jaumann_written_out_equal_the_tensor_forms():
    """The plane-strain closed forms against the 3 x 3 matrix algebra, on random batches."""
    rng = np.random.default_rng(12)
    L = rng.normal(size=(50, 2, 2))
    stress = rng.normal(size=(50, 4)) * 1e4
    rate, spin = mat.rate_and_spin(jnp.asarray(L))
    L3 = np.zeros((50, 3, 3))
    L3[:, :2, :2] = L
    D3, W3 = 0.5 * (L3 + L3.transpose(0, 2, 1)), 0.5 * (L3 - L3.transpose(0, 2, 1))
    np.testing.assert_allclose(rate, D3[:, [0, 1, 2, 0], [0, 1, 2, 1]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(spin, W3[:, :2, :2], rtol=0, atol=1e-15)
    s3 = np.stack([_np_tensor(s) for s in stress])
    want = s3 + 1e-3 * (W3 @ s3 - s3 @ W3)
    got = mat.jaumann_rotation(jnp.asarray(stress), spin, 1e-3)
    np.testing.assert_allclose(got, want[:, [0, 1, 2, 0], [0, 1, 2, 1]], rtol=1e-14, atol=1e-10)


def test_stress_update_and_per_cell_parameters():
    """Per-cell phi over a (2, 3) grid of cells; a cell equals rotation + trial + return by hand."""
    s0 = np.array([-1e4, -2e4, -1.5e4, 3e3])
    s = np.broadcast_to(s0, (2, 3, 4))
    rate = np.broadcast_to(np.array([0.0, 0.0, 0.0, 25.0]), (2, 3, 4))  # simple shear, 50 1/s
    spin = np.broadcast_to(np.array([[0.0, 25.0], [-25.0, 0.0]]), (2, 3, 2, 2))
    phi = np.linspace(10.0, 40.0, 6).reshape(2, 3)
    out = jax.jit(mat.stress_update)(s, rate, spin, 1e-3, 1e6, 0.3, phi, 0.0, 0.0)
    assert out.stress.shape == (2, 3, 4) and out.deps_eq.shape == (2, 3)
    K, G = mat.elastic_moduli(1e6, 0.3)  # cell (1, 2) by hand, in numpy
    w = np.zeros((3, 3))
    w[:2, :2] = spin[1, 2]
    rotated = _np_tensor(s0) + 1e-3 * (w @ _np_tensor(s0) - _np_tensor(s0) @ w)
    de = _np_tensor(rate[1, 2]) * 1e-3
    trial = rotated + (K - 2 * G / 3) * np.trace(de) * np.eye(3) + 2 * G * de
    one = ret(
        _np_stored(np.linalg.eigvalsh(trial), np.linalg.eigh(trial)[1], 4),
        K,
        G,
        float(phi[1, 2]),
        0.0,
        0.0,
        None,
    )
    np.testing.assert_allclose(out.stress[1, 2], one.stress, rtol=1e-12, atol=1e-9)
    gd = mat.shear_rate(out.deps_p, 1e-3)
    assert bool(jnp.all(gd[0] >= gd[1])) and float(gd[0, 0]) > 0  # weaker cells shear more


def test_invalid_input_raises():
    K, G = mat.elastic_moduli(1e6, 0.3)
    with pytest.raises(ValueError, match="4 .plane strain. or 6"):
        mat.return_mapping(jnp.zeros(3), K, G, 30.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="yield_surface"):
        mat.return_mapping(jnp.zeros(4), K, G, 30.0, 0.0, 0.0, yield_surface="tresca")
    with pytest.raises(ValueError, match="sigma_t"):
        mat.return_mapping(jnp.zeros(4), K, G, 30.0, 0.0, 0.0, 1.0, yield_surface="drucker_prager")
    with pytest.raises(ValueError, match="spin"):
        mat.jaumann_rotation(jnp.zeros(4), jnp.zeros((3, 3)), 0.1)
