"""The 3x3 symmetric eigen-solver of the 3D return mapping (``principal.eigh3``, cyclic Jacobi)
against LAPACK (NumPy's ``eigh`` in float64): eigenvalues, reconstruction and orthonormality to
a few eps of the tensor's size, on random, clustered, repeated, diagonal and widely scaled
spectra, in both precisions; and the isotropic maps built on it unchanged in value."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgran.mechanics.principal import eigh3, from_tensor, isotropic_map, principal_values, to_tensor


def spectra(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Symmetric (n, 3, 3) float64 tensors of several kinds of spectrum."""
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(n, 3, 3))
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    lam = rng.normal(size=(n, 3))
    close = lam.copy()  # a pair 1e-16 .. 1e-2 apart relative
    close[:, 1] = close[:, 0] * (1.0 + 10.0 ** rng.uniform(-16, -2, n))
    triple = np.repeat(lam[:, :1], 3, axis=1) * (1.0 + 1e-12 * rng.normal(size=(n, 3)))
    rotate = lambda lam_: np.einsum("nik,nk,njk->nij", q, lam_, q)  # noqa: E731
    diag = np.zeros((n, 3, 3))
    diag[:, [0, 1, 2], [0, 1, 2]] = lam
    return {"random": m + np.swapaxes(m, -1, -2), "close pair": rotate(close), "near triple": rotate(triple),
            "exact pair": rotate(np.stack([lam[:, 0], lam[:, 0], lam[:, 2]], -1)), "diagonal": diag,
            "scaled 1e-6..1e6": (m + np.swapaxes(m, -1, -2)) * 10.0 ** rng.uniform(-6, 6, (n, 1, 1)),
            "zero": np.zeros((4, 3, 3)), "plane strain": rotate(lam) * np.array([1, 1, 0])[:, None]
            * np.array([1, 1, 0])[None, :] + np.diag([0, 0, 1.0]) * lam[:, 2:3, None]}


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_eigh3_matches_lapack_to_round_off(dtype):
    eps = float(np.finfo(dtype).eps)
    solve = jax.jit(eigh3)
    for kind, t in spectra(4000).items():
        with jax.enable_x64(dtype == "float64"):
            w, v = (np.asarray(x, np.float64) for x in solve(jnp.asarray(t, dtype)))
        t32 = t.astype(dtype).astype(np.float64)  # the tensor the solver saw
        scale = np.abs(t32).max(axis=(1, 2)) + np.finfo(dtype).tiny
        ref = np.linalg.eigvalsh(t32)
        assert np.all(np.diff(w, axis=-1) >= 0), kind  # ascending, as eigh
        assert np.max(np.abs(w - ref).max(-1) / scale) < 16 * eps, kind
        rebuilt = np.einsum("nik,nk,njk->nij", v, w, v)
        assert np.max(np.abs(rebuilt - t32).max(axis=(1, 2)) / scale) < 16 * eps, kind
        assert np.max(np.abs(np.einsum("nki,nkj->nij", v, v) - np.eye(3))) < 16 * eps, kind
        # each column an eigenvector of its own value: t v_i = w_i v_i
        resid = np.einsum("nij,njk->nik", t32, v) - v * w[:, None, :]
        assert np.max(np.abs(resid).max(axis=(1, 2)) / scale) < 16 * eps, kind


def test_eigh3_of_a_diagonal_tensor_is_exact():
    t = jnp.asarray(np.diag([3.0, -1.0, 2.0]))
    w, v = eigh3(t)
    np.testing.assert_array_equal(np.asarray(w), [-1.0, 2.0, 3.0])
    np.testing.assert_array_equal(np.abs(np.asarray(v)), np.eye(3)[:, [1, 2, 0]])


def test_principal_values_and_isotropic_map_in_3d_use_the_solver_consistently():
    """Principal values of stored 3D tensors equal LAPACK's, and an isotropic map that
    shifts every principal value by one returns the tensor plus the identity (to round-off)."""
    t = spectra(500, seed=3)["random"]
    stored = from_tensor(jnp.asarray(t), 6)
    s = np.asarray(principal_values(stored))
    np.testing.assert_allclose(s, np.linalg.eigvalsh(t)[:, ::-1], rtol=0, atol=1e-13 * np.abs(t).max())

    def shift(s_, params):
        return s_ + 1.0, jnp.zeros(s_.shape[:-1], jnp.int32), jnp.ones_like(s_)

    out, _ = isotropic_map(stored, shift, ())
    atol = 1e-13 * np.abs(t).max()
    np.testing.assert_allclose(np.asarray(to_tensor(out)), t + np.eye(3), rtol=0, atol=atol)


def test_eigh3_compiles_without_custom_calls():
    """The point of the Jacobi solver: no LAPACK call (a custom call per batch) in 3D."""
    t = jnp.zeros((8, 8, 8, 3, 3))
    assert "custom-call" not in jax.jit(eigh3).lower(t).compile().as_text()
    assert "custom-call" in jax.jit(jnp.linalg.eigh).lower(t).compile().as_text()  # what it replaces
