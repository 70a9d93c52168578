"""B3: the cylindrical bladed mixer (two flat opposed blades) in 3D with the flow solver.

Shows: VALIDATION.md's B3 vessel (249 mm inner diameter, 32 mm shaft, two flat blades 40 mm high
and 10 mm thick reaching to 5 mm from the wall, bed up to the blade top, 1 rad/s, rho = 1500
kg/m^3, nu = 0.3, psi = 0.1 deg, no cohesion, mu = 0.3 on floor, wall and blades, dx = 5 mm,
``jg.scenes.bladed_mixer``'s defaults) at phi = 15, 25 and 35 deg, from rest for T = 1.5 s
(0.24 of a turn), the stiffness scaled to E = 1e5 Pa (``--E 1e6`` for VALIDATION's 1e6, 3.2x
the steps). In the blades' frame, over the saves of the last 0.5 s and both blades:

* the heap: the bed's surface height (each column's sum of evf dx) against the angle from the
  blade (positive ahead, counter-clockwise) in the ring 0.3 R < r < 0.9 R; the heap height is
  the highest 5-degree bin ahead of the blade, the trough the lowest behind it;
* the recirculation: the velocity (tangential and vertical, lab frame) in the vertical section
  0.5 R < r < 0.7 R, positioned in the blades' frame (angle from the blade against height): the
  mean vertical velocity of the full cells just ahead of the blade (5-30 deg: lifted) and just
  behind it (-30..-5 deg: falling back into its wake);
* the PDFs of the speed and of the radial and tangential velocity (bin 0.004 m/s) of the full
  cells (evf > 0.5) at the last save, and the torque on the rotor about +z against time.

VALIDATION.md quotes a heap of about 0.08 m at phi = 15 deg rising to 0.11 m at 35 deg; the
table prints ours beside it. Material parameters as given there; E and dx are numerical.

Run:  python experiments/b3_bladed_mixer.py [--quick] [--out DIR] [--E PA] [--t-end S]
Writes DIR/b3/result.json, b3_bladed_mixer.png and one HDF5 run per friction angle (float32,
the scene default: a 3D run in float64 costs twice the time). --quick: phi = 15 deg, 0.1 s.
"""

from __future__ import annotations

import math

import numpy as np
from common import log, start

import jaxgran as jg

PHIS = (15.0, 25.0, 35.0)  # [deg]
OMEGA = 1.0  # blade speed [rad/s]
SAVE = 0.05  # [s]
AVERAGE = 0.5  # the last AVERAGE seconds are averaged [s]
BIN_DEG = 5.0
PDF_BIN = 0.004  # [m/s]
BLADES = 2
BLADE_HEIGHT = 0.04  # [m], bladed_mixer's default
HEAP_VALIDATION = {15.0: 0.08, 35.0: 0.11}  # [m], VALIDATION.md B3


def flags(parser):
    parser.add_argument("--E", type=float, default=1e5, help="Young's modulus [Pa] (stiffness scaling)")
    parser.add_argument("--t-end", type=float, default=None, help="simulated time [s] (default 1.5)")


def cell_velocity(vel):
    """Cell means of the nodal velocity (3D): the average of each cell's eight corners."""
    n = [s - 1 for s in vel.shape[:3]]
    corners = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    return 0.125 * sum(vel[i:i + n[0], j:j + n[1], k:k + n[2]] for i, j, k in corners)


def blade_frame(scene, t):
    """Per cell: radius [m], angle from the nearest blade [rad] (positive ahead) at time t."""
    x, y, _ = (np.asarray(c) for c in scene.grid.cell_centers(np.float64))
    period = 2 * math.pi / BLADES
    rel = (np.arctan2(y, x) - OMEGA * t + 0.5 * period) % period - 0.5 * period
    return np.hypot(x, y), rel, np.arctan2(y, x)


