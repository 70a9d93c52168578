"""C7: percolation segregation of a well-mixed bidisperse bed in the three-bladed mixer (3D).

Shows: VALIDATION.md's C7 (1 rad/s, chi = 0.1, l_seg 0.1-0.25 mm; "large particles rise to the
top and outside, small ones sink to the bottom and centre") in B4's vessel and blades
(``b4_high_shear_mixer.py``: 0.15 m, bed 20 mm, bulk rho 432 kg/m^3, phi = 17 deg, psi = 0.1 deg,
mu = 0.3, three blades raked 45 deg and bevelled 45 deg, E = 1e5 Pa, dx = 5 mm, float32), the
bed coloured "random" (c = 1/2 plus seeded noise: conc[0] the small species), grain size d_p =
1 mm (our choice: VALIDATION.md gives none; it sets D = chi gamma_dot d_p^2), effects mechanics,
convection, diffusion and percolation, from rest. Per l_seg (``--l-seg``, default 0.25 mm and
0, the control without percolation's drift):

* the centres of mass of the small and the large species, height z and radius r, weighted by
  the cell mass times c (resp. 1 - c), rotor cells included: z_l - z_s and r_l - r_s growing is
  C7's claim (the seeded noise leaves offsets of a few 0.01 mm at t = 0: the change is shown);
* the segregation index I(t) = sigma / sqrt(cbar (1 - cbar)) (``jg.metrics.segregation_index``);
* the azimuthal mean of c in the r-z plane at the end, and c's layer means against height at
  the start and the end.

Cost: one flow step of this 34 x 34 x 13 grid takes ~75 ms on two cores and dt ~1.3e-4 s, so a
revolution at 1 rad/s (6.3 s, ~48,000 steps) is about an hour; the default run covers
``--t-end`` = 2 s (a third of a revolution): the early drift of segregation, not its end state.

Run:  python experiments/c7_mixer_segregation.py [--quick] [--out DIR] [--t-end T] [--l-seg L ...]
Writes DIR/c7/result.json, c7_mixer_segregation.png and one HDF5 run per l_seg (written as it
goes; ``--resume`` continues them). --quick: 0.1 s.
"""

from __future__ import annotations

import math
import time

import numpy as np
from b4_high_shear_mixer import BLADES, DIAMETER, FILL, SHAFT
from common import log, start

import jaxgran as jg

OMEGA, CHI, D_P = 1.0, 0.1, 1e-3  # [rad/s], [-], [m]
L_SEGS = (2.5e-4, 0.0)  # [m]
SAVES = 30
R_BIN = 5e-3  # [m] radial bins of the r-z map


def flags(parser):
    parser.add_argument("--t-end", type=float, default=2.0, help="simulated time [s] (default 2)")
    parser.add_argument("--l-seg", type=float, nargs="+", default=None, help="segregation lengths [m]")
    parser.add_argument("--resume", action="store_true", help="continue the HDF5 runs in the output folder")


def centres(scene, traj):
    """Per save: the small (c) and large (1 - c) species' mass-weighted mean height and radius [m]."""
    x, y, z = (np.asarray(a) for a in scene.grid.cell_centers(np.float64))
    r = np.hypot(x, y)
    m = np.asarray(traj.mechanics.m, np.float64)
    c = np.asarray(traj.conc, np.float64)[:, 0]
    out = {}
    for name, w in (("small", m * c), ("large", m * (1 - c))):
        total = w.sum(axis=(1, 2, 3))
        out[name] = {"z": (w * z).sum(axis=(1, 2, 3)) / total, "r": (w * r).sum(axis=(1, 2, 3)) / total,
                     "amount": total}
    return out


def rz_map(scene, m, c):
    """The mass-weighted azimuthal mean of c on (r, z) bins, and the radial bin centres [m]."""
    x, y, _ = (np.asarray(a) for a in scene.grid.cell_centers(np.float64))
    edges = np.arange(0.0, 0.5 * DIAMETER + R_BIN, R_BIN)
    k = np.clip(np.digitize(np.hypot(x, y), edges) - 1, 0, len(edges) - 2)
    nz = scene.grid.shape[2]
    mc, mm = np.zeros((len(edges) - 1, nz)), np.zeros((len(edges) - 1, nz))
    iz = np.broadcast_to(np.arange(nz), k.shape)
    np.add.at(mc, (k, iz), m * c)
    np.add.at(mm, (k, iz), m)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mm > 0.05 * mm.max(), mc / mm, np.nan), 0.5 * (edges[1:] + edges[:-1])


