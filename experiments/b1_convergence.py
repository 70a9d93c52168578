"""B1 convergence: the flow solver's drum40 in mesh (dx) and stiffness (E), Mohr-Coulomb and mu(I).

Issue 11's convergence study. Every row is the drum40 set-up (D = 0.07 m, 40 % fill, 15 rpm,
wall friction 0.3, bulk density 930 kg/m^3, float64), spun up from a level bed at rest for
``--revs`` revolutions and measured over the last half revolution as the DEM README defines it
(experiments/b1_fidelity_probe.py, function ``probe``): dynamic angle, flowing-layer thickness,
top downslope speed, bed rotation ratio near the wall, and the RMS difference of the mean
velocity against the DEM's 2.5 mm field (relative to the DEM's RMS speed). Material parameters
are fixed, not fitted: Mohr-Coulomb phi = 25 deg; mu(I) with the glass beads of Jop et al.
(2006) (the Params defaults mu_s = 0.382, mu_2 = 0.643, I_0 = 0.279, d_p = 2 mm,
rho_s = 1500 kg/m^3). DEM drum40: 29.0 deg, 9.9 mm, 0.185 m/s, 0.97.

Rows are appended to OUT/b1_convergence/rows.jsonl as each run ends, and a row already there
(same dx, E, material, revs) is not run again: a killed study resumes where it stopped, and a
later call with other --dx / --E adds rows; the table shows every stored row.
Target (issue 11): from dx 3.5 -> 2 mm and E 1e5 -> 1e6 the angle moves <= 1 deg, the layer
and the top speed <= 15 %; the script prints these moves per material.

Run:  python experiments/b1_convergence.py [--quick] [--out DIR] [--dx ...] [--E ...]
          [--materials mohr_coulomb mu_i] [--revs 2]
Full: dx 5, 3.5, 2.5, 2 mm x E 1e5, 1e6 x both materials, plus E 3e6 at 5 mm (~1 h on two
cores); the finer rows: --dx 1.5e-3 --E 1e5 --E-coarsest --materials mu_i mohr_coulomb
(~20 min).
--quick: dx 5 mm, E 1e5, Mohr-Coulomb, 1 revolution (~20 s).
Writes rows.jsonl, fields/*.npz (each row's mean fields), result.json, convergence.png and
profiles.png; prints a table and, last, one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from b1_drum import dem_surface_reference  # noqa: E402
from b1_fidelity_probe import print_dem_reference, run  # noqa: E402  (switches on x64)
from common import log, plain, shared_dir  # noqa: E402

DEM = {"angle_deg": 29.0, "layer_m": 0.00987, "u_top_m_s": 0.185, "bed_rotation_ratio": 0.97}
PHI = 25.0
MU_WALL = 0.3


def plan(dxs, Es, materials, extra_E_coarsest):
    """(dx, E, material) of every row, cheapest first within each E so partial studies inform."""
    rows = [(dx, E, m) for E in Es for m in materials for dx in sorted(dxs, reverse=True)]
    coarsest = max(dxs)
    rows += [(coarsest, E, m) for E in extra_E_coarsest for m in materials]
    return rows


def key(dx, E, material, revs):
    return (round(dx * 1e4), round(E), material, revs)


def moves(rows, material):
    """Relative (layer, top speed) and absolute (angle) moves from 3.5 -> 2 mm (issue 11's
    target) and 2 -> 1.5 mm at E 1e5 and 1e6, and from E 1e5 -> 1e6 at each dx, where both
    rows exist."""
    by = {(round(r["dx_m"] * 1e4), round(r["E_Pa"])): r for r in rows if r["material"] == material}
    out = {}

    def move(a, b):
        return {"angle_deg": b["angle_deg"] - a["angle_deg"],
                "layer_rel": b["layer_m"] / a["layer_m"] - 1,
                "u_top_rel": b["u_top_m_s"] / a["u_top_m_s"] - 1}

    for E in (100000, 1000000):
        if (35, E) in by and (20, E) in by:
            out[f"dx 3.5->2 mm at E {E:.0e}"] = move(by[(35, E)], by[(20, E)])
        if (20, E) in by and (15, E) in by:
            out[f"dx 2->1.5 mm at E {E:.0e}"] = move(by[(20, E)], by[(15, E)])
    for dx in sorted({k[0] for k in by}, reverse=True):
        if (dx, 100000) in by and (dx, 1000000) in by:
            out[f"E 1e5->1e6 at dx {dx / 10:g} mm"] = move(by[(dx, 100000)], by[(dx, 1000000)])
    return out


def figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    quantities = [("angle_deg", "dynamic angle [deg]", 1.0), ("layer_m", "flowing layer [mm]", 1e3),
                  ("u_top_m_s", "top downslope speed [m/s]", 1.0),
                  ("vel_rms_rel", "RMS velocity difference / DEM RMS speed [-]", 1.0)]
    for material, marker in (("mohr_coulomb", "o"), ("mu_i", "s"), ("nonlocal", "^")):
        for E, colour in ((1e5, "C0"), (1e6, "C1"), (3e6, "C2")):
            sel = sorted((r for r in rows if r["material"] == material and r["E_Pa"] == E),
                         key=lambda r: r["dx_m"])
            if not sel:
                continue
            for ax, (q, _, scale) in zip(axes, quantities):
                ax.plot([r["dx_m"] * 1e3 for r in sel], [(r[q] or np.nan) * scale for r in sel],
                        marker=marker, color=colour, label=f"{material}, E = {E:.0e} Pa")
    for ax, (q, label, scale) in zip(axes, quantities):
        if q in DEM:
            ax.axhline(DEM[q] * scale, color="k", ls="--", lw=1, label="DEM drum40")
        ax.set_xlabel("dx [mm]")
        ax.set_ylabel(label)
        ax.invert_xaxis()
    axes[0].legend(fontsize=7)
    fig.suptitle("drum40 set-up: convergence in mesh and stiffness (phi 25 deg MC; Jop mu(I))")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def profile_figure(rows, path):
    """The binned downslope profiles (bins counted by the DEM's floor) of every E = 1e5 row,
    one panel per material, beside drum40's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from b1_drum import DEM_MIN_FILL

    dem = dem_surface_reference()
    materials = [m for m in ("mohr_coulomb", "mu_i", "nonlocal") if any(r["material"] == m for r in rows)]
    fig, axes = plt.subplots(1, len(materials), figsize=(5 * len(materials), 4.5), sharey=True, squeeze=False)
    for ax, material in zip(axes[0], materials):
        sel = [r for r in rows if r["material"] == material and r["E_Pa"] == 1e5 and "profile" in r]
        for r in sorted(sel, key=lambda r: -r["dx_m"]):
            p = r["profile"]
            ok = np.asarray(p["fill"]) >= DEM_MIN_FILL
            ax.plot(np.asarray(p["u_down_m_s"], float)[ok], np.asarray(p["depth_m"])[ok] * 1e3, marker=".",
                    label=f"dx {r['dx_m'] * 1e3:g} mm")
        if dem is not None:
            d = np.load(shared_dir() / "dem" / "drum40" / "drum40_flow.npz")
            ok = d["layer_count_normal"] >= 20
            ax.plot(d["layer_u_down_normal"][ok], d["layer_depth_normal"][ok] * 1e3, "k--",
                    label="DEM drum40")
            # solid-body rotation (15 rpm) on the DEM's normal: the axis lies h above its surface line
            h = abs(float(d["surface_intercept"])) / math.hypot(1.0, float(d["surface_slope"]))
            z = np.linspace(0.0, 0.03, 7)
            ax.plot(-2 * math.pi * 15.0 / 60 * (z + h), z * 1e3, color="0.6", lw=1,
                    label="solid-body rotation")
        ax.axvline(0, color="k", lw=0.5)
        ax.set(xlabel="mean downslope velocity [m/s]", title=f"{material}, E = 1e5 Pa", ylim=(30, -4))
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("depth below the surface, on the normal through the axis [mm]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="dx 5 mm, E 1e5, Mohr-Coulomb, 1 revolution")
    ap.add_argument("--out", type=Path, default=Path("out"), help="output root (default out/)")
    ap.add_argument("--dx", type=float, nargs="+", default=[5e-3, 3.5e-3, 2.5e-3, 2e-3],
                    help="cell sizes [m]")
    ap.add_argument("--E", type=float, nargs="+", default=[1e5, 1e6], help="Young's moduli [Pa]")
    ap.add_argument("--E-coarsest", type=float, nargs="*", default=[3e6],
                    help="further moduli at the coarsest dx only [Pa]")
    ap.add_argument("--materials", nargs="+", default=["mohr_coulomb", "mu_i"])
    ap.add_argument("--revs", type=float, default=2.0, help="revolutions per run (from rest)")
    a = ap.parse_args(argv)
    if a.quick:
        a.dx, a.E, a.E_coarsest, a.materials, a.revs = [5e-3], [1e5], [], ["mohr_coulomb"], 1.0
    folder = a.out / ("b1_convergence_quick" if a.quick else "b1_convergence")
    folder.mkdir(parents=True, exist_ok=True)
    store = folder / "rows.jsonl"
    rows = [json.loads(line) for line in store.read_text().splitlines()] if store.is_file() else []
    done = {key(r["dx_m"], r["E_Pa"], r["material"], r["revs"]) for r in rows}
    todo = plan(a.dx, a.E, a.materials, a.E_coarsest)
    for i, (dx, E, material) in enumerate(todo):
        if key(dx, E, material, a.revs) in done:
            continue
        log(f"[b1_convergence] {i + 1}/{len(todo)}: dx {dx * 1e3:g} mm, E {E:.0e} Pa, {material}")
        r, fm = run(dx, E, a.revs, PHI, MU_WALL, material=material)
        fields = folder / "fields"
        fields.mkdir(exist_ok=True)
        np.savez(fields / f"{material}_dx{dx * 1e3:g}mm_E{E:.0e}_revs{a.revs:g}.npz",
                 **{k: fm[k] for k in ("vel", "nodal_m", "evf", "angles_deg")})
        r["vel_rms_rel"] = (r["vel_rms_m_s"] / r["dem_rms_speed_m_s"]) if r.get("vel_rms_m_s") else None
        with store.open("a") as f:
            f.write(json.dumps(plain(r)) + "\n")
        rows.append(plain(r))
        done.add(key(dx, E, material, a.revs))
    rows = [r for r in rows if r["revs"] == a.revs]  # every row stored so far (other --dx runs too)
    rows.sort(key=lambda r: (r["material"], r["E_Pa"], -r["dx_m"]))
    print_dem_reference()
    print(f"{'material':>12} {'dx[mm]':>6} {'E[Pa]':>7} {'angle':>6} {'layer[mm]':>9} {'u_top':>6} "
          f"{'bed_ratio':>9} {'v_rms/DEM':>9} {'wall[s]':>7}   (DEM: 29.0, 9.9, 0.185, 0.97)")
    for r in rows:
        print(f"{r['material']:>12} {r['dx_m'] * 1e3:6.1f} {r['E_Pa']:7.0e} {r['angle_deg']:6.1f} "
              f"{r['layer_m'] * 1e3:9.1f} {r['u_top_m_s']:6.3f} {r['bed_rotation_ratio']:9.2f} "
              f"{(r['vel_rms_rel'] or float('nan')):9.2f} {r['wall_s']:7.0f}")
    summary = {m: moves(rows, m) for m in a.materials}
    for m, mv in summary.items():
        for label, d in mv.items():
            print(f"{m:>12}  {label}: angle {d['angle_deg']:+.1f} deg, layer {100 * d['layer_rel']:+.0f} %, "
                  f"top speed {100 * d['u_top_rel']:+.0f} %")
    figure(rows, folder / "convergence.png")
    profile_figure(rows, folder / "profiles.png")
    result = plain({"id": "b1_convergence", "quick": a.quick, "phi_deg": PHI, "mu_wall": MU_WALL,
                    "revs": a.revs, "dem": DEM, "rows": rows, "moves": summary})
    (folder / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
