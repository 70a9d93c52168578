"""Explicit simulation state and the kinematic fields that drive transport (pytrees)."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


class State(eqx.Module):
    """Everything that changes in time.

    Attributes:
        t: simulated time [s] (scalar).
        step: number of steps taken (int scalar).
        evf: material volume fraction per cell, 0..1 [-], shape ``grid.shape``.
        conc: species concentrations per cell, 0..1 [-], shape ``(n_species, *grid.shape)``;
            a concentration is the species' share of the material in the cell.
        substep_ratio: largest ratio, over the operators of the last step, of the sub-steps a
            stability limit asked for to the sub-steps allowed (``> 1`` means unstable).
        mechanics: the computed solid mechanics' fields
            (:class:`jaxgran.mechanics.lagrangian.MechanicsState`) in scenes with the
            ``"mechanics"`` effect, else None.
    """

    t: Float[Array, ""]
    step: Int[Array, ""]
    evf: Float[Array, "*grid"]
    conc: Float[Array, " n_species *grid"]  # a leading space: a shape, not a forward reference
    substep_ratio: Float[Array, ""]
    mechanics: Any = None  # a jaxgran.mechanics.lagrangian.MechanicsState (a higher layer)

    @classmethod
    def create(cls, evf, conc, t=0.0, mechanics=None) -> State:
        evf = jnp.asarray(evf)
        conc = jnp.asarray(conc, evf.dtype)
        if conc.ndim == evf.ndim:
            conc = conc[None]
        return cls(
            t=jnp.asarray(t, evf.dtype),
            step=jnp.asarray(0, jnp.int32),
            evf=evf,
            conc=conc,
            substep_ratio=jnp.asarray(0.0, evf.dtype),
            mechanics=mechanics,
        )


class Kinematics(eqx.Module):
    """The flow seen by the transport operators.

    Attributes:
        face_vel: per axis, the normal velocity [m/s] on the faces normal to that axis,
            shape ``grid.face_shape(axis)``.
        gamma_dot: shear rate per cell [1/s], shape ``grid.shape``.
        solid: cells inside rigid bodies (boolean, ``grid.shape``); no flux crosses their faces.
    """

    face_vel: tuple[Float[Array, "*faces"], ...]
    gamma_dot: Float[Array, "*grid"]
    solid: Bool[Array, "*grid"]
