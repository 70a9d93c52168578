"""C1: mixing of two colours in a prescribed rolling drum, mesh by mesh, with and without
shear diffusion, against the DEM reference drum40.

Shows: the mixing index M(t) of a drum (D = 0.07 m, fill 40 %, 15 rpm, 29 deg, flowing layer
9.5 mm, d_p = 2 mm) coloured left/right, for chi = 0 (convection only: all the mixing is
numerical, so M depends on the mesh), chi = 0.1 and chi = 0.5, on three meshes; the table of
M after 1, 2 and 3 revolutions, the rate k of a fit M0 + N0 exp(-k t), and the spread of the
final M across meshes per chi (reported as measured). M is also sampled as the DEM does: the
red fraction on 5 mm square bins (edges on multiples of 5 mm, bins at least 25 % full),
sigma about the global red fraction, M = 1 - sigma / sigma(t0), next to M_aroundP_5mm of
shared/dem/drum40. The diffusive length L_d = sqrt(D_mid L / v_mid) at the chord centre says
which meshes can resolve the diffusion (dx < L_d / 3).

Run:  python experiments/c1_prescribed_drum.py [--quick] [--out DIR]
Writes DIR/c1/result.json, mixing.png, mixing_5mm.png, snapshots.png and one HDF5 run;
set JAXGRAN_SHARED to the shared/ folder if it is not beside the repository.
"""

from __future__ import annotations

import math

import numpy as np
from common import PRECISION, dem_csv, start

import jaxgran as jg
from jaxgran import metrics
from jaxgran.io import plot
from jaxgran.setup.prescribed import segment_angle

CHIS = (0.0, 0.1, 0.5)
BIN = 5e-3  # DEM sampling cell [m]
PERIOD = 4.0  # one revolution at 15 rpm [s]
BASE = jg.Params(fill=0.4, rpm=15.0, repose=29.0, layer_depth=9.5e-3, d_p=2e-3)


def diffusive_length(params) -> dict:
    """L_d = sqrt(D_mid L / v_mid) at the chord centre of the prescribed layer: L the half
    chord, delta0 the layer depth there, Q = omega (R^2 - (h_s - delta0)^2) / 2 its flux,
    v_mid = Q / delta0 the layer-mean speed, D_mid = chi (2 Q / delta0^2) d_p^2."""
    R = 0.035
    theta = float(segment_angle(params.fill))
    L, h_s, delta = R * math.sin(theta / 2), -R * math.cos(theta / 2), params.layer_depth
    Q = 0.5 * params.omega * (R**2 - (h_s - delta) ** 2)
    v_mid, gamma_mid = Q / delta, 2 * Q / delta**2
    D_mid = params.chi * gamma_mid * params.d_p**2
    L_d = math.sqrt(D_mid * L / v_mid)
    return {"half_chord": L, "v_mid": v_mid, "gamma_dot_mid": gamma_mid, "D_mid": D_mid,
            "L_d": L_d, "dx_max": L_d / 3}


def dem_like_index(traj):
    """M around P on BIN-sized square bins (unweighted over bins at least 25 % full)."""
    c, evf = traj.conc[:, 0], traj.evf
    c_bin, occupied = metrics.coarse_grain(c, evf, traj.scene.grid, BIN)
    P = float(np.sum(evf[0] * c[0]) / np.sum(evf[0]))
    sigma = np.asarray(metrics.weighted_std(c_bin, occupied, 1, around=P))
    return 1.0 - sigma / sigma[0], P


def at_revolutions(t, M, t_end):
    return {f"{n}": float(M[int(np.argmin(np.abs(t - n * PERIOD)))]) if n * PERIOD <= t_end + 1e-9
            else None for n in (1, 2, 3)}