def analyse(scene, traj, params, R):
    grid = scene.grid
    t = np.asarray(traj.t)
    last = np.flatnonzero(t >= t[-1] - AVERAGE + 1e-9)
    _, _, z = (np.asarray(c) for c in grid.cell_centers(np.float64))
    bins = np.arange(-90.0, 90.0 + BIN_DEG, BIN_DEG)
    mid = 0.5 * (bins[1:] + bins[:-1])
    profiles, lift_ahead, fall_behind = [], [], []
    nz = grid.shape[2]
    zc = grid.axis_coords(2)
    sec_u = np.zeros((len(mid), nz))
    sec_w = np.zeros((len(mid), nz))
    sec_n = np.zeros((len(mid), nz))
    for k in last:
        r, rel, th = blade_frame(scene, float(t[k]))
        evf = np.asarray(traj.evf[k], np.float64)
        depth = evf.sum(axis=2) * grid.dx
        rotor = scene.motion.bodies[2]  # columns the blades cover at mid-blade height are left out
        mid_z = tuple(np.asarray(c)[..., 0] for c in grid.cell_centers(np.float64)[:2]) + (np.full(
            grid.shape[:2], 0.5 * BLADE_HEIGHT),)
        clear = np.asarray(rotor.distance(mid_z, float(t[k]), params)) > 0.5 * grid.dx
        ring = (r[..., 0] > 0.3 * R) & (r[..., 0] < 0.9 * R) & clear
        deg = np.degrees(rel[..., 0])
        idx = np.digitize(deg[ring], bins) - 1
        prof = np.bincount(idx, depth[ring], len(mid)) / np.maximum(np.bincount(idx, minlength=len(mid)), 1)
        profiles.append(prof)
        v = cell_velocity(np.asarray(traj.mechanics.vel[k], np.float64))
        v_t = -np.sin(th) * v[..., 0] + np.cos(th) * v[..., 1]  # lab frame
        band = (r > 0.5 * R) & (r < 0.7 * R) & (evf > 0.5)
        d3 = np.degrees(rel)
        lift_ahead.append(v[..., 2][band & (d3 > 5) & (d3 < 30)].mean())
        fall_behind.append(v[..., 2][band & (d3 < -5) & (d3 > -30)].mean())
        ib = np.clip(np.digitize(d3[band], bins) - 1, 0, len(mid) - 1)
        iz = np.broadcast_to(np.arange(nz), band.shape)[band]
        np.add.at(sec_u, (ib, iz), v_t[band])
        np.add.at(sec_w, (ib, iz), v[..., 2][band])
        np.add.at(sec_n, (ib, iz), 1.0)
    prof = np.mean(profiles, axis=0)
    ahead, behind = mid > 0, mid < 0
    # PDFs at the last save, full cells
    r, rel, th = blade_frame(scene, float(t[-1]))
    v = cell_velocity(np.asarray(traj.mechanics.vel[-1], np.float64))
    full = np.asarray(traj.evf[-1]) > 0.5
    v_r = np.cos(th) * v[..., 0] + np.sin(th) * v[..., 1]
    v_t = -np.sin(th) * v[..., 0] + np.cos(th) * v[..., 1]
    speed = np.linalg.norm(v, axis=-1)
    pdfs = {}
    for name, comp in (("speed", speed), ("radial", v_r), ("tangential", v_t)):
        vals = comp[full]
        lo = min(0.0, math.floor(vals.min() / PDF_BIN) * PDF_BIN)
        edges = np.arange(lo, vals.max() + 2 * PDF_BIN, PDF_BIN)
        f, _ = np.histogram(vals, bins=edges, density=True)
        pdfs[name] = {"centres": 0.5 * (edges[1:] + edges[:-1]), "f": f, "mean": float(vals.mean()),
                      "p99": float(np.quantile(vals, 0.99))}
    torque = np.asarray(traj.mechanics.torque, np.float64)[:, 2]
    m = np.asarray(traj.mechanics.m, np.float64).reshape(len(t), -1).sum(1)
    with np.errstate(invalid="ignore"):
        section = (sec_u / sec_n, sec_w / sec_n)
    return {"angle_deg": mid, "surface_height_m": prof, "heap_height_m": float(prof[ahead].max()),
            "heap_angle_deg": float(mid[ahead][np.argmax(prof[ahead])]),
            "trough_height_m": float(prof[behind].min()),
            "lift_ahead_m_s": float(np.mean(lift_ahead)), "fall_behind_m_s": float(np.mean(fall_behind)),
            "pdfs": pdfs, "t": t, "torque_Nm": torque,
            "torque_last_mean_Nm": float(torque[last].mean()),
            "mass_error": float(abs(m[-1] / m[0] - 1))}, (section, zc)


