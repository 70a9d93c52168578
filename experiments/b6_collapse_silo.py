"""B6: granular column collapse and a filled silo, run to rest with the flow solver.

Shows: (1) a column of aspect ratio a = H / W = 2 (W = 20 mm, phi = 30 deg, floor mu = 0.5)
collapsing onto a rough floor: the deposit profile in time, the run-out (L_f - W) / W next to
the experimental scaling 1.2 a for a < 1.8-3 (Lube et al. 2005; Lajeunesse et al. 2005), the
final slope, the kinetic energy decaying to rest, and the floor normal and shear stresses;
(2) a 60 mm wide silo filled at once to 100 mm with stress-free material (phi = 30 deg, wall
mu = 0.4) settling under gravity (dynamic relaxation): the wall normal and shear stresses
along the left wall against Janssen's solution sigma_n = K rho g W / (2 mu K) (1 - exp(-2 mu K
z / W)) K with K = 1 - sin(phi) (Jaky) and against the hydrostatic K rho g z, and the check
that the walls and floor carry the whole weight.

Run:  python experiments/b6_collapse_silo.py [--quick] [--out DIR]
Writes DIR/b6/result.json, collapse.png, silo.png, collapse.h5, silo.h5 (with the stress
profiles under /profiles).
"""

from __future__ import annotations

import h5py
import numpy as np
from common import PRECISION, start

import jaxgran as jg
from jaxgran import bed

G, RHO = 9.81, 930.0


def kinetic_energy(traj):
    """Kinetic energy [J per m depth] per save from the nodal velocities and lumped masses."""
    from jaxgran.mechanics.lagrangian import nodal_mass

    grid = traj.scene.grid
    out = []
    for m, v in zip(np.asarray(traj.mechanics.m), np.asarray(traj.mechanics.vel)):
        mass = np.asarray(nodal_mass(m, RHO, grid))
        out.append(0.5 * float(np.sum(mass[..., None] * v**2)))
    return np.array(out)


def wall_profile(force, grid, x_lo, x_hi, axis_normal=0):
    """Normal and shear stress [Pa] per node row of the nodes with x in [x_lo, x_hi]: the
    contact force on the wall per unit length, sigma_n = -F_normal / dx, tau = -F_y / dx."""
    xn = np.asarray(grid.nodes()[0])
    band = (xn >= x_lo) & (xn <= x_hi)
    F = np.asarray(force)
    fn = np.array([F[..., axis_normal][band[:, j], j].sum() for j in range(F.shape[1])])
    ft = np.array([F[..., 1][band[:, j], j].sum() for j in range(F.shape[1])])
    return grid.axis_coords(1, "node"), -fn / grid.dx, -ft / grid.dx


def mass_error(traj) -> float:
    m = np.asarray(traj.mechanics.m).sum((1, 2))
    return float(np.max(np.abs(m / m[0] - 1)))


def collapse(exp):
    dx = 2.5e-3 if exp.quick else 1e-3
    W, H = 0.02, 0.04
    scene = jg.scenes.column_collapse(width=W, height=H, length=0.14, dx=dx, precision=PRECISION)
    params = jg.Params(phi=30.0, mu=0.5)
    t_end = 0.4 if exp.quick else 0.6
    traj = exp.simulate("collapse", scene, params, t_end, 0.02, h5="collapse.h5")
    solid = scene.motion.solid(scene.grid)
    h = np.asarray(bed.surface_height(traj.evf, scene.grid, solid))
    runout = bed.run_out(h[-1], scene.grid)
    x = scene.grid.axis_coords(0, "cell")
    slope_sel = (h[-1] > 0.2 * h[-1].max()) & (h[-1] < 0.8 * h[-1].max())
    slope = None
    if slope_sel.sum() > 2:
        slope = float(np.degrees(np.arctan(-np.polyfit(x[slope_sel], h[-1][slope_sel], 1)[0])))
    ke = kinetic_energy(traj)
    ys, sn, tau = floor_profile(traj, scene)
    a = H / W
    res = {"dx": dx, "aspect_ratio": a, "runout_m": runout, "runout_rel": (runout - W) / W,
           "lube_scaling_rel": 1.2 * a, "deposit_slope_deg": slope, "height_final_m": float(h[-1, 0]),
           "ke_peak_J": float(ke.max()), "ke_final_J": float(ke[-1]),
           "ke_final_over_peak": float(ke[-1] / ke.max()), "mass_error": mass_error(traj)}
    with h5py.File(exp.path("collapse.h5"), "a") as f:
        g = f.require_group("profiles")
        for k, v in {"surface_height": h, "x": x, "kinetic_energy": ke, "floor_x": ys,
                     "floor_normal_stress": sn, "floor_shear_stress": tau}.items():
            g.create_dataset(k, data=v)
    return scene, traj, h, ke, (ys, sn, tau), res


def floor_profile(traj, scene):
    """Floor normal and shear stress [Pa] along x at the last save (nodes on the floor row)."""
    grid = scene.grid
    yn = np.asarray(grid.nodes()[1])
    F = np.asarray(traj.mechanics.force[-1])
    band = (yn >= -1.5 * grid.dx) & (yn <= 0.5 * grid.dx)
    fy = np.array([F[i, :, 1][band[i]].sum() for i in range(F.shape[0])])
    fx = np.array([F[i, :, 0][band[i]].sum() for i in range(F.shape[0])])
    return grid.axis_coords(0, "node"), -fy / grid.dx, -fx / grid.dx


