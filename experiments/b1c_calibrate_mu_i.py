"""B1c: the mu(I) material calibrated against drum40's flow (issue 11), at the converged
numerical settings of b1_convergence.py.

Numerical settings (fixed, not fitted): dx = 2 mm (= d_p), E = 1e5 Pa, dt 0.9 of its elastic
limit, float64, the flow scenes' remap (van Leer fields, superbee + THINC free surface), the drum40
geometry (D = 0.07 m, 15 rpm, wall friction mu = 0.3, bulk density 930 kg/m^3, grains
d_p = 2 mm of rho_s = 1500 kg/m^3), filled with drum40's mass at that density
(``common.dem_fill``: 0.375; the DEM's 40 % chord holds a looser packing, docs/theory.md
section 9). Material parameters fitted: mu_s and I_0 of mu(I) (mu_2 kept at Jop et al.'s
0.643), from ``--start`` (default Jop et al.'s glass beads, 0.382 and 0.279;
``mu_i_drum40_superbee.json``, the fit of the same targets made with the superbee-only free
surface before THINC, is the start of the installed fit).

Procedure: the drum spins up from rest for 1.5 revolutions with the starting parameters; every
calibration run continues from that state (``jg.calibrate(initial_state=...)``) for one
revolution and is measured over its last half revolution as b1_convergence measures its rows
(``b1_drum.flow_measures``: DEM README definitions): the dynamic angle at every save, and the
flowing-layer thickness, top downslope speed and RMS velocity difference against the DEM's
2.5 mm field (``b1_drum.dem_velocity_error``) of the mean flow (a host callback into the
NumPy post-processing). The loss is the sum of the squared errors against the DEM's 29.0 deg,
9.87 mm, 0.185 m/s and a zero difference, each in units of issue 11's tolerance (1 deg, 15 %,
20 %, 0.2 of the DEM field's RMS speed).
Levenberg-Marquardt steps on those residuals (``jg.fit.calibrate.LevenbergMarquardt``), I_0 in
log space, mu_s as a sigmoid onto (0, mu_2), the Jacobian from central differences of 0.02
in those variables (differences of the steady means: the measures are NumPy callbacks, and
the exact derivative of a revolution's ~5e4 steps was unbounded before the vapour's
derivatives were cut, g3_tangent_growth.py).
Then the fitted material is run from rest for 2 revolutions and measured as every
b1_convergence row (angle, layer, top speed, bed rotation ratio, RMS velocity difference),
next to the DEM's and the start's.

Run:  python experiments/b1c_calibrate_mu_i.py [--quick] [--out DIR] [--start FILE] [--steps N]
--quick: dx 5 mm, 2 iterations (~2 min). Full: 10 iterations (``--start
mu_i_drum40_superbee.json --steps 12`` for the installed fit: 71 min on two cores with other
jobs).
Writes DIR/b1c/result.json, calibrated.json (the fitted material; experiments/mu_i_drum40.json
is a copy, c1d_tracer_fit.py's default flow material), history.json, fields.png (our and the
DEM's velocity fields) and profile.png (the start's, the fit's and the DEM's profiles); prints
the table and, last, one JSON line.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import numpy as np
from b1_drum import X_RANGE, dem_velocity_error, mean_flow_measures
from b1_fidelity_probe import run
from common import PRECISION, dem_fill, log, shared_dir, start

import jaxgran as jg
from jaxgran import bed
from jaxgran.fit import targets
from jaxgran.fit.calibrate import LevenbergMarquardt
from jaxgran.mechanics.lagrangian import stable_dt

HERE = Path(__file__).resolve().parent
PERIOD, E, WALL_MU = 4.0, 1e5, 0.3
FILL = dem_fill("drum40")  # the DEM's mass at 930 kg/m^3 (0.375; its 40 % chord holds 6.7 % less than 0.4)
FIT = ("mu_s", "I_0")
BASE = jg.Params(phi=25.0, rpm=15.0, E=E, mu=WALL_MU, rho=930.0, fill=FILL, d_p=2e-3, rho_s=1500.0)
DEM = {"angle_deg": 29.0, "layer_m": 0.00987, "u_top_m_s": 0.185, "bed_rotation_ratio": 0.97}
# issue 11's tolerances: each target's error counts in units of its own (the RMS velocity
# difference in units of 0.2 of the DEM field's RMS speed)
TOLERANCE = {"angle_deg": 1.0, "layer_m": 0.15 * DEM["layer_m"], "u_top_m_s": 0.2 * DEM["u_top_m_s"],
             "vel_rms_ratio": 0.2}


def dem_profile():
    """The DEM's downslope profile on the normal to its surface line through the axis: depths
    [m] and velocities [m/s]."""
    d = np.load(shared_dir() / "dem" / "drum40" / "drum40_flow.npz")
    depth, u, n = d["layer_depth_normal"], d["layer_u_down_normal"], d["layer_count_normal"]
    keep = n > 0
    return depth[keep], u[keep]


def register(window):
    """The observables, over the last ``window`` [s] of a run: the angle at every save, and
    (layer, top speed, RMS velocity difference against the DEM's field) over their tolerances,
    measured by ``b1_drum``'s NumPy post-processing of the mean fields (a host callback: the
    fit's Jacobian is by differences, so the measure need not be differentiable)."""

    def angle(traj, save_times):
        sel = save_times >= save_times[-1] - window - 1e-9
        grid = traj.scene.grid
        a = bed.repose_angle(traj.evf, grid, X_RANGE, traj.scene.motion.solid(grid))
        return save_times[sel], a[sel]

    def flow(traj, save_times):
        sel = np.nonzero(save_times >= save_times[-1] - window - 1e-9)[0]
        grid, solid = traj.scene.grid, traj.scene.motion.solid(traj.scene.grid)

        def measure(vel, m, evf, solid):
            fm = mean_flow_measures(grid, np.asarray(solid), np.asarray(vel), np.asarray(m), np.asarray(evf))
            err, _ = dem_velocity_error(grid, fm["vel"], fm["evf"], fm["nodal_m"])
            ratio = err["rms_m_s"] / err["dem_rms_speed_m_s"]
            return np.array([fm["layer_m"] / TOLERANCE["layer_m"], fm["u_top_m_s"] / TOLERANCE["u_top_m_s"],
                             ratio / TOLERANCE["vel_rms_ratio"]], vel.dtype)

        vel, m, evf = traj.mechanics.vel[sel], traj.mechanics.m[sel], traj.evf[sel]
        y = jax.pure_callback(measure, jax.ShapeDtypeStruct((3,), vel.dtype), vel, m, evf, solid)
        return np.array([0.0, 1.0, 2.0]), y

    for kind, fn, ab in (("drum40_angle", angle, "t"), ("drum40_flow", flow, "index")):
        if kind not in targets.OBSERVABLES:
            targets.register_observable(kind, fn, abscissa=ab)


def extra(p):
    p.add_argument("--start", default=None,
                   help="material JSON to start from (default: Jop et al.'s beads, mu_i_glass_beads.json)")
    p.add_argument("--steps", type=int, default=None, help="Levenberg-Marquardt iterations (default 10)")


def main():
    exp = start(__file__, __doc__, extra)
    dx = 5e-3 if exp.quick else 2e-3
    steps = exp.args.steps or (2 if exp.quick else 10)
    first = json.loads((HERE / (exp.args.start or "mu_i_glass_beads.json")).read_text())
    START = BASE.replace(**{n: first[n] for n in (*FIT, "mu_2")})
    dt = 0.9 * float(stable_dt(E, START.nu, START.rho, dx, 0.5))
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection"), dt=dt, precision=PRECISION,
                           material="mu_i")
    save, run_t, window = 0.1, 1.0 * PERIOD, 0.5 * PERIOD
    register(window)
    clock = time.perf_counter()
    spin = exp.simulate("spin-up", scene, START, 1.5 * PERIOD, save)
    t_angle = np.arange(run_t - window, run_t + 1e-9, save)
    tgs = [jg.Target("drum40_angle", tuple(t_angle), (DEM["angle_deg"],) * len(t_angle)),
           jg.Target("drum40_flow", (0.0, 1.0, 2.0),
                     (DEM["layer_m"] / TOLERANCE["layer_m"], DEM["u_top_m_s"] / TOLERANCE["u_top_m_s"], 0.0),
                     weight=3.0)]
    fit = jg.calibrate(scene, START, tgs, fit=FIT, steps=steps, t_end=run_t, save_every=save,
                       optimizer=LevenbergMarquardt(difference_step=0.02), progress=True,
                       bounds={"mu_s": (0.0, START.mu_2)},
                       initial_state=spin.final, history=exp.path("history.json"))
    fit_s = time.perf_counter() - clock
    log(f"[b1c] fitted {dict((n, float(getattr(fit.params, n))) for n in FIT)} in {fit_s:.0f} s")
    rows, fields = {}, {}
    for label, p in (("start", START), ("calibrated", fit.params)):
        r, fm = run(dx, E, 2.0, START.phi, WALL_MU, material="mu_i", fill=FILL,
                    material_params={n: float(getattr(p, n)) for n in FIT})
        rows[label] = r
        fields[label] = dem_velocity_error(scene.grid, fm["vel"], fm["evf"], fm["nodal_m"])[1]
    print(f"{'':>20} {'angle':>6} {'layer[mm]':>9} {'u_top':>6} {'bed_ratio':>9} {'v_rms/DEM':>9}")
    for label, r in rows.items():
        print(f"{label:>20} {r['angle_deg']:6.1f} {r['layer_m'] * 1e3:9.1f} {r['u_top_m_s']:6.3f} "
              f"{r['bed_rotation_ratio']:9.2f} {r['vel_rms_m_s'] / r['dem_rms_speed_m_s']:9.2f}")
    print(f"{'DEM drum40':>20} {29.0:6.1f} {9.9:9.1f} {0.185:6.3f} {0.97:9.2f} {0.0:9.2f}")
    cal = {n: float(getattr(fit.params, n)) for n in FIT}
    origin = ("mu(I) mu_s, I_0 fitted by b1c_calibrate_mu_i.py to drum40's dynamic angle, flowing-layer "
              "thickness, top speed and velocity field (mu_2 Jop et al.'s), at dx = d_p = "
              f"{dx * 1e3:g} mm, E = {E:g} Pa, fill {FILL:.4f} (the DEM's mass at 930 kg/m^3)")
    material = {"material": "mu_i", **cal, "mu_2": START.mu_2, "dx_m": dx, "E_Pa": E, "origin": origin}
    (exp.dir / "calibrated.json").write_text(json.dumps(material, indent=1) + "\n")
    figures(exp, fields, rows)
    exp.finish({"dx_m": dx, "fit": FIT, "fitted": cal, "loss": fit.loss, "history": fit.history,
                "iterations": fit.iterations, "fit_wall_s": fit_s, "rows": rows, "dem": DEM,
                "tolerance": TOLERANCE})


def figures(exp, fields, rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    depth, u_dem = dem_profile()
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(u_dem, depth * 1e3, "k.", label="DEM drum40")
    for label, r in rows.items():
        prof = r["profile"]
        ax.plot(prof["u_down_m_s"], np.asarray(prof["depth_m"]) * 1e3, "-", label=f"jaxgran, {label}")
    ax.set_ylim(30, -4)
    ax.set_xlabel("mean downslope velocity [m/s]")
    ax.set_ylabel("depth below the surface, on the normal through the axis [mm]")
    ax.legend(fontsize=8)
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
