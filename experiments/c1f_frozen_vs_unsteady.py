"""C1f: is the frozen flow good enough? Tracers in the frozen mean flow against tracers in the
flow as it evolves (issue 12 item 3), and what each costs per revolution.

Set-up: the prediction pipeline's drum40 (``predict_drum.py``: D = 0.07 m, 15 rpm, drum40's mass,
the flow material, mesh rule and chi of ``experiments/calibrated_params.json``, E = 1e5 Pa).
The flow solver turns one revolution from rest to steady rolling and then goes on for three
more, saving every 0.05 s. Tracers coloured x < 0 (as many as the DEM's 2136 grains, M around P
on its 5 mm bins, tracer step 0.01 s) then follow the three revolutions twice, with the same
noise: (a) frozen: the mean flow of the half revolution after the spin-up, as the calibration
and the predictions use it; (b) unsteady: the flow of each 0.05 s save interval (velocity and
evf averaged over 0.25 s, so that its shear rate is coarse-grained in time like the frozen
one's). Target: M differs by <= 0.03 at 1 / 2 / 3 revolutions; as a single save carries the
binned index's sampling scatter, also printed: the mean difference over +-0.1 revolution around
each mark and the RMS difference over every save. The cost: wall seconds per
revolution of the flow solver (what a two-way run pays every revolution; compiled beforehand)
against the frozen tracer run (what a calibration iteration pays once the flow is frozen;
compiled beforehand).

Run:  python experiments/c1f_frozen_vs_unsteady.py [--quick] [--out DIR]
--quick: one revolution followed. Writes DIR/c1f/result.json and mixing.png; prints the table
and, last, one JSON line.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from common import dem_csv, dem_fill, start  # noqa: E402  (switches on x64)
from predict_drum import CALIBRATION, PER_SAVE, TRACER_DT, E, flow_scene  # noqa: E402

import jaxgran as jg  # noqa: E402
from jaxgran.analysis.tracers import binned_mixing_index  # noqa: E402
from jaxgran.io import plot  # noqa: E402
from jaxgran.transport import tracer_mixing as tm  # noqa: E402

DIAMETER, PERIOD, N_GRAINS, SMOOTH = 0.07, 4.0, 2136, 0.25


def main():
    exp = start(__file__, __doc__)
    revs = 1 if exp.quick else 3
    cal = json.loads(CALIBRATION.read_text())
    params = jg.Params(**cal["params"]).replace(rpm=15.0, fill=dem_fill("drum40"), E=E)
    scene, dx = flow_scene(DIAMETER, params, cal["numerical"])
    run = frozen_and_unsteady(scene, params, revs)
    curves = {f"tracers, {name} flow": (t / PERIOD, M) for name, (t, M) in run["curves"].items()}
    table = {name: {f"{n}": float(np.interp(n * PERIOD, t, M)) for n in range(1, revs + 1)}
             for name, (t, M) in run["curves"].items()}
    wall, flow_s_per_rev, save = run["tracer_s_per_rev"], run["flow_s_per_rev"], run["save_s"]
    per_rev = int(round(PERIOD / save))
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    diff = {k: table["unsteady"][k] - table["frozen"][k] for k in table["frozen"]}
    # single saves carry the binned index's sampling scatter; the curves compared as a whole:
    (_, m_f), (_, m_u) = curves["tracers, frozen flow"], curves["tracers, unsteady flow"]
    rms_diff = float(np.sqrt(np.mean((m_u - m_f) ** 2)))
    window = int(round(0.1 * PERIOD / save))  # +-0.1 revolution around each mark
    windowed = {k: float(np.mean(m_u[max(int(k) * per_rev - window, 0):int(k) * per_rev + window + 1]
                                 - m_f[max(int(k) * per_rev - window, 0):int(k) * per_rev + window + 1]))
                for k in table["frozen"]}
    for name in table:
        print(f"{name:>9}: " + "  ".join(f"M({k}) {v:.3f}" for k, v in table[name].items())
              + f"   {wall[name]:.2f} s per revolution", flush=True)
    print("unsteady - frozen: " + "  ".join(f"{k} rev {v:+.3f}" for k, v in diff.items()))
    print("unsteady - frozen, mean over +-0.1 rev: "
          + "  ".join(f"{k} rev {v:+.3f}" for k, v in windowed.items())
          + f"; RMS over every save {rms_diff:.3f}")
    print(f"flow solver: {flow_s_per_rev:.1f} s per revolution = {flow_s_per_rev / wall['frozen']:.0f} x the "
          f"frozen tracer run")
    ref = None
    if dem is not None:
        ref = ("DEM drum40", np.asarray(dem["revolutions"]), np.asarray(dem["M_aroundP_5mm"]))
    plot.index_curves(exp.path("mixing.png"), curves, ylabel="M around P, 5 mm bins", xlabel="revolutions",
                      reference=ref, title=f"drum40, chi = {params.chi:.3g}: frozen vs unsteady flow")
    exp.finish({"M_at_revolutions": table, "unsteady_minus_frozen": diff,
                "max_abs_difference": max(abs(v) for v in diff.values()),
                "unsteady_minus_frozen_windowed": windowed, "rms_difference": rms_diff,
                "tracer_s_per_rev": wall, "flow_solver_s_per_rev": flow_s_per_rev,
                "flow_over_frozen_cost": flow_s_per_rev / wall["frozen"], "smooth_s": SMOOTH,
                "dx_m": dx, "params": params.to_dict()})


def frozen_and_unsteady(scene, params, revs: int) -> dict:
    """drum40's mixing after ``revs`` revolutions with tracers both ways (module docstring):
    the flow solver turns one revolution from rest (also compiling it), then ``revs`` more,
    timed; tracers follow the frozen mean flow of the first half revolution after the spin-up
    and the unsteady flow of every save, each compiled first, then timed.

    Returns {"curves": {"frozen" | "unsteady": (t [s], M around P on 5 mm bins)},
    "tracer_s_per_rev": {...} [s], "flow_s_per_rev" [s], "spin_s" (the spin-up's wall clock,
    compilation included) [s], "save_s" [s]}."""
    save = TRACER_DT * PER_SAVE
    per_rev = int(round(PERIOD / save))  # one compiled chunk per revolution, compiled by the spin-up
    clock = time.perf_counter()
    spin = jg.simulate(scene, params, PERIOD, save, chunk_saves=per_rev, progress=False)
    spin_s = time.perf_counter() - clock
    clock = time.perf_counter()
    follow = jg.simulate(scene, params, revs * PERIOD, save, chunk_saves=per_rev, progress=False,
                         initial_state=spin.final)
    flow_s_per_rev = (time.perf_counter() - clock) / revs
    frozen = tm.frozen_flow(_head(follow, 0.5 * PERIOD), 0.5 * PERIOD, radius=0.5 * DIAMETER)
    unsteady = tm.unsteady_flow(follow, float(follow.t[0]), SMOOTH, radius=0.5 * DIAMETER)
    n_saves = int(round(revs * PERIOD / save))
    pts = tm.seed_bed(frozen, N_GRAINS, np.random.default_rng(0))
    key = jax.random.PRNGKey(0)
    curves, wall = {}, {}
    for name, flow in (("frozen", frozen), ("unsteady", unsteady)):
        run = jax.jit(lambda p, f: tm.run(p, f, key, TRACER_DT, PER_SAVE, n_saves, params.chi, params.d_p))
        run(pts, flow).block_until_ready()  # compile
        clock = time.perf_counter()
        traj = np.asarray(run(pts, flow))
        wall[name] = (time.perf_counter() - clock) / revs
        M = np.asarray(binned_mixing_index(traj, pts[:, 0] < 0, 5e-3))
        curves[name] = (np.arange(n_saves + 1) * save, M)
    return {"curves": curves, "tracer_s_per_rev": wall, "flow_s_per_rev": flow_s_per_rev,
            "spin_s": spin_s, "save_s": save}


def _head(traj, window):
    """``traj`` cut to its saves within ``window`` [s] of its start (for frozen_flow, which
    averages the last ``window`` of what it is given)."""
    keep = int(np.searchsorted(np.asarray(traj.t), float(traj.t[0]) + window + 1e-9))
    return jg.Trajectory(traj.t[:keep], traj.evf[:keep], traj.conc[:keep], traj.final, traj.scene,
                         jax.tree_util.tree_map(lambda a: a[:keep], traj.mechanics))


if __name__ == "__main__":
    main()
