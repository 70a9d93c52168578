"""Convection (the Eulerian remap) of the material volume fraction and the concentrations.

Conservative flux form, directionally split with alternating sweep order. Each sweep uses the
one-step limited upwind flux of Sweby (1984): the face value is the upwind cell value plus
``(1 - |Cr|) / 2`` times a limited slope, which is second order in space and time away from
extrema and total-variation diminishing for ``|Cr| <= 1``.

The concentrations ride on the volume fraction: the species volume ``evf * c`` moves with the
same volume flux as ``evf``, times a limited face value of ``c``, so ``c`` obeys a local maximum
principle (no over- or undershoot, no clipping) and both totals are conserved to round-off.
With ``dilatation=True`` each sweep adds the term of Weymouth & Yue (2010, eq. 12), with the
cell indicator ``evf > 1/2`` frozen over the step, which cancels over the sweeps of a discretely
divergence-free flow and keeps full cells exactly full.

With ``thinc > 0`` the volume fraction's face values in the cells an interface crosses come from
the THINC reconstruction (Xiao, Honma & Kono 2005, Int. J. Numer. Meth. Fluids 48, 1023): a
tanh step inside the upwind cell with the cell's mean, whose mean over the slab that leaves is
the face value (:func:`interface_face_values`); elsewhere the limiter's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core import stencils
from ..core.substeps import n_substeps, substep


def limited_slope(d_up, d_down, limiter: str):
    """Limited slope from the upwind-side and downwind-side differences (Sweby 1984 region).

    ``limiter`` is one of ``upwind`` (zero slope), ``minmod``, ``vanleer``, ``mc`` (monotonised
    central, van Leer 1977), ``superbee``. Each is symmetric in its two arguments and at most
    twice the smaller difference, so a cell's reconstruction ``c +- slope / 2`` stays within its
    neighbours' range.
    """
    same = d_up * d_down > 0
    if limiter == "upwind":
        return jnp.zeros_like(d_up)
    if limiter == "minmod":
        return jnp.where(same, jnp.sign(d_up) * jnp.minimum(jnp.abs(d_up), jnp.abs(d_down)), 0.0)
    if limiter == "vanleer":
        return _van_leer(d_up, d_down)
    if limiter == "mc":
        a, b = jnp.abs(d_up), jnp.abs(d_down)
        mag = jnp.minimum(jnp.minimum(2 * a, 2 * b), 0.5 * (a + b))
        return jnp.where(same, jnp.sign(d_up) * mag, 0.0)
    if limiter == "superbee":
        a, b = jnp.abs(d_up), jnp.abs(d_down)
        mag = jnp.maximum(jnp.minimum(2 * a, b), jnp.minimum(a, 2 * b))
        return jnp.where(same, jnp.sign(d_up) * mag, 0.0)
    raise ValueError(f"unknown limiter {limiter!r}")


def _van_leer_parts(a, b):
    """Van Leer's slope ``2 a b / (a + b)`` (0 unless ``a b > 0``) and the shares ``a / (a + b)``,
    ``b / (a + b)`` in (0, 1) of the same-sign case."""
    same = a * b > 0
    s = jnp.where(same, a + b, 1.0)
    wa, wb = jnp.where(same, a / s, 0.0), jnp.where(same, b / s, 0.0)
    return jnp.where(same, 2.0 * a * b / s, 0.0), wa, wb


@jax.custom_jvp
def _van_leer(a, b):
    """Van Leer's limited slope of the differences ``a``, ``b``; its derivative is written as
    ``2 (b / (a + b))^2 da + 2 (a / (a + b))^2 db``, each factor in [0, 2]: the quotient rule
    multiplies a cotangent by ``1 / (a + b)^2``, which overflows for differences near 1e-19 in
    float32 (the float32 shear cell at phi = 89 deg got a NaN gradient from it)."""
    return _van_leer_parts(a, b)[0]


@_van_leer.defjvp
def _van_leer_jvp(primals, tangents):
    slope, wa, wb = _van_leer_parts(*primals)
    ta, tb = tangents
    return slope, 2.0 * (wb * wb * ta + wa * wa * tb)


def face_values(q, courant, grid, axis: int, limiter: str):
    """Limited upwind value of cell field ``q`` on every face normal to ``axis``.

    Args:
        q: cell field, optionally with leading batch axes.
        courant: signed Courant number ``u dt / dx`` on the faces (face shape).
    """
    left2, left, right, right2 = stencils.face_neighbours(q, grid, axis, width=2)
    pos = courant >= 0
    up = jnp.where(pos, left, right)
    down = jnp.where(pos, right, left)
    upup = jnp.where(pos, left2, right2)
    slope = limited_slope(up - upup, down - up, limiter)
    return up + 0.5 * (1.0 - jnp.abs(courant)) * slope


def _tanh_slab_mean(a, beta, nu):
    """Mean over the slab ``[1 - nu, 1]`` of the rising step ``(1 + tanh(beta (xi - xi0))) / 2``
    on the unit cell ``xi in [0, 1]`` whose mean over the cell is ``a`` (0 < a < 1): the share of
    the cell's material in the part of width ``nu`` (0 <= nu <= 1) next to its high side.

    The cell mean gives ``tanh(beta xi0) = (cosh beta - exp(beta (2 a - 1))) / sinh beta``, so
    ``A = beta (1 - xi0) = beta (1 - a) + (log expm1(2 beta a) - log expm1(2 beta (1 - a))) / 2``
    (the same, free of the cancellation in ``1 - tanh(beta xi0)`` near a = 0); with
    ``d = beta nu`` the mean is ``1/2 + log(cosh A / cosh(A - d)) / (2 d)``. The log is taken
    as ``log1p(2 sinh^2(d / 2) + tanh(A - d) sinh d)`` for d < 1 (no cancellation as d -> 0,
    where the mean tends to the face value ``(1 + tanh A) / 2``) and as the difference of
    ``log cosh x = |x| + log1p(exp(-2 |x|)) - log 2`` for d >= 1 (where the log1p argument
    nears -1). Below ``d = eps^(1/3)`` the series ``(1 + T) / 2 - S d / 4 - S T d^2 / 6``
    (``T = tanh A``, ``S = 1 - T^2``; its error, O(d^3), is below round-off) replaces it: the
    quotient's derivative in d is the difference of two terms ~ 1 / d, which cancel to
    round-off as d shrinks and overflow below d ~ 1e-19 in float32 (a NaN gradient wherever a
    face's velocity was round-off, e.g. the axial faces of a 3D drum)."""
    log_lo, log_hi = jnp.log(jnp.expm1(2.0 * beta * a)), jnp.log(jnp.expm1(2.0 * beta * (1.0 - a)))
    big = beta * (1.0 - a) + 0.5 * (log_lo - log_hi)
    d = beta * nu
    tiny = jnp.finfo(jnp.result_type(d)).eps ** (1.0 / 3.0)
    series = d < tiny
    d_ = jnp.where(series, tiny, d)  # the quotient never sees the small d (its derivative would)
    small = jnp.log1p(2.0 * jnp.sinh(0.5 * d_) ** 2 + jnp.tanh(big - d_) * jnp.sinh(d_))
    large = _log_cosh(big) - _log_cosh(big - d_)
    log_ratio = jnp.where(d_ < 1.0, small, large)
    t = jnp.tanh(big)
    sech2 = 1.0 - t * t
    near = 0.5 * (1.0 + t) - sech2 * d / 4.0 - sech2 * t * d * d / 6.0
    return jnp.where(series, near, 0.5 + log_ratio / (2.0 * d_))


def _log_cosh(x):
    ax = jnp.abs(x)
    return ax + jnp.log1p(jnp.exp(-2.0 * ax)) - jnp.log(2.0)


def interface_normal_share(q, grid, axis: int):
    """``|n_axis|`` [-] of the unit normal ``grad q / |grad q|`` per cell (central differences;
    0 where the gradient vanishes)."""
    grads = []
    for b in range(grid.dim):
        lo, hi = stencils.face_neighbours(q, grid, b)
        g = hi - lo
        n = grid.shape[b]
        grads.append(stencils.take(g, grid, b, 0, n) + stencils.take(g, grid, b, 1, n))
    sq = sum(g * g for g in grads)
    has = sq > 0
    return jnp.where(has, jnp.abs(grads[axis]) / jnp.sqrt(jnp.where(has, sq, 1.0)), 0.0)


THINC_JUMP = (0.02, 0.1)
"""Jumps ``hi - lo`` [-] of the volume fraction across the upwind cell below which
:func:`interface_face_values` keeps the limiter's face value, and above which it takes THINC's;
between them a smoothstep blend. The compressed bulk's variations (``m - 1 ~ p / K``, a few 1e-3)
are not interfaces; a free surface or a front one or two cells wide jumps by 0.3 to 1."""


def interface_face_values(q, courant, grid, axis: int, limiter: str, beta: float):
    """Face values of a volume fraction ``q`` normal to ``axis`` with the THINC reconstruction
    where an interface crosses the upwind cell, ``limiter``'s (:func:`face_values`) elsewhere.

    Where the upwind cell's value lies strictly between those of its upstream and downstream
    neighbours (a monotone step from ``lo`` to ``hi``), it is reconstructed as
    ``lo + (hi - lo) H`` with ``H`` a tanh step of steepness ``beta |n_axis|`` (``n`` the
    interface normal, :func:`interface_normal_share`: the steepness a plane tanh front of
    steepness ``beta`` along its normal has along the axis) and the cell's mean; the face value
    is its mean over the slab of width ``|courant|`` that crosses the face
    (:func:`_tanh_slab_mean`). It lies in ``[lo, hi]``, so the sweep stays bounded by the
    neighbours for ``|courant| <= 1/2``, and it keeps a front one to two cells wide at any
    Courant number, where a TVD limiter lets a front that the flow keeps in place (a free
    surface with the material flowing along it) spread over several cells. Only jumps larger
    than :data:`THINC_JUMP` are interfaces: below it the limiter's value, across it a smooth
    blend of the two (both in ``[lo, hi]``), so the face value is continuous in ``q``.
    """
    left2, left, right, right2 = stencils.face_neighbours(q, grid, axis, width=2)
    pos = courant >= 0
    up, down, upup = jnp.where(pos, left, right), jnp.where(pos, right, left), jnp.where(pos, left2, right2)
    tvd = face_values(q, courant, grid, axis, limiter)
    lo, hi = jnp.minimum(upup, down), jnp.maximum(upup, down)
    span = hi - lo
    ramp = jnp.clip((span - THINC_JUMP[0]) / (THINC_JUMP[1] - THINC_JUMP[0]), 0.0, 1.0)
    weight = ramp * ramp * (3.0 - 2.0 * ramp)
    band = 1e3 * jnp.finfo(q.dtype).eps
    inside = (up - upup) * (down - up) > 0
    a = jnp.where(inside, (up - lo) / jnp.where(inside, span, 1.0), 0.5)
    use = inside & (a > band) & (a < 1.0 - band)
    rising = down > upup
    a = jnp.clip(jnp.where(rising, a, 1.0 - a), band, 1.0 - band)
    n_lo, n_hi = stencils.face_neighbours(interface_normal_share(q, grid, axis), grid, axis)
    steep = jnp.maximum(beta * jnp.where(pos, n_lo, n_hi), 1e-2)
    h = _tanh_slab_mean(a, steep, jnp.minimum(jnp.abs(courant), 1.0))
    thinc = lo + span * jnp.where(rising, h, 1.0 - h)
    return jnp.where(use, tvd + weight * (thinc - tvd), tvd)


def sweep(evf, conc, courant, full, conc0, grid, axis: int, limiter: str, dilatation: bool,
          field_limiter: str | None = None, thinc: float = 0.0):
    """One directional remap sweep of ``evf`` and ``conc`` by face Courant numbers ``courant``.

    ``conc`` may hold any per-material cell fields along its leading axis (concentrations,
    stress components, plastic strain): each rides on the material volume. ``full`` (evf > 1/2)
    and ``conc0`` are the indicator and fields frozen at the start of the step for the
    dilatation term. ``field_limiter`` (default ``limiter``) limits the fields' face values;
    ``thinc`` > 0 is the steepness of :func:`interface_face_values` for ``evf`` (0: the limiter).
    Returns the new (evf, conc, volume flux).
    """
    if thinc > 0:
        vol_flux = courant * interface_face_values(evf, courant, grid, axis, limiter, thinc)
    else:
        vol_flux = courant * face_values(evf, courant, grid, axis, limiter)
    spec_flux = vol_flux * face_values(conc, courant, grid, axis, field_limiter or limiter)
    evf_new = evf - stencils.divergence(vol_flux, grid, axis)
    spec_new = evf * conc - stencils.divergence(spec_flux, grid, axis)
    if dilatation:
        dil = full * stencils.divergence(courant, grid, axis)
        evf_new = evf_new + dil
        spec_new = spec_new + dil * conc0
    return evf_new, stencils.concentration(spec_new, evf_new, conc), vol_flux


def convection_dt(kin, grid, cfl: float):
    """Largest stable sub-step [s] of the split remap: every sweep's ``|u| dt / dx <= cfl``."""
    u_max = jnp.max(jnp.stack([jnp.max(jnp.abs(u)) for u in kin.face_vel]))
    return cfl * grid.dx / u_max


@jax.named_call
def convection(evf, conc, kin, grid, dt, parity, *, limiter: str, cfl: float, dilatation: bool,
               max_substeps: int, thinc: float = 0.0):
    """Remap ``evf`` and ``conc`` over ``dt`` [s] by the face velocities of ``kin``.

    Sub-steps keep every sweep's Courant number below ``cfl``; sweep order alternates with the
    sub-step index plus ``parity`` (an int, e.g. the step counter). Faces of walls and of solid
    cells carry no flux; ``thinc``: see :func:`sweep`. Returns (evf, conc, substep_ratio).
    """
    dtype = evf.dtype
    vel = [
        u.astype(dtype) * stencils.open_faces(kin.solid, grid, a, dtype)
        for a, u in enumerate(kin.face_vel)
    ]
    n, ratio = n_substeps(dt, convection_dt(kin, grid, cfl), max_substeps)
    axes = tuple(range(grid.dim))

    def update(carry, k, h):
        e, c = carry
        full = (e > 0.5).astype(dtype)
        c0 = c
        courants = [u * (h / grid.dx) for u in vel]

        def run(order):
            def go(ec):
                e_, c_ = ec
                for a in order:
                    e_, c_, _ = sweep(e_, c_, courants[a], full, c0, grid, a, limiter, dilatation,
                                     thinc=thinc)
                return e_, c_
            return go

        forward = (k + parity) % 2 == 0
        if grid.dim == 1:
            return run(axes)((e, c))
        return jax.lax.cond(forward, run(axes), run(axes[::-1]), (e, c))

    evf, conc = substep(update, (evf, conc), dt, n, max_substeps)
    return evf, conc, ratio


def _in_order(make, parity, dim: int, operand):
    """``make(order)(operand)`` with the axes swept forwards for an even ``parity`` (an int,
    traced or not) and backwards for an odd one."""
    axes = tuple(range(dim))
    if dim == 1:
        return make(axes)(operand)
    return jax.lax.cond(parity % 2 == 0, make(axes), make(axes[::-1]), operand)


def _outflow(flux, grid, axis: int):
    """Material leaving every cell through its two faces normal to ``axis`` (cell shape)."""
    n = grid.shape[axis]
    return (jnp.maximum(stencils.take(flux, grid, axis, 1, n), 0.0)
            + jnp.maximum(-stencils.take(flux, grid, axis, 0, n), 0.0))


def outflow_ratio(m, fluxes, grid, parity):
    """Largest share of a cell's material that leaves it within one directional sweep when the
    per-axis material fluxes ``fluxes`` [-] (cell-volume fractions, face shapes, positive
    towards +axis) are applied to ``m`` [-] in the order :func:`flux_sweeps` uses for
    ``parity``: the material Courant number of those fluxes. Infinite where material would
    leave an empty cell. :func:`flux_sweeps` keeps the concentrations a convex combination of
    their old values while this is at most 1."""

    def make(order):
        def go(m_):
            worst = jnp.zeros((), m_.dtype)
            for a in order:
                out = _outflow(fluxes[a], grid, a)
                has = m_ > 0
                r = jnp.where(has, out / jnp.where(has, m_, 1.0), jnp.where(out > 0, jnp.inf, 0.0))
                worst = jnp.maximum(worst, jnp.max(r))
                m_ = m_ - stencils.divergence(fluxes[a], grid, a)
            return worst
        return go

    return _in_order(make, parity, grid.dim, m)


def _flux_face_values(c, amount, flux, grid, axis: int, limiter: str):
    """Upwind-biased MUSCL value of ``c`` on the faces normal to ``axis`` for a material flux
    ``flux``: the upwind cell's value plus ``(1 - nu) / 2`` of its limited slope, with
    ``nu = |flux| / amount`` the share of the upwind cell's material that crosses the face. It
    is the mean of the cell's linear reconstruction over the slab that leaves, so what stays in
    the cell is the mean over the slab in between (Sweby's form with the velocity Courant
    number replaced by the material one, which is what the fluxes hold)."""
    left2, left, right, right2 = stencils.face_neighbours(c, grid, axis, width=2)
    m_lo, m_hi = stencils.face_neighbours(amount, grid, axis)
    pos = flux >= 0
    up, down, upup = jnp.where(pos, left, right), jnp.where(pos, right, left), jnp.where(pos, left2, right2)
    m_up = jnp.where(pos, m_lo, m_hi)
    has = m_up > 0
    nu = jnp.clip(jnp.where(has, jnp.abs(flux) / jnp.where(has, m_up, 1.0), 0.0), 0.0, 1.0)
    return up + 0.5 * (1.0 - nu) * limited_slope(up - upup, down - up, limiter)


@jax.named_call
def flux_sweeps(m, conc, fluxes, grid, parity, limiter: str):
    """Advance the species amounts ``s = c m`` by given per-axis material fluxes.

    Args:
        m: material amount per cell [-] (cell-volume fraction) the concentrations refer to.
        conc: concentrations ``(k, *shape)`` [-].
        fluxes: per axis, the material flux through every face [-] (cell-volume fractions,
            positive towards +axis), e.g. summed over many remap steps, so that
            ``m_new = m - sum_a div(fluxes[a])``.
        parity: sweep order, as in :func:`outflow_ratio`; limiter: for the face values of ``c``.

    One directional sweep per axis: the intermediate material amounts follow from the fluxes,
    the species move with each face's flux times :func:`_flux_face_values` of ``c``. Species are
    conserved to round-off; where :func:`outflow_ratio` is at most 1, the new ``c`` is a convex
    combination of the old values around it (in [0, 1] without clipping) and a uniform ``c``
    stays uniform. Returns (the material amount after the fluxes, conc).
    """

    def make(order):
        def go(carry):
            m_, c_ = carry
            for a in order:
                f = fluxes[a]
                face = _flux_face_values(c_, m_, f, grid, a, limiter)
                spec = m_ * c_ - stencils.divergence(f * face, grid, a)
                m_ = m_ - stencils.divergence(f, grid, a)
                c_ = stencils.concentration(spec, m_, c_)
            return m_, c_
        return go

    return _in_order(make, parity, grid.dim, (m, conc))
