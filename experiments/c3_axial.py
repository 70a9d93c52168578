"""C3: axial mixing of a long drum the cheap way, from the cross-section flow.

Shows: the calibrated flow of experiments/calibrated_params.json (mu(I), dx = d_p = 2 mm, E = 1e5
Pa; D = 0.07 m, d_p = 2 mm, chi as fitted on drum40) turned one revolution from rest and frozen
as its mean over the next half revolution (predict_drum.frozen), at 7.5, 15 and 30 rpm with fill
0.4 and at fill 0.3 and 0.5 with 15 rpm. For each: the bed-mean shear rate of the cross-section
(jaxgran.analysis.axial.axial_shear_rate), so D_ax = chi gamma_ax d_p^2, split into the flowing
layer's D_F and its share V_F / V (layer_share: cells above 1/10 of the largest shear rate);
then the 1D axial problem (jg.scenes.axial_drum, L = 0.4 m, dx = 1 mm, float64) from a colour
step at the middle over 120 s, against the erfc answer (largest difference) and with D read
back from the profile. The full 3D check on a short drum: c3b_axial_3d.py.

Run:  python experiments/c3_axial.py [--quick] [--out DIR]
(--quick: 15 rpm, fill 0.4 only, on a 5 mm flow mesh: a smoke test, not the calibrated setting.)
Writes DIR/c3/result.json, d_ax.png (D_ax against speed and fill) and profile.png.
"""

from __future__ import annotations

import json

import numpy as np
from common import PRECISION, log, start
from predict_drum import CALIBRATION, frozen

import jaxgran as jg
from jaxgran.analysis import axial

DIAMETER, T_AXIAL, LENGTH, DX_AXIAL = 0.07, 120.0, 0.4, 1e-3  # [m], [s], [m], [m]


def axial_case(flow, params) -> dict:
    """The cross-section's D_ax and its split, and the 1D axial run it drives."""
    g_ax = float(axial.axial_shear_rate(flow.gamma_dot, flow.evf))
    g_f, share = axial.layer_share(flow.gamma_dot, flow.evf)
    d2 = params.chi * params.d_p**2
    scene = jg.scenes.axial_drum(length=LENGTH, dx=DX_AXIAL, dt=0.05, precision=PRECISION)
    traj = jg.simulate(scene, params.replace(shear_rate=g_ax), T_AXIAL, T_AXIAL / 4, progress=False)
    z = np.asarray(scene.grid.axis_coords(0, "cell"))
    c = np.asarray(traj.conc[-1][0])
    exact = np.asarray(axial.step_profile(z, T_AXIAL, d2 * g_ax))
    return {"gamma_ax_1_s": g_ax, "D_ax_m2_s": d2 * g_ax, "gamma_layer_1_s": g_f, "layer_share": share,
            "D_F_m2_s": d2 * g_f, "D_F_VF_over_V_m2_s": d2 * g_f * share,
            "erfc_max_diff": float(np.abs(c - exact).max()),
            "D_read_back_m2_s": axial.profile_diffusivity(c, DX_AXIAL, T_AXIAL),
            "profile": {"z_m": z, "c": c, "erfc": exact}}


def main():
    exp = start(__file__, __doc__)
    cal = json.loads(CALIBRATION.read_text())
    params = jg.Params(**cal["params"])
    numerical = dict(cal["numerical"], dx_per_d_p=2.5) if exp.quick else cal["numerical"]
    cases = [(15.0, 0.4)] if exp.quick else [(7.5, 0.4), (15.0, 0.4), (30.0, 0.4), (15.0, 0.3), (15.0, 0.5)]
    rows = []
    for rpm, fill in cases:
        log(f"[c3] flow at {rpm:g} rpm, fill {fill:g}")
        flow, period = frozen(DIAMETER, fill, rpm, params, numerical)
        rows.append({"rpm": rpm, "fill": fill, **axial_case(flow, params)})
    print(f"{'rpm':>5} {'fill':>5} {'gamma_ax':>9} {'D_ax':>10} {'gamma_F':>8} {'V_F/V':>6} "
          f"{'D_F V_F/V':>10} {'erfc diff':>9} {'D back/D':>8}   [1/s, m^2/s]")
    for r in rows:
        print(f"{r['rpm']:5g} {r['fill']:5g} {r['gamma_ax_1_s']:9.3f} {r['D_ax_m2_s']:10.3e} "
              f"{r['gamma_layer_1_s']:8.2f} {r['layer_share']:6.3f} {r['D_F_VF_over_V_m2_s']:10.3e} "
              f"{r['erfc_max_diff']:9.1e} {r['D_read_back_m2_s'] / r['D_ax_m2_s']:8.5f}")
    figures(exp, rows)
    exp.finish({"chi": params.chi, "d_p_m": params.d_p, "numerical": numerical, "t_axial_s": T_AXIAL,
                "rows": rows})


def figures(exp, rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    speed = sorted((r for r in rows if r["fill"] == 0.4), key=lambda r: r["rpm"])
    fills = sorted((r for r in rows if r["rpm"] == 15.0), key=lambda r: r["fill"])
    for ax, sel, key, label in ((axs[0], speed, "rpm", "speed [rpm] (fill 0.4)"),
                                (axs[1], fills, "fill", "fill [-] (15 rpm)")):
        x = [r[key] for r in sel]
        ax.plot(x, [r["D_ax_m2_s"] for r in sel], "o-", label="D_ax = chi gamma_ax d_p^2")
        ax.plot(x, [r["D_F_m2_s"] for r in sel], "s--", label="D_F (flowing layer)")
        ax.set(xlabel=label, ylabel="diffusivity [m^2/s]", yscale="log")
        ax.legend(fontsize=8)
    fig.suptitle("C3: axial diffusivity of the calibrated drum flow")
    fig.tight_layout()
    fig.savefig(exp.path("d_ax.png"), dpi=110)
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in speed:
        p = r["profile"]
        ax.plot(np.asarray(p["z_m"]) * 1e3, p["c"], label=f"{r['rpm']:g} rpm")
        ax.plot(np.asarray(p["z_m"]) * 1e3, p["erfc"], "k:", lw=1)
    ax.set(xlabel="axial position z [mm]", ylabel="cross-section mean colour c [-]",
           title=f"axial profiles after {T_AXIAL:g} s (dotted: erfc)", xlim=(-60, 60))
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(exp.path("profile.png"), dpi=110)


if __name__ == "__main__":
    main()
