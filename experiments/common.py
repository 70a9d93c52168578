"""Plumbing shared by the experiment scripts: float64, command line, output folder, timed runs,
order fits, the DEM reference and the JSON result line.

Import this module before anything that creates a JAX array: it switches on ``jax_enable_x64``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxgran as jg  # noqa: E402

PRECISION = "float64"


@dataclass
class Experiment:
    """One experiment run: its id, mode, output folder and the wall time of its simulations."""

    id: str
    quick: bool
    dir: Path
    started: float = field(default_factory=time.perf_counter)
    runs: list = field(default_factory=list)
    args: argparse.Namespace | None = None  # the parsed command line (extra flags included)

    def path(self, name: str) -> str:
        """A file in the experiment's output folder."""
        return os.fspath(self.dir / name)

    def simulate(self, label: str, scene, params, t_end: float, save_every: float,
                 h5: str | None = None, initial_state=None) -> jg.Trajectory:
        """``jg.simulate`` in one compiled chunk, timed (compilation included) and logged to
        stderr; ``h5`` names an HDF5 file in the output folder to write; ``initial_state`` as
        in ``jg.simulate``."""
        t = time.perf_counter()
        n_saves = int(round(t_end / save_every))
        traj = jg.simulate(scene, params, t_end, save_every, chunk_saves=n_saves,
                           out=self.path(h5) if h5 else None, progress=False,
                           initial_state=initial_state)
        wall = time.perf_counter() - t
        self.runs.append({"run": label, "cells": scene.grid.n_cells, "wall_s": round(wall, 2)})
        log(f"[{self.id}] {label}: {scene.grid.shape} cells, t_end {t_end:g} s, {wall:.1f} s")
        return traj

    def finish(self, result: dict) -> dict:
        """Write ``result.json`` (with id, mode, timings) and print it as the last stdout line."""
        out = {"id": self.id, "quick": self.quick, **result, "runs": self.runs,
               "wall_s": round(time.perf_counter() - self.started, 2)}
        out = plain(out)
        (self.dir / "result.json").write_text(json.dumps(out, indent=1) + "\n")
        print(json.dumps(out), flush=True)
        return out


def start(script: str, doc: str, extra=None) -> Experiment:
    """Parse ``[--quick] [--out DIR]`` (and the flags ``extra(parser)`` adds) for the script at
    ``script`` and make ``DIR/<id>``."""
    exp_id = Path(script).stem.split("_")[0]
    parser = argparse.ArgumentParser(description=doc.strip().splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=doc)
    parser.add_argument("--quick", action="store_true",
                        help="small version (under a minute on two cores)")
    parser.add_argument("--out", type=Path, default=Path("out"),
                        help="output root; files go to OUT/<id>/ (default: out/)")
    if extra is not None:
        extra(parser)
    args = parser.parse_args()
    folder = args.out / exp_id
    folder.mkdir(parents=True, exist_ok=True)
    return Experiment(exp_id, args.quick, folder, args=args)


def log(message: str) -> None:
    """A progress line on stderr (stdout is kept for tables and the JSON line)."""
    print(message, file=sys.stderr, flush=True)


