"""Figures of runs and studies, saved as PNG (matplotlib, Agg canvas, no pyplot state).

Every function draws one figure, saves it to ``path`` and returns ``path``; the figure is built
on a :class:`matplotlib.figure.Figure` with its own Agg canvas, so nothing is left open in a
global figure manager and no display is needed.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

EMPTY = 1e-3  # cells with evf below this are drawn as empty (white)


@contextmanager
def _figure(path, ncols: int = 1, nrows: int = 1, size=(5.0, 3.8)) -> Iterator:
    """Yield ``(fig, axes)`` (axes a 2D array) of a new figure and save it to ``path`` on exit."""
    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    yield fig, axes
    fig.savefig(os.fspath(path), dpi=120)


def _xy(x, curve):
    """A curve given as ``y`` (on the shared ``x``) or as an ``(x, y)`` pair."""
    if isinstance(curve, tuple) and len(curve) == 2:
        return np.asarray(curve[0]), np.asarray(curve[1])
    return np.asarray(x), np.asarray(curve)


def _section(a, dim: int):
    """The 2D part of a cell field of a ``dim``-dimensional grid: the mid z-slice in 3D."""
    a = np.asarray(a)
    return a[..., a.shape[-1] // 2] if dim == 3 else a


def concentration_maps(path, grid, panels: Mapping, solid=None, clabel: str = "c [-]",
                       ncols: int | None = None):
    """Maps of cell fields side by side with one colour bar.

    Args:
        grid: the :class:`jaxgran.Grid` (2D, or 3D drawn at its mid z-slice).
        panels: title -> ``c`` or ``(c, evf)``: a cell is shaded by its fill (opacity ``evf``,
            so a thin spreading layer looks as thin as it is) and the ``evf = 1/2`` contour,
            the material's surface, is drawn; cells with ``evf < 1e-3`` are left white.
        solid: boolean cell mask of walls and bodies, drawn grey with a black outline.
    """
    if grid.dim not in (2, 3):
        raise ValueError(f"maps need a 2D or 3D grid, got {grid.dim}D (use profile)")
    fields = [p if isinstance(p, tuple) else (p, None) for p in panels.values()]
    values = np.concatenate([np.ravel(c) for c, _ in fields])
    lo, hi = (0.0, 1.0) if values.min() >= 0 and values.max() <= 1 else (values.min(), values.max())
    ncols = ncols or min(len(panels), 4)
    nrows = -(-len(panels) // ncols)
    x0, y0 = grid.origin[:2]
    extent = (x0, x0 + grid.lengths[0], y0, y0 + grid.lengths[1])
    wall = None if solid is None else _section(solid, grid.dim).astype(bool)
    if wall is not None and not wall.any():
        wall = None
    with _figure(path, ncols, nrows, size=(3.6, 3.3)) as (fig, axes):
        for ax, title, (c, evf) in zip(axes.flat, panels, fields):
            c = _section(c, grid.dim)
            hidden = np.zeros(c.shape, bool) if evf is None else _section(evf, grid.dim) < EMPTY
            if wall is not None:
                hidden = hidden | wall
            alpha = None if evf is None else np.clip(_section(evf, grid.dim), 0.0, 1.0).T
            image = ax.imshow(np.ma.masked_where(hidden, c).T, origin="lower", extent=extent,
                              vmin=lo, vmax=hi, cmap="coolwarm", interpolation="nearest", alpha=alpha)
            if evf is not None:
                xc, yc = (grid.axis_coords(a) for a in range(2))
                ax.contour(xc, yc, _section(evf, grid.dim).T, levels=[0.5], colors="0.3",
                           linewidths=0.6)
            if wall is not None:
                ax.imshow(np.ma.masked_where(~wall, wall).T, origin="lower", extent=extent,
                          cmap="Greys", vmin=0, vmax=2.5, interpolation="nearest")
                xc, yc = (grid.axis_coords(a) for a in range(2))
                ax.contour(xc, yc, wall.T.astype(float), levels=[0.5], colors="k",
                           linewidths=0.8)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.set_aspect("equal")
        for ax in axes.flat[len(panels):]:
            ax.set_visible(False)
        fig.colorbar(image, ax=axes, label=clabel, shrink=0.8)
    return path


def _save_indices(t, times, count: int = 4):
    """Indices of the saves nearest to ``times`` [s], or ``count`` saves spread over the run."""
    if times is None:
        return np.unique(np.linspace(0, len(t) - 1, count).round().astype(int))
    return [int(np.argmin(np.abs(t - ti))) for ti in times]


def _solid(traj):
    """Walls and bodies of a Trajectory (from its flow) or of a run file read back."""
    solid = getattr(traj, "solid", None)
    if solid is not None:
        return np.asarray(solid)
    flow = getattr(traj.scene, "mechanics", None)
    return np.asarray(flow.solid(traj.scene.grid)) if hasattr(flow, "solid") else None


def concentration_snapshots(path, traj, times=None, species: int = 0):
    """Maps of species ``species`` of a 2D (or, at the mid z-slice, 3D) trajectory at the saves
    nearest to ``times`` [s] (default: four saves spread over the run).

    ``traj`` is a :class:`jaxgran.Trajectory` or a run file read by
    ``jaxgran.io.load(path, as_trajectory=True)``."""
    t = np.asarray(traj.t)
    scene = traj.scene
    conc, evf = np.asarray(traj.conc[:, species]), np.asarray(traj.evf)
    panels = {f"{scene.name}, t = {t[i]:.3g} s": (conc[i], evf[i]) for i in _save_indices(t, times)}
    return concentration_maps(path, scene.grid, panels, solid=_solid(traj))


def concentration_profiles(path, traj, times=None, species: int = 0, axis: int | None = None):
    """Profiles c(x_axis) of species ``species`` at the saves nearest to ``times`` [s] (default:
    five saves spread over the run): the field itself on a 1D grid, else its material-weighted
    mean over the other axes (default ``axis``: the longest)."""
    t = np.asarray(traj.t)
    grid = traj.scene.grid
    axis = int(np.argmax(grid.shape)) if axis is None else axis
    conc, evf = np.asarray(traj.conc[:, species], float), np.asarray(traj.evf, float)
    others = tuple(1 + a for a in range(grid.dim) if a != axis)
    if others:
        w = np.sum(evf, axis=others)
        conc = np.sum(conc * evf, axis=others) / np.where(w > 0, w, 1.0)
    curves = {f"t = {t[i]:.3g} s": conc[i] for i in _save_indices(t, times, count=5)}
    name = "xyz"[axis]
    title = traj.scene.name + ("" if not others else f", mean over {', '.join('xyz'[a - 1] for a in others)}")
    return profile(path, grid.axis_coords(axis), curves, f"{name} [m]", f"c_{species} [-]", title=title)


def run_figures(folder, traj, stem: str = "run") -> dict:
    """The standard figures of a run, as ``jaxgran plot`` makes them, in ``folder``.

    Per species: concentration maps at four saves (2D, 3D at the mid z-slice) or profiles at
    five (1D grids, and layers fewer than 8 cells across, averaged across them),
    ``<stem>_snapshots[_c<k>].png``; and the mixing index M(t) and segregation index
    I(t) of :mod:`jaxgran.analysis.metrics`, ``<stem>_indices[_c<k>].png``. Returns name -> path.
    """
    from ..analysis import metrics

    os.makedirs(folder, exist_ok=True)
    n_species = int(np.shape(traj.conc)[1])
    t = np.asarray(traj.t)
    out = {}
    for k in range(n_species):
        tag = f"_c{k}" if n_species > 1 else ""
        snap = os.path.join(folder, f"{stem}_snapshots{tag}.png")
        if traj.scene.grid.dim == 1 or min(traj.scene.grid.shape[:2]) < 8:
            out[f"snapshots{tag}"] = concentration_profiles(snap, traj, species=k)
        else:
            out[f"snapshots{tag}"] = concentration_snapshots(snap, traj, species=k)
        curves = {
            "M = 1 - sigma / sigma_max": (t, np.asarray(metrics.mixing_index(traj, k))),
            "I = sigma / sigma_0": (t, np.asarray(metrics.segregation_index(traj, k))),
        }
        out[f"indices{tag}"] = index_curves(
            os.path.join(folder, f"{stem}_indices{tag}.png"),
            curves,
            ylabel="index [-]",
            title=f"{traj.scene.name}, c_{k}",
        )
    return out


def index_curves(
    path,
    curves: Mapping,
    ylabel: str = "M",
    xlabel: str = "t [s]",
    reference=None,
    logy: bool = False,
    title: str | None = None,
):
    """Index (or any quantity) against time for several runs.

    Args:
        curves: label -> ``(t, y)``.
        reference: optional ``(label, t, y)`` drawn as black markers (e.g. the DEM).
    """
    with _figure(path, size=(6.0, 4.0)) as (fig, axes):
        ax = axes[0, 0]
        for label, (t, y) in curves.items():
            ax.plot(np.asarray(t), np.asarray(y), label=label, lw=1.4)
        if reference is not None:
            label, t, y = reference
            ax.plot(np.asarray(t), np.asarray(y), "ko", ms=3, mfc="none", label=label)
        _finish(ax, xlabel, ylabel, title, logy=logy)
    return path


def convergence(path, h, errors: Mapping, orders: Mapping | None = None,
                xlabel: str = "dx [m]", ylabel: str = "error", title: str | None = None):
    """Log-log error against the mesh size with reference slopes 1 and 2.

    Args:
        h: mesh sizes shared by every series, or a mapping label -> mesh sizes.
        errors: label -> errors; orders: label -> fitted order, added to the legend.
    """
    with _figure(path, size=(5.5, 4.2)) as (fig, axes):
        ax = axes[0, 0]
        all_h, all_e = [], []
        for label, err in errors.items():
            hs = np.asarray(h[label] if isinstance(h, Mapping) else h, float)
            err = np.asarray(err, float)
            order = (orders or {}).get(label)
            name = label if order is None else f"{label} (order {order:.2f})"
            ax.loglog(hs, err, "o-", label=name)
            all_h.append(hs)
            all_e.append(err)
        hs, es = np.concatenate(all_h), np.concatenate(all_e)
        h_ref = np.geomspace(hs.min(), hs.max(), 10)
        anchor_h, anchor_e = np.exp(np.mean(np.log(hs))), np.exp(np.mean(np.log(es)))
        for p, style in ((1, "k:"), (2, "k--")):
            ax.loglog(h_ref, anchor_e * (h_ref / anchor_h) ** p, style, lw=1, label=f"slope {p}")
        _finish(ax, xlabel, ylabel, title, grid_which="both")
    return path


def profile(path, z, curves: Mapping, xlabel: str, ylabel: str, reference: Mapping | None = None,
            title: str | None = None):
    """Line plot of profiles against ``z``.

    Args:
        curves: label -> ``y`` on ``z``, or label -> ``(z_i, y_i)``; drawn as solid lines.
        reference: label -> ``y`` or ``(z_i, y_i)``: exact answers, drawn dashed in black tones.
    """
    with _figure(path, size=(6.0, 4.0)) as (fig, axes):
        ax = axes[0, 0]
        for label, curve in curves.items():
            ax.plot(*_xy(z, curve), lw=1.6, label=label)
        refs = dict(reference or {})
        for k, (label, curve) in enumerate(refs.items()):
            ax.plot(*_xy(z, curve), ls="--", color=str(0.45 * k / max(1, len(refs) - 1)),
                    lw=1.2, label=label)
        _finish(ax, xlabel, ylabel, title)
    return path


def pdf(path, centres, f, reference=None, xlabel: str = "V [m/s]", ylabel: str = "f(V) [s/m]",
        title: str | None = None, label: str = "jaxgran"):
    """A probability density as steps on its bins, with an optional ``(label, v, f)`` reference
    curve (e.g. ``2 v / (omega^2 R^2)`` for a rigidly turning bed)."""
    with _figure(path, size=(5.5, 4.0)) as (fig, axes):
        ax = axes[0, 0]
        ax.step(np.asarray(centres), np.asarray(f), where="mid", label=label)
        if reference is not None:
            label, v, fr = reference
            ax.plot(np.asarray(v), np.asarray(fr), "k--", lw=1.2, label=label)
        _finish(ax, xlabel, ylabel, title)
    return path


def _finish(ax, xlabel, ylabel, title, logy: bool = False, grid_which: str = "major"):
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(True, which=grid_which, alpha=0.3)
    if len(ax.get_legend_handles_labels()[1]) > 6:  # many curves: a wider figure, legend beside
        ax.figure.set_figwidth(1.4 * ax.figure.get_figwidth())
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    else:
        ax.legend(fontsize=8)
