"""C1b: fit the shear-diffusion coefficient chi of the prescribed rolling drum to the DEM
mixing curve of shared/dem/drum40, at dx = 2 mm and 1 mm.

Target: M_aroundP_5mm(t) of drum40_mixing_extra.csv (LIGGGHTS, 2136 spheres of 2 mm, two
colours split at x = 0 after one steady revolution). The continuum M is sampled the same way
(experiments/common.py: dem_mixing_index): red fraction on 5 mm square bins with edges on
multiples of 5 mm, bins at least 25 % full, sigma about the global red fraction P, unweighted
over the bins, M = 1 - sigma / sigma(t0). The drum is the C1 one (D = 0.07 m, fill 40 %,
15 rpm, 29 deg, layer 9.5 mm, d_p = 2 mm, effects diffusion + convection); chi is fitted by
jaxgran.fit.calibrate (forward mode, Adam with step 0.2 in the unconstrained variable, chi bounded
to (0, 1) through a sigmoid, start 0.1).

Reported per mesh: fitted chi, RMSE of M(t) against the DEM, iterations, wall time; the
convection-only curve (chi = 0, the remap's numerical diffusion alone) against the DEM at 1, 2
and 3 revolutions, and the loss at a few chi values (so whether the best chi is inside the
range or at its lower bound is seen directly, not only from where the optimiser stopped).

Run:  python experiments/c1b_fit_chi_to_dem.py [--quick] [--out DIR]
Writes DIR/c1b/result.json, fit.png (fitted and convection-only curves over the DEM curve)
and loss.png; set JAXGRAN_SHARED to the shared/ folder if it is not beside the repository.
"""

from __future__ import annotations

import math

import numpy as np
import optax
from common import PRECISION, dem_csv, dem_mixing_index_5mm, log, start

import jaxgran as jg
from jaxgran.io import plot

PERIOD = 4.0  # one revolution at 15 rpm [s]
BASE = jg.Params(fill=0.4, rpm=15.0, repose=29.0, layer_depth=9.5e-3, d_p=2e-3, chi=0.1)
BOUNDS = {"chi": (0.0, 1.0)}
SAVE = 0.05  # the DEM's output interval [s]
PROBE_CHIS = (0.01, 0.05, 0.1, 0.3)
LEARNING_RATE = 0.2  # larger than calibrate's default 0.05: chi has a decade or two to travel


def at_revolutions(t, y, t_end):
    return {str(n): float(np.interp(n * PERIOD, t, y)) for n in (1, 2, 3) if n * PERIOD <= t_end + 1e-9}


def rmse(t, y, t_ref, y_ref) -> float:
    return float(np.sqrt(np.mean((np.interp(t_ref, t, y) - y_ref) ** 2)))


