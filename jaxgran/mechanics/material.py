"""Linear elastic, perfectly plastic Mohr-Coulomb material (tension cut-off, dilation psi), or
Drucker-Prager matched to it in plane strain: the stress update of the Lagrangian phase.

Conventions: tension positive, stresses [Pa]; symmetric tensors stored component-last as
(xx, yy, zz, xy) in plane strain (zz kept as a state component) or (xx, yy, zz, xy, xz, yz) in 3D,
shears as tensor (not engineering) components; see ``jaxgran.mechanics.principal``. Every function
broadcasts over leading cell axes and is jit/grad/vmap-safe; material constants are traced
(scalars or per-cell arrays); only ``yield_surface`` is static. Angles phi, psi in degrees.

Mohr-Coulomb (s1 >= s2 >= s3): F = (s1 - s3) + (s1 + s3) sin(phi) - 2 c cos(phi) <= 0 and the
Rankine cut-off s1 <= sigma_t <= c cot(phi) (the apex; sigma_t = the apex by default, so c = 0 means
no tension). Plastic potential G = (s1 - s3) + (s1 + s3) sin(psi) on the shear planes, associated on
the cut-off planes (which makes the apex return well posed even for psi = 0). The return is closed
form in principal space (Clausen, Damkilde & Andersen 2006, 2007; de Souza Neto, Peric & Owen 2008,
ch. 8): every candidate -- main plane, the two edges s1 = s2 and s2 = s3, the cut-off plane, the
line where it meets the main plane, the cut-off edge and the three corners -- is computed; the valid
one has non-negative multipliers and lies on its own facet (equivalently, the plastic strain
increment lies in the cone of the active flow directions: Clausen's boundary-plane tests).

mu(I), rate-dependent friction (``mu_i_update``; Jop, Forterre & Pouliquen 2006, Nature 441, 727,
eqs. 1-2; GDR MiDi 2004): p = -tr(sigma) / 3 (compression positive), tau = sqrt(J2) = |dev sigma| /
sqrt2, inertial number I = gamma_dot d / sqrt(p / rho_s) (rho_s: grain density, d: grain diameter)
and mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I). The update is the elasto-viscoplastic one of
Dunatunga & Kamrin (2015, J. Fluid Mech. 779, 483, sec. 3), from the elastic trial (p, tau_tr, s_tr):
- tau_tr <= mu_s p: elastic, unchanged (zero stress included);
- else p <= 0: disconnected, stress-free -- the apex of the cohesionless cone, as the Mohr-Coulomb
  return with c = 0 gives (no tension cut-off, no cohesion: Params.cohesion, sigma_t unused);
- else a radial, deviatoric (non-dilatant, p kept) return s = (tau / tau_tr) s_tr with
  tau = tau_tr - G dt gamma_dot_p = p mu(I(gamma_dot_p)). With c0 = I_0 sqrt(p / rho_s) / d (the
  shear rate at I = I_0) and the excess S = tau_tr - mu_s p > 0 this is the quadratic
      gamma^2 + b gamma - k = 0,  b = c0 + ((mu_2 - mu_s) p - S) / (G dt),  k = S c0 / (G dt) >= 0,
  whose one non-negative root is taken without cancellation: (-b + sqrt(b^2 + 4k)) / 2 for b < 0,
  2k / (b + sqrt(b^2 + 4k)) for b >= 0. It lies in [max(0, tau_tr - mu_2 p), S] / (G dt); tau is
  then evaluated as p mu(I) (no cancellation where almost all of tau_tr relaxes). mu_2 = mu_s gives
  the rate-independent cone tau = mu_s p: Drucker-Prager with psi = 0, c = 0, sin(phi) = mu_s.

Nonlocal granular fluidity (``nonlocal_return``; Kamrin & Koval 2012, Phys. Rev. Lett. 108, 178301;
Henann & Kamrin 2013, PNAS 110, 6730): the plastic shear rate is gamma_dot_p = g mu (mu = tau / p)
with a fluidity field g [1/s] that obeys xi^2 lap(g) = g - g_loc, xi = A d / sqrt(|mu - mu_s|) (the
cooperativity length; A [-] the nonlocal amplitude) and g_loc the local fluidity of mu(I),
gamma_dot / mu at the mu(I) state. Flow spreads over a few grain diameters from where mu exceeds
mu_s: creep below the flowing layer, and a finite shear rate up to the free surface where the local
law's vanishes with sqrt(p). One step: the mu(I) return of the trial stress gives g_loc (implicit,
so as robust as ``mu_i_return``); one Jacobi sweep of the fluidity equation on the cell grid,
      g = (a sum_nb g_nb + w g_loc) / (a n_nb + w),  a = (A d / dx)^2,  w = |mu - mu_s|,
over the n_nb face neighbours that hold material (what is outside is a zero-flux boundary, the
usual free-surface and wall condition), their g from the step before (a relaxation in pseudo-time
that the flow's many elastic steps per flow time converge; its steady state is the fluidity
equation's); then the deviatoric stress relaxes with that g at fixed p, tau = tau_tr / (1 + G dt g
/ p), so gamma_dot_p = g tau / p. A = 0 is the mu(I) return (to round-off: the local g gives back
its tau exactly). Henann & Kamrin's glass beads: A = 0.48 with mu_s, b = (mu_2 - mu_s) / I_0 from
Jop et al.'s law, the defaults here (they used its linearised form mu_s + b I for g_loc).
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp

from .principal import ddot, deviator, identity, isotropic_map, n_components, principal_values, safe_sqrt
from .principal import from_tensor as _from_tensor
from .principal import to_tensor as _to_tensor
from .principal import trace as _trace

SURFACES = ("mohr_coulomb", "drucker_prager")
MU_I = "mu_i"  # the rate-dependent law of ``mu_i_update`` (not a yield surface of ``return_mapping``)
NONLOCAL = "nonlocal"  # mu(I) with the nonlocal fluidity of ``nonlocal_return``
# return regions (``Plastic.region``); 7-9 coincide with the apex when sigma_t is the apex value
ELASTIC, PLANE, EDGE_COMPRESSION, EDGE_EXTENSION, TENSION, PLANE_TENSION, TENSION_EDGE = range(7)
CORNER_COMPRESSION, CORNER_EXTENSION, APEX = 7, 8, 9


class Plastic(eqx.Module):
    """Result of a return mapping.

    Attributes:
        stress: returned stress [Pa], stored form.
        deps_p: plastic strain increment tensor [-], stored form (tensor shears), equal to the
            elastic compliance applied to (trial - returned) stress.
        deps_eq: equivalent plastic strain increment sqrt(2/3 deps_p : deps_p) [-].
        region: which facet the stress returned to (``ELASTIC`` ... ``APEX``), int32.
    """

    stress: jnp.ndarray
    deps_p: jnp.ndarray
    deps_eq: jnp.ndarray
    region: jnp.ndarray


class ViscoPlastic(eqx.Module):
    """Result of the mu(I) update (``mu_i_return``): the fields of :class:`Plastic` (region
    ``ELASTIC``, ``PLANE`` for the cone or ``APEX`` for a stress-free, disconnected cell) plus the
    plastic shear rate.

    Attributes:
        gamma_dot_p: plastic shear rate [1/s] that solves the return, sqrt(2 e_p : e_p) / dt with
            e_p = dev(deps_p) (tau_tr / (G dt) in a disconnected cell, 0 where elastic).
    """

    stress: jnp.ndarray
    deps_p: jnp.ndarray
    deps_eq: jnp.ndarray
    region: jnp.ndarray
    gamma_dot_p: jnp.ndarray
    fluidity: jnp.ndarray | None = None  # g [1/s] of ``nonlocal_return`` (None for mu(I))


def elastic_moduli(E, nu):
    """Bulk and shear moduli (K, G) [Pa] from Young's modulus E [Pa] and Poisson's ratio nu [-]."""
    return E / (3.0 * (1.0 - 2.0 * nu)), E / (2.0 * (1.0 + nu))


def elastic_trial(stress, dstrain, K, G):
    """Trial stress sigma + (K - 2G/3) tr(de) I + 2G de for a strain increment de [-]."""
    K, G = jnp.asarray(K)[..., None], jnp.asarray(G)[..., None]
    vol = _trace(dstrain)[..., None] * identity(stress.shape[-1], stress.dtype)
    return stress + (K - 2.0 * G / 3.0) * vol + 2.0 * G * dstrain


def compliance(dstress, K, G):
    """Strain [-] of a stress [Pa]: dev(ds) / 2G + tr(ds) / 9K I."""
    K, G = jnp.asarray(K)[..., None], jnp.asarray(G)[..., None]
    vol = _trace(dstress)[..., None] * identity(dstress.shape[-1], dstress.dtype)
    return deviator(dstress) / (2.0 * G) + vol / (9.0 * K)


def _to_3x3(a):
    """A (..., d, d) matrix (d = 2 or 3) in the upper-left block of a (..., 3, 3) one, zeros elsewhere."""
    d = a.shape[-1]
    return jnp.pad(a, [(0, 0)] * (a.ndim - 2) + [(0, 3 - d), (0, 3 - d)])


def rate_and_spin(vel_grad):
    """Strain rate (stored form, zz = 0 in plane strain) [1/s] and spin W = (L - L^T)/2 [1/s] of
    the velocity gradient L_ij = d v_i / d x_j, shape (..., d, d) with d = 2 or 3. In plane
    strain the components are written out (no 3 x 3 tensors: the flow step compiles to fewer,
    cheaper kernels)."""
    d = vel_grad.shape[-1]
    if d == 2:
        lxx, lxy, lyx, lyy = (vel_grad[..., i, j] for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
        zero, w = jnp.zeros_like(lxx), 0.5 * (lxy - lyx)
        spin = jnp.stack([jnp.stack([zero, w], -1), jnp.stack([-w, zero], -1)], -2)
        return jnp.stack([lxx, lyy, zero, 0.5 * (lxy + lyx)], -1), spin
    full = _to_3x3(vel_grad)
    rate = _from_tensor(0.5 * (full + jnp.swapaxes(full, -1, -2)), 4 if d == 2 else 6)
    return rate, 0.5 * (vel_grad - jnp.swapaxes(vel_grad, -1, -2))


def jaumann_rotation(stress, spin, dt):
    """Objective (Jaumann) correction sigma + dt (W sigma - sigma W); W (..., 2, 2) in plane
    strain or (..., 3, 3) in 3D [1/s], antisymmetric (its antisymmetric part is used in plane
    strain, written out there: with w = W_xy, (W s - s W) = (2 w s_xy, -2 w s_xy, 0,
    w (s_yy - s_xx))), dt [s]."""
    n, d = n_components(stress), spin.shape[-1]
    if d != (2 if n == 4 else 3):
        raise ValueError(f"spin must be (..., {2 if n == 4 else 3}, same) for {n} stress components")
    if n == 4:
        w = 0.5 * (spin[..., 0, 1] - spin[..., 1, 0])
        sxx, syy, sxy = stress[..., 0], stress[..., 1], stress[..., 3]
        two = 2.0 * w * sxy
        rot = jnp.stack([two, -two, jnp.zeros_like(two), w * (syy - sxx)], -1)
        return stress + jnp.asarray(dt)[..., None] * rot
    w = _to_3x3(spin)
    s = _to_tensor(stress)
    return stress + jnp.asarray(dt)[..., None] * _from_tensor(w @ s - s @ w, n)


def tension_cutoff(phi, cohesion, sigma_t=None):
    """Effective cut-off [Pa]: min(sigma_t, c cot(phi)); the apex c cot(phi) when sigma_t is None.

    For phi -> 0 (Tresca) the apex is taken at c / sqrt(eps) so everything stays finite.
    """
    sf, cf = jnp.sin(jnp.deg2rad(phi)), jnp.cos(jnp.deg2rad(phi))
    small = jnp.sqrt(jnp.finfo(jnp.result_type(sf, float)).eps)
    apex = cohesion * cf / jnp.maximum(sf, small)
    return apex if sigma_t is None else jnp.minimum(sigma_t, apex)


def drucker_prager_parameters(phi, psi):
    """(eta, eta_g, xi) of F = sqrt(J2) + eta p - xi c, G = sqrt(J2) + eta_g p (p = tr sigma / 3).

    Plane-strain match: at steady plastic flow (no out-of-plane plastic strain) the in-plane
    stresses satisfy the Mohr-Coulomb criterion with phi, c, and the dilatancy ratio
    tr(de_p) / (de_p1 - de_p3) equals sin(psi). Derivation: de_zz^p = 0 gives
    s_zz = -2/3 eta_g sqrt(J2), so sqrt(J2) = R / sqrt(1 - eta_g^2 / 3) with R the in-plane radius;
    then eta_g = sqrt3 sin(psi) / sqrt(3 + sin^2 psi), eta = sqrt3 sin(phi) sqrt(3 + sin^2 psi) /
    (3 + sin(phi) sin(psi)), xi = eta cot(phi). psi = phi gives the associated plane-strain match
    eta = 3 tan(phi) / sqrt(9 + 12 tan^2 phi) (Drucker & Prager 1952; de Souza Neto et al. 2008,
    ch. 6); psi = 0 gives eta = sin(phi), xi = cos(phi).
    """
    sf, cf = jnp.sin(jnp.deg2rad(phi)), jnp.cos(jnp.deg2rad(phi))
    sg = jnp.sin(jnp.deg2rad(psi))
    root, den = jnp.sqrt(3.0 + sg * sg), 3.0 + sf * sg
    return math.sqrt(3.0) * sf * root / den, math.sqrt(3.0) * sg / root, math.sqrt(3.0) * cf * root / den


def yield_function(stress, phi, psi, cohesion, *, yield_surface="mohr_coulomb"):
    """Shear yield function [Pa] (negative inside). Mohr-Coulomb ignores psi; Drucker-Prager uses
    the plane-strain match (``drucker_prager_parameters``). The tension cut-off is not included."""
    _check_surface(yield_surface)
    if yield_surface == "drucker_prager":
        eta, _, xi = drucker_prager_parameters(phi, psi)
        s = deviator(stress)
        q = safe_sqrt(0.5 * ddot(s, s), jnp.finfo(s.dtype).tiny)
        return q + eta * _trace(stress) / 3.0 - xi * cohesion
    p = principal_values(stress)
    sf, cf = jnp.sin(jnp.deg2rad(phi)), jnp.cos(jnp.deg2rad(phi))
    return (p[..., 0] - p[..., 2]) + (p[..., 0] + p[..., 2]) * sf - 2.0 * cohesion * cf


def return_mapping(
    stress, K, G, phi, psi, cohesion, sigma_t=None, *, yield_surface="mohr_coulomb"
) -> Plastic:
    """Return a trial stress [Pa] to the yield surface (closed form, one step).

    Args:
        stress: elastic trial stress [Pa], stored form.
        K, G: bulk and shear moduli [Pa].
        phi: friction angle [deg], 0 <= phi < 90; psi: dilation angle [deg], 0 <= psi <= phi.
        cohesion: c [Pa] >= 0; sigma_t: tension cut-off [Pa] (None: the apex c cot(phi)).
        yield_surface: "mohr_coulomb" or "drucker_prager" (static; DP takes no sigma_t).
    """
    _check_surface(yield_surface, sigma_t)
    # sigma_t = None -> +inf, so that min(sigma_t, apex) = apex and one compiled program serves both
    given = [K, G, phi, psi, cohesion] + (
        [jnp.inf if sigma_t is None else sigma_t] if yield_surface == SURFACES[0] else []
    )
    dtype = jnp.result_type(stress, *given, float)
    stress = jnp.asarray(stress, dtype)
    n = n_components(stress)
    batch = jnp.broadcast_shapes(stress.shape[:-1], *(jnp.shape(a) for a in given))
    stress = jnp.broadcast_to(stress, batch + (n,))
    args = tuple(jnp.broadcast_to(jnp.asarray(a, dtype), batch) for a in given)
    if yield_surface == "drucker_prager":
        new, region = _drucker_prager(stress, *args)
    else:
        new, region = isotropic_map(stress, _mohr_coulomb, args)
    new = jnp.where((region == ELASTIC)[..., None], stress, new)  # elastic states bitwise unchanged
    deps_p = compliance(stress - new, args[0], args[1])
    deps_eq = math.sqrt(2.0 / 3.0) * safe_sqrt(ddot(deps_p, deps_p), jnp.finfo(dtype).tiny)
    return Plastic(stress=new, deps_p=deps_p, deps_eq=deps_eq, region=region)


def stress_update(
    stress, strain_rate, spin, dt, E, nu, phi, psi, cohesion, sigma_t=None, *, yield_surface="mohr_coulomb"
) -> Plastic:
    """One stress update: Jaumann rotation of the old stress, elastic trial with strain_rate * dt,
    return mapping. strain_rate [1/s] stored form, spin [1/s] (..., d, d), dt [s], E [Pa], nu [-];
    the rest as in ``return_mapping``."""
    K, G = elastic_moduli(jnp.asarray(E), jnp.asarray(nu))
    trial = elastic_trial(jaumann_rotation(stress, spin, dt), strain_rate * jnp.asarray(dt)[..., None], K, G)
    return return_mapping(trial, K, G, phi, psi, cohesion, sigma_t, yield_surface=yield_surface)


def shear_rate(deps_p, dt):
    """Plastic shear rate gamma_dot = sqrt(2 e_p : e_p) / dt [1/s], e_p = dev(deps_p)."""
    e = deviator(deps_p)
    return safe_sqrt(2.0 * ddot(e, e), jnp.finfo(e.dtype).tiny) / dt


def inertial_number(gamma_dot, p, d_p, rho_s):
    """I = gamma_dot d_p / sqrt(p / rho_s) [-] for gamma_dot [1/s], pressure p [Pa] (compression
    positive), grain diameter d_p [m] and grain density rho_s [kg/m^3]; +inf where p <= 0."""
    ok = p > 0
    return jnp.where(ok, gamma_dot * d_p * jnp.sqrt(rho_s / jnp.where(ok, p, 1.0)), jnp.inf)


def friction_mu_i(I, mu_s, mu_2, I_0):  # noqa: E741 (the literature's name)
    """mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I) [-], written I / (I + I_0) so that I = 0 gives
    mu_s and I = inf gives mu_2 (Jop, Forterre & Pouliquen 2006, eq. 2)."""
    finite = jnp.isfinite(I)
    frac = jnp.where(finite, I / (jnp.where(finite, I, 0.0) + I_0), 1.0)
    return mu_s + (mu_2 - mu_s) * frac


def mu_i_return(stress, K, G, dt, mu_s, mu_2, I_0, d_p, rho_s) -> ViscoPlastic:
    """Elasto-viscoplastic mu(I) return of a trial stress (closed form, one step; see the module
    docstring and Dunatunga & Kamrin 2015, sec. 3).

    Args:
        stress: elastic trial stress [Pa], stored form (tension positive).
        K, G: bulk and shear moduli [Pa]; dt: time step [s].
        mu_s, mu_2: static and limiting friction coefficients [-], 0 <= mu_s <= mu_2.
        I_0: inertial-number scale [-] > 0; d_p: grain diameter [m]; rho_s: grain density [kg/m^3].
    All but ``stress`` may be scalars or per-cell arrays (traced).
    """
    args = (K, G, dt, mu_s, mu_2, I_0, d_p, rho_s)
    dtype = jnp.result_type(stress, *args, float)
    stress = jnp.asarray(stress, dtype)
    n = n_components(stress)
    batch = jnp.broadcast_shapes(stress.shape[:-1], *(jnp.shape(a) for a in args))
    stress = jnp.broadcast_to(stress, batch + (n,))
    K, G, dt, mu_s, mu_2, I_0, d_p, rho_s = (jnp.broadcast_to(jnp.asarray(a, dtype), batch) for a in args)
    eps, tiny = jnp.finfo(dtype).eps, jnp.finfo(dtype).tiny
    p, s = -_trace(stress) / 3.0, deviator(stress)
    floor = (64 * eps * jnp.max(jnp.abs(stress), -1)) ** 2 + tiny  # round-off of J2, as in _drucker_prager
    tau_tr = safe_sqrt(0.5 * ddot(s, s), floor)
    # zero stress is elastic (unchanged, as in return_mapping); p <= 0 otherwise is disconnected
    elastic = (p >= 0.0) & (tau_tr <= mu_s * p)
    connected = p > 0.0
    plastic = connected & ~elastic
    # every quantity below is finite for any input (each where picks among finite values only)
    pc = jnp.where(connected, p, 0.0)
    a = G * dt  # [Pa s]
    c0 = I_0 * safe_sqrt(pc / rho_s, tiny) / d_p  # shear rate at I = I_0 [1/s]
    excess = jnp.where(plastic, tau_tr - mu_s * pc, 0.0)  # >= 0 [Pa]
    span = (mu_2 - mu_s) * pc  # [Pa]
    b = c0 + (span - excess) / a  # gamma^2 + b gamma - k = 0 with k >= 0
    k = excess * c0 / a
    root = safe_sqrt(b * b + 4.0 * k, tiny)
    den = b + root
    small = 2.0 * k / jnp.where(den > tiny, den, 1.0)
    gamma = jnp.where(b >= 0.0, jnp.where(den > tiny, small, 0.0), 0.5 * (root - b))
    # tau from mu(I), not tau_tr - a gamma: no cancellation where almost all of tau_tr relaxes
    rate_sum = gamma + c0
    frac = jnp.where(rate_sum > tiny, gamma / jnp.where(rate_sum > tiny, rate_sum, 1.0), 1.0)
    tau = mu_s * pc + span * frac
    ratio = jnp.where(plastic, tau / jnp.where(plastic, tau_tr, 1.0), 1.0)
    returned = (-pc)[..., None] * identity(n, dtype) + ratio[..., None] * s
    new = jnp.where(plastic[..., None], returned, jnp.where(elastic[..., None], stress, 0.0))
    region = jnp.where(elastic, ELASTIC, jnp.where(plastic, PLANE, APEX)).astype(jnp.int32)
    deps_p = compliance(stress - new, K, G)
    deps_eq = math.sqrt(2.0 / 3.0) * safe_sqrt(ddot(deps_p, deps_p), tiny)
    gamma_dot_p = jnp.where(plastic, gamma, jnp.where(elastic, 0.0, tau_tr / a))
    return ViscoPlastic(stress=new, deps_p=deps_p, deps_eq=deps_eq, region=region, gamma_dot_p=gamma_dot_p)


def mu_i_update(stress, strain_rate, spin, dt, E, nu, mu_s, mu_2, I_0, d_p, rho_s) -> ViscoPlastic:
    """One mu(I) stress update: Jaumann rotation of the old stress, elastic trial with
    strain_rate * dt, ``mu_i_return``. strain_rate [1/s] stored form, spin [1/s] (..., d, d),
    dt [s], E [Pa], nu [-]; the rest as in ``mu_i_return``."""
    K, G = elastic_moduli(jnp.asarray(E), jnp.asarray(nu))
    trial = elastic_trial(jaumann_rotation(stress, spin, dt), strain_rate * jnp.asarray(dt)[..., None], K, G)
    return mu_i_return(trial, K, G, dt, mu_s, mu_2, I_0, d_p, rho_s)


def nonlocal_return(stress, K, G, dt, mu_s, mu_2, I_0, d_p, rho_s, A, dx, g_sum, n_nb) -> ViscoPlastic:
    """Elasto-viscoplastic return with the nonlocal fluidity (one step; see the module docstring).

    Args:
        stress, K, G, dt, mu_s, mu_2, I_0, d_p, rho_s: as in ``mu_i_return``.
        A: nonlocal amplitude [-] >= 0 (0: the local mu(I) return); dx: cell size [m].
        g_sum: sum of the fluidity [1/s] of the face neighbours that hold material, from the
            step before; n_nb: how many there are [-].
    Returns the :class:`ViscoPlastic` fields, region ``PLANE`` wherever g > 0, and ``fluidity``
    g [1/s] (0 in disconnected cells).
    """
    local = mu_i_return(stress, K, G, dt, mu_s, mu_2, I_0, d_p, rho_s)
    dtype = local.stress.dtype
    tiny = jnp.finfo(dtype).tiny
    trial = jnp.broadcast_to(jnp.asarray(stress, dtype), local.stress.shape)
    n = n_components(trial)
    p, s = -_trace(trial) / 3.0, deviator(trial)
    connected = p > 0.0
    pc = jnp.where(connected, p, 1.0)
    tau_tr = safe_sqrt(0.5 * ddot(s, s), tiny)
    s_loc = deviator(local.stress)
    tau_loc = safe_sqrt(0.5 * ddot(s_loc, s_loc), tiny)
    flowing = connected & (local.region == PLANE) & (tau_loc > tiny)
    g_loc = jnp.where(flowing, local.gamma_dot_p * pc / jnp.where(flowing, tau_loc, 1.0), 0.0)
    mu = jnp.where(flowing, tau_loc, tau_tr) / pc
    w = jnp.abs(mu - mu_s)
    a = (A * d_p / dx) ** 2
    den = a * n_nb + w
    g = jnp.where(den > tiny, (a * g_sum + w * g_loc) / jnp.where(den > tiny, den, 1.0), g_loc)
    g = jnp.where(connected, g, 0.0)
    ratio = 1.0 / (1.0 + G * dt * g / pc)
    relaxed = (-p)[..., None] * identity(n, dtype) + ratio[..., None] * s
    moving = connected & (g > 0.0)
    new = jnp.where(moving[..., None], relaxed, jnp.where(connected[..., None], trial, local.stress))
    region = jnp.where(moving, PLANE, jnp.where(connected, ELASTIC, local.region)).astype(jnp.int32)
    deps_p = compliance(trial - new, K, G)
    deps_eq = math.sqrt(2.0 / 3.0) * safe_sqrt(ddot(deps_p, deps_p), tiny)
    gamma_dot_p = jnp.where(connected, g * ratio * tau_tr / pc, local.gamma_dot_p)
    return ViscoPlastic(stress=new, deps_p=deps_p, deps_eq=deps_eq, region=region, gamma_dot_p=gamma_dot_p,
                        fluidity=g)


def nonlocal_update(stress, strain_rate, spin, dt, E, nu, mu_s, mu_2, I_0, d_p, rho_s, A, dx, g_sum,
                    n_nb) -> ViscoPlastic:
    """One nonlocal-fluidity stress update: Jaumann rotation, elastic trial with strain_rate * dt,
    ``nonlocal_return``; arguments as in ``mu_i_update`` and ``nonlocal_return``."""
    K, G = elastic_moduli(jnp.asarray(E), jnp.asarray(nu))
    trial = elastic_trial(jaumann_rotation(stress, spin, dt), strain_rate * jnp.asarray(dt)[..., None], K, G)
    return nonlocal_return(trial, K, G, dt, mu_s, mu_2, I_0, d_p, rho_s, A, dx, g_sum, n_nb)


def _check_surface(yield_surface, sigma_t=None):
    if yield_surface not in SURFACES:
        raise ValueError(f"yield_surface = {yield_surface!r} is not allowed: need one of {SURFACES}")
    if yield_surface == "drucker_prager" and sigma_t is not None:
        raise ValueError("sigma_t applies to mohr_coulomb only (Drucker-Prager has its apex c cot(phi))")


def _drucker_prager(stress, K, G, phi, psi, c):
    """Cone or apex return of Drucker-Prager (de Souza Neto et al. 2008, ch. 8)."""
    eta, eta_g, xi = drucker_prager_parameters(phi, psi)
    eps = jnp.finfo(stress.dtype).eps
    p, s = _trace(stress) / 3.0, deviator(stress)
    floor = (64 * eps * jnp.max(jnp.abs(stress), -1)) ** 2 + jnp.finfo(stress.dtype).tiny
    j2 = 0.5 * ddot(s, s)
    q = safe_sqrt(j2, floor)
    f = q + eta * p - xi * c
    dgamma = f / (G + K * eta * eta_g)
    q_cone, p_cone = q - G * dgamma, p - K * eta_g * dgamma
    apex = q_cone < 0.0
    p_new = jnp.where(apex, xi * c / jnp.maximum(eta, jnp.sqrt(eps)), p_cone)
    ratio = jnp.where(apex | (j2 <= floor), 0.0, q_cone / jnp.where(j2 > floor, q, 1.0))
    region = jnp.where(f <= 0.0, ELASTIC, jnp.where(apex, APEX, PLANE)).astype(jnp.int32)
    return p_new[..., None] * identity(stress.shape[-1], stress.dtype) + ratio[..., None] * s, region


def _mohr_coulomb(s, params):
    """Principal-space return: sorted trial s (..., 3) -> (returned values, region, pair limits)."""
    s, params = jax.lax.optimization_barrier((s, params))
    cands = _mc_candidates(s, params)
    out, region = list(jnp.broadcast_arrays(*jnp.moveaxis(cands[-1][1], -1, 0))), cands[-1][2]
    for valid, f, code in reversed(cands[:-1]):  # the first valid candidate wins; the apex if none
        out = [jnp.where(valid, f[..., i], out[i]) for i in range(3)]
        region = jnp.where(valid, code, region)
    out, region = jnp.stack(out, -1), jnp.asarray(region).astype(jnp.int32)
    out, region = jax.lax.optimization_barrier((out, region))
    # (f_i - f_j) / (s_i - s_j) at a repeated pair: 1 where the return keeps that difference (elastic;
    # s2 = s3 on the cut-off plane), 0 where it collapses the pair onto an edge or a corner
    keep23 = (region == ELASTIC) | (region == TENSION)
    limit = jnp.stack([region == ELASTIC, region == ELASTIC, keep23], -1).astype(s.dtype)
    return out, region, limit


def _mc_candidates(s, params):
    """Every candidate return as (valid, values (..., 3), region code), in order of priority.

    Sorted principal space, tension positive. a_ij, b_ij: gradients of F and of the plastic potential
    for the pair (i, j), e.g. a13 = (1 + sin phi, 0, -(1 - sin phi)); e_i: the cut-off plane s_i = st;
    D = lam 1 1^T + 2G I. A candidate is s - D sum_k dl_k b_k with its planes active; it is valid when
    every multiplier is >= 0 (compared as 2G dl_k [Pa] with a round-off tolerance) and it lies on its
    own facet. At the corners (four planes meet at the first) the test is instead that the plastic
    strain C (s - corner) lies in the cone of the flow directions there. The regions tile principal
    space (tests/test_material.py checks that exactly one candidate is valid).
    """
    K, G, phi, psi, c, sigma_t = params
    s1, s2, s3 = s[..., 0], s[..., 1], s[..., 2]
    eps = jnp.finfo(s.dtype).eps
    sf, cf, sg = jnp.sin(jnp.deg2rad(phi)), jnp.cos(jnp.deg2rad(phi)), jnp.sin(jnp.deg2rad(psi))
    lam, m1, g2 = K - 2.0 * G / 3.0, K + 4.0 * G / 3.0, 2.0 * G
    cc = 2.0 * c * cf
    apex = tension_cutoff(phi, c)
    st = jnp.minimum(sigma_t, apex)
    s3tc = ((1.0 + sf) * st - cc) / (1.0 - sf)  # s3 where the main plane meets s1 = st
    tol = 64 * eps * (jnp.abs(s1) + jnp.abs(s3) + c) + jnp.finfo(s.dtype).tiny
    F = lambda x1, x3: (1.0 + sf) * x1 - (1.0 - sf) * x3 - cc  # noqa: E731
    ftr = F(s1, s3)
    db = (2 * lam * sg + g2 * (1 + sg), 2 * lam * sg, 2 * lam * sg - g2 * (1 - sg))  # D b13
    h = (1 + sf) * db[0] - (1 - sf) * db[2]  # a13 . D b13 > 0
    stack = lambda *x: jnp.stack(jnp.broadcast_arrays(*x), -1)  # noqa: E731
    nonneg = lambda *xs: functools.reduce(jnp.logical_and, [x >= -tol for x in xs])  # noqa: E731
    cands = [((ftr <= 0.0) & (s1 <= st), s, ELASTIC)]

    dl = ftr / h  # main plane
    x = [s[..., i] - dl * db[i] for i in range(3)]
    cands.append((ftr > 0.0, stack(*x), PLANE))
    cands[-1] = (cands[-1][0] & nonneg(x[0] - x[1], x[1] - x[2], st - x[0]),) + cands[-1][1:]

    u = (s1 - s2) / (g2 * (1 + sg))  # edge s1 = s2: multipliers alpha (b13), beta (b23)
    beta = (ftr - u * h) / (h + 4 * lam * sf * sg + g2 * (1 - sf) * (1 - sg))
    alpha = beta + u
    vol = 2 * lam * sg * (alpha + beta)
    x = [
        s1 - vol - g2 * alpha * (1 + sg),
        s2 - vol - g2 * beta * (1 + sg),
        s3 - vol + g2 * (alpha + beta) * (1 - sg),
    ]
    x1 = 0.5 * (x[0] + x[1])
    cands.append((nonneg(g2 * alpha, g2 * beta, st - x1), stack(x1, x1, x[2]), EDGE_COMPRESSION))

    u = (s2 - s3) / (g2 * (1 - sg))  # edge s2 = s3: alpha (b13), beta (b12)
    beta = (ftr - u * h) / (h + 4 * lam * sf * sg + g2 * (1 + sf) * (1 + sg))
    alpha = beta + u
    vol = 2 * lam * sg * (alpha + beta)
    x = [
        s1 - vol - g2 * (alpha + beta) * (1 + sg),
        s2 - vol + g2 * beta * (1 - sg),
        s3 - vol + g2 * alpha * (1 - sg),
    ]
    x3 = 0.5 * (x[1] + x[2])
    cands.append((nonneg(g2 * alpha, g2 * beta, st - x[0]), stack(x[0], x3, x3), EDGE_EXTENSION))

    g = (s1 - st) / m1  # cut-off plane s1 = st
    x2, x3 = s2 - g * lam, s3 - g * lam
    cands.append((nonneg(s1 - st, st - x2, -F(st, x3)), stack(st, x2, x3), TENSION))

    h4 = (1 + sf) * m1 - (1 - sf) * lam  # line s1 = st on the main plane: alpha (b13), gamma (e1)
    det = db[0] * h4 - m1 * h
    alpha = ((s1 - st) * h4 - m1 * ftr) / det
    gamma = (db[0] * ftr - h * (s1 - st)) / det
    x2 = s2 - alpha * db[1] - gamma * lam
    cands.append((nonneg(g2 * alpha, g2 * gamma, st - x2, x2 - s3tc), stack(st, x2, s3tc), PLANE_TENSION))

    gsum, gdif = (s1 + s2 - 2 * st) / (m1 + lam), (s1 - s2) / g2  # cut-off edge s1 = s2 = st
    x3 = s3 - lam * gsum
    cands.append(
        (
            nonneg(g2 * (gsum + gdif), g2 * (gsum - gdif), st - x3, -F(st, x3)),
            stack(st, st, x3),
            TENSION_EDGE,
        )
    )

    def strain_to(*corner):  # 2G * plastic strain increment to reach a corner, principal frame
        ds = [s[..., i] - corner[i] for i in range(3)]
        mean = (ds[0] + ds[1] + ds[2]) / 3.0
        return [ds[i] - mean + g2 * mean / (3.0 * K) for i in range(3)]

    near_apex = st >= apex - tol  # the corners are all the apex point
    d = strain_to(st, st, s3tc)  # cone of b13, b23, e1, e2
    ok = nonneg(d[1], -d[2], (1 - sg) * (d[0] + d[1]) + (1 + sg) * d[2])
    cands.append((ok, stack(st, st, s3tc), jnp.where(near_apex, APEX, CORNER_COMPRESSION)))
    d = strain_to(st, s3tc, s3tc)  # cone of b13, b12, e1
    ok = nonneg(-d[1], (1 - sg) * d[0] + (1 + sg) * (d[1] + d[2]))
    cands.append((ok, stack(st, s3tc, s3tc), jnp.where(near_apex, APEX, CORNER_EXTENSION)))
    d = strain_to(st, st, st)  # cone of e1, e2, e3
    cands.append((nonneg(d[2]), stack(st, st, st), APEX))
    return cands
