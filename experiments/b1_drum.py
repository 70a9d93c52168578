"""B1: the quasi-2D rotating drum with the flow solver, against the DEM reference drum40.

Shows: the drum (D = 0.07 m, fill 40 %, phi = 20 deg, mu = 0.3, bulk density 930 kg/m^3) starts
at rest with a level bed and spins up; the dynamic angle of repose per save (least-squares line
through the surface heights over the DEM's x range), its mean over the last half revolution at
5, 15 and 30 rpm; at 15 rpm the flowing-layer thickness (first sign change of the downslope
velocity along the surface normal through the axis), the largest surface speed and the velocity
field on the DEM's 2.5 mm cells against shared/dem/drum40; the angle at 15 rpm for several phi
(which phi gives the DEM's 29 deg); and one coupled run (flow + convection + diffusion,
coloured x < 0 after one steady revolution as the DEM does) whose M(t) sits beside the
prescribed drum's M(t) and the DEM curve.

Stiffness scaling: E = 1e5 Pa instead of 1e6 (the P-wave speed drops from 38 to 12 m/s, still
60 times the fastest grain; the flow step grows 3.2 times). The full run repeats 15 rpm at
E = 1e6 Pa to show what that costs and changes.

Run:  python experiments/b1_drum.py [--quick] [--out DIR]
Writes DIR/b1/result.json, angle.png, fields.png, velocity_dem.png, mixing.png and HDF5 runs.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from common import PRECISION, colour_left, dem_csv, dem_mixing_index, log, shared_dir, start

import jaxgran as jg
from jaxgran import bed
from jaxgran.mechanics.lagrangian import stable_dt

X_RANGE = (-0.02125, 0.02625)  # the DEM's angle-fit range [m]
DIAMETER = 0.07  # drum40 [m]
DEM_ANGLE, DEM_LAYER, DEM_USURF = 29.0, 0.00987, 0.185


def drum(dx, effects=("mechanics", "convection"), E=1e5):
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, dx, 0.5))
    return jg.scenes.drum(dx=dx, effects=effects, dt=dt, precision=PRECISION)


def run_angle(exp, dx, rpm, phi, E, revs, label):
    scene = drum(dx, E=E)
    period = 60.0 / rpm
    params = jg.Params(phi=phi, rpm=rpm, E=E, mu=0.3, rho=930.0, fill=0.4)
    traj = exp.simulate(label, scene, params, revs * period, period / 80, h5=f"{label}.h5")
    ang = np.asarray(bed.repose_angle(traj.evf, scene.grid, X_RANGE, scene.motion.solid(scene.grid)))
    last = np.asarray(traj.t) >= (revs - 0.5) * period
    return scene, traj, ang, float(ang[last].mean()), float(ang[last].std())


def dem_surface_reference() -> dict | None:
    """What the continuum measure takes from drum40's own profile (``layer_count_normal``, 1 mm
    bins on the normal through the axis, particle samples over the 0.5 s window): the bulk
    count of a bin (median over 2-8 mm depth), the count floor of postproc.py (20 samples) as
    a fraction of it, and the depth [m] below the DEM's line of top-most particle centres where
    the particle density falls to half the bulk's. None without the DEM file."""
    path = shared_dir() / "dem" / "drum40" / "drum40_flow.npz"
    if not path.is_file():
        return None
    d = np.load(path)
    dc, c = d["layer_depth_normal"], d["layer_count_normal"].astype(float)
    bulk = float(np.median(c[(dc > 2e-3) & (dc < 8e-3)]))
    i = int(np.nonzero(c >= 0.5 * bulk)[0][0])
    half = dc[i - 1] + (dc[i] - dc[i - 1]) * (0.5 * bulk - c[i - 1]) / (c[i] - c[i - 1])
    return {"bulk_count": bulk, "min_fill": 20.0 / bulk, "half_density_depth_m": float(half)}


DEM_MIN_FILL = 20.0 / 357.0  # dem_surface_reference()["min_fill"] on drum40 (tests/test_metrics.py checks it)


