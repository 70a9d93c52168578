"""Signed distance functions (SDF) of rigid bodies and regions, negative inside [m].

Each primitive is a frozen (hashable) dataclass, so it can sit in a static Scene, and is
called with a tuple of coordinate arrays [m]. Only the geometry the mixing scenes need so far
lives here; the flow solver adds moving bodies on top of the same interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..core.errors import is_number, require


@dataclass(frozen=True)
class Circle:
    """Disk (2D) or infinite cylinder along the third axis (3D) of ``radius`` [m]."""

    center: tuple[float, float]
    radius: float

    def __call__(self, x):
        r2 = (x[0] - self.center[0]) ** 2 + (x[1] - self.center[1]) ** 2
        return _safe_sqrt(r2) - self.radius


@dataclass(frozen=True)
class Box:
    """Axis-aligned box between ``lower`` and ``upper`` [m] (exact SDF)."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def __call__(self, x):
        q = [jnp.abs(xi - 0.5 * (lo + hi)) - 0.5 * (hi - lo) for xi, lo, hi in zip(x, self.lower, self.upper)]
        outside = _safe_sqrt(sum(jnp.maximum(qi, 0.0) ** 2 for qi in q))
        inside = jnp.minimum(jnp.max(jnp.stack(jnp.broadcast_arrays(*q)), axis=0), 0.0)
        return outside + inside


@dataclass(frozen=True)
class Complement:
    """Everything outside ``body`` (e.g. the wall around a drum's interior)."""

    body: object

    def __call__(self, x):
        return -self.body(x)


@dataclass(frozen=True)
class Union:
    parts: tuple

    def __call__(self, x):
        return jnp.min(jnp.stack([p(x) for p in self.parts]), axis=0)


@dataclass(frozen=True)
class Intersection:
    parts: tuple

    def __call__(self, x):
        return jnp.max(jnp.stack([p(x) for p in self.parts]), axis=0)


