"""Uniform Cartesian Eulerian grid in 1, 2 or 3 dimensions (static, hashable).

Cells are indexed ``[i, j, k]`` (``indexing='ij'``). Cell-centred fields have ``grid.shape``;
nodal (corner) fields have ``grid.node_shape``; the normal-velocity field on the faces normal to
axis ``a`` has ``grid.face_shape(a)`` (one more entry along ``a``, so face ``f`` lies between
cells ``f - 1`` and ``f``). On a periodic axis, face ``0`` and face ``n`` are the same face.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from .errors import require


@dataclass(frozen=True)
class Grid:
    """Static Eulerian grid.

    Args:
        shape: number of cells per axis.
        dx: cell size [m] (cubic cells).
        origin: coordinates of the lower corner of cell 0 [m].
        periodic: per axis, whether the axis wraps around (otherwise walls: zero flux).
    """

    shape: tuple[int, ...]
    dx: float
    origin: tuple[float, ...] = None  # type: ignore[assignment]
    periodic: tuple[bool, ...] = None  # type: ignore[assignment]

    def __post_init__(self):
        shape = tuple(int(n) for n in self.shape)
        require(1 <= len(shape) <= 3, "grid.shape", self.shape, "1 to 3 axes")
        require(all(n >= 1 for n in shape), "grid.shape", self.shape, "every axis >= 1 cell")
        require(float(self.dx) > 0, "grid.dx", self.dx, "dx > 0 [m]")
        origin = (0.0,) * len(shape) if self.origin is None else tuple(float(o) for o in self.origin)
        periodic = (False,) * len(shape) if self.periodic is None else tuple(bool(p) for p in self.periodic)
        require(len(origin) == len(shape), "grid.origin", self.origin, f"{len(shape)} coordinates")
        require(len(periodic) == len(shape), "grid.periodic", self.periodic, f"{len(shape)} flags")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "dx", float(self.dx))
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "periodic", periodic)

    @classmethod
    def box(cls, lower, upper, dx: float, periodic=None) -> Grid:
        """Grid covering the box [lower, upper] [m] with cells of size ``dx`` [m].

        The number of cells per axis is rounded to the nearest integer and the box is kept
        centred on the requested one.
        """
        lower = np.asarray(lower, float)
        upper = np.asarray(upper, float)
        require(bool(np.all(upper > lower)), "grid box", (tuple(lower), tuple(upper)), "upper > lower")
        counts = np.maximum(1.0, np.rint((upper - lower) / dx))  # floats: a huge count must not wrap
        cells = float(np.prod(counts))
        require(cells < 2**31, "dx", dx, f"a grid under 2^31 cells over the box ({cells:.3g} at this dx)")
        n = counts.astype(int)
        centre = 0.5 * (lower + upper)
        origin = centre - 0.5 * n * dx
        return cls(tuple(int(v) for v in n), dx, tuple(float(v) for v in origin), periodic)

    @property
    def dim(self) -> int:
        return len(self.shape)

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.shape))

    @property
    def node_shape(self) -> tuple[int, ...]:
        return tuple(n + 1 for n in self.shape)

    @property
    def cell_volume(self) -> float:
        """Cell volume [m^dim]."""
        return self.dx**self.dim

    @property
    def lengths(self) -> tuple[float, ...]:
        return tuple(n * self.dx for n in self.shape)

    def face_shape(self, axis: int) -> tuple[int, ...]:
        return tuple(n + (a == axis) for a, n in enumerate(self.shape))

    def axis_coords(self, axis: int, where: str = "cell") -> np.ndarray:
        """1D coordinates [m] along ``axis`` of cell centres (``"cell"``) or nodes (``"node"``)."""
        n = self.shape[axis]
        if where == "cell":
            return self.origin[axis] + (np.arange(n) + 0.5) * self.dx
        if where == "node":
            return self.origin[axis] + np.arange(n + 1) * self.dx
        raise ValueError(f"where must be 'cell' or 'node', got {where!r}")

    def cell_centers(self, dtype=None) -> tuple[jnp.ndarray, ...]:
        """Coordinates [m] of cell centres, one array of ``shape`` per axis."""
        axes = [self.axis_coords(a, "cell") for a in range(self.dim)]
        return tuple(jnp.asarray(c, dtype) for c in np.meshgrid(*axes, indexing="ij"))

    def nodes(self, dtype=None) -> tuple[jnp.ndarray, ...]:
        """Coordinates [m] of nodes (cell corners), one array of ``node_shape`` per axis."""
        axes = [self.axis_coords(a, "node") for a in range(self.dim)]
        return tuple(jnp.asarray(c, dtype) for c in np.meshgrid(*axes, indexing="ij"))

    def face_centers(self, axis: int, dtype=None) -> tuple[jnp.ndarray, ...]:
        """Coordinates [m] of the centres of the faces normal to ``axis``."""
        axes = [self.axis_coords(a, "node" if a == axis else "cell") for a in range(self.dim)]
        return tuple(jnp.asarray(c, dtype) for c in np.meshgrid(*axes, indexing="ij"))


def occupied(evf: jnp.ndarray, threshold: float = 1e-3) -> jnp.ndarray:
    """Cells holding material: ``evf > threshold`` (evf: material volume fraction [-])."""
    return evf > threshold


def solid_cells(grid: Grid, sdf, dtype=None) -> jnp.ndarray:
    """Cells whose centre lies inside a rigid body given by its signed distance ``sdf``.

    Args:
        sdf: callable mapping a tuple of coordinate arrays [m] to the signed distance [m],
            negative inside the body.
    Returns:
        boolean array of ``grid.shape``.
    """
    return sdf(grid.cell_centers(dtype)) < 0.0


def nodes_touching(cells: jnp.ndarray) -> jnp.ndarray:
    """Nodes that are a corner of at least one ``True`` cell (boolean, ``node_shape``)."""
    out = jnp.pad(cells, 1)
    res = jnp.zeros_like(out[tuple(slice(1, None) for _ in range(cells.ndim))])
    for corner in np.ndindex(*(2,) * cells.ndim):
        res = res | out[tuple(slice(c, c + n + 1) for c, n in zip(corner, cells.shape))]
    return res