def flow_measures(scene, traj, period):
    """The DEM README's flow quantities over the last half revolution of ``traj``, measured as
    drum40's postproc.py measures particles: the angle (least-squares line through the column
    heights over the DEM's x range, per save, mean and std); the mass-weighted mean fields
    (``bed.time_mean_flow``); the binned downslope profile on the normal through the axis from
    the mean evf's 1/2 level (``bed.normal_profile``), and from it the layer thickness and the
    top speed over bins with mean evf >= DEM_MIN_FILL; the bed rotation 2-6 mm above the wall."""
    t = np.asarray(traj.t)
    last = t >= t[-1] - 0.5 * period - 1e-9
    solid = scene.motion.solid(scene.grid)
    fm = mean_flow_measures(scene.grid, solid, np.asarray(traj.mechanics.vel)[last],
                            np.asarray(traj.mechanics.m)[last], np.asarray(traj.evf)[last])
    fm["angles_deg"] = np.asarray(bed.repose_angle(traj.evf, scene.grid, X_RANGE, solid))
    fm["bed_rotation_ratio"] = bed.wall_rotation_ratio(fm["vel"], scene.grid, fm["angle_deg"],
                                                       2 * np.pi / period, 0.5 * DIAMETER)
    return fm


def mean_flow_measures(grid, solid, vel, m, evf) -> dict:
    """The measures of :func:`flow_measures` (bed rotation aside; ``angles_deg`` of the window
    only) from the saved series
    ``vel (T, *node_shape, 2)``, ``m``, ``evf (T, *shape)`` of the window to average."""
    ang = np.asarray(bed.repose_angle(evf, grid, X_RANGE, solid))
    angle = float(ang.mean())
    vel_w, nodal_m, evf_m = bed.time_mean_flow(vel, m, evf, grid)
    depth, u, fill = bed.normal_profile(vel_w, nodal_m, evf_m, grid, float(np.tan(np.deg2rad(angle))))
    layer, top = bed.layer_and_top_speed(depth, u, fill, DEM_MIN_FILL)
    return {"angle_deg": angle, "angle_std_deg": float(ang.std()), "angles_deg": ang,
            "layer_m": layer, "u_top_m_s": top, "depth_m": depth, "u_down_m_s": u, "fill": fill,
            "vel": vel_w, "nodal_m": nodal_m, "evf": evf_m}


def passive_bed(scene, traj, period, depth_min=0.015, band=5e-3):
    """Does the bed below the flowing layer turn with the drum? Over the last half revolution:
    per radial band of width ``band`` [m], the mass-weighted mean tangential (counter-clockwise)
    nodal velocity over the solid-body omega r, and the mean plastic shear rate [1/s] of the
    full cells, both counted more than ``depth_min`` [m] below the free surface (the line fitted
    through the column heights over the DEM's x range). Returns rows (r_lo, r_hi, ratio,
    mean shear rate, nodes)."""
    last = np.asarray(traj.t) >= float(traj.t[-1]) - 0.5 * period - 1e-9
    vel, nodal_m, evf = bed.time_mean_flow(np.asarray(traj.mechanics.vel)[last],
                                           np.asarray(traj.mechanics.m)[last], np.asarray(traj.evf)[last],
                                           scene.grid)
    gd = np.asarray(traj.mechanics.gamma_dot)[last].mean(0)
    m = np.asarray(traj.mechanics.m)[last].mean(0)
    h = np.asarray(bed.surface_height(jnp.asarray(evf), scene.grid, scene.motion.solid(scene.grid)))
    cols = (scene.grid.axis_coords(0) >= X_RANGE[0]) & (scene.grid.axis_coords(0) <= X_RANGE[1])
    slope, icept = np.polyfit(scene.grid.axis_coords(0)[cols], h[cols], 1)
    below = lambda x, y: (slope * x + icept - y) * np.cos(np.arctan(slope)) > depth_min  # noqa: E731
    omega = 2 * np.pi / period
    xn, yn = (np.asarray(c) for c in scene.grid.nodes())
    rn = np.hypot(xn, yn)
    v_t = (-yn * vel[..., 0] + xn * vel[..., 1]) / np.where(rn > 0, rn, 1.0)
    xc, yc = (np.asarray(c) for c in scene.grid.cell_centers())
    rc = np.hypot(xc, yc)
    rows = []
    for lo in np.arange(0.0, 0.5 * DIAMETER, band):
        nodes = (rn >= lo) & (rn < lo + band) & below(xn, yn) & (nodal_m > 0.5 * nodal_m.max())
        cells = (rc >= lo) & (rc < lo + band) & below(xc, yc) & (m > 0.9)
        if nodes.sum() and cells.sum():
            ratio = float(np.sum(v_t[nodes] * nodal_m[nodes]) / np.sum(omega * rn[nodes] * nodal_m[nodes]))
            rows.append((float(lo), float(lo + band), ratio, float(gd[cells].mean()), int(nodes.sum())))
    return rows