def _safe_sqrt(x):
    """sqrt with a finite gradient at 0 (double-where)."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


@dataclass(frozen=True)
class RoundedBox:
    """2D box of half-sizes ``half`` [m] with corners rounded by ``radius`` [m], centred at
    ``center`` (exact SDF of the rounded rectangle)."""

    center: tuple[float, float]
    half: tuple[float, float]
    radius: float = 0.0

    def __call__(self, x):
        q = [jnp.abs(x[i] - self.center[i]) - (self.half[i] - self.radius) for i in range(2)]
        outside = _safe_sqrt(jnp.maximum(q[0], 0.0) ** 2 + jnp.maximum(q[1], 0.0) ** 2)
        return outside + jnp.minimum(jnp.maximum(q[0], q[1]), 0.0) - self.radius


# The primitives below are differentiated through a custom JVP whose gradient is the unit outward normal
# at the nearest surface point: exact where the distance is smooth, finite and of unit length also on
# corners, axes and centres, where one of the one-sided normals is taken (each class says which).


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _signed_distance(body, x):
    """Signed distance [m] of ``body`` at points ``x``, differentiated with its ``_sdf_and_grad``."""
    return body._sdf_and_grad(jnp.broadcast_arrays(*x))[0]


@_signed_distance.defjvp
def _signed_distance_jvp(body, primals, tangents):
    d, g = body._sdf_and_grad(jnp.broadcast_arrays(*primals[0]))
    return d, sum(gi * ti for gi, ti in zip(g, tangents[0]))


def _plane(axis):
    """The two axes (a, b) across ``axis`` with e_a x e_b = e_axis (counter-clockwise a -> b)."""
    return (axis + 1) % 3, (axis + 2) % 3


def _product(da, ga, db, gb):
    """Signed distance and unit gradient of the product A x B of two sets in orthogonal coordinates,
    from theirs (``ga`` and ``gb`` orthogonal): exact, as for an extrusion (Quilez's opExtrusion)."""
    wa, wb = jnp.maximum(da, 0.0), jnp.maximum(db, 0.0)
    out2 = wa**2 + wb**2
    outside = out2 > 0
    r = jnp.sqrt(jnp.where(outside, out2, 1.0))
    d = jnp.where(outside, r, jnp.maximum(da, db))
    tie = math.sqrt(0.5)  # on an inner edge of the medial axis or an outer rim: the bisector
    ca = jnp.where(outside, wa / r, jnp.where(da > db, 1.0, jnp.where(da < db, 0.0, tie)))
    cb = jnp.where(outside, wb / r, jnp.where(db > da, 1.0, jnp.where(db < da, 0.0, tie)))
    return d, tuple(ca * a + cb * b for a, b in zip(ga, gb))


def _ellipse_nearest(a, b, px, py):
    """Nearest point (a cos t, b sin t) [m] on the axis-aligned ellipse of semi-axes ``a``, ``b`` to
    ``(px, py)`` in the first quadrant (px, py >= 0): ten osculating-circle steps (the evolute
    iteration of C. Chou, 2017: robust from anywhere, slowest near the evolute's cusps), then two
    Newton steps on the angle."""
    tiny = jnp.finfo(px.dtype).tiny

    def osculating(_, cs):
        c, s = cs
        ex, ey = (a * a - b * b) * c**3 / a, (b * b - a * a) * s**3 / b  # centre of curvature
        radius = jnp.hypot(a * c - ex, b * s - ey)
        qx, qy = px - ex, py - ey
        ratio = radius / jnp.maximum(jnp.hypot(qx, qy), tiny)
        u = jnp.clip((qx * ratio + ex) / a, 0.0, 1.0)
        v = jnp.clip((qy * ratio + ey) / b, 0.0, 1.0)
        n = jnp.hypot(u, v)
        ok = n > 0  # only at the centre of a circle, where any point is nearest
        n = jnp.where(ok, n, 1.0)
        return jnp.where(ok, u / n, c), jnp.where(ok, v / n, s)

    def newton(_, cs):
        c, s = cs
        f = (a * a - b * b) * s * c - a * px * s + b * py * c  # (p - q) . dq/dt
        df = (a * a - b * b) * (c * c - s * s) - a * px * c - b * py * s
        ok = df < 0  # a minimum of the distance; not at a centre of curvature
        step = jnp.clip(jnp.where(ok, -f / jnp.where(ok, df, -1.0), 0.0), -0.5, 0.5)
        u = jnp.clip(c * jnp.cos(step) - s * jnp.sin(step), 0.0, 1.0)
        v = jnp.clip(s * jnp.cos(step) + c * jnp.sin(step), 0.0, 1.0)
        n = jnp.hypot(u, v)
        return u / n, v / n

    start = jnp.full_like(px, math.sqrt(0.5))
    c, s = jax.lax.fori_loop(0, 2, newton, jax.lax.fori_loop(0, 10, osculating, (start, start)))
    return a * c, b * s


@dataclass(frozen=True)
class Ellipse:
    """Ellipse of semi-axes ``semi_axes`` [m] about ``center`` [m], its first semi-axis turned
    ``angle_deg`` [deg] counter-clockwise from +x (2D; in 3D an infinite elliptic cylinder along the
    third axis).

    The nearest surface point comes from a fixed iteration (:func:`_ellipse_nearest`) and the value is
    the distance to the tangent line there, so it never exceeds the exact signed distance (it is
    negative everywhere inside). Error in float64 against a dense nearest-point search
    (tests/test_bodies.py), worst near the evolute's cusps: below 3e-10 of the smaller semi-axis up
    to aspect ratio 3, 1.5e-9 at 30, 3e-9 at 100; in float32 it is the coordinates' round-off. The
    gradient is the unit normal at that point: on the focal segment (the centre included) the normal
    at the nearest point on the positive side of the shorter semi-axis.
    """

    center: tuple[float, float]
    semi_axes: tuple[float, float]
    angle_deg: float = 0.0

    def __post_init__(self):
        require(min(self.semi_axes) > 0, "semi_axes", self.semi_axes, "semi_axes > 0 [m]")

    def __call__(self, x):
        return _signed_distance(self, x)

    def _sdf_and_grad(self, x):
        a, b = self.semi_axes
        cos, sin = math.cos(math.radians(self.angle_deg)), math.sin(math.radians(self.angle_deg))
        dx, dy = x[0] - self.center[0], x[1] - self.center[1]
        u, v = cos * dx + sin * dy, cos * dy - sin * dx
        su, sv = jnp.where(u >= 0, 1.0, -1.0), jnp.where(v >= 0, 1.0, -1.0)
        qx, qy = _ellipse_nearest(a, b, su * u, sv * v)
        nx, ny = qx / a**2, qy / b**2
        norm = jnp.hypot(nx, ny)  # > 0: q is on the ellipse
        nx, ny = su * nx / norm, sv * ny / norm
        d = (u - su * qx) * nx + (v - sv * qy) * ny
        return d, (cos * nx - sin * ny, sin * nx + cos * ny)


@dataclass(frozen=True)
class Polygon:
    """Simple (not self-intersecting, not checked) polygon of ``vertices`` ((x, y), ...) [m], in
    either orientation (2D; in 3D an infinite prism along the third axis).

    Exact SDF: the distance to the nearest edge, negative where the winding number is non-zero. The
    gradient is exact off the medial axis; on an edge it is the edge's outward normal, on a vertex the
    outward normal of the first edge at the minimum distance.
    """

    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self):
        require(len(self.vertices) >= 3, "vertices", self.vertices, "at least 3 (x, y) vertices [m]")
        require(self._area() != 0, "vertices", self.vertices, "a polygon of non-zero area")

    def _area(self):
        v = np.asarray(self.vertices, dtype=float)
        w = np.roll(v, -1, axis=0)
        return 0.5 * float(np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]))

    def __call__(self, x):
        return _signed_distance(self, x)

    def _sdf_and_grad(self, x):
        dtype = x[0].dtype
        v = np.asarray(self.vertices, dtype=float)
        e = np.roll(v, -1, axis=0) - v
        length = np.hypot(e[:, 0], e[:, 1])
        n = np.sign(self._area()) * np.stack([e[:, 1], -e[:, 0]], axis=1) / length[:, None]
        v, e, n = (jnp.asarray(arr, dtype) for arr in (v, e, n))
        wx, wy = x[0][..., None] - v[:, 0], x[1][..., None] - v[:, 1]  # from each edge's start
        t = jnp.clip((wx * e[:, 0] + wy * e[:, 1]) / jnp.asarray(length**2, dtype), 0.0, 1.0)
        rx, ry = wx - t * e[:, 0], wy - t * e[:, 1]  # from the nearest point of each edge
        r2 = rx**2 + ry**2
        k = jnp.argmin(r2, axis=-1)[..., None]

        def pick(arr):
            return jnp.take_along_axis(jnp.broadcast_to(arr, r2.shape), k, axis=-1)[..., 0]

        rx, ry, r2, t, nx, ny = (pick(arr) for arr in (rx, ry, r2, t, n[:, 0], n[:, 1]))
        # winding number (Sunday 2001): upward crossings left of the edge, downward ones right of it
        cross = e[:, 0] * wy - e[:, 1] * wx
        end_y = v[:, 1] + e[:, 1]
        below, end_below = v[:, 1] <= x[1][..., None], end_y <= x[1][..., None]
        winding = jnp.sum(below & ~end_below & (cross > 0), axis=-1) - jnp.sum(
            ~below & end_below & (cross < 0), axis=-1
        )
        sign = jnp.where(winding != 0, -1.0, 1.0)
        at_vertex = (t <= 0) | (t >= 1)
        off = r2 > 0
        r = jnp.sqrt(jnp.where(off, r2, 1.0))
        radial = at_vertex & off
        d = jnp.where(at_vertex, sign * jnp.where(off, r, 0.0), rx * nx + ry * ny)
        return d, (jnp.where(radial, sign * rx / r, nx), jnp.where(radial, sign * ry / r, ny))