def figure(path, scene, results, final, section, R):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 3, figsize=(15, 8.5))
    grid = scene.grid
    x, y = grid.axis_coords(0), grid.axis_coords(1)
    depth = np.asarray(final.evf, np.float64).sum(axis=2) * grid.dx
    inside = np.hypot(*np.meshgrid(x, y, indexing="ij")) < R
    im = axs[0, 0].pcolormesh(x, y, np.where(inside, depth, np.nan).T * 1e3, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=axs[0, 0], label="surface height [mm]")
    first = next(iter(results))
    axs[0, 0].set(aspect="equal", xlabel="x [m]", ylabel="y [m]",
                  title=f"bed at t = {float(results[first]['t'][-1]):.2f} s (phi = {first:g} deg)")
    for phi, r in results.items():
        axs[0, 1].plot(r["angle_deg"], 1e3 * r["surface_height_m"], label=f"phi = {phi:g} deg")
    axs[0, 1].axhline(40.0, color="k", lw=0.8, ls=":", label="bed at rest")
    axs[0, 1].set(xlabel="angle from the blade, + ahead [deg]", ylabel="surface height [mm]",
                  title="heap in the blades' frame (0.3 R < r < 0.9 R)")
    axs[0, 1].legend(fontsize=8)
    (u, w), zc = section
    ang = results[first]["angle_deg"]
    A, Z = np.meshgrid(ang, zc, indexing="ij")
    ok = np.isfinite(u)
    axs[0, 2].quiver(A[ok], 1e3 * Z[ok], u[ok], w[ok], angles="xy", scale_units="xy", scale=0.01)
    axs[0, 2].axvline(0.0, color="r", lw=2)
    axs[0, 2].set(xlabel="angle from the blade [deg]", ylabel="z [mm]",
                  title=f"(v_t, v_z), 0.5-0.7 R, blades' frame (phi = {first:g}); 0.1 m/s = 10 units")
    for phi, r in results.items():
        p = r["pdfs"]["speed"]
        axs[1, 0].plot(p["centres"], p["f"], label=f"phi = {phi:g}")
        for name, ls in (("radial", "--"), ("tangential", "-")):
            q = r["pdfs"][name]
            axs[1, 1].plot(q["centres"], q["f"], ls, label=f"{name}, phi = {phi:g}")
        axs[1, 2].plot(r["t"], r["torque_Nm"], label=f"phi = {phi:g}")
    axs[1, 0].set(xlabel="speed [m/s]", ylabel="PDF [s/m]", yscale="log",
                  title="speed (evf > 0.5, last save)")
    axs[1, 1].set(xlabel="velocity [m/s]", ylabel="PDF [s/m]", yscale="log", title="radial and tangential")
    axs[1, 2].set(xlabel="t [s]", ylabel="torque on the rotor about +z [N m]", title="shaft torque")
    for ax in axs[1]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main():
    exp = start(__file__, __doc__, flags)
    E = exp.args.E
    t_end = exp.args.t_end or (0.1 if exp.quick else 1.5)
    phis = PHIS[:1] if exp.quick else PHIS
    results, final, section = {}, None, None
    R = 0.5 * 0.249
    print("| phi [deg] | heap height [m] (at angle ahead) | trough behind [m] | mean vertical velocity "
          "ahead / behind [m/s] | shaft torque, last 0.5 s [N m] | speed mean / p99 [m/s] | "
          "VALIDATION heap [m] |")
    print("|---|---|---|---|---|---|---|")
    for phi in phis:
        params = jg.Params(E=E, rho=1500.0, nu=0.3, phi=phi, psi=0.1, cohesion=0.0, mu=0.3,
                           rpm=OMEGA * 60.0 / (2 * math.pi))
        scene = jg.scenes.bladed_mixer(params=params)
        traj = exp.simulate(f"phi={phi:g}", scene, params, t_end, min(SAVE, t_end / 2), h5=f"phi{phi:g}.h5")
        r, sec = analyse(scene, traj, params, R)
        results[phi] = r
        if final is None:
            final, section = traj.final, sec
        p = r["pdfs"]["speed"]
        print(f"| {phi:g} | {r['heap_height_m']:.4f} ({r['heap_angle_deg']:.1f} deg) | "
              f"{r['trough_height_m']:.4f} | "
              f"{r['lift_ahead_m_s']:+.4f} / {r['fall_behind_m_s']:+.4f} | {r['torque_last_mean_Nm']:.3f} | "
              f"{p['mean']:.4f} / {p['p99']:.4f} | {HEAP_VALIDATION.get(phi, '-')} |", flush=True)
    path = exp.path("b3_bladed_mixer.png")
    figure(path, scene, results, final, section, R)
    log(f"[b3] figure {path}")
    exp.finish({"E": E, "t_end": t_end, "dx": scene.grid.dx, "grid": list(scene.grid.shape),
                "dt": scene.dt, "results": {f"{k:g}": v for k, v in results.items()}})


if __name__ == "__main__":
    main()