def dem_passive_bed(depth_min=0.015, band=5e-3):
    """:func:`passive_bed`'s turning ratio for drum40's particle field (2.5 mm cells weighted by
    their particle samples, below its line of top-most centres; 15 rpm): rows (r_lo, r_hi,
    ratio, cells), or None without the DEM file."""
    path = shared_dir() / "dem" / "drum40" / "drum40_flow.npz"
    if not path.is_file():
        return None
    d = np.load(path)
    x, y = np.meshgrid(d["x_centres"], d["y_centres"], indexing="ij")  # arrays are [ix, iy]
    vx, vy, n = d["vx_mean"], d["vy_mean"], d["samples"].astype(float)
    slope, icept = float(d["surface_slope"]), float(d["surface_intercept"])
    below = (slope * x + icept - y) * np.cos(np.arctan(slope)) > depth_min
    r = np.hypot(x, y)
    ok = below & (n > 0) & np.isfinite(vx) & np.isfinite(vy)
    v_t = (-y * np.nan_to_num(vx) + x * np.nan_to_num(vy)) / np.where(r > 0, r, 1.0)
    omega = 2 * np.pi * 15.0 / 60.0
    rows = []
    for lo in np.arange(0.0, 0.5 * DIAMETER, band):
        sel = ok & (r >= lo) & (r < lo + band)
        if sel.sum():
            rows.append((float(lo), float(lo + band),
                         float(np.sum(v_t[sel] * n[sel]) / np.sum(omega * r[sel] * n[sel])), int(sel.sum())))
    return rows


def shear_in_layer(scene, traj, angle, period, depth_max=DEM_LAYER):
    """Share of the bed's plastic shear (sum of gamma_dot m over the last half revolution) in
    the cells less than ``depth_max`` [m] below the fitted free surface, next to the share of
    material there."""
    last = np.asarray(traj.t) >= float(traj.t[-1]) - 0.5 * period
    gd = np.asarray(traj.mechanics.gamma_dot)[last].mean(0)
    m = np.asarray(traj.mechanics.m)[last].mean(0)
    x, y = (np.asarray(c) for c in scene.grid.cell_centers())
    h = np.asarray(bed.surface_height(jnp.asarray(np.asarray(traj.evf)[last].mean(0)), scene.grid,
                                      scene.motion.solid(scene.grid)))
    cols = (scene.grid.axis_coords(0) >= X_RANGE[0]) & (scene.grid.axis_coords(0) <= X_RANGE[1])
    xs = scene.grid.axis_coords(0)[cols]
    slope, icept = np.polyfit(xs, h[cols], 1)
    beta = np.arctan(slope)
    depth = (slope * x + icept - y) * np.cos(beta)
    top = (depth < depth_max) & (m > 0.5)
    bedm = m > 0.5
    return {"shear_share_top": float((gd * m)[top].sum() / (gd * m)[bedm].sum()),
            "material_share_top": float(m[top].sum() / m[bedm].sum()), "depth_m": depth_max,
            "gamma_dot_mean_top": float(gd[top].mean()),
            "gamma_dot_mean_below": float(gd[bedm & ~top].mean())}


def dem_velocity_error(grid, vel_nodes, evf, nodal_m):
    """RMS difference [m/s] of our mean velocity against the DEM's 2.5 mm field, at DEM cells
    with solid fraction > 0.3 inside our bed (evf > 1/2 at the cell centre), and the DEM field
    itself. Ours is the mass-weighted mean over each DEM cell (``bed.cell_mean_velocity`` of
    ``time_mean_flow``'s ``vel_nodes`` and ``nodal_m``), as the DEM averages its particles."""
    path = shared_dir() / "dem" / "drum40" / "drum40_flow.npz"
    if not path.is_file():
        log(f"note: {path} not found; no velocity comparison")
        return None, None
    d = np.load(path)
    X, Y = np.meshgrid(d["x_centres"], d["y_centres"], indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], -1)
    h = float(d["x_edges"][1] - d["x_edges"][0])
    ours = bed.cell_mean_velocity(vel_nodes, nodal_m, grid, pts, h).reshape(X.shape + (2,))
    full = bed._bilinear(evf, grid, pts).reshape(X.shape) > 0.5
    dem = np.stack([d["vx_mean"], d["vy_mean"]], -1)
    ok = full & (d["solid_fraction"] > 0.3) & np.isfinite(dem).all(-1) & np.isfinite(ours).all(-1)
    rms = float(np.sqrt(np.mean(np.sum((ours[ok] - dem[ok]) ** 2, -1))))
    scale = float(np.sqrt(np.mean(np.sum(dem[ok] ** 2, -1))))
    return {"rms_m_s": rms, "dem_rms_speed_m_s": scale, "cells": int(ok.sum())}, (X, Y, ours, dem, ok)


