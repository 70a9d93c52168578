"""B1c: the mu(I) material calibrated against drum40 by gradients (issue 11), at the converged
numerical settings of b1_convergence.py.

Numerical settings (fixed, not fitted): dx = 2 mm (= d_p; the angle moves 0.2 deg from 2 to
1.5 mm and 0.5 deg from E = 1e5 to 1e6 Pa there), E = 1e5 Pa, dt 0.9 of its elastic limit,
float64, the drum40 geometry (D = 0.07 m, 40 % fill, 15 rpm, wall friction mu = 0.3, bulk
density 930 kg/m^3, grains d_p = 2 mm of rho_s = 1500 kg/m^3). Material parameters fitted:
mu_s and I_0 of mu(I) (mu_2 kept at Jop et al.'s 0.643), from Jop et al.'s glass beads
(0.382, 0.279).

Procedure: the drum spins up from rest for 1.5 revolutions with the starting parameters; every
calibration run continues from that state (``jg.calibrate(initial_state=...)``) for one
revolution and is compared over its last half revolution with (1) the DEM's dynamic angle,
29.0 deg, fitted over the DEM's x range, and (2) the DEM's time-averaged downslope velocity
profile along the normal to its surface line through the axis (``drum40_flow.npz``, depths
0.5-28.5 mm), sampled at the same points in the mass-weighted mean nodal velocity (weight: 1
cm/s counts as 1 deg). Levenberg-Marquardt steps on the residuals (``jg.fit.calibrate.LevenbergMarquardt``),
I_0 in log space, mu_s as a sigmoid onto (0, mu_2), with the Jacobian from central
differences of 0.02 in those variables: forward-mode tangents through the ~5e4 flow steps of a
revolution grow about tenfold every half second although the flow is steady (the first
attempt's Jacobian reached 1e5 deg per unit log I_0), so they do not describe the response
of the steady means to a finite change; differences of the steady means do. Then the fitted material is run
from rest for 2 revolutions and measured as b1_convergence measures every row (angle, layer,
top speed, bed rotation ratio, RMS velocity difference), next to the DEM's and the start's.

Run:  python experiments/b1c_calibrate_mu_i.py [--quick] [--out DIR]
--quick: dx 5 mm, 2 iterations (~5 min). Full: 10 iterations, ~45 min on two cores.
Writes DIR/b1c/result.json, calibrated.json (the fitted material, for c1d_tracer_fit.py
--material-file), fields.png (our and the DEM's velocity fields) and profile.png; prints the
table and, last, one JSON line.
"""

from __future__ import annotations

import json
import math
import time

import jax.numpy as jnp
import numpy as np
from b1_drum import X_RANGE, dem_velocity_error
from b1_fidelity_probe import run
from common import PRECISION, log, shared_dir, start

import jaxgran as jg
from jaxgran import bed
from jaxgran.analysis.tracers import nodal_velocity_at
from jaxgran.fit import targets
from jaxgran.fit.calibrate import LevenbergMarquardt
from jaxgran.mechanics.lagrangian import stable_dt

PERIOD, E, WALL_MU = 4.0, 1e5, 0.3
FIT = ("mu_s", "I_0")
START = jg.Params(phi=25.0, rpm=15.0, E=E, mu=WALL_MU, rho=930.0, fill=0.4, d_p=2e-3, rho_s=1500.0)
DEM_ANGLE, PROFILE_WEIGHT = 29.0, 1e4  # [deg]; [1/(m/s)^2]: 1 cm/s weighs as 1 deg


def dem_profile():
    """The DEM's downslope profile: depths [m], the sample points [m] on its normal through the
    axis, the downslope unit vector and the velocities [m/s]."""
    d = np.load(shared_dir() / "dem" / "drum40" / "drum40_flow.npz")
    depth, u, n = d["layer_depth_normal"], d["layer_u_down_normal"], d["layer_count_normal"]
    keep = (n > 0) & (depth >= 5e-4)
    slope, icept = float(d["surface_slope"]), float(d["surface_intercept"])
    beta = math.atan(slope)
    normal = np.array([-math.sin(beta), math.cos(beta)])  # out of the bed
    foot = np.array([-slope * icept, icept]) / (1.0 + slope**2)  # of the normal through the axis
    pts = foot[None] - depth[keep, None] * normal[None]
    return depth[keep], pts, np.asarray(d["downslope_unit_vector"]), u[keep]


def register(window):
    """The two observables, averaged over the last ``window`` [s] of a run."""
    depth, pts, down, _ = dem_profile()

    def angle(traj, save_times):
        sel = save_times >= save_times[-1] - window - 1e-9
        grid = traj.scene.grid
        a = bed.repose_angle(traj.evf, grid, X_RANGE, traj.scene.motion.solid(grid))
        return save_times[sel], a[sel]

    def profile(traj, save_times):
        sel = np.nonzero(save_times >= save_times[-1] - window - 1e-9)[0]
        m = jnp.pad(traj.mechanics.m[sel], ((0, 0), (1, 1), (1, 1)))
        nodal = 0.25 * (m[:, :-1, :-1] + m[:, 1:, :-1] + m[:, :-1, 1:] + m[:, 1:, 1:])
        total = nodal.sum(0)
        # mass-weighted, as bed.time_mean_flow: an empty node does not count as at rest
        vel = (nodal[..., None] * traj.mechanics.vel[sel]).sum(0) / jnp.maximum(total, 1e-12)[..., None]
        v = nodal_velocity_at(vel, traj.scene.grid, np.asarray(pts, vel.dtype))
        return depth, v @ np.asarray(down, vel.dtype)

    for kind, fn, ab in (("drum40_angle", angle, "t"), ("drum40_profile", profile, "depth")):
        if kind not in targets.OBSERVABLES:
            targets.register_observable(kind, fn, abscissa=ab)


