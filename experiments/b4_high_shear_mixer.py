"""B4: a Mipro-like high-shear mixer with three raked, bevelled blades, in 3D with the flow solver.

Shows: VALIDATION.md's B4 vessel (0.15 m, bed 0.02 m, bulk density 432 kg/m^3, phi = 17 deg,
rake 45 deg, mesh 5 mm) stirred by three blades (20 mm high, 10 mm thick, bevel 45 deg, 5 mm
above the floor, 5 mm from the wall; VALIDATION.md does not give the blade size: our choice)
on a 16 mm shaft at 50, 100 and 200 rpm (``--rpm`` to change; 20-300 in VALIDATION.md), mu =
0.3, psi = 0.1 deg, the stiffness scaled to E = 1e5 Pa, from rest for one revolution each
(``jg.scenes.bladed_mixer``). Per speed:

* the bed profile: the surface height (each column's sum of evf dx) averaged over the azimuth
  in 5 mm radial bins, over the last quarter revolution (the bed climbing the wall as the
  speed rises);
* the PDFs of the speed and of the stress invariants (pressure p = -tr(sigma) / 3 and von Mises
  stress) of the full cells (evf > 0.5) at the last save;
* the torque on the rotor about +z against time, and its mean over the last quarter revolution;
* the wall velocity profile: the tangential velocity of the full cells next to the wall (R - 1.5
  dx < r < R) against height, azimuthally averaged at the last save.

Run:  python experiments/b4_high_shear_mixer.py [--quick] [--out DIR] [--rpm R [R ...]]
Writes DIR/b4/result.json, b4_high_shear_mixer.png and one HDF5 run per speed (float32).
--quick: 100 rpm, a tenth of a revolution.
"""

from __future__ import annotations

import numpy as np
from b3_bladed_mixer import cell_velocity  # the 3D cell mean of the nodal velocity
from common import log, start

import jaxgran as jg
from jaxgran.io.export import stress_invariants

DIAMETER, SHAFT, FILL = 0.15, 0.016, 0.02  # [m]
BLADES = dict(blades=3, blade_height=0.02, blade_thickness=0.01, rake_deg=45.0, bevel_deg=45.0,
              bottom_gap=0.005, tip_gap=0.005)
RPMS = (50.0, 100.0, 200.0)
SAVES_PER_REV = 24
PDF_BINS = 40


def flags(parser):
    parser.add_argument("--rpm", type=float, nargs="+", default=None, help="blade speeds [rev/min]")


def analyse(scene, traj, quarter):
    grid, R = scene.grid, 0.5 * DIAMETER
    x, y, z = (np.asarray(c) for c in grid.cell_centers(np.float64))
    r, th = np.hypot(x, y), np.arctan2(y, x)
    edges = np.arange(0.0, R + 5e-3, 5e-3)
    radial = np.clip(np.digitize(r[..., 0], edges) - 1, 0, len(edges) - 2)
    inside = r[..., 0] < R
    t = np.asarray(traj.t)
    last = np.flatnonzero(t >= t[-1] - quarter + 1e-9)
    depth = np.mean([np.asarray(traj.evf[k], np.float64).sum(axis=2) * grid.dx for k in last], axis=0)
    n = np.bincount(radial[inside], minlength=len(edges) - 1)
    profile = np.bincount(radial[inside], depth[inside], len(edges) - 1) / np.maximum(n, 1)
    evf = np.asarray(traj.evf[-1], np.float64)
    full = evf > 0.5
    v = cell_velocity(np.asarray(traj.mechanics.vel[-1], np.float64))
    speed = np.linalg.norm(v, axis=-1)
    p, q = stress_invariants(np.asarray(traj.mechanics.stress[-1], np.float64))
    pdfs = {}
    for name, vals in (("speed", speed[full]), ("pressure", p[full]), ("mises", q[full])):
        f, e = np.histogram(vals, bins=PDF_BINS, density=True)
        pdfs[name] = {"centres": 0.5 * (e[1:] + e[:-1]), "f": f, "mean": float(vals.mean()),
                      "p99": float(np.quantile(vals, 0.99))}
    v_t = -np.sin(th) * v[..., 0] + np.cos(th) * v[..., 1]
    wall = full & (r > R - 1.5 * grid.dx) & (r < R)
    zs = grid.axis_coords(2)
    wall_profile = [float(v_t[..., k][wall[..., k]].mean()) if wall[..., k].any() else float("nan")
                    for k in range(grid.shape[2])]
    torque = np.asarray(traj.mechanics.torque, np.float64)[:, 2]
    m = np.asarray(traj.mechanics.m, np.float64).reshape(len(t), -1).sum(1)
    return {"radius_m": 0.5 * (edges[1:] + edges[:-1]), "surface_height_m": profile,
            "wall_height_m": float(profile[-1]), "centre_height_m": float(profile[int(0.3 * len(profile))]),
            "pdfs": pdfs, "t": t, "torque_Nm": torque, "torque_last_mean_Nm": float(torque[last].mean()),
            "wall_z_m": zs, "wall_v_t_m_s": np.asarray(wall_profile),
            "mass_error": float(abs(m[-1] / m[0] - 1))}


