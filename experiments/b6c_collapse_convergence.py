"""B6 convergence: column collapse run-out and final height over aspect ratio and mesh, against
the experimental scalings of Lube et al. (2005).

Set-up (issue 11): ``jg.scenes.column_collapse``, a column of width W = 20 mm and height
H = a W, a = 0.5, 1, 2, 4, against the free-slip left wall (a symmetry plane), released at rest
with its at-rest stress onto a floor with Coulomb friction mu = 0.5; Mohr-Coulomb phi = 30 deg,
psi = 0, E = 1 MPa (no stiffness scaling), bulk density 930 kg/m^3, float64; run 0.8 s (at rest
well before: the largest speed at the end is printed relative to its peak). Meshes: dx = W / 8,
W / 12.5, W / 16 (2.5, 1.6, 1.25 mm; a = 0.5 allows no coarser, 4 cells across H).

Measured on the final deposit (``jaxgran.analysis.bed.surface_height``): the run-out L_f, the
largest x where the deposit is thicker than 1 mm (a fixed physical threshold, so that it does
not move with dx; half a grain of the reference material), as (L_f - W) / W, and the final
height at the wall H_f / W. Lube et al. (2005, quasi-2D channel): (L_f - W) / W = 1.2 a for
a < 1.8 and 1.9 a^(2/3) for a > 2.8; H_f / W = a for a < 1.15 and a^(2/5) above. Target: the two
finest meshes within 10 % of each other.

Run:  python experiments/b6c_collapse_convergence.py [--quick] [--out DIR] [--aspect A ...] [--cells N ...]
(--cells: meshes dx = W / N, e.g. ``--aspect 0.5 1 --cells 16 20`` for the short columns' finer pair)
--quick: a = 1 and 2 at 4 and 2.5 mm (~2 min); full ~20 min. Writes DIR/b6c/result.json and
runout.png; prints a table and, last, one JSON line.
"""

from __future__ import annotations

import numpy as np
from common import PRECISION, start

import jaxgran as jg
from jaxgran import bed

W, PHI, MU, T_END, THRESHOLD = 0.02, 30.0, 0.5, 0.8, 1e-3


def lube_runout(a):
    """(L_f - W) / W of Lube et al. (2005), 2D; None between the two regimes."""
    return 1.2 * a if a < 1.8 else (1.9 * a ** (2 / 3) if a > 2.8 else None)


def lube_height(a):
    """H_f / W of Lube et al. (2005), 2D."""
    return a if a < 1.15 else a**0.4


def collapse(exp, a, dx):
    H = a * W
    length = W * (2.0 + 1.6 * max(lube_runout(a) or 1.2 * a, 1.0))
    scene = jg.scenes.column_collapse(width=W, height=H, length=length, dx=dx, precision=PRECISION)
    params = jg.Params(phi=PHI, mu=MU)
    traj = exp.simulate(f"a = {a:g}, dx = {dx * 1e3:g} mm", scene, params, T_END, T_END / 8)
    h = np.asarray(bed.surface_height(traj.evf, scene.grid, scene.motion.solid(scene.grid)))
    vel = np.asarray(traj.mechanics.vel)
    speed = np.sqrt((vel**2).sum(-1)).reshape(len(vel), -1).max(1)
    L = bed.run_out(h[-1], scene.grid, threshold=THRESHOLD)
    m = np.asarray(traj.mechanics.m).sum((1, 2))
    return {"a": a, "dx_m": dx, "runout_rel": (L - W) / W, "height_rel": float(h[-1, 0]) / W,
            "max_speed_end_over_peak": float(speed[-1] / speed.max()), "length_m": length,
            "front_at_box_end": bool(L > length - 3 * dx), "mass_error": float(np.abs(m / m[0] - 1).max()),
            "lube_runout_rel": lube_runout(a), "lube_height_rel": lube_height(a)}


def figure(exp, rows, aspect):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    dxs = sorted({r["dx_m"] for r in rows}, reverse=True)
    for dx in dxs:
        sel = [r for r in rows if r["dx_m"] == dx]
        for ax, q in zip(axes, ("runout_rel", "height_rel")):
            ax.plot([r["a"] for r in sel], [r[q] for r in sel], "o-", label=f"dx = {dx * 1e3:g} mm")
    a = np.linspace(0.3, 5, 100)
    lo, hi = a[a < 1.8], a[a > 2.8]
    axes[0].plot(lo, 1.2 * lo, "k--", label="Lube et al. (2005)")
    axes[0].plot(hi, 1.9 * hi ** (2 / 3), "k--")
    axes[1].plot(a, [lube_height(x) for x in a], "k--", label="Lube et al. (2005)")
    for ax, lab in zip(axes, ["run-out (L_f - W) / W", "final height H_f / W"]):
        ax.set_xlabel("aspect ratio a = H / W")
        ax.set_ylabel(lab)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(aspect, [f"{x:g}" for x in aspect], minor=False)
        ax.set_xticks([], minor=True)
        ax.legend(fontsize=8)
    fig.suptitle(f"column collapse, phi = {PHI:g} deg, floor mu = {MU:g}, W = {W * 1e3:g} mm")
    fig.tight_layout()
    fig.savefig(exp.path("runout.png"), dpi=110)
    plt.close(fig)


def main():
    def extra(p):
        p.add_argument("--aspect", type=float, nargs="+", default=None, help="aspect ratios a = H / W")
        p.add_argument("--cells", type=float, nargs="+", default=None,
                       help="meshes as cells per column width, dx = W / N (default 8 12.5 16)")

    exp = start(__file__, __doc__, extra)
    aspect = tuple(exp.args.aspect or ((1.0, 2.0) if exp.quick else (0.5, 1.0, 2.0, 4.0)))
    cells = exp.args.cells or ((5, 8) if exp.quick else (8, 12.5, 16))
    dxs = tuple(W / n for n in sorted(cells))
    rows = [collapse(exp, a, dx) for a in aspect for dx in dxs]
    print(f"{'a':>4} {'dx[mm]':>6} {'runout':>7} {'Lube':>5} {'height':>6} {'Lube':>5} {'v_end/v_peak':>12}")
    for r in rows:
        lr = r["lube_runout_rel"]
        print(f"{r['a']:4g} {r['dx_m'] * 1e3:6.2f} {r['runout_rel']:7.2f} {lr if lr else float('nan'):5.2f} "
              f"{r['height_rel']:6.2f} {r['lube_height_rel']:5.2f} {r['max_speed_end_over_peak']:12.3f}")
    fine, finer = dxs[-2], dxs[-1]
    change = {}
    for a in aspect:
        r1 = next(r for r in rows if r["a"] == a and r["dx_m"] == fine)
        r2 = next(r for r in rows if r["a"] == a and r["dx_m"] == finer)
        change[f"{a:g}"] = {"runout": r2["runout_rel"] / r1["runout_rel"] - 1,
                            "height": r2["height_rel"] / r1["height_rel"] - 1}
        d = change[f"{a:g}"]
        print(f"a = {a:g}: {fine * 1e3:g} -> {finer * 1e3:g} mm: run-out {100 * d['runout']:+.0f} %, "
              f"height {100 * d['height']:+.0f} %")
    figure(exp, rows, aspect)
    exp.finish({"rows": rows, "finest_two_change": change, "phi_deg": PHI, "mu": MU, "W_m": W,
                "threshold_m": THRESHOLD})


if __name__ == "__main__":
    main()
