"""C6, the quasi-2D part: a bidisperse drum bed whose friction follows its composition.

Shows: the flow-solver drum (``jg.scenes.drum``; D = 0.07 m, fill 0.4, 15 rpm, E = 1e5 Pa,
Mohr-Coulomb, wall friction mu = 0.5, float64, dx = 3.5 mm, five revolutions) filled with a
well-mixed bed (``split="random"``: c_s = 0.5 plus seeded noise), the small grains
(``conc[0]``) percolating with l_seg = 0.5 mm and diffusing with chi = 0.02 (d_p = 2 mm).
Three runs:
- ``mixture``: ``mixture_friction=True`` with VALIDATION.md C6's friction angles, small phi_s =
  35 deg, large phi_l = 15 deg: each cell's phi = c_s phi_s + (1 - c_s) phi_l;
- ``mean``: one material at their mean, phi = 25 deg (what a passive colour would see);
- ``mixture, no segregation``: the mixture with l_seg = 0 (the feedback without segregation).
Per save: the segregation index I = sigma / sigma_0 (``jg.metrics.segregation_index``), the
small grains' share in the bed's core (cells within a quarter radius of the bed's centre of
mass; the well-mixed bed starts at 0.5), the share in the surface cells (the flowing layer's
composition) and the surface angle (``jg.bed.repose_angle`` on the chord's middle 60 %). What it
shows: segregation feeds back on the flow. Without it the mixture flows as the mean material;
as the small, frictional grains gather in the core (and the surface cells become large-rich)
the mixture's angle rises above the mean material's, though the layer's own friction falls:
the frictional core, not the layer's composition alone, sets the angle here. The segregation
itself hardly changes with the feedback.

Run:  python experiments/c6_mixture_friction.py [--quick] [--out DIR]
(--quick: dx = 5 mm, one revolution, about a minute; full: dx = 3.5 mm, five revolutions). Writes
DIR/c6/<run>.h5, c6_mixture_friction.png (I(t), core share, angle against time, and the final
c_s of the mixture run) and result.json; prints one row per run and, last, one JSON line.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from common import PRECISION, bed_shares, log, start  # noqa: E402  (switches on x64)

import jaxgran as jg  # noqa: E402

DIAMETER, RPM, FILL = 0.07, 15.0, 0.4  # [m], [rev/min], [-]
PHI_SMALL, PHI_LARGE = 35.0, 15.0  # [deg], VALIDATION.md C6
BASE = jg.Params(E=1e5, mu=0.5, rpm=RPM, fill=FILL, chi=0.02, d_p=2e-3, l_seg=5e-4)
EFFECTS = ("mechanics", "convection", "diffusion", "percolation")
SAVE = 0.25  # [s]
RUNS = (  # label, mixture_friction, params changes
    ("mixture", True, {"phi": PHI_SMALL, "phi_l": PHI_LARGE}),
    ("mean", False, {"phi": 0.5 * (PHI_SMALL + PHI_LARGE)}),
    ("mixture, no segregation", True, {"phi": PHI_SMALL, "phi_l": PHI_LARGE, "l_seg": 0.0}),
)


def figure(path: str, results: dict, final, grid) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(15, 3.4))
    for label, r in results.items():
        t = np.asarray(r["t"])
        axes[0].plot(t, r["segregation_index"], label=label)
        axes[1].plot(t, r["core_share"], label=label)
        axes[2].plot(t, r["angle_deg"], label=label)
    for ax, name in zip(axes[:3], ("segregation index I [-]", "small share in the core [-]",
                                   "surface angle [deg]")):
        ax.set_xlabel("t [s]")
        ax.set_ylabel(name)
    axes[0].legend(fontsize=8)
    evf, c = np.asarray(final.evf), np.asarray(final.conc[0])
    img = axes[3].imshow(np.where(evf > 0.05, c, np.nan).T, origin="lower", cmap="coolwarm", vmin=0, vmax=1,
                         extent=(grid.origin[0], grid.origin[0] + grid.lengths[0], grid.origin[1],
                                 grid.origin[1] + grid.lengths[1]))
    axes[3].set_title("mixture run, final c_s (small)")
    axes[3].set_xlabel("x [m]")
    axes[3].set_ylabel("y [m]")
    fig.colorbar(img, ax=axes[3])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    exp = start(__file__, __doc__)
    dx = 5e-3 if exp.quick else 3.5e-3
    t_end = (1.0 if exp.quick else 5.0) * 60.0 / RPM
    chord = (-0.3 * DIAMETER, 0.3 * DIAMETER)
    results, final = {}, None
    print("| run | I at the end | small share in the core (start -> end) | in the surface cells (end) | "
          "angle, first / last revolution mean [deg] |")
    print("|---|---|---|---|---|")
    for label, mixture, changes in RUNS:
        params = BASE.replace(**changes)
        scene = jg.scenes.drum(diameter=DIAMETER, dx=dx, effects=EFFECTS, split="random", precision=PRECISION,
                               params=params, mixture_friction=mixture)
        h5 = label.replace(", ", "_").replace(" ", "_") + ".h5"
        traj = exp.simulate(label, scene, params, t_end, SAVE, h5=h5)
        solid = scene.motion.solid(scene.grid)
        seg = np.asarray(jg.metrics.segregation_index(traj))
        angle = np.abs(np.asarray(jg.bed.repose_angle(traj.evf, scene.grid, chord, solid)))
        core, top = bed_shares(traj.evf, traj.conc[:, 0], scene.grid, 0.25 * DIAMETER / 2)
        t = np.asarray(traj.t)
        per_rev = int(round(60.0 / RPM / SAVE))
        first, last = float(angle[1:per_rev + 1].mean()), float(angle[-per_rev:].mean())
        results[label] = {"t": t, "segregation_index": seg, "core_share": core, "surface_share": top,
                          "angle_deg": angle, "angle_first_rev_deg": first, "angle_last_rev_deg": last,
                          "mixture_friction": mixture, "params": params.to_dict()}
        print(f"| {label} | {seg[-1]:.3f} | {core[0]:.3f} -> {core[-1]:.3f} | {top[-1]:.3f} | "
              f"{first:.1f} / {last:.1f} |", flush=True)
        if label == "mixture":
            final = traj.final
            grid = scene.grid
    figure(exp.path("c6_mixture_friction.png"), results, final, grid)
    log(f"[c6] figure {exp.path('c6_mixture_friction.png')}")
    exp.finish({"dx": dx, "t_end": t_end, "phi_small": PHI_SMALL, "phi_large": PHI_LARGE,
                "results": results})


if __name__ == "__main__":
    main()
