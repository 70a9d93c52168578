"""Material lines carried by a computed 2D flow: how far a flow stretches an interface.

A colour interface is a material line. Its length L(t) is what VALIDATION.md C2's count of
interface nodes (0.49 < c < 0.51) measures on a mesh fine enough to keep the colours sharp: about
L / dx nodes. On the meshes a drum runs on, the remap's numerical diffusion smears a striation
thinner than a few cells and the count saturates; a material line has no diffusion, so it
shows the flow's own stretching: a steady 2D flow stretches lines at most linearly in time (its
streamlines are closed, and a line winds around them), a time-periodic one with chaotic regions
exponentially (Ottino 1989, *The kinematics of mixing*; Khakhar, McCarthy, Gilchrist & Ottino
1999, Chaos 9, 195, for circular, elliptical and square tumblers).

The line is a polyline of points, carried by the same advection as the tracers
(:func:`jaxgran.analysis.tracers.rk4_step` through a :class:`FrozenFlow`, mirrored back into the
bed by :func:`jaxgran.transport.tracer_mixing.reflect_into_bed`); a time-stacked flow
(:func:`jaxgran.transport.tracer_mixing.unsteady_flow`) is used snapshot k in save interval k.
After each save interval every segment longer than ``spacing`` is split into equal parts no
longer than it (new points on the chord), so the polyline keeps resolving the line as it is
stretched; the length is the sum of the chords. The chord error is second order in ``spacing``
where the line is smooth on that scale (``tests/test_material_line.py`` measures it).

Between saves the points are a fixed-size array (padded to a power of two, so a growing line
recompiles only when it doubles); the splitting is NumPy. Not differentiable (the number of
points depends on the flow).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..analysis.tracers import rk4_step
from ..core.errors import require
from .tracer_mixing import FrozenFlow, flow_at, reflect_into_bed


@dataclass(frozen=True)
class LineHistory:
    """A material line's history.

    Attributes:
        t: times of the records [s], ``(n_records,)``.
        length: the polyline's length [m] at each record.
        points: the number of points at each record.
        final: the last polyline's points [m], ``(n, 2)``.
        truncated: whether the run stopped early because the line reached ``max_points``.
    """

    t: np.ndarray
    length: np.ndarray
    points: np.ndarray
    final: np.ndarray
    truncated: bool


def polyline_length(pts) -> float:
    """Sum of the chords [m] of a polyline ``(n, 2)``."""
    return float(np.sum(np.hypot(*np.diff(np.asarray(pts), axis=0).T)))


def refine(pts, spacing: float) -> np.ndarray:
    """The polyline ``pts`` ``(n, 2)`` [m] with every segment longer than ``spacing`` [m] split
    into ``ceil(length / spacing)`` equal parts (the new points on the chord)."""
    pts = np.asarray(pts, float)
    seg = np.diff(pts, axis=0)
    parts = np.maximum(np.ceil(np.hypot(*seg.T) / spacing).astype(int), 1)
    start = np.repeat(np.arange(len(seg)), parts)
    frac = np.arange(len(start)) - np.repeat(np.cumsum(parts) - parts, parts)
    frac = frac / np.repeat(parts, parts)
    return np.concatenate([pts[start] + frac[:, None] * seg[start], pts[-1:]])


@partial(jax.jit, static_argnames=("steps",))
def _carry(pts, flow: FrozenFlow, dt, steps: int):
    """``pts`` after ``steps`` RK4 steps of ``dt`` [s] in the steady ``flow``, each step that
    leaves the bed mirrored back into it."""

    def one(p, _):
        q = rk4_step(p, flow.vel, flow.grid, dt, flow.center, flow.radius)
        return reflect_into_bed(flow, p, q), None

    return jax.lax.scan(one, pts, None, length=steps)[0]


def _capacity(n: int) -> int:
    return max(1024, 1 << int(np.ceil(np.log2(n))))


def advect_line(pts, flow: FrozenFlow, save_dt: float, n_saves: int, steps_per_save: int,
                spacing: float, max_points: int = 1 << 19) -> LineHistory:
    """Carry the polyline ``pts`` ``(n, 2)`` [m] through ``flow`` (steady, or time-stacked with at
    least ``n_saves`` snapshots) for ``n_saves`` intervals of ``save_dt`` [s], each in
    ``steps_per_save`` RK4 steps, refining it to ``spacing`` [m] (module docstring) before the
    start and after every interval. Stops early (``truncated``) once the refined line would pass
    ``max_points``. Returns its :class:`LineHistory` (records at t = 0 and after each interval)."""
    require(spacing > 0, "spacing", f"{spacing}", "> 0 [m]")
    require(steps_per_save >= 1, "steps_per_save", f"{steps_per_save}", ">= 1")
    unsteady = flow.vel.ndim == 4
    if unsteady:
        require(flow.vel.shape[0] >= n_saves, "flow", f"{flow.vel.shape[0]} snapshots",
                f"an unsteady flow of at least n_saves = {n_saves} snapshots")
    dtype = flow.vel.dtype
    dt = save_dt / steps_per_save
    line = refine(pts, spacing)
    t, length, count = [0.0], [polyline_length(line)], [len(line)]
    truncated = False
    for k in range(n_saves):
        n = len(line)
        padded = np.concatenate([line, np.repeat(line[-1:], _capacity(n) - n, axis=0)])
        f = flow_at(flow, k) if unsteady else flow
        moved = np.asarray(_carry(jnp.asarray(padded, dtype), f, dt, steps_per_save))[:n]
        refined = refine(moved, spacing)
        if len(refined) > max_points:
            truncated = True
            break
        line = refined
        t.append((k + 1) * save_dt)
        length.append(polyline_length(line))
        count.append(len(line))
    return LineHistory(np.asarray(t), np.asarray(length), np.asarray(count), line, truncated)