def main():
    exp = start(__file__, __doc__)
    dx = 5e-3 if exp.quick else 2e-3
    steps = 2 if exp.quick else 10
    dt = 0.9 * float(stable_dt(E, START.nu, START.rho, dx, 0.5))
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection"), dt=dt, precision=PRECISION,
                           material="mu_i")
    save, run_t, window = 0.1, 1.0 * PERIOD, 0.5 * PERIOD
    register(window)
    clock = time.perf_counter()
    spin = exp.simulate("spin-up", scene, START, 1.5 * PERIOD, save)
    depth, _, _, u_dem = dem_profile()
    t_angle = np.arange(run_t - window, run_t + 1e-9, save)
    tgs = [jg.Target("drum40_angle", tuple(t_angle), (DEM_ANGLE,) * len(t_angle)),
           jg.Target("drum40_profile", tuple(depth), tuple(u_dem), weight=PROFILE_WEIGHT)]
    fit = jg.calibrate(scene, START, tgs, fit=FIT, steps=steps, t_end=run_t, save_every=save,
                       optimizer=LevenbergMarquardt(difference_step=0.02), progress=True,
                       bounds={"mu_s": (0.0, START.mu_2)},
                       initial_state=spin.final, history=exp.path("history.json"))
    fit_s = time.perf_counter() - clock
    log(f"[b1c] fitted {dict((n, float(getattr(fit.params, n))) for n in FIT)} in {fit_s:.0f} s")
    rows, fields = {}, {}
    for label, p in (("start (Jop et al.)", START), ("calibrated", fit.params)):
        r, fm = run(dx, E, 2.0, START.phi, WALL_MU, material="mu_i",
                    material_params={n: float(getattr(p, n)) for n in FIT})
        rows[label] = r
        fields[label] = dem_velocity_error(scene, fm["vel"], fm["evf"], fm["nodal_m"])[1]
    dem = {"angle_deg": 29.0, "layer_m": 0.00987, "u_top_m_s": 0.185, "bed_rotation_ratio": 0.97}
    print(f"{'':>20} {'angle':>6} {'layer[mm]':>9} {'u_top':>6} {'bed_ratio':>9} {'v_rms/DEM':>9}")
    for label, r in rows.items():
        print(f"{label:>20} {r['angle_deg']:6.1f} {r['layer_m'] * 1e3:9.1f} {r['u_top_m_s']:6.3f} "
              f"{r['bed_rotation_ratio']:9.2f} {r['vel_rms_m_s'] / r['dem_rms_speed_m_s']:9.2f}")
    print(f"{'DEM drum40':>20} {29.0:6.1f} {9.9:9.1f} {0.185:6.3f} {0.97:9.2f} {0.0:9.2f}")
    cal = {n: float(getattr(fit.params, n)) for n in FIT}
    origin = "mu(I) mu_s, I_0 fitted by b1c_calibrate_mu_i.py to drum40's angle and profile"
    material = {"material": "mu_i", **cal, "mu_2": START.mu_2, "dx_m": dx, "E_Pa": E, "origin": origin}
    (exp.dir / "calibrated.json").write_text(json.dumps(material, indent=1) + "\n")
    figures(exp, fields, fit)
    exp.finish({"dx_m": dx, "fit": FIT, "fitted": cal, "loss": fit.loss, "history": fit.history,
                "iterations": fit.iterations, "fit_wall_s": fit_s, "rows": rows, "dem": dem})


def figures(exp, fields, fit):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depth, _, _, u_dem = dem_profile()
    x, y = fit.curves[1]
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(u_dem, depth * 1e3, "k.", label="DEM drum40")
    ax.plot(np.asarray(y), np.asarray(x) * 1e3, "-", label="jaxgran, calibrated mu(I)")
    ax.invert_yaxis()
    ax.set_xlabel("downslope velocity [m/s]")
    ax.set_ylabel("depth below the DEM's surface line [mm]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(exp.path("profile.png"), dpi=110)
    plt.close(fig)
    if fields["calibrated"] is None:
        return
    X, Y, ours, demv, ok = fields["calibrated"]
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    for a, (vv, name) in zip(axs, ((ours, "jaxgran, calibrated mu(I)"), (demv, "DEM drum40"))):
        a.quiver(X[ok], Y[ok], vv[..., 0][ok], vv[..., 1][ok], scale=2.0)
        a.set(aspect="equal", title=f"{name}: mean velocity, 2.5 mm cells", xlabel="x [m]", ylabel="y [m]")
    fig.tight_layout()
    fig.savefig(exp.path("fields.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