def coupled_mixing(exp, dx, chi, E):
    """Spin up one revolution, colour x < 0, follow ``revs`` revolutions with diffusion."""
    scene = drum(dx, ("mechanics", "convection", "diffusion"), E)
    params = jg.Params(phi=20.0, rpm=15.0, E=E, chi=chi, d_p=2e-3, rho=930.0)
    spin_up = 2.0 if exp.quick else 4.0  # half a revolution in the quick mode
    spin = exp.simulate("coupled spin-up", scene, params, spin_up, spin_up / 4)
    state = colour_left(spin.final, scene.grid)
    revs = 0.5 if exp.quick else 3
    run = jg.simulate(scene, params, 4.0 * revs, 0.2, initial_state=state, progress=False)
    traj = dataclasses.replace(run, t=run.t - spin_up)  # time since colouring
    return traj, np.asarray(dem_mixing_index(traj))


def main():
    exp = start(__file__, __doc__)
    quick = exp.quick
    dx = 5e-3 if quick else 3.5e-3
    rpms = (15.0,) if quick else (5.0, 15.0, 30.0)
    revs = 1.0 if quick else 2.0
    result = {"dx": dx, "E_scaled": 1e5, "angle": {}, "dem": {"angle": DEM_ANGLE, "layer": DEM_LAYER,
                                                             "u_surface_max": DEM_USURF}}
    curves = {}
    for rpm in rpms:
        scene, traj, ang, mean, std = run_angle(exp, dx, rpm, 20.0, 1e5, revs, f"rpm{rpm:g}")
        curves[rpm] = (np.asarray(traj.t) * rpm / 60.0, ang)
        result["angle"][f"{rpm:g}"] = {"mean_deg": mean, "std_deg": std}
        if rpm == 15.0:
            fm = flow_measures(scene, traj, 4.0)
            cmp, fields = dem_velocity_error(scene.grid, fm["vel"], fm["evf"], fm["nodal_m"])
            result["rpm15"] = {"layer_thickness_m": fm["layer_m"], "u_surface_max_m_s": fm["u_top_m_s"],
                               "profile": {"depth_m": fm["depth_m"], "u_down_m_s": fm["u_down_m_s"],
                                           "fill": fm["fill"]},
                               "velocity_vs_dem": cmp,
                               "mass_error": float(abs(np.asarray(traj.mechanics.m).sum((1, 2)) /
                                                       np.asarray(traj.mechanics.m)[0].sum() - 1).max()),
                               "evf_max": float(np.asarray(traj.evf).max()),
                               "shear": shear_in_layer(scene, traj, mean, 4.0),
                               "bed_rotation_ratio": fm["bed_rotation_ratio"]}
            keep15 = (scene, traj, fm["depth_m"], fm["u_down_m_s"], fields)
    if not quick:
        result["phi_scan"] = {}
        for phi in (25.0, 30.0):
            *_, mean, std = run_angle(exp, dx, 15.0, phi, 1e5, revs, f"phi{phi:g}")
            result["phi_scan"][f"{phi:g}"] = mean
        result["phi_scan"]["20"] = result["angle"]["15"]["mean_deg"]
        phis = np.array([20.0, 25.0, 30.0])
        angs = np.array([result["phi_scan"][f"{p:g}"] for p in phis])
        rising = np.all(np.diff(angs) > 0)
        result["phi_for_dem_angle"] = float(np.interp(DEM_ANGLE, angs, phis)) if rising else None
        *_, mean, std = run_angle(exp, dx, 15.0, 20.0, 1e6, revs, "rpm15_E1e6")
        result["angle_E1e6_15rpm"] = {"mean_deg": mean, "std_deg": std}
    mix_traj, M = coupled_mixing(exp, dx, 0.1, 1e5)
    result["coupled_M"] = {"t": np.asarray(mix_traj.t), "M_5mm": M}
    figures(exp, curves, keep15, mix_traj, M, result)
    table(result)
    exp.finish(result)