def main():
    exp = start(__file__, __doc__)
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    if dem is None:
        raise SystemExit("c1b needs shared/dem/drum40 (set JAXGRAN_SHARED)")
    dxs = (2e-3,) if exp.quick else (2e-3, 1e-3)
    t_end = 4.0 if exp.quick else 12.0
    steps = {2e-3: 20 if exp.quick else 40, 1e-3: 30}
    keep = dem["t_since_colour_s"] <= t_end + 1e-9
    t_dem, M_dem = dem["t_since_colour_s"][keep], dem["M_aroundP_5mm"][keep]
    target = jg.Target(dem_mixing_index_5mm, t_dem, M_dem)

    table, curves = {}, {}
    for dx in dxs:
        mm = f"{1e3 * dx:g}mm"
        scene = jg.scenes.prescribed_drum(
            dx=dx, effects=("diffusion", "convection"), dt=0.01, precision=PRECISION
        )
        fit = jg.calibrate(
            scene,
            BASE,
            target,
            fit=("chi",),
            steps=steps[dx],
            bounds=BOUNDS,
            optimizer=optax.adam(LEARNING_RATE),
            t_end=t_end,
            save_every=SAVE,
        )
        t, M_fit = fit.curves[0]
        log(
            f"[c1b] dx {mm}: chi {BASE.chi:g} -> {fit.params.chi:.4g} in {fit.iterations} steps, "
            f"loss {fit.loss[0]:.4g} -> {fit.loss[-1]:.4g}, {fit.wall_s:.1f} s"
        )
        conv_scene = jg.scenes.prescribed_drum(dx=dx, effects=("convection",), dt=0.01, precision=PRECISION)
        conv = exp.simulate(f"chi=0 dx={mm}", conv_scene, BASE, t_end, SAVE)
        M_conv5 = np.asarray(dem_mixing_index_5mm(conv))
        M_conv_all = np.asarray(jg.metrics.mixing_index(conv))
        probes = {"0 (convection only)": rmse(t, M_conv5, t_dem, M_dem)}
        for chi in PROBE_CHIS:
            traj = exp.simulate(f"chi={chi:g} dx={mm}", scene, BASE.replace(chi=chi), t_end, SAVE)
            probes[f"{chi:g}"] = rmse(t, np.asarray(dem_mixing_index_5mm(traj)), t_dem, M_dem)
        chi_fit = float(fit.params.chi)
        probe_rmse = [probes[k] for k in probes]  # chi = 0, then PROBE_CHIS ascending
        table[mm] = {
            "dx": dx,
            "chi_start": BASE.chi,
            "chi_fit": chi_fit,
            # the optimiser walks chi down at every step, and the loss rises with chi from
            # chi = 0 on: the best chi in [0, 1) is the lower bound
            "chi_decreased_every_step": bool(np.all(np.diff(fit.history["chi"]) < 0)),
            "loss_rises_with_chi_from_0": bool(np.all(np.diff(probe_rmse) > 0)),
            "rmse_fit": math.sqrt(float(fit.loss[-1])),
            "rmse_start": math.sqrt(float(fit.loss[0])),
            "rmse_convection_only": probes["0 (convection only)"],
            "rmse_at_chi": probes,
            "iterations": fit.iterations,
            "wall_s": fit.wall_s,
            "mode": fit.mode,
            "M5_fit_at_rev": at_revolutions(t, M_fit, t_end),
            "M5_convection_only_at_rev": at_revolutions(t, M_conv5, t_end),
            "M_all_cells_convection_only_at_rev": at_revolutions(t, M_conv_all, t_end),
            "chi_history": fit.history["chi"],
            "loss_history": fit.loss,
        }
        curves[f"fit chi={chi_fit:.3g}, dx={mm}"] = (t, M_fit)
        curves[f"chi=0 (convection only), dx={mm}"] = (t, M_conv5)

    dem_at_rev = at_revolutions(t_dem, M_dem, t_end)
    reference = ("DEM drum40 (M around P, 5 mm)", t_dem, M_dem)
    plot.index_curves(
        exp.path("fit.png"),
        curves,
        reference=reference,
        ylabel="M around P, 5 mm bins",
        title="C1b: chi fitted to DEM drum40 (prescribed drum)",
    )
    plot.index_curves(
        exp.path("loss.png"),
        {mm: (np.arange(len(r["loss_history"])), r["loss_history"]) for mm, r in table.items()},
        xlabel="iteration",
        ylabel="loss (mean squared error of M)",
        logy=True,
        title="C1b: calibration loss",
    )

    print(
        f"{'mesh':>6} {'chi fit':>9} {'RMSE fit':>9} {'RMSE chi=0':>10} {'iters':>6} {'wall s':>7}"
        f"  M5 at 1/2/3 rev: fit | convection only | DEM"
    )
    for mm, r in table.items():
        fmt = lambda d: "/".join(f"{v:.2f}" for v in d.values())  # noqa: E731
        print(
            f"{mm:>6} {r['chi_fit']:9.3g} {r['rmse_fit']:9.4f} {r['rmse_convection_only']:10.4f} "
            f"{r['iterations']:6d} {r['wall_s']:7.1f}  {fmt(r['M5_fit_at_rev'])} | "
            f"{fmt(r['M5_convection_only_at_rev'])} | {fmt(dem_at_rev)}"
        )
    exp.finish(
        {
            "t_end": t_end,
            "save_every": SAVE,
            "bounds": BOUNDS,
            "base": BASE.to_dict(),
            "dem_M5_at_rev": dem_at_rev,
            "table": table,
        }
    )


if __name__ == "__main__":
    main()