@dataclass(frozen=True)
class Cylinder:
    """Finite (capped) cylinder of ``radius`` [m] and half-length ``half_length`` [m] along ``axis``
    (0, 1 or 2), centred at ``center`` [m] (3D, exact SDF).

    The gradient is exact off the medial axis; on the cylinder's axis it points along the first axis
    across it (+x for ``axis=2``), on the rims and the inner cone edges along the bisector.
    """

    center: tuple[float, float, float]
    radius: float
    half_length: float
    axis: int = 2

    def __post_init__(self):
        require(self.radius > 0, "radius", self.radius, "radius > 0 [m]")
        require(self.half_length > 0, "half_length", self.half_length, "half_length > 0 [m]")
        require(self.axis in (0, 1, 2), "axis", self.axis, "axis 0, 1 or 2")

    def __call__(self, x):
        return _signed_distance(self, x)

    def _sdf_and_grad(self, x):
        a, b = _plane(self.axis)
        u, v = x[a] - self.center[a], x[b] - self.center[b]
        z = x[self.axis] - self.center[self.axis]
        rho2 = u**2 + v**2
        off = rho2 > 0
        rho = jnp.sqrt(jnp.where(off, rho2, 1.0))
        zero = jnp.zeros_like(u)
        radial = [zero] * 3
        radial[a], radial[b] = jnp.where(off, u / rho, 1.0), jnp.where(off, v / rho, 0.0)
        axial = [zero] * 3
        axial[self.axis] = jnp.where(z >= 0, 1.0, -1.0)
        return _product(jnp.where(off, rho, 0.0) - self.radius, radial, jnp.abs(z) - self.half_length, axial)