def plain(obj):
    """``obj`` with arrays and NumPy scalars turned into lists and floats, non-finite -> None."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, (np.ndarray, jax.Array)):
        return plain(np.asarray(obj).tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def fit_order(h, err) -> float:
    """Slope of the least-squares line through (log h, log err): the measured order."""
    return float(np.polyfit(np.log(np.asarray(h, float)), np.log(np.asarray(err, float)), 1)[0])


def shared_dir() -> Path:
    """The shared/ folder: ``$JAXGRAN_SHARED`` if set, else beside the repository."""
    env = os.environ.get("JAXGRAN_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared"


def dem_csv(relative: str) -> dict | None:
    """Columns (name -> float array) of a DEM reference CSV under ``shared/dem``, or None with a
    note on stderr when it is not there."""
    path = shared_dir() / "dem" / relative
    if not path.is_file():
        log(f"note: DEM reference {path} not found (set JAXGRAN_SHARED); skipping the overlay")
        return None
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


BULK_SOLID_FRACTION = 0.62  # the DEM README's continuum density: 0.62 x 1500 kg/m^3
# dem_fill() of shared/dem's cases (tests/test_metrics.py checks them against the files)
DEM_FILL = {"drum40": 0.3749835418038182, "seg40": 0.395084485407066}


def fill_of(grains, radius: float, depth: float) -> float:
    """The fill [-] of a drum of ``radius`` [m] whose slab of ``depth`` [m] holds ``grains``,
    pairs (count, diameter [m]), at the bulk solid fraction 0.62."""
    volume = sum(n * math.pi * d**3 / 6.0 for n, d in grains)
    return volume / (BULK_SOLID_FRACTION * math.pi * radius**2 * depth)


def dem_fill(case: str) -> float:
    """The continuum fill [-] that holds the DEM case's mass at the bulk density its README
    prescribes: particle volume / (0.62 pi R^2 Lz). The DEM cuts its bed at the chord of its
    ``fill_target`` but its packing is looser than 0.62 near the wall and in the flowing layer,
    so a continuum of density 0.62 x 1500 kg/m^3 filled to the target would carry more material
    than the DEM (drum40: 6.7 % more). From ``shared/dem/<case>``'s summary (drum40) or
    params.json (seg40); :data:`DEM_FILL` when they are not there."""
    root = shared_dir() / "dem" / case
    src = root / f"{case}_summary.json"
    if not src.is_file():
        return DEM_FILL[case]
    s = json.loads(src.read_text())
    if "n_small" in s:  # bidisperse: small and large spheres
        sizes = ((s["n_small"], s["dp"]), (s["n_large"], s["dp2"]))
    else:
        sizes = ((s["particle_count"], s["particle_diameter_m"]),)
    return fill_of(sizes, s["R"], s["Lz"])


def colour_left(state, grid):
    """``state`` with one species, red where x < 0 as the DEM colours drum40 (the cell's share
    of x < 0, so the cut is sharp at any dx)."""
    x = np.asarray(grid.cell_centers()[0])
    red = np.clip(0.5 - x / grid.dx, 0.0, 1.0)
    return dataclasses.replace(state, conc=jax.numpy.asarray(red[None], state.conc.dtype))


def dem_mixing_index(traj, h: float = 5e-3, min_fill: float = 0.25):
    """M(t) sampled as the DEM post-processing of ``shared/dem/drum40`` does, as a traceable
    JAX function of the run (so it can be a calibration target): the red fraction on square
    bins of side ``h`` [m] (edges on multiples of ``h``, bins at least ``min_fill`` full, by
    :func:`jaxgran.analysis.metrics.coarse_grain`), sigma about the global red fraction P of the first
    save, unweighted over the occupied bins, and M = 1 - sigma / sigma(t0)."""
    c, evf = traj.conc[:, 0], traj.evf
    c_bin, occupied = jg.metrics.coarse_grain(c, evf, traj.scene.grid, h, min_fill)
    P = jax.numpy.sum(evf[0] * c[0]) / jax.numpy.sum(evf[0])
    sigma = jg.metrics.weighted_std(c_bin, occupied, 1, around=P)
    return 1.0 - sigma / sigma[0]


def dem_mixing_index_5mm(traj):
    """:func:`dem_mixing_index` on the 5 mm bins of ``M_aroundP_5mm`` (a named function, so a
    calibration target that uses it has a stable name)."""
    return dem_mixing_index(traj, 5e-3)


def bed_shares(evf, c, grid, core_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Per save of the quasi-2D drum fields ``evf``, ``c`` ``(saves, nx, ny)``: the share [-] of
    species c in the bed's core (full cells within ``core_radius`` [m] of the bed's centre of
    mass) and in its surface cells (full cells under a cell less than half full)."""
    evf, c = np.asarray(evf, np.float64), np.asarray(c, np.float64)
    x, y = (np.asarray(a) for a in grid.cell_centers(jax.numpy.float64)[:2])
    core, top = [], []
    for e, s in zip(evf, c):
        w = e.sum()
        cx, cy = (e * x).sum() / w, (e * y).sum() / w
        full = e > 0.5
        near = full & (np.hypot(x - cx, y - cy) < core_radius)
        above = np.concatenate([e[:, 1:], np.zeros_like(e[:, :1])], axis=1)  # the cell above (+y)
        surface = full & (above < 0.5)
        core.append(float((e * s)[near].sum() / e[near].sum()))
        top.append(float((e * s)[surface].sum() / e[surface].sum()))
    return np.array(core), np.array(top)