def silo(exp):
    dx = 3e-3 if exp.quick else 2e-3
    W, Hf, mu, phi = 0.06, 0.1, 0.4, 30.0
    scene = jg.scenes.silo(width=W, fill_height=Hf, dx=dx, precision=PRECISION)
    params = jg.Params(phi=phi, mu=mu)
    t_end = 0.4 if exp.quick else 0.8
    traj = exp.simulate("silo", scene, params, t_end, 0.05, h5="silo.h5")
    ys, sn, tau = wall_profile(traj.mechanics.force[-1], scene.grid, -1.5 * dx, 0.5 * dx)
    z = np.clip(Hf - ys, 0.0, None)
    K = 1 - np.sin(np.radians(phi))
    janssen = K * RHO * G * W / (2 * mu * K) * (1 - np.exp(-2 * mu * K * z / W))
    hydro = K * RHO * G * z
    inside = (z > 0.2 * Hf) & (ys > 2 * dx)
    ke = kinetic_energy(traj)
    weight = RHO * G * float(np.asarray(traj.mechanics.m[-1]).sum()) * dx**2
    carried = -float(np.asarray(traj.mechanics.force[-1])[..., 1].sum())
    res = {"dx": dx, "K_jaky": K, "sn_over_janssen_mean": float(np.mean(sn[inside] / janssen[inside])),
           "sn_over_janssen_range": [float(np.min(sn[inside] / janssen[inside])),
                                     float(np.max(sn[inside] / janssen[inside]))],
           "sn_bottom_Pa": float(sn[inside][0]), "janssen_bottom_Pa": float(janssen[inside][0]),
           "hydrostatic_bottom_Pa": float(hydro[inside][0]),
           "tau_over_mu_sn_mean": float(np.mean(tau[inside] / np.maximum(mu * sn[inside], 1e-9))),
           "weight_N_per_m": weight, "carried_by_walls_N_per_m": carried,
           "ke_final_over_peak": float(ke[-1] / ke.max())}
    with h5py.File(exp.path("silo.h5"), "a") as f:
        g = f.require_group("profiles")
        for k, v in {"wall_y": ys, "wall_normal_stress": sn, "wall_shear_stress": tau,
                     "janssen_normal": janssen, "hydrostatic_normal": hydro, "kinetic_energy": ke}.items():
            g.create_dataset(k, data=v)
    return traj, (ys, sn, tau, janssen, hydro), res


def figures(exp, col, sil):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scene, traj, h, ke, (fx, fsn, ftau), res = col
    x = scene.grid.axis_coords(0, "cell")
    fig, axs = plt.subplots(1, 3, figsize=(15, 4))
    for k in range(0, len(h), max(1, len(h) // 6)):
        axs[0].plot(x * 1e3, h[k] * 1e3, label=f"t = {float(traj.t[k]):.2f} s")
    axs[0].plot(x * 1e3, h[-1] * 1e3, "k", lw=2, label="final")
    axs[0].set(xlabel="x [mm]", ylabel="surface height [mm]", title="B6 column collapse: deposit profile")
    axs[0].legend(fontsize=7)
    axs[1].semilogy(np.asarray(traj.t), np.maximum(ke, 1e-12))
    axs[1].set(xlabel="t [s]", ylabel="kinetic energy [J/m]", title="to rest")
    axs[2].plot(fx * 1e3, fsn, label="normal")
    axs[2].plot(fx * 1e3, ftau, label="shear")
    axs[2].set(xlabel="x [mm]", ylabel="floor stress [Pa]", title="floor stresses (final)")
    axs[2].legend()
    fig.savefig(exp.path("collapse.png"), dpi=120, bbox_inches="tight")
    traj_s, (ys, sn, tau, janssen, hydro), _ = sil
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    axs[0].plot(sn, ys * 1e3, "o-", ms=3, label="jaxgran wall normal")
    axs[0].plot(tau, ys * 1e3, "s-", ms=3, label="jaxgran wall shear")
    axs[0].plot(janssen, ys * 1e3, "k--", label="Janssen normal (K = 1 - sin phi)")
    axs[0].plot(hydro, ys * 1e3, "k:", label="K rho g z")
    axs[0].set(xlabel="stress [Pa]", ylabel="height [mm]", title="B6 silo: left-wall stresses at rest")
    axs[0].legend(fontsize=8)
    g = traj_s.scene.grid
    xc, yc = (np.asarray(c) for c in g.cell_centers())
    axs[1].pcolormesh(xc, yc, np.asarray(traj_s.conc[-1, 0]) * np.asarray(traj_s.evf[-1]), shading="auto")
    axs[1].set(aspect="equal", title="silo at rest (colour: lower half)")
    fig.savefig(exp.path("silo.png"), dpi=120, bbox_inches="tight")


def main():
    exp = start(__file__, __doc__)
    col = collapse(exp)
    sil = silo(exp)
    figures(exp, col, sil)
    result = {"collapse": col[-1], "silo": sil[-1]}
    c, s = result["collapse"], result["silo"]
    print(f"collapse: run-out (L - W)/W = {c['runout_rel']:.2f} "
          f"(scaling 1.2 a = {c['lube_scaling_rel']:.2f}), "
          f"slope {c['deposit_slope_deg']} deg, KE final/peak {c['ke_final_over_peak']:.2e}")
    print(f"silo: sigma_n / Janssen = {s['sn_over_janssen_mean']:.2f} (range {s['sn_over_janssen_range']}), "
          f"walls carry {s['carried_by_walls_N_per_m']:.2f} of {s['weight_N_per_m']:.2f} N/m")
    exp.finish(result)


if __name__ == "__main__":
    main()
