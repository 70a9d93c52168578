"""Initial conditions (static recipes; traced parameters may enter their values)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ..core.errors import require
from ..core.grid import Grid
from ..core.state import State
from ..transport.diffusion import diffusivity

if TYPE_CHECKING:  # a drum bed is drawn from the prescribed drum's geometry
    from .prescribed import RollingDrum


def gaussian_pulse(x, t, D, t0: float, center):
    """Exact pulse solution of the diffusion equation with unit mass [1/m^dim]:
    ``(4 pi D (t + t0))^(-d/2) exp(-|x - x0|^2 / (4 D (t + t0)))``."""
    s = 4.0 * D * (t + t0)
    r2 = sum((xi - ci) ** 2 for xi, ci in zip(x, center))
    return (jnp.pi * s) ** (-len(x) / 2) * jnp.exp(-r2 / s)


@dataclass(frozen=True)
class GaussianPulse:
    """Gaussian pulse at ``center`` [m], as if released ``t0`` [s] earlier, in a full domain
    (evf = 1), with D = chi * shear_rate * d_p^2 from the params. The concentration is the pulse
    times ``scale`` [m^dim]."""

    center: tuple[float, ...]
    t0: float
    scale: float

    def state(self, params, grid: Grid, kin, dtype) -> State:
        D = diffusivity(params.shear_rate, params.chi, params.d_p)
        c = self.scale * gaussian_pulse(grid.cell_centers(dtype), 0.0, D, self.t0, self.center)
        return State.create(jnp.ones(grid.shape, dtype), c.astype(dtype))


@dataclass(frozen=True)
class SlottedDisk:
    """Zalesak's slotted disk (c = 1 inside, volume-averaged over ``subsample^dim`` points per
    cell) in a full domain: disk of ``radius`` at ``center`` with a vertical slot of
    ``slot_width`` cut from the bottom up to ``slot_top`` [m]."""

    center: tuple[float, float]
    radius: float
    slot_width: float
    slot_top: float
    subsample: int = 8

    def concentration(self, grid: Grid) -> np.ndarray:
        s = self.subsample
        offsets = (np.arange(s) + 0.5) / s - 0.5
        x0 = [grid.axis_coords(a) for a in range(2)]
        xs = np.add.outer(x0[0], offsets * grid.dx).ravel()
        ys = np.add.outer(x0[1], offsets * grid.dx).ravel()
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        disk = (X - self.center[0]) ** 2 + (Y - self.center[1]) ** 2 < self.radius**2
        slot = (np.abs(X - self.center[0]) < 0.5 * self.slot_width) & (Y < self.slot_top)
        inside = (disk & ~slot).astype(float)
        n = grid.shape
        return inside.reshape(n[0], s, n[1], s).mean(axis=(1, 3))

    def state(self, params, grid: Grid, kin, dtype) -> State:
        c = jnp.asarray(self.concentration(grid), dtype)
        return State.create(jnp.ones(grid.shape, dtype), c)


@dataclass(frozen=True)
class Uniform:
    """Full domain with ``c = c0 + amplitude * cos(2 pi mode x / L)`` along ``axis``, plus
    uniform noise of half-width ``noise`` drawn with ``seed``."""

    c0: float = 0.5
    amplitude: float = 0.0
    mode: int = 1
    axis: int = 0
    noise: float = 0.0
    seed: int = 0

    def state(self, params, grid: Grid, kin, dtype) -> State:
        x = grid.cell_centers(dtype)[self.axis] - grid.origin[self.axis]
        k = 2 * np.pi * self.mode / grid.lengths[self.axis]
        c = self.c0 + self.amplitude * jnp.cos(k * x)
        if self.noise:
            rng = np.random.default_rng(self.seed)
            c = c + jnp.asarray(rng.uniform(-self.noise, self.noise, grid.shape), dtype)
        return State.create(jnp.ones(grid.shape, dtype), c)


@dataclass(frozen=True)
class Split:
    """Full domain with c = 1 below ``at`` [m] along ``axis`` and 0 above (the cells a level
    cuts take their fraction below it)."""

    at: float = 0.0
    axis: int = 0

    def state(self, params, grid: Grid, kin, dtype) -> State:
        x = grid.cell_centers(dtype)[self.axis]
        return State.create(jnp.ones(grid.shape, dtype), ramp(x - self.at, grid.dx).astype(dtype))


SPLITS = ("left_right", "top_bottom", "mixed", "random", "layered", "axial")
RANDOM_NOISE = 0.05  # half-width [-] of the seeded noise of the "random" colouring


def _level(amount, target, lo: float, hi: float, iterations: int = 60):
    """The level ``y`` in [lo, hi] [m] with ``amount(y) = target``, for ``amount`` non-decreasing
    and piecewise smooth in ``y``: bisection, then one Newton step whose slope is held fixed, so
    that the level is exact and its derivative with respect to ``target`` (and whatever else
    ``amount`` depends on) is ``-d(amount - target) / (d amount / dy)``, the implicit-function
    derivative, where bisection alone would give zero."""
    def body(_, bracket):
        a, b = bracket
        mid = 0.5 * (a + b)
        below = amount(mid) < target
        return jnp.where(below, mid, a), jnp.where(below, b, mid)

    a, b = jax.lax.fori_loop(0, iterations, body, (jnp.asarray(lo, jnp.result_type(target)),
                                                  jnp.asarray(hi, jnp.result_type(target))))
    y = jax.lax.stop_gradient(0.5 * (a + b))
    slope = jax.lax.stop_gradient(jax.grad(amount)(y))
    safe = jnp.where(slope > 0, slope, 1.0)
    return y - jnp.where(slope > 0, (amount(y) - target) / safe, 0.0)


def noisy(c0: float, shape, seed: int, dtype):
    """``c0`` [-] plus uniform noise of half-width :data:`RANDOM_NOISE` drawn with ``seed``,
    clipped to [0, 1]: a well-mixed bidisperse bed."""
    noise = np.random.default_rng(seed).uniform(-RANDOM_NOISE, RANDOM_NOISE, shape)
    return jnp.clip(c0 + jnp.asarray(noise, dtype), 0.0, 1.0)


def ramp(x, width):
    """1 below 0, 0 above, linear over ``width`` [m] about 0: a level's cell fraction."""
    return jnp.clip(0.5 - x / width, 0.0, 1.0)