def layer_means(m, c):
    """Mass-weighted mean c of every horizontal layer (nan where the layer is nearly empty)."""
    mm = m.sum(axis=(0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mm > 0.05 * mm.max(), (m * c).sum(axis=(0, 1)) / mm, np.nan)


def analyse(scene, traj):
    cen = centres(scene, traj)
    m = np.asarray(traj.mechanics.m, np.float64)
    c = np.asarray(traj.conc, np.float64)[:, 0]
    grid_map, radius = rz_map(scene, m[-1], c[-1])
    dz = cen["large"]["z"] - cen["small"]["z"]  # the noise leaves offsets of a few 0.01 mm at t = 0
    dr = cen["large"]["r"] - cen["small"]["r"]
    t = np.asarray(traj.t, np.float64)
    amount = cen["small"]["amount"]
    return {"t": t, "dz_m": dz, "dr_m": dr, "dz_change_m": float(dz[-1] - dz[0]),
            "dr_change_m": float(dr[-1] - dr[0]), "dz_rate_m_s": float(np.polyfit(t, dz, 1)[0]),
            "dr_rate_m_s": float(np.polyfit(t, dr, 1)[0]),
            "segregation_index": np.asarray(jg.metrics.segregation_index(traj), np.float64),
            "rz_c": grid_map, "rz_radius_m": radius, "z_m": scene.grid.axis_coords(2),
            "layers_start": layer_means(m[0], c[0]), "layers_end": layer_means(m[-1], c[-1]),
            "species_error": float(abs(amount[-1] / amount[0] - 1)),
            "mass_error": float(abs(m[-1].sum() / m[0].sum() - 1))}


def figure(path, results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 4, figsize=(19, 4.4))
    for name, r in results.items():
        lab = f"l_seg = {name} mm"
        axs[0].plot(r["t"], 1e3 * (r["dz_m"] - r["dz_m"][0]), label=f"z_l - z_s, {lab}")
        axs[0].plot(r["t"], 1e3 * (r["dr_m"] - r["dr_m"][0]), "--", label=f"r_l - r_s, {lab}")
        axs[1].plot(r["t"], r["segregation_index"], label=lab)
        axs[3].plot(r["layers_end"], 1e3 * r["z_m"], "o-", ms=3, label=f"end, {lab}")
    first = next(iter(results.values()))
    axs[3].plot(first["layers_start"], 1e3 * first["z_m"], "k:", label="start")
    seg = max(results, key=lambda k: float(k))
    r = results[seg]
    rr, zz = 1e3 * r["rz_radius_m"], 1e3 * r["z_m"]
    half = max(0.02, float(np.nanmax(np.abs(r["rz_c"] - 0.5))))
    im = axs[2].pcolormesh(rr, zz, r["rz_c"].T, cmap="coolwarm", shading="nearest", vmin=0.5 - half,
                           vmax=0.5 + half)
    fig.colorbar(im, ax=axs[2], label="c (small species)")
    axs[0].axhline(0.0, color="k", lw=0.6)
    axs[0].set(xlabel="t [s]", ylabel="change since t = 0 [mm]",
               title="large minus small: centre height, radius")
    axs[1].set(xlabel="t [s]", ylabel="I = sigma / sqrt(cbar (1 - cbar))", title="segregation index")
    axs[2].set(xlabel="r [mm]", ylabel="z [mm]", ylim=(0, 2e3 * FILL),
               title=f"azimuthal mean c at the end, l_seg = {seg} mm")
    axs[3].set(xlabel="layer mean c (small species)", ylabel="z [mm]", title="layer means")
    for ax in (axs[0], axs[1], axs[3]):
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main():
    exp = start(__file__, __doc__, flags)
    t_end = 0.1 if exp.quick else exp.args.t_end
    l_segs = exp.args.l_seg or L_SEGS
    results = {}
    print("| l_seg [mm] | t_end [s] | z_l - z_s: change since t = 0 [mm] (fitted rate [mm/s]) | r_l - r_s: "
          "change [mm] (rate [mm/s]) | segregation index start / end | species / mass error |")
    print("|---|---|---|---|---|---|")
    for l_seg in l_segs:
        params = jg.Params(E=1e5, rho=432.0, nu=0.3, phi=17.0, psi=0.1, cohesion=0.0, mu=0.3,
                           rpm=60.0 * OMEGA / (2 * math.pi), chi=CHI, d_p=D_P, l_seg=l_seg)
        scene = jg.scenes.bladed_mixer(diameter=DIAMETER, shaft=SHAFT, fill_height=FILL, params=params,
                                       effects=("mechanics", "convection", "diffusion", "percolation"),
                                       split="random", **BLADES)
        name = f"{1e3 * l_seg:g}"
        h5 = exp.path(f"lseg{name}mm.h5")
        log(f"[c7] l_seg = {name} mm: {scene.grid.shape} cells, dt {scene.dt:.3g} s, "
            f"{round(t_end / scene.dt)} steps")
        wall = time.perf_counter()
        traj = jg.simulate(scene, params, t_end, t_end / (4 if exp.quick else SAVES), out=h5,
                           resume=exp.args.resume, chunk_saves=1 if exp.quick else 2)
        wall = time.perf_counter() - wall
        exp.runs.append({"run": f"l_seg {name} mm", "cells": scene.grid.n_cells, "wall_s": round(wall, 2)})
        r = analyse(scene, traj)
        results[name] = r
        seg_index = r["segregation_index"]
        print(f"| {name} | {t_end:g} | {1e3 * r['dz_change_m']:+.3f} ({1e3 * r['dz_rate_m_s']:+.3f}) | "
              f"{1e3 * r['dr_change_m']:+.3f} ({1e3 * r['dr_rate_m_s']:+.3f}) | "
              f"{seg_index[0]:.3f} / {seg_index[-1]:.3f} | {r['species_error']:.1e} / "
              f"{r['mass_error']:.1e} |", flush=True)
    path = exp.path("c7_mixer_segregation.png")
    figure(path, results)
    log(f"[c7] figure {path}")
    exp.finish({"grid": list(scene.grid.shape), "dt": scene.dt, "t_end": t_end, "omega": OMEGA,
                "chi": CHI, "d_p": D_P, "blades": BLADES, "results": results})


if __name__ == "__main__":
    main()