@dataclass(frozen=True)
class Blade:
    """Flat mixer blade on a shaft (3D, exact SDF): a plate with a bevelled leading edge.

    Frame: the shaft is the line along e_axis through ``center``; (a, b) are the axes across it in
    counter-clockwise order ((x, y) for ``axis=2``); the blade's radial axis is
    e_r = cos(azimuth) e_a + sin(azimuth) e_b and e_t = e_axis x e_r the way it moves when spun
    counter-clockwise about +e_axis (omega > 0), so its +e_t face leads. The plate is a prism: its
    :meth:`section` across e_r extruded along e_r.

    Args:
        center: a point on the shaft axis [m], at the blade's mid-height.
        half_length: half its radial length [m]: it spans ``root`` to ``root + 2 half_length`` along e_r.
        half_height: half its height [m] (along e_axis before the rake).
        half_thickness: half its thickness [m] (along e_t before the rake).
        azimuth_deg: turn about the shaft, from e_a towards e_b [deg].
        rake_deg: tilt about e_r [deg], the plate's normal turning from e_t towards +e_axis: with a
            positive rake the bottom edge leads and the leading face lifts material.
        bevel_deg: angle [deg] between the faces and the bevel, a plane through the trailing face's
            bottom edge that cuts away the leading bottom edge (a single-bevel knife edge); 90 leaves
            it square; above atan(half_thickness / half_height), so the bevel ends below the top.
        root: distance [m] of the plate's inner end from the shaft axis.
        axis: the shaft axis, 0, 1 or 2.
    """

    center: tuple[float, float, float]
    half_length: float
    half_height: float
    half_thickness: float
    azimuth_deg: float = 0.0
    rake_deg: float = 0.0
    bevel_deg: float = 90.0
    root: float = 0.0
    axis: int = 2

    def __post_init__(self):
        for name in ("half_length", "half_height", "half_thickness"):
            require(getattr(self, name) > 0, name, getattr(self, name), f"{name} > 0 [m]")
        sharpest = math.degrees(math.atan(self.half_thickness / self.half_height))
        require(
            is_number(self.bevel_deg) and sharpest < self.bevel_deg <= 90.0,
            "bevel_deg",
            self.bevel_deg,
            f"{sharpest:.6g} < bevel_deg <= 90 [deg] (the bevel within the blade's height)",
        )
        require(self.axis in (0, 1, 2), "axis", self.axis, "axis 0, 1 or 2")

    def section(self) -> Polygon:
        """The plate's cross-section [m] in (e_t, e_axis) coordinates, rake applied."""
        w, h = self.half_thickness, self.half_height
        cut = 2 * w / math.tan(math.radians(self.bevel_deg)) if self.bevel_deg < 90 else 0.0
        cos, sin = math.cos(math.radians(self.rake_deg)), math.sin(math.radians(self.rake_deg))
        plate = ((-w, -h), (w, -h + cut), (w, h), (-w, h))  # (normal, height) before the rake
        return Polygon(tuple((cos * p - sin * q, sin * p + cos * q) for p, q in plate))

    def __call__(self, x):
        return _signed_distance(self, x)

    def _sdf_and_grad(self, x):
        a, b = _plane(self.axis)
        cos, sin = math.cos(math.radians(self.azimuth_deg)), math.sin(math.radians(self.azimuth_deg))
        u, v = x[a] - self.center[a], x[b] - self.center[b]
        z = x[self.axis] - self.center[self.axis]
        s, t = cos * u + sin * v - (self.root + self.half_length), cos * v - sin * u
        d_sec, (g_t, g_z) = self.section()._sdf_and_grad((t, z))
        sec = [None] * 3
        sec[a], sec[b], sec[self.axis] = -sin * g_t, cos * g_t, g_z
        along = jnp.where(s >= 0, 1.0, -1.0)
        rad = [jnp.zeros_like(u)] * 3
        rad[a], rad[b] = cos * along, sin * along
        return _product(d_sec, sec, jnp.abs(s) - self.half_length, rad)
