"""Cahn-Hilliard segregation of a binary mixture (explicit, sub-stepped).

    d(c)/dt = div( B grad(mu) ),   mu = psi'(c) - kappa lap(c),
    psi'(c) = ln(c / (1 - c)) / (2 theta) + 1 - 2 c,
    B = b_seg gamma_dot d_p^2 [m^2/s],   kappa = zeta d_p^2 [m^2],

a regular-solution free energy with gradient energy (Cahn & Hilliard 1958), with the mobility
driven by the shear rate as in the segregation model of the reference literature. A small
mode ``c0 + eps cos(k x)`` grows at the rate ``B k^2 (-psi''(c0) - kappa k^2)``. The logarithm is
evaluated at ``c`` clamped to ``[C_FLOOR, 1 - C_FLOOR]`` so that the explicit stability limit
stays finite near pure phases.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core import stencils
from ..core.substeps import n_substeps, substep
from .diffusion import _update_conc, face_mean, face_weight

C_FLOOR = 1e-3


def _clamp(c):
    return jnp.clip(c, C_FLOOR, 1.0 - C_FLOOR)


def dpsi(c, theta):
    """psi'(c) [-] of the regular-solution free energy."""
    c = _clamp(c)
    return jnp.log(c / (1.0 - c)) / (2.0 * theta) + 1.0 - 2.0 * c


def d2psi(c, theta):
    """psi''(c) [-]; negative inside the spinodal."""
    c = _clamp(c)
    return 1.0 / (2.0 * theta * c * (1.0 - c)) - 2.0


def psi(c, theta):
    """psi(c) [-], the bulk free-energy density, with psi' = dpsi."""
    c = _clamp(c)
    return (c * jnp.log(c) + (1.0 - c) * jnp.log(1.0 - c)) / (2.0 * theta) + c * (1.0 - c)


def _laplacian(c, weights, grid):
    out = 0.0
    for a in range(grid.dim):
        lo, hi = stencils.face_neighbours(c, grid, a)
        out = out + stencils.divergence(weights[a] * (hi - lo), grid, a)
    return out / grid.dx**2


def free_energy(c, evf, solid, grid, theta, kappa):
    """Discrete free energy sum(psi(c) + kappa/2 |grad c|^2) dV [m^dim], whose variational
    derivative is the discrete chemical potential used by :func:`cahn_hilliard`."""
    bulk = jnp.sum(psi(c, theta) * (evf > 0))
    grad2 = 0.0
    for a in range(grid.dim):
        lo, hi = stencils.face_neighbours(c, grid, a)
        w = face_weight(evf, solid, grid, a)
        # a periodic axis repeats face 0 as face n: count it once
        w = stencils.take(w, grid, a, 1, grid.shape[a]) if grid.periodic[a] else w
        d = stencils.take(hi - lo, grid, a, 1, grid.shape[a]) if grid.periodic[a] else hi - lo
        grad2 = grad2 + jnp.sum(w * d**2)
    return (bulk + 0.5 * kappa * grad2 / grid.dx**2) * grid.cell_volume


def cahn_hilliard_dt(B, kappa, theta, c, grid, safety: float):
    """Largest stable explicit sub-step [s]: ``safety 2 / (B_max L (|psi''|_max + kappa L))``."""
    lam = 4.0 * grid.dim / grid.dx**2
    stiff = jnp.max(jnp.abs(d2psi(c, theta))) + kappa * lam
    return safety * 2.0 / (jnp.max(B) * lam * stiff)


@jax.named_call
def cahn_hilliard(evf, conc, kin, grid, dt, B, kappa, theta, *, safety: float, max_substeps: int):
    """Advance ``conc[0]`` by the Cahn-Hilliard equation over ``dt`` [s].

    Args:
        B: mobility per cell [m^2/s]; kappa: gradient energy [m^2]; theta: [-].
    Forward Euler sub-steps below ``2 / (B_max L (|psi''|_max + kappa L))``, ``L = 4 dim / dx^2``
    the largest eigenvalue of the discrete Laplacian. Returns (conc, substep_ratio).
    """
    dtype = evf.dtype
    B = jnp.broadcast_to(jnp.asarray(B, dtype), grid.shape)
    w = [face_weight(evf, kin.solid, grid, a) for a in range(grid.dim)]
    mob = [w[a] * face_mean(B, grid, a) for a in range(grid.dim)]
    n, ratio = n_substeps(dt, cahn_hilliard_dt(B, kappa, theta, conc[0], grid, safety),
                          max_substeps)

    def update(c, k, h):
        mu = dpsi(c[0], theta) - kappa * _laplacian(c[0], w, grid)
        out = -_laplacian(mu, mob, grid) * h
        return c.at[0].set(_update_conc(evf, c[0], out))

    return substep(update, conc, dt, n, max_substeps), ratio
