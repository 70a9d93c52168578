"""Symmetric stress/strain storage and isotropic maps in principal space, with safe derivatives.

Storage (component-last, so every function broadcasts over leading cell axes; shear entries are
tensor components, never engineering strains):
    plane strain: ``(..., 4)`` = (xx, yy, zz, xy); zz is a principal direction.
    3D:           ``(..., 6)`` = (xx, yy, zz, xy, xz, yz).

An isotropic map replaces the principal values ``s1 >= s2 >= s3`` of a tensor by ``f(s)`` and keeps
its eigenvectors. Its derivative holds ratios ``(f_i - f_j) / (s_i - s_j)``, so a repeated pair
needs the limit instead (de Souza Neto, Peric & Owen 2008, App. A). ``jnp.linalg.eigh`` gives NaN
there, so: in plane strain the in-plane 2x2 problem is solved in closed form (double-where sqrt);
in 3D the eigen-decomposition (:func:`eigh3`, cyclic Jacobi in elementwise arithmetic) runs
forward only and a custom JVP builds the derivative from the eigenvectors, using the supplied
pair limit when two principal values are closer than sqrt(eps) * scale.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

_INDEX = {4: ((0, 0), (1, 1), (2, 2), (0, 1)), 6: ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))}
_PAIRS = ((0, 1), (0, 2), (1, 2))  # order of the pair limits an isotropic map returns


def n_components(v) -> int:
    """4 (plane strain) or 6 (3D), from the last axis; anything else is an error."""
    n = v.shape[-1]
    if n not in _INDEX:
        raise ValueError(f"symmetric tensors are stored with 4 (plane strain) or 6 (3D) components, got {n}")
    return n


def to_tensor(v):
    """Full symmetric (3, 3) tensor from the stored components."""
    n = n_components(v)
    where = {ij: k for k, ij in enumerate(_INDEX[n])}
    zero = jnp.zeros(v.shape[:-1], v.dtype)

    def entry(i, j):
        k = where.get((min(i, j), max(i, j)))
        return zero if k is None else v[..., k]

    return jnp.stack([jnp.stack([entry(i, j) for j in range(3)], -1) for i in range(3)], -2)


def from_tensor(t, n: int):
    """Stored components (n = 4 or 6) of a symmetric (3, 3) tensor."""
    return jnp.stack([0.5 * (t[..., i, j] + t[..., j, i]) for i, j in _INDEX[n]], axis=-1)


def identity(n: int, dtype):
    """The unit tensor in stored form."""
    return jnp.asarray([1.0, 1.0, 1.0] + [0.0] * (n - 3), dtype)


def ddot(a, b):
    """Double contraction a : b of two stored symmetric tensors (shears counted twice)."""
    return jnp.sum(a[..., :3] * b[..., :3], -1) + 2.0 * jnp.sum(a[..., 3:] * b[..., 3:], -1)


def trace(v):
    """tr v of stored tensors."""
    return v[..., 0] + v[..., 1] + v[..., 2]


def deviator(v):
    """v - tr(v) / 3 I of stored tensors."""
    return v - (trace(v) / 3.0)[..., None] * identity(v.shape[-1], v.dtype)


def safe_sqrt(x, floor):
    """sqrt(x) for x > floor, else 0; both branches (and their gradients) finite."""
    ok = x > floor
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def _in_plane(v):
    """In-plane mean, half difference, radius R and the test R > round-off (plane strain)."""
    xx, yy, zz, xy = (v[..., k] for k in range(4))
    m, d = 0.5 * (xx + yy), 0.5 * (xx - yy)
    scale = jnp.abs(xx) + jnp.abs(yy) + jnp.abs(zz) + jnp.abs(xy)
    floor = (64 * jnp.finfo(v.dtype).eps * scale) ** 2 + jnp.finfo(v.dtype).tiny
    r2 = d * d + xy * xy
    return m, d, xy, zz, safe_sqrt(r2, floor), r2 > floor


def _sort3(a, b, z):
    """Sorted (descending) values of (a, b, z) with a >= b, and where z went."""
    s = jnp.stack([jnp.maximum(a, z), jnp.minimum(jnp.maximum(z, b), a), jnp.minimum(b, z)], -1)
    return s, z >= a, z < b


def principal_values(v):
    """Principal values s1 >= s2 >= s3 (gradients finite at repeated values)."""
    if n_components(v) == 4:
        m, _, _, zz, r, _ = _in_plane(v)
        return _sort3(m + r, m - r, zz)[0]
    return _eigvals3(to_tensor(v))[..., ::-1]


JACOBI_SWEEPS = 5  # cyclic sweeps of eigh3: 4 reach round-off on 2e5 random and clustered spectra


def eigh3(t, sweeps: int = JACOBI_SWEEPS):
    """Eigenvalues (ascending) and unit eigenvectors (columns) of symmetric (..., 3, 3) tensors,
    as ``jnp.linalg.eigh`` returns them, by cyclic Jacobi rotations (Golub & Van Loan 2013,
    section 8.5) on each tensor's six entries.

    Every rotation is elementwise arithmetic on the batch, so XLA compiles it into fused kernels
    with no custom call (LAPACK's batched ``eigh`` is a custom call per batch: 1.8-2x slower on 32^3
    tensors, ``benchmarks/eigen3.py``). Each rotation zeroes the entry (p, q) with the stable tangent
    t = sign(theta) / (|theta| + sqrt(theta^2 + 1)), theta = (a_qq - a_pp) / (2 a_pq), the
    smaller of the two angles, so the diagonal moves by t a_pq only; convergence is quadratic,
    and ``sweeps`` fixes the work (no data-dependent loop, so ``vmap`` and ``jit`` see one
    program). Not differentiated: its callers carry custom JVPs.
    """
    a = {(i, j): t[..., i, j] for i in range(3) for j in range(i, 3)}

    def entry(i, j):
        return a[min(i, j), max(i, j)]

    one, zero = jnp.ones(t.shape[:-2], t.dtype), jnp.zeros(t.shape[:-2], t.dtype)
    v = [[one if i == j else zero for j in range(3)] for i in range(3)]  # v[row][column]
    tiny = jnp.finfo(t.dtype).tiny
    for _ in range(sweeps):
        for p, q in ((0, 1), (0, 2), (1, 2)):
            r = 3 - p - q
            apq, app, aqq, arp, arq = entry(p, q), entry(p, p), entry(q, q), entry(r, p), entry(r, q)
            rotate = jnp.abs(apq) > tiny
            theta = (aqq - app) / jnp.where(rotate, 2.0 * apq, 1.0)
            sign = jnp.where(theta >= 0, 1.0, -1.0)
            tan = jnp.where(rotate, sign / (jnp.abs(theta) + jnp.sqrt(theta * theta + 1.0)), 0.0)
            cos = 1.0 / jnp.sqrt(tan * tan + 1.0)
            sin = tan * cos
            a[p, p], a[q, q], a[p, q] = app - tan * apq, aqq + tan * apq, zero
            a[min(r, p), max(r, p)] = cos * arp - sin * arq
            a[min(r, q), max(r, q)] = sin * arp + cos * arq
            for row in v:
                row[p], row[q] = cos * row[p] - sin * row[q], sin * row[p] + cos * row[q]
    w = [a[0, 0], a[1, 1], a[2, 2]]
    cols = [[v[k][i] for k in range(3)] for i in range(3)]
    for i, j in ((0, 1), (1, 2), (0, 1)):  # sort ascending, columns along (a sorting network)
        swap = w[i] > w[j]
        w[i], w[j] = jnp.where(swap, w[j], w[i]), jnp.where(swap, w[i], w[j])
        cols[i], cols[j] = ([jnp.where(swap, y, x) for x, y in zip(cols[i], cols[j])],
                            [jnp.where(swap, x, y) for x, y in zip(cols[i], cols[j])])
    vec = jnp.stack([jnp.stack([cols[i][k] for i in range(3)], -1) for k in range(3)], -2)
    return jnp.stack(w, -1), vec


@jax.custom_jvp
def _eigvals3(t):
    return eigh3(t)[0]


@_eigvals3.defjvp
def _eigvals3_jvp(primals, tangents):
    (t,), (dt,) = primals, tangents
    w, vec = eigh3(t)
    return w, jnp.einsum("...ki,...kl,...li->...i", vec, dt, vec)


def isotropic_map(v, fn, params: tuple):
    """Apply ``fn`` to the principal values of ``v``, keeping the principal directions.

    Args:
        v: stored symmetric tensors.
        fn: ``fn(s, params) -> (f, aux, limit)``; ``s`` the sorted principal values ``(..., 3)``
            (descending), ``f`` the new ones in the same order, ``aux`` any integer array of the
            batch shape, ``limit`` ``(..., 3)`` the values of ``(f_i - f_j) / (s_i - s_j)`` for
            the pairs (1,2), (1,3), (2,3) when ``s_i = s_j``. ``fn`` must be equivariant (equal
            inputs give equal outputs).
        params: tuple of arrays of the batch shape, passed to ``fn`` (differentiable).
    Returns:
        (the mapped tensors in stored form, aux).
    """
    if n_components(v) == 4:
        return _isotropic_plane(v, fn, params)
    out, aux = _isotropic_3d(fn, to_tensor(v), params)
    return from_tensor(out, 6), aux


def _isotropic_plane(v, fn, params):
    m, d, xy, zz, r, distinct = _in_plane(v)
    s, z_top, z_low = _sort3(m + r, m - r, zz)
    f, aux, limit = fn(s, params)
    a_new = jnp.where(z_top, f[..., 1], f[..., 0])
    b_new = jnp.where(z_low, f[..., 1], f[..., 2])
    z_new = jnp.where(z_top, f[..., 0], jnp.where(z_low, f[..., 2], f[..., 1]))
    pair_limit = jnp.where(z_top, limit[..., 2], jnp.where(z_low, limit[..., 0], limit[..., 1]))
    ratio = jnp.where(distinct, (a_new - b_new) / jnp.where(distinct, 2.0 * r, 1.0), pair_limit)
    m_new = 0.5 * (a_new + b_new)
    return jnp.stack([m_new + ratio * d, m_new - ratio * d, z_new, ratio * xy], -1), aux


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _isotropic_3d(fn, t, params):
    w, vec = eigh3(t)
    f, aux, _ = fn(w[..., ::-1], params)
    return jnp.einsum("...ik,...k,...jk->...ij", vec[..., ::-1], f, vec[..., ::-1]), aux


@_isotropic_3d.defjvp
def _isotropic_3d_jvp(fn, primals, tangents):
    t, params = primals
    dt, dparams = tangents
    w, vec = eigh3(t)
    s, vec = w[..., ::-1], vec[..., ::-1]
    f, aux, limit = fn(s, params)
    dt_p = jnp.einsum("...ki,...kl,...lj->...ij", vec, dt, vec)  # tangent in the principal frame
    ds = jnp.diagonal(dt_p, axis1=-2, axis2=-1)
    df = jax.jvp(lambda s_, p_: fn(s_, p_)[0], (s, params), (ds, dparams))[1]
    # off-diagonal coefficients (f_i - f_j) / (s_i - s_j), or the pair limit when s_i ~ s_j
    tol = jnp.sqrt(jnp.finfo(t.dtype).eps) * jnp.max(jnp.abs(s), -1) + jnp.finfo(t.dtype).tiny
    th = {}
    for k, (i, j) in enumerate(_PAIRS):
        gap = s[..., i] - s[..., j]
        far = gap > tol
        ratio = (f[..., i] - f[..., j]) / jnp.where(far, gap, 1.0)
        th[i, j] = th[j, i] = jnp.where(far, ratio, limit[..., k])
    zero = jnp.zeros(s.shape[:-1], s.dtype)
    theta = jnp.stack([jnp.stack([th.get((i, j), zero) for j in range(3)], -1) for i in range(3)], -2)
    dout_p = theta * dt_p + jnp.einsum("...i,ij->...ij", df, jnp.eye(3, dtype=t.dtype))
    out = jnp.einsum("...ik,...k,...jk->...ij", vec, f, vec)
    dout = jnp.einsum("...ik,...kl,...jl->...ij", vec, dout_p, vec)
    return (out, aux), (dout, np.zeros(aux.shape, jax.dtypes.float0))
