"""Prescribed (kinematic) flows that drive transport without the flow solver.

Every 2D flow here comes from a stream function ``psi`` sampled at the nodes: the normal
velocity of a face is the difference of ``psi`` between its end nodes over ``dx``, so the face
velocities are exactly divergence-free on the grid (to round-off) and volume fractions stay
bounded. Nodes touching a solid cell take the wall value of ``psi``, so no face of a body or
wall carries flux. In 3D the flows are extruded along the third axis.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax.numpy as jnp

from ..core.errors import require
from ..core.grid import Grid, nodes_touching, solid_cells
from ..core.motion import Motion
from ..core.scheme import Scheme
from ..core.state import Kinematics, State
from ..geometry.shapes import Circle, Complement
from ..transport.advection import convection


def face_velocity_from_streamfunction(psi_nodes, grid: Grid, solid, psi_wall):
    """Face-normal velocities [m/s] of the 2D flow with nodal stream function ``psi`` [m^2/s].

    ``u = dpsi/dy`` on x-faces and ``v = -dpsi/dx`` on y-faces; a 3D grid gets the same in every
    z-layer and no z-velocity. Nodes touching ``solid`` cells are set to ``psi_wall``.
    """
    psi = jnp.where(nodes_touching(solid), psi_wall, psi_nodes)
    if grid.dim == 2:
        return ((psi[:, 1:] - psi[:, :-1]) / grid.dx, -(psi[1:, :] - psi[:-1, :]) / grid.dx)
    u = (psi[:, 1:, :-1] - psi[:, :-1, :-1]) / grid.dx
    v = -(psi[1:, :, :-1] - psi[:-1, :, :-1]) / grid.dx
    return (u, v, jnp.zeros(grid.face_shape(2), psi.dtype))


class PrescribedMotion(Motion):
    """A motion whose kinematics are fixed in time: ``"convection"`` is the flux-limited remap
    of the volume fraction and concentrations with those face velocities."""

    def advect(self, state: State, params, kin: Kinematics, grid: Grid, dt: float, scheme: Scheme):
        evf, conc, ratio = convection(state.evf, state.conc, kin, grid, dt, state.step,
                                      limiter=scheme.limiter, cfl=scheme.cfl,
                                      dilatation=scheme.dilatation, max_substeps=scheme.max_substeps,
                                      thinc=scheme.thinc)
        return dataclasses.replace(state, evf=evf, conc=conc), ratio


def _zero_faces(grid, dtype):
    return tuple(jnp.zeros(grid.face_shape(a), dtype) for a in range(grid.dim))


@dataclass(frozen=True)
class Still(PrescribedMotion):
    """No motion, uniform shear rate ``params.shear_rate`` (diffusion and segregation tests)."""

    def solid(self, grid: Grid):
        return jnp.zeros(grid.shape, bool)

    def kinematics(self, params, grid: Grid, dtype) -> Kinematics:
        gd = jnp.full(grid.shape, params.shear_rate, dtype)
        return Kinematics(_zero_faces(grid, dtype), gd, self.solid(grid))


@dataclass(frozen=True)
class SimpleShear(PrescribedMotion):
    """Uniform simple shear ``u_flow = shear_rate * (x_grad - x_mid)`` along a periodic axis.

    Args:
        flow_axis: axis of the velocity (must be periodic).
        gradient_axis: axis along which the velocity varies (walls: zero flux).
    """

    flow_axis: int = 0
    gradient_axis: int = 1

    def solid(self, grid: Grid):
        return jnp.zeros(grid.shape, bool)

    def kinematics(self, params, grid: Grid, dtype) -> Kinematics:
        require(grid.periodic[self.flow_axis], "grid.periodic", grid.periodic,
                f"axis {self.flow_axis} periodic for simple shear")
        xg = grid.face_centers(self.flow_axis, dtype)[self.gradient_axis]
        mid = grid.origin[self.gradient_axis] + 0.5 * grid.lengths[self.gradient_axis]
        faces = list(_zero_faces(grid, dtype))
        faces[self.flow_axis] = params.shear_rate * (xg - mid)
        gd = jnp.full(grid.shape, params.shear_rate, dtype)
        return Kinematics(tuple(faces), gd, self.solid(grid))


@dataclass(frozen=True)
class SolidRotation(PrescribedMotion):
    """Rigid rotation at ``params.rpm`` (counter-clockwise) inside ``radius`` [m] of ``center``;
    at rest outside (so the walls of the box see no flow)."""

    center: tuple[float, float]
    radius: float

    def solid(self, grid: Grid):
        return jnp.zeros(grid.shape, bool)

    def kinematics(self, params, grid: Grid, dtype) -> Kinematics:
        x, y = grid.nodes(dtype)[:2]
        r2 = (x - self.center[0]) ** 2 + (y - self.center[1]) ** 2
        psi = -params.omega * jnp.minimum(r2, self.radius**2) / 2
        wall = -params.omega * self.radius**2 / 2
        faces = face_velocity_from_streamfunction(psi, grid, self.solid(grid), wall)
        return Kinematics(faces, jnp.zeros(grid.shape, dtype), self.solid(grid))


def segment_angle(fill):
    """Central angle theta [rad] of the circular segment holding ``fill`` of the disk:
    ``theta - sin(theta) = 2 pi fill`` (Newton from pi, monotone on both sides)."""
    theta = jnp.pi * jnp.ones_like(jnp.asarray(fill, float))
    for _ in range(40):
        theta = theta - (theta - jnp.sin(theta) - 2 * jnp.pi * fill) / (1 - jnp.cos(theta) + 1e-30)
    return theta


@dataclass(frozen=True)
class RollingDrum(PrescribedMotion):
    """Rotating drum in the rolling regime (Khakhar, McCarthy & Ottino 1997).

    A flat free surface at the dynamic angle ``params.repose`` [deg] bounds a bed that turns
    counter-clockwise at ``params.rpm`` as a solid body, feeding a surface flowing layer of depth
    ``delta(x) = layer_depth * sqrt(1 - (x / L)^2)`` (``x`` along the surface from the chord
    centre, ``L`` the half chord), limited by the local bed depth. The layer carries the flux
    ``Q(x)`` that the rotating bed brings through its lower boundary, with a linear velocity
    profile (largest at the surface, zero at the bed): ``psi = psi_s + Q G(eta)``,
    ``G = 2 eta - eta^2``, ``eta`` = depth / delta. Its shear rate is ``2 Q / delta^2``
    (``omega L^2 / layer_depth^2`` in the thin-layer limit); the bed does not shear.

    Args:
        diameter: drum inner diameter [m]; center: drum axis position [m].
    """

    diameter: float
    center: tuple[float, float] = (0.0, 0.0)

    def solid(self, grid: Grid):
        return solid_cells(grid, Complement(Circle(self.center, 0.5 * self.diameter)))

    def frame(self, params, x, y):
        """Surface-frame coordinates (along the surface, height above it) [m] and geometry."""
        R = 0.5 * self.diameter
        theta = segment_angle(params.fill)
        h_s = -R * jnp.cos(theta / 2)  # signed offset of the free surface from the axis
        L = R * jnp.sin(theta / 2)
        beta = jnp.deg2rad(params.repose)
        px, py = x - self.center[0], y - self.center[1]
        xs = px * jnp.cos(beta) + py * jnp.sin(beta)
        ys = -px * jnp.sin(beta) + py * jnp.cos(beta) - h_s
        return xs, ys, h_s, L, beta

    def _layer(self, params, x, y):
        R = 0.5 * self.diameter
        xs, ys, h_s, L, _ = self.frame(params, x, y)
        ratio = jnp.clip(1.0 - (xs / L) ** 2, 0.0, 1.0)
        delta = params.layer_depth * _safe_sqrt(ratio)
        bed_depth = _safe_sqrt(jnp.clip(R**2 - xs**2, 0.0, None)) + h_s
        delta = jnp.clip(jnp.minimum(delta, bed_depth), 0.0, None)
        Q = 0.5 * params.omega * jnp.clip(R**2 - xs**2 - (h_s - delta) ** 2, 0.0, None)
        inside = (x - self.center[0]) ** 2 + (y - self.center[1]) ** 2 < R**2
        in_layer = inside & (ys < 0) & (ys > -delta) & (delta > 0)
        eta = jnp.where(in_layer, -ys / jnp.where(in_layer, delta, 1.0), 0.0)
        return xs, ys, delta, Q, inside, in_layer, eta

    def stream_function(self, params, x, y):
        """psi [m^2/s] at points (x, y) [m]."""
        R = 0.5 * self.diameter
        xs, ys, delta, Q, inside, in_layer, eta = self._layer(params, x, y)
        psi_s = -params.omega * R**2 / 2
        psi_bed = -params.omega * ((x - self.center[0]) ** 2 + (y - self.center[1]) ** 2) / 2
        psi = jnp.where(ys >= 0, psi_s, psi_bed)
        psi = jnp.where(in_layer, psi_s + Q * (2 * eta - eta**2), psi)
        return jnp.where(inside, psi, psi_s)

    def shear_rate(self, params, x, y):
        """gamma_dot [1/s] at points (x, y) [m]: 2 Q / delta^2 in the layer, 0 elsewhere."""
        _, _, delta, Q, _, in_layer, _ = self._layer(params, x, y)
        return jnp.where(in_layer, 2 * Q / jnp.where(in_layer, delta, 1.0) ** 2, 0.0)

    def kinematics(self, params, grid: Grid, dtype) -> Kinematics:
        solid = self.solid(grid)
        xn, yn = grid.nodes(dtype)[:2]
        xc, yc = grid.cell_centers(dtype)[:2]
        psi = self.stream_function(params, xn, yn)
        wall = -params.omega * (0.5 * self.diameter) ** 2 / 2
        faces = face_velocity_from_streamfunction(psi, grid, solid, wall)
        gd = jnp.where(solid, 0.0, self.shear_rate(params, xc, yc)).astype(dtype)
        return Kinematics(faces, gd, solid)

    def bed_evf(self, params, grid: Grid, dtype):
        """Initial material volume fraction: the bed below the free surface, 0 in the wall."""
        xc, yc = grid.cell_centers(dtype)[:2]
        _, ys, _, _, beta = self.frame(params, xc, yc)
        width = grid.dx * (jnp.abs(jnp.sin(beta)) + jnp.abs(jnp.cos(beta)))
        evf = jnp.clip(0.5 - ys / width, 0.0, 1.0)
        return jnp.where(self.solid(grid), 0.0, evf).astype(dtype)


def _safe_sqrt(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)

