"""Smooth stand-ins for the switches of the flow solver (contact, loose fill), so that the
solution, and gradients through many steps, are smooth in the parameters (issue 16).

A branch switch that moves with a parameter (a node that turns from stick to slip, a cell that
crosses the critical fill) makes the result piecewise smooth: ``jax.grad`` differentiates the
branch it is on while a finite difference sees the switches too. Rounding the corner over a
documented width removes the kink and keeps the law outside a band of that width.

The remap's "vapour" (cells and nodes holding less than ~1e-3 of a full one) is the other
source: its state is a ratio of nearly cancelling fluxes, and the linearisation of its
limited slopes is unstable, so exact tangents grow there and, through the surface, into the
bed. :func:`without_vapour_tangent` keeps a value and scales its derivative by
:func:`vapour_weight`, which the flow applies in the vapour only (``vapour_fill``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def smooth_relu(x, width: float):
    """``max(x, 0)`` rounded over ``width`` (units of ``x``): ``width * softplus(x / width)``,
    above it by at most ``width ln 2`` (at ``x = 0``) and by less than ``width exp(-|x| / width)``
    away from 0; the exact ``max`` for ``width = 0`` (a static float)."""
    if width == 0:
        return jnp.maximum(x, 0.0)
    return width * jax.nn.softplus(x / width)


def vapour_weight(fill, vapour_fill: float):
    """``x^4 / (1 + x^4)``, ``x = fill / vapour_fill``: the share [-] of a cell's or node's
    derivative that :func:`without_vapour_tangent` keeps (0.9999 at 10 ``vapour_fill``, 1e-4
    at 0.1)."""
    x4 = (fill / vapour_fill) ** 4
    return x4 / (1.0 + x4)


def without_vapour_tangent(x, weight):
    """``x`` itself, with its derivative (forward and reverse mode) scaled by ``weight``."""
    held = jax.lax.stop_gradient(x)
    return held + weight * (x - held)