def colouring(split: str, evf, grid: Grid, center, c0: float = 0.5, seed: int = 0):
    """Initial concentration of a drum bed ``evf`` [-] whose axis is at ``center`` [m]:
    ``"left_right"`` (c = 1 left of the axis), ``"top_bottom"`` (c = 1 above it), ``"mixed"``
    (c = ``c0``), ``"random"`` (a well-mixed bidisperse bed: ``c0`` plus uniform noise of
    half-width :data:`RANDOM_NOISE`, drawn with ``seed``), ``"layered"`` (c = 1 in the lower half
    of the bed by volume, below a level line) or, on a 3D grid, ``"axial"`` (c = 1 in the half of
    the grid's length along z nearer its origin: a long drum's colour step)."""
    if split == "axial":
        require(grid.dim == 3, "split", split, "a 3D grid for the axial colour step")
        z = grid.cell_centers(evf.dtype)[2]
        return ramp(z - (grid.origin[2] + 0.5 * grid.lengths[2]), grid.dx)
    x, y = grid.cell_centers(evf.dtype)[:2]
    if split == "left_right":
        return ramp(x - center[0], grid.dx)
    if split == "top_bottom":
        return jnp.clip(0.5 + (y - center[1]) / grid.dx, 0.0, 1.0)
    if split == "mixed":
        return jnp.full(grid.shape, c0, evf.dtype)
    if split == "random":
        return noisy(c0, grid.shape, seed, evf.dtype)
    lo, hi = grid.origin[1], grid.origin[1] + grid.lengths[1]
    half = _level(lambda h: jnp.sum(evf * ramp(y - h, grid.dx)), 0.5 * jnp.sum(evf), lo, hi)
    return ramp(y - half, grid.dx)


def _check_split(split: str, c0: float) -> None:
    require(split in SPLITS, "split", split, f"one of {SPLITS}")
    require(0 <= c0 <= 1, "c0", c0, "0 <= c0 <= 1 [-]")


