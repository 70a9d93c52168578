"""Initial conditions (static recipes; traced parameters may enter their values)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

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


SPLITS = ("left_right", "top_bottom", "mixed")


@dataclass(frozen=True)
class DrumBed:
    """The bed of a rolling drum (the geometry of ``drum``, a RollingDrum), coloured by ``split``:
    ``"left_right"`` (c = 1 where x < drum axis, as the DEM reference colours red),
    ``"top_bottom"`` (c = 1 above the axis) or ``"mixed"`` (c = ``c0`` everywhere). The free
    surface lies at ``params.repose`` or, with ``level``, horizontal (a drum at rest)."""

    drum: RollingDrum
    split: str = "left_right"
    c0: float = 0.5
    level: bool = False

    def __post_init__(self):
        require(self.split in SPLITS, "split", self.split, f"one of {SPLITS}")
        require(0 <= self.c0 <= 1, "c0", self.c0, "0 <= c0 <= 1 [-]")

    def state(self, params, grid: Grid, kin, dtype) -> State:
        evf = self.drum.bed_evf(params.replace(repose=0.0) if self.level else params, grid, dtype)
        x, y = grid.cell_centers(dtype)[:2]
        cx, cy = self.drum.center
        if self.split == "left_right":
            c = jnp.clip(0.5 - (x - cx) / grid.dx, 0.0, 1.0)
        elif self.split == "top_bottom":
            c = jnp.clip(0.5 + (y - cy) / grid.dx, 0.0, 1.0)
        else:
            c = jnp.full(grid.shape, self.c0, dtype)
        return State.create(evf, c.astype(dtype))


@dataclass(frozen=True)
class Region:
    """Material inside the region ``sdf`` (volume fraction from 4x4 sub-samples per cell in 2D,
    2x2x2 in 3D), coloured c = 1 below ``split_at`` [m] along ``split_axis`` (c = 1 everywhere
    when ``split_at`` is None)."""

    sdf: Callable
    split_axis: int = 1
    split_at: float | None = None

    def state(self, params, grid: Grid, kin, dtype) -> State:
        s = 4 if grid.dim == 2 else 2
        axes = [(grid.axis_coords(a, "node")[:-1, None] + (np.arange(s) + 0.5)[None] * grid.dx / s).ravel()
                for a in range(grid.dim)]
        pts = np.meshgrid(*axes, indexing="ij")
        inside = (self.sdf(tuple(jnp.asarray(p, dtype) for p in pts)) < 0).astype(dtype)
        shape = sum(((n, s) for n in grid.shape), ())
        evf = inside.reshape(shape).mean(axis=tuple(range(1, 2 * grid.dim, 2)))
        x = grid.cell_centers(dtype)[self.split_axis]
        c = jnp.ones(grid.shape, dtype) if self.split_at is None else jnp.clip(
            0.5 - (x - self.split_at) / grid.dx, 0.0, 1.0)
        return State.create(jnp.asarray(evf, dtype), c.astype(dtype))