def main():
    exp = start(__file__, __doc__)
    dxs = (2e-3, 3.5e-3) if exp.quick else (1e-3, 2e-3, 3.5e-3)
    t_end = 4.0 if exp.quick else 12.0
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    table, curves, curves_5mm, snapshot = {}, {}, {}, None
    for chi in CHIS:
        params = BASE.replace(chi=chi)
        effects = ("diffusion", "convection") if chi > 0 else ("convection",)
        for dx in dxs:
            scene = jg.scenes.prescribed_drum(dx=dx, effects=effects, dt=0.01,
                                              precision=PRECISION)
            show = chi == 0.1 and dx == dxs[0]
            label = f"chi={chi:g} dx={1e3 * dx:g}mm"
            traj = exp.simulate(label, scene, params, t_end, 0.1,
                                h5="drum_chi0.1_finest.h5" if show else None)
            t = np.asarray(traj.t)
            M = np.asarray(metrics.mixing_index(traj))
            M5, P = dem_like_index(traj)
            M0, N0, k = metrics.fit_mixing_rate(t, M)
            row = {"chi": chi, "dx": dx, "M_at_rev": at_revolutions(t, M, t_end),
                   "M5_at_rev": at_revolutions(t, M5, t_end), "M_final": M[-1],
                   "M5_final": M5[-1], "fit": {"M0": M0, "N0": N0, "k": k}, "P": P}
            if dem is not None:
                ref = np.interp(dem["t_since_colour_s"], t, M5)
                keep = dem["t_since_colour_s"] <= t_end + 1e-9
                row["rms_vs_dem_5mm"] = float(np.sqrt(np.mean(
                    (ref[keep] - dem["M_aroundP_5mm"][keep]) ** 2)))
            table[label] = row
            curves[label] = (t, M)
            curves_5mm[label] = (t, M5)
            if show:
                snapshot = traj
    spread = {}
    for chi in CHIS:
        rows = [r for r in table.values() if r["chi"] == chi]
        ptp = lambda key: float(np.ptp([r[key] for r in rows]))  # noqa: E731
        spread[f"{chi:g}"] = {"M_final": ptp("M_final"), "M5_final": ptp("M5_final"),
                              "M_at_rev": {n: float(np.ptp([r["M_at_rev"][n] for r in rows]))
                                           for n in rows[0]["M_at_rev"]
                                           if rows[0]["M_at_rev"][n] is not None}}
    lengths = {f"{chi:g}": diffusive_length(BASE.replace(chi=chi)) for chi in CHIS if chi > 0}

    plot.index_curves(exp.path("mixing.png"), curves, ylabel="M = 1 - sigma / sigma_max",
                      title="C1 prescribed drum: mixing index (all cells, evf-weighted)")
    reference = None
    if dem is not None:
        reference = ("DEM drum40, M_aroundP_5mm", dem["t_since_colour_s"], dem["M_aroundP_5mm"])
    plot.index_curves(exp.path("mixing_5mm.png"), curves_5mm, reference=reference,
                      ylabel="M around P, 5 mm bins",
                      title="C1 prescribed drum vs DEM drum40 (5 mm bins, around P)")
    plot.concentration_snapshots(exp.path("snapshots.png"), snapshot)

    print(f"{'run':>20} {'M 1rev':>7} {'M 2rev':>7} {'M 3rev':>7} {'k [1/s]':>8} "
          f"{'M5 1rev':>8} {'M5 2rev':>8} {'M5 3rev':>8}")
    fmt = lambda v: f"{v:7.4f}" if v is not None else f"{'-':>7}"  # noqa: E731
    for label, r in table.items():
        print(f"{label:>20} " + " ".join(fmt(v) for v in r["M_at_rev"].values())
              + f" {r['fit']['k']:8.4f} " + " ".join(" " + fmt(v) for v in r["M5_at_rev"].values()))
    for chi, s in spread.items():
        ld = lengths.get(chi)
        extra = (f"  L_d = {1e3 * ld['L_d']:.2f} mm (dx < {1e3 * ld['dx_max']:.2f} mm resolves it)"
                 if ld else "")
        by_rev = ", ".join(f"{v:.4f}" for v in s["M_at_rev"].values())
        print(f"chi {chi}: spread of M across meshes after 1.. revolutions {by_rev}; final "
              f"{s['M_final']:.4f} (5 mm bins {s['M5_final']:.4f}){extra}")
    if dem is not None:
        print("DEM M_aroundP_5mm at 1, 2, 3 rev:",
              [round(float(np.interp(n * PERIOD, dem["t_since_colour_s"], dem["M_aroundP_5mm"])),
                     4) for n in (1, 2, 3)])
    exp.finish({"t_end": t_end, "dx": list(dxs), "chi": list(CHIS), "table": table,
                "k": {label: r["fit"]["k"] for label, r in table.items()},
                "mesh_spread": spread, "diffusive_length": lengths,
                "dem_found": dem is not None})


if __name__ == "__main__":
    main()