def figures(exp, curves, keep15, mix_traj, M, result):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for rpm, (rev, ang) in curves.items():
        ax.plot(rev, ang, label=f"{rpm:g} rpm")
    ax.axhline(DEM_ANGLE, color="k", ls="--", label="DEM drum40 (15 rpm)")
    ax.set(xlabel="revolutions", ylabel="surface angle [deg]", title="B1: dynamic angle of repose")
    ax.legend()
    fig.savefig(exp.path("angle.png"), dpi=120, bbox_inches="tight")
    scene, traj, depth, u, fields = keep15
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    v = bed.cell_velocity(np.asarray(traj.mechanics.vel[-1]))
    x, y = (np.asarray(c) for c in scene.grid.cell_centers())
    evf = np.asarray(traj.evf[-1])
    axs[0].pcolormesh(x, y, evf, shading="auto", cmap="Greys", vmin=0, vmax=1)
    s = evf > 0.3
    axs[0].quiver(x[s], y[s], v[..., 0][s], v[..., 1][s], color="tab:red", scale=2.0)
    axs[0].set(aspect="equal", title="15 rpm: evf and velocity (last save)")
    axs[1].plot(u, depth * 1e3, label="jaxgran")
    dem = np.load(shared_dir() / "dem" / "drum40" / "drum40_flow.npz") if fields is not None else None
    if dem is not None:
        axs[1].plot(dem["layer_u_down_normal"], dem["layer_depth_normal"] * 1e3, label="DEM drum40")
    axs[1].axvline(0, color="k", lw=0.5)
    axs[1].invert_yaxis()
    axs[1].set(xlabel="downslope velocity [m/s]", ylabel="depth below surface [mm]",
               title="profile through the axis")
    axs[1].legend()
    fig.savefig(exp.path("fields.png"), dpi=120, bbox_inches="tight")
    if fields is not None:
        X, Y, ours, demv, ok = fields
        fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
        for a, (vv, name) in zip(axs, ((ours, "jaxgran"), (demv, "DEM drum40"))):
            a.quiver(X[ok], Y[ok], vv[..., 0][ok], vv[..., 1][ok], scale=2.0)
            a.set(aspect="equal", title=f"{name}: mean velocity on 2.5 mm cells")
        fig.savefig(exp.path("velocity_dem.png"), dpi=120, bbox_inches="tight")
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(np.asarray(mix_traj.t) / 4.0, M, label="coupled flow (chi = 0.1)")
    pres = prescribed_mixing(exp, result["dx"])
    ax.plot(pres[0] / 4.0, pres[1], label="prescribed flow (chi = 0.1)")
    demc = dem_csv("drum40/drum40_mixing_extra.csv")
    if demc is not None:
        ax.plot(demc["revolutions"], demc["M_aroundP_5mm"], "k--", label="DEM drum40")
    ax.set(xlabel="revolutions after colouring", ylabel="M (5 mm bins, around P)", title="B1: mixing")
    ax.legend()
    fig.savefig(exp.path("mixing.png"), dpi=120, bbox_inches="tight")
    result["prescribed_M"] = {"t": pres[0], "M_5mm": pres[1]}


def prescribed_mixing(exp, dx):
    scene = jg.scenes.prescribed_drum(dx=dx, effects=("diffusion", "convection"), dt=0.01,
                                      precision=PRECISION)
    params = jg.Params(fill=0.4, rpm=15.0, repose=29.0, layer_depth=9.5e-3, d_p=2e-3, chi=0.1)
    t_end = 2.0 if exp.quick else 12.0
    traj = exp.simulate("prescribed", scene, params, t_end, 0.2)
    return np.asarray(traj.t), np.asarray(dem_mixing_index(traj))


def table(result):
    print("rpm   angle [deg]   (DEM 29.0 at 15 rpm)")
    for rpm, a in result["angle"].items():
        print(f"{rpm:>4}  {a['mean_deg']:6.1f} +- {a['std_deg']:.1f}")
    r = result["rpm15"]
    print(f"15 rpm: layer {r['layer_thickness_m'] * 1e3:.1f} mm (DEM {DEM_LAYER * 1e3:.1f}), "
          f"max surface speed {r['u_surface_max_m_s']:.3f} m/s (DEM {DEM_USURF}), "
          f"velocity vs DEM {r['velocity_vs_dem']}")
    print(f"15 rpm: share of the plastic shear in the top {r['shear']['depth_m'] * 1e3:.1f} mm: "
          f"{r['shear']['shear_share_top']:.2f} (material there: {r['shear']['material_share_top']:.2f})")
    if "phi_scan" in result:
        print(f"angle at 15 rpm vs phi: {result['phi_scan']}; phi for 29 deg: {result['phi_for_dem_angle']}")


if __name__ == "__main__":
    main()
