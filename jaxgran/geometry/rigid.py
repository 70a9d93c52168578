"""Rigid motion of immersed bodies (drum walls, shafts, blades): rotation about an axis plus
translation, and a body as an SDF carried by such a motion."""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp

from ..core.errors import require

FRICTIONS = ("mu", "mu_end")  # the Params fields a body's Coulomb friction may be


@dataclass(frozen=True)
class RigidMotion:
    """Rigid motion of a body: rotation at ``omega`` [rad/s] (counter-clockwise about +z, or
    about ``axis`` in 3D) around ``center`` [m], plus a translation ``velocity`` [m/s].

    ``omega`` and ``velocity`` are static defaults; a traced angular speed can be passed to
    :meth:`velocity_at` and :meth:`to_body` instead (e.g. from ``Params.rpm``).
    """

    center: tuple[float, ...]
    omega: float = 0.0
    velocity: tuple[float, ...] | None = None
    axis: int = 2

    def _lever(self, x):
        return [xi - ci for xi, ci in zip(x, self.center)]

    def velocity_at(self, x, t, omega=None):
        """Body velocity [m/s] at points ``x`` (tuple of arrays) at time ``t`` [s]."""
        w = self.omega if omega is None else omega
        r = self._lever(x)
        dim = len(x)
        a, b = [(1, 2), (2, 0), (0, 1)][self.axis] if dim == 3 else (0, 1)
        v = [jnp.zeros_like(x[0]) for _ in range(dim)]
        v[a] = -w * r[b]
        v[b] = w * r[a]
        if self.velocity is not None:
            v = [vi + ui for vi, ui in zip(v, self.velocity)]
        return v

    def to_body(self, x, t, omega=None):
        """Points ``x`` mapped back to the body's frame at t = 0 (for evaluating its SDF)."""
        w = self.omega if omega is None else omega
        dim = len(x)
        shift = [0.0] * dim if self.velocity is None else [ui * t for ui in self.velocity]
        r = [xi - ci - si for xi, ci, si in zip(x, self.center, shift)]
        a, b = [(1, 2), (2, 0), (0, 1)][self.axis] if dim == 3 else (0, 1)
        ang = -w * t
        out = list(r)
        out[a] = jnp.cos(ang) * r[a] - jnp.sin(ang) * r[b]
        out[b] = jnp.sin(ang) * r[a] + jnp.cos(ang) * r[b]
        return tuple(o + c for o, c in zip(out, self.center))


@dataclass(frozen=True)
class MovingBody:
    """A rigid body: its shape ``sdf`` (an SDF above, in its position at t = 0) carried by
    ``motion`` (:class:`RigidMotion`). ``spin_with_rpm`` makes the angular speed
    ``Params.omega`` (traced) instead of ``motion.omega``; ``moves_shape`` is False for a body
    whose shape is invariant under its own rotation (a drum wall), which skips the mapping;
    ``friction`` names the :class:`jaxgran.Params` field of its Coulomb coefficient (``"mu"``;
    a 3D drum's end walls ``"mu_end"``); ``face_contact`` also holds the remap's face velocities
    out of the cells it covers (:func:`jaxgran.mechanics.contact.face_contact`; a body whose
    shape moves only: the bladed mixer's rotor)."""

    sdf: object
    motion: RigidMotion
    spin_with_rpm: bool = True
    moves_shape: bool = True
    friction: str = "mu"
    face_contact: bool = False

    def __post_init__(self):
        require(self.friction in FRICTIONS, "friction", self.friction, f"one of {FRICTIONS} (Params fields)")
        require(not self.face_contact or self.moves_shape, "face_contact", self.face_contact,
                "False for a body of fixed shape (moves_shape=False: the rigid velocity on its staircase "
                "faces would move material across them)")

    def omega(self, params):
        return params.omega if self.spin_with_rpm else self.motion.omega

    def distance(self, x, t, params):
        """Signed distance [m] at points ``x`` at time ``t`` [s]."""
        if not self.moves_shape:
            return self.sdf(x)
        return self.sdf(self.motion.to_body(x, t, self.omega(params)))

    def velocity(self, x, t, params):
        """Body velocity [m/s] at ``x`` at ``t``, stacked on the last axis."""
        return jnp.stack(self.motion.velocity_at(x, t, self.omega(params)), axis=-1)
