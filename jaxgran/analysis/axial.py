"""Axial mixing of a long drum from its cross-section flow (VALIDATION C3, the cheap way).

A grain mixes axially only while it is in the flowing layer, and it visits the layer for the
share V_F / V of its time, so the cross-section-averaged colour obeys a 1D diffusion along the
axis with D_ax = D_F V_F / V (D_F the layer's mean shear diffusivity; Hajra & Khakhar 2004).
With D = chi gamma_dot d_p^2, D_ax is the bed mean of D, hence chi times the bed-mean shear rate
times d_p^2: :func:`axial_shear_rate` gives that rate (JAX, differentiable), which drives
``jaxgran.scenes.axial_drum``. :func:`layer_share` splits it into layer and share for reports;
:func:`step_profile` is the exact answer from a step and :func:`profile_diffusivity` reads D back
from a profile.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfc


def axial_shear_rate(gamma_dot, evf):
    """Bed-mean shear rate [1/s] of a cross-section: sum(evf gamma_dot) / sum(evf) over the
    cells (``gamma_dot`` [1/s] and the material fraction ``evf`` [-] on the same grid)."""
    return jnp.sum(evf * gamma_dot) / jnp.sum(evf)


def layer_share(gamma_dot, evf, fraction: float = 0.1) -> tuple[float, float]:
    """(mean shear rate of the flowing layer [1/s], its share V_F / V of the bed [-]), the layer
    being the cells whose shear rate reaches ``fraction`` of the bed's largest: a split of
    :func:`axial_shear_rate` for reports (their product is the layer's part of it; the rest is
    the creep of the bed below)."""
    g, e = np.asarray(gamma_dot), np.asarray(evf)
    layer = g >= fraction * g[e > 0.5].max()
    share = float((e * layer).sum() / e.sum())
    return float((e * g)[layer].sum() / e[layer].sum()), share


def step_profile(z, t, D, at: float = 0.0):
    """c(z, t) [-] of 1D diffusion with diffusivity ``D`` [m^2/s] from c = 1 for z < ``at`` [m]
    at t = 0 on an unbounded axis: erfc((z - at) / (2 sqrt(D t))) / 2."""
    return 0.5 * erfc((jnp.asarray(z) - at) / (2.0 * jnp.sqrt(D * t)))


def profile_diffusivity(c, dx: float, t: float, at: float = 0.0) -> float:
    """D [m^2/s] read from a 1D cell profile ``c`` [-] at time ``t`` [s] that started as a step
    at ``at`` [m] on cells of ``dx`` [m] centred on a symmetric axis: the variance of -dc/dz
    (the step's spreading Gaussian, variance 2 D t) over 2 t."""
    c = np.asarray(c, float)
    faces = (np.arange(1, len(c)) - 0.5 * len(c)) * dx  # interior faces of the centred axis
    drop = c[:-1] - c[1:]
    return float(np.sum(drop * (faces - at) ** 2) / np.sum(drop) / (2.0 * t))