def figure(path, results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 3, figsize=(15, 8.5))
    for rpm, r in results.items():
        lab = f"{rpm:g} rpm"
        axs[0, 0].plot(1e3 * r["radius_m"], 1e3 * r["surface_height_m"], "o-", ms=3, label=lab)
        axs[0, 1].plot(r["t"] * rpm / 60.0, r["torque_Nm"], label=lab)
        axs[0, 2].plot(r["wall_v_t_m_s"], 1e3 * r["wall_z_m"], "o-", ms=3, label=lab)
        for ax, name in zip(axs[1], ("speed", "pressure", "mises")):
            d = r["pdfs"][name]
            ax.plot(d["centres"], d["f"], label=lab)
    axs[0, 0].axhline(1e3 * FILL, color="k", lw=0.8, ls=":", label="bed at rest")
    axs[0, 0].set(xlabel="r [mm]", ylabel="surface height [mm]",
                  title="bed profile (last quarter revolution)")
    axs[0, 1].set(xlabel="revolutions", ylabel="torque on the rotor about +z [N m]", title="shaft torque")
    axs[0, 2].set(xlabel="tangential velocity at the wall [m/s]", ylabel="z [mm]",
                  title="wall velocity profile")
    for ax, name, unit in zip(axs[1], ("speed", "pressure", "von Mises stress"), ("m/s", "Pa", "Pa")):
        ax.set(xlabel=f"{name} [{unit}]", ylabel=f"PDF [1/({unit})]", yscale="log",
               title=f"{name} (evf > 0.5)")
    for ax in axs.ravel():
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main():
    exp = start(__file__, __doc__, flags)
    rpms = exp.args.rpm or ((100.0,) if exp.quick else RPMS)
    results = {}
    print("| rpm | surface height at the wall / at 0.3 R [mm] | shaft torque, last quarter rev [N m] | "
          "speed mean / p99 [m/s] | pressure mean / p99 [Pa] | von Mises mean / p99 [Pa] |")
    print("|---|---|---|---|---|---|")
    for rpm in rpms:
        params = jg.Params(E=1e5, rho=432.0, nu=0.3, phi=17.0, psi=0.1, cohesion=0.0, mu=0.3, rpm=rpm)
        scene = jg.scenes.bladed_mixer(diameter=DIAMETER, shaft=SHAFT, fill_height=FILL, params=params,
                                       **BLADES)
        rev = 60.0 / rpm
        t_end = 0.1 * rev if exp.quick else rev
        save = t_end / (4 if exp.quick else SAVES_PER_REV)
        traj = exp.simulate(f"{rpm:g} rpm", scene, params, t_end, save, h5=f"rpm{rpm:g}.h5")
        r = analyse(scene, traj, 0.25 * t_end)
        results[rpm] = r
        s, p, q = (r["pdfs"][k] for k in ("speed", "pressure", "mises"))
        print(f"| {rpm:g} | {1e3 * r['wall_height_m']:.1f} / {1e3 * r['centre_height_m']:.1f} | "
              f"{r['torque_last_mean_Nm']:.4f} | {s['mean']:.4f} / {s['p99']:.4f} | {p['mean']:.1f} / "
              f"{p['p99']:.1f} | {q['mean']:.1f} / {q['p99']:.1f} |", flush=True)
    path = exp.path("b4_high_shear_mixer.png")
    figure(path, results)
    log(f"[b4] figure {path}")
    exp.finish({"grid": list(scene.grid.shape), "dt": scene.dt, "blades": BLADES,
                "results": {f"{k:g}": v for k, v in results.items()}})


if __name__ == "__main__":
    main()