@dataclass(frozen=True)
class DrumBed:
    """The bed of a rolling drum (the geometry of ``drum``, a RollingDrum), coloured by ``split``
    (:func:`colouring`; ``"left_right"`` is how the DEM reference colours red). The free
    surface lies at ``params.repose`` or, with ``level``, horizontal (a drum at rest)."""

    drum: RollingDrum
    split: str = "left_right"
    c0: float = 0.5
    level: bool = False
    seed: int = 0

    def __post_init__(self):
        _check_split(self.split, self.c0)

    def state(self, params, grid: Grid, kin, dtype) -> State:
        evf = self.drum.bed_evf(params.replace(repose=0.0) if self.level else params, grid, dtype)
        c = colouring(self.split, evf, grid, self.drum.center, self.c0, self.seed)
        return State.create(evf, c.astype(dtype))


@dataclass(frozen=True)
class ShapedBed:
    """A level bed at rest filling ``params.fill`` of the cross-section of a drum of any shape:
    the interior ``interior`` (an SDF, negative inside, in its position at t = 0) below a
    horizontal surface whose height is solved for so that the bed's volume on the grid is
    exactly ``fill`` times the interior's (:func:`_level`, differentiable in ``fill``); coloured
    by ``split`` (:func:`colouring`) about the drum axis ``center`` [m].

    The interior's cell fractions come from 4 x 4 sub-samples per cell, the surface's from a
    linear ramp over one cell (as :class:`DrumBed`)."""

    interior: Callable
    center: tuple[float, float] = (0.0, 0.0)
    split: str = "left_right"
    c0: float = 0.5
    seed: int = 0

    def __post_init__(self):
        _check_split(self.split, self.c0)

    def inside(self, grid: Grid, dtype):
        """Cell fraction [-] inside the interior (sub-sampled)."""
        return Region(self.interior).state(None, grid, None, dtype).evf

    def state(self, params, grid: Grid, kin, dtype) -> State:
        inside = self.inside(grid, dtype)
        y = grid.cell_centers(dtype)[1]
        lo, hi = grid.origin[1], grid.origin[1] + grid.lengths[1]
        fill = jnp.asarray(params.fill, dtype)
        target = fill * jnp.sum(inside)
        surface = _level(lambda h: jnp.sum(inside * ramp(y - h, grid.dx)), target, lo, hi)
        evf = inside * ramp(y - surface, grid.dx)
        # 1 to round-off; makes d(bed volume)/d(fill) exact also where the level sits on a kink
        # of the piecewise-linear volume (a grid-aligned square), where the Newton slope of
        # _level is one-sided
        evf = evf * (target / jnp.sum(evf))
        c = colouring(self.split, evf, grid, self.center, self.c0, self.seed)
        return State.create(evf, c.astype(dtype))


@dataclass(frozen=True)
class Region:
    """Material inside the region ``sdf`` (volume fraction from 4x4 sub-samples per cell in 2D,
    2x2x2 in 3D), coloured c = 1 below ``split_at`` [m] along ``split_axis``; when ``split_at``
    is None, c = ``c0`` everywhere or, with ``seed``, ``c0`` plus uniform noise of half-width
    :data:`RANDOM_NOISE` drawn with it (:func:`noisy`)."""

    sdf: Callable
    split_axis: int = 1
    split_at: float | None = None
    c0: float = 1.0
    seed: int | None = None

    def __post_init__(self):
        require(0 <= self.c0 <= 1, "c0", self.c0, "0 <= c0 <= 1 [-]")

    def state(self, params, grid: Grid, kin, dtype) -> State:
        s = 4 if grid.dim == 2 else 2
        axes = [(grid.axis_coords(a, "node")[:-1, None] + (np.arange(s) + 0.5)[None] * grid.dx / s).ravel()
                for a in range(grid.dim)]
        pts = np.meshgrid(*axes, indexing="ij")
        inside = (self.sdf(tuple(jnp.asarray(p, dtype) for p in pts)) < 0).astype(dtype)
        shape = sum(((n, s) for n in grid.shape), ())
        evf = inside.reshape(shape).mean(axis=tuple(range(1, 2 * grid.dim, 2)))
        if self.split_at is not None:
            c = ramp(grid.cell_centers(dtype)[self.split_axis] - self.split_at, grid.dx)
        elif self.seed is None:
            c = jnp.full(grid.shape, self.c0, dtype)
        else:
            c = noisy(self.c0, grid.shape, self.seed, dtype)
        return State.create(jnp.asarray(evf, dtype), c.astype(dtype))
