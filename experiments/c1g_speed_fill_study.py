"""C1g: the calibrated drum's mixing over speed x fill, as one vmapped study (issue 15 item 8).

Shows: drum40's drum (D = 0.07 m, colours left / right at rest) with the calibrated flow material
and tracer chi of experiments/calibrated_params.json (mu(I) fitted to drum40, chi to its M(t))
and a preset's numerics (``balanced``: dx 2.5 mm, float32, remap every 4 steps, the step at 0.9
of its limit; ``--quick``: ``fast``, 5 mm), at 7.5 / 15 / 30 rpm x fill 0.3 / 0.4 / 0.5, from
rest for 16 s (2 / 4 / 8 revolutions):

1. the flow of all nine drums in one ``jg.sweep`` call (one compiled, vmapped batch), its
   outputs the nodal velocity and evf of every 0.05 s save;
2. the mixing of each by tracers in its own unsteady flow (``tracer_mixing.flow_series``, the
   running mean over 0.25 s; as the pipeline predicts drum40, ``c1f_frozen_vs_unsteady.py``),
   drum40's grain count per bed area (2136 at its fill), the three speeds of a fill in one
   vmapped tracer call;
3. the same nine flows as a loop of single ``simulate_pure`` runs (compiled once), timed, for
   the throughput ratio (each way with its one compilation), and their saved fields against
   the sweep's.

M(t) on 5 mm bins as the DEM bins its grains (``binned_mixing_index``), against revolutions, at
1, 2, 4 and 8 revolutions, and the mean rate dM / d(revolution) over the first two (a line
fitted to M against revolutions: within 16 s most runs are still far from their plateau, where
the fit of M = M0 + N0 exp(-k t) of VALIDATION.md D is degenerate, k -> 0 with M0 -> infinity).
Figure: M against revolutions, one panel per fill.

Run:  python experiments/c1g_speed_fill_study.py [--quick] [--out DIR]
(--quick: the ``fast`` preset, 4 s). Writes DIR/c1g/speed_fill.png and result.json; prints the
table and, last, one JSON line.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import dem_fill, log, start  # noqa: E402  (switches on x64)

import jaxgran as jg  # noqa: E402
from jaxgran.analysis.tracers import binned_mixing_index  # noqa: E402
from jaxgran.setup import presets  # noqa: E402
from jaxgran.transport import tracer_mixing as tm  # noqa: E402

CALIBRATION = Path(__file__).resolve().parent / "calibrated_params.json"
DIAMETER, SAVE, SMOOTH = 0.07, 0.05, 0.25  # [m], [s], [s]
TRACER_DT, PER_SAVE = 0.01, 5  # [s], tracer steps per save
RPMS, FILLS = (7.5, 15.0, 30.0), (0.3, 0.4, 0.5)
DEM_GRAINS = 2136  # drum40's grains, at its continuum fill dem_fill("drum40")


def flow_outputs(traj):
    return {"vel": traj.mechanics.vel, "evf": traj.evf}


def flows(scene, params, t_end: float) -> tuple[dict, dict]:
    """The nine flows as one sweep and as a loop of single runs (module docstring, 1 and 3)."""
    grid = {"rpm": RPMS, "fill": FILLS}
    clock = time.perf_counter()
    study = jg.sweep(scene, params, grid, t_end, SAVE, outputs=flow_outputs)
    sweep_s = time.perf_counter() - clock
    single = jax.jit(lambda p: flow_outputs(jg.simulate_pure(scene, p, t_end, SAVE)))
    clock = time.perf_counter()
    single(params).__getitem__("evf").block_until_ready()  # compile once
    compile_s = time.perf_counter() - clock
    clock = time.perf_counter()
    diff = 0.0
    for i, rpm in enumerate(RPMS):
        for j, fill in enumerate(FILLS):
            one = single(params.replace(rpm=rpm, fill=fill))
            diff = max(diff, float(np.max(np.abs(np.asarray(one["evf"]) - study["evf"][i, j]))))
    loop_s = time.perf_counter() - clock + compile_s  # each way with its one compilation
    n_steps = int(round(t_end / scene.dt))
    n = len(RPMS) * len(FILLS)
    cost = {"sweep_s": sweep_s, "loop_s": loop_s, "loop_compile_s": compile_s,
            "sweep_drum_steps_per_s": n * n_steps / sweep_s, "loop_drum_steps_per_s": n * n_steps / loop_s,
            "sweep_over_loop_throughput": loop_s / sweep_s, "max_evf_difference": diff,
            "flow_steps_per_run": n_steps}
    return study, cost


def mixing(scene, params, study, t_end: float) -> dict:
    """M(t) of tracers in each flow (module docstring, 2): {(rpm, fill): (t [s], M)}."""
    n_saves = int(round(t_end / SAVE))
    t = np.arange(n_saves + 1) * SAVE
    key = jax.random.PRNGKey(0)
    out, clock = {}, time.perf_counter()
    for j, fill in enumerate(FILLS):
        stack = [tm.flow_series(t, study["vel"][i, j], study["evf"][i, j], scene.grid, 0.0, SMOOTH,
                                radius=0.5 * DIAMETER) for i in range(len(RPMS))]
        batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *stack)
        n = int(round(DEM_GRAINS * fill / dem_fill("drum40")))
        pts = jnp.stack([jnp.asarray(tm.seed_bed(f, n, np.random.default_rng(0)))
                         for f in stack])
        run = jax.vmap(lambda p, f: tm.run(p, f, key, TRACER_DT, PER_SAVE, n_saves, params.chi, params.d_p))
        traj = np.asarray(run(pts, batch))
        for i, rpm in enumerate(RPMS):
            red = np.asarray(pts[i, :, 0]) < 0.0
            out[(rpm, fill)] = (t, np.asarray(binned_mixing_index(traj[i], red, 5e-3)), n)
    log(f"[c1g] tracers: {time.perf_counter() - clock:.1f} s")
    return out


def main():
    exp = start(__file__, __doc__)
    name = "fast" if exp.quick else "balanced"
    t_end = 4.0 if exp.quick else 16.0
    cal = json.loads(CALIBRATION.read_text())
    params = presets.preset(name).params(jg.Params(**cal["params"]).replace(rpm=15.0, fill=0.4))
    scene = jg.scenes.drum(diameter=DIAMETER, effects=("mechanics", "convection"), params=params,
                           material=cal["numerical"]["material"], preset=name)
    log(f"[c1g] preset {name!r}: {scene.grid.shape} cells, dt {scene.dt:.3g} s, {scene.precision}")
    study, cost = flows(scene, params, t_end)
    curves = mixing(scene, params, study, t_end)
    rows = {}
    marks = (1, 2, 4, 8)
    heads = " ".join(f"{'M ' + str(r) + ' rev':>8}" for r in marks)
    print(f"{'rpm':>5} {'fill':>5} {'tracers':>7} {heads} {'dM/drev':>8}")
    for (rpm, fill), (t, M, n) in curves.items():
        revs = t * rpm / 60.0
        at = {r: float(np.interp(r, revs, M)) if r <= revs[-1] + 1e-9 else None for r in marks}
        first = revs <= min(2.0, revs[-1]) + 1e-9
        rate = float(np.polyfit(revs[first], M[first], 1)[0])
        rows[f"{rpm:g} rpm, fill {fill:g}"] = {"rpm": rpm, "fill": fill, "tracers": n, "M_at_revolutions": at,
                                               "dM_per_rev_first_two": rate, "t_s": t, "M": M}
        cells = " ".join(f"{v:>8.3f}" if v is not None else f"{'-':>8}" for v in at.values())
        print(f"{rpm:>5g} {fill:>5g} {n:>7d} {cells} {rate:>8.3f}")
    print(f"flow: one sweep {cost['sweep_s']:.1f} s, compilation included "
          f"({cost['sweep_drum_steps_per_s']:.0f} drum-steps/s) "
          f"against a loop of 9 single runs {cost['loop_s']:.1f} s "
          f"({cost['loop_drum_steps_per_s']:.0f} drum-steps/s, "
          f"{cost['loop_compile_s']:.1f} s of it compiling): {cost['sweep_over_loop_throughput']:.2f}x the "
          f"loop's throughput; evf equal to {cost['max_evf_difference']:.1e}")
    figure(exp, rows, name)
    exp.finish({"preset": name, "t_end_s": t_end, "dx_m": scene.grid.dx, "precision": scene.precision,
                "params": params.to_dict(), "cost": cost, "rows": rows})


def figure(exp, rows, name) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(FILLS), figsize=(4.2 * len(FILLS), 3.6), sharey=True)
    for a, fill in zip(axes, FILLS):
        for rpm in RPMS:
            r = rows[f"{rpm:g} rpm, fill {fill:g}"]
            a.plot(r["t_s"] * rpm / 60.0, r["M"], label=f"{rpm:g} rpm")
        a.set(title=f"fill {fill:g}", xlabel="revolutions [-]")
        a.legend(fontsize=7)
    axes[0].set_ylabel("mixing index M (tracers, 5 mm bins) [-]")
    fig.suptitle(f"calibrated drum40 drum, preset {name!r}: one vmapped sweep of 9 flows")
    fig.tight_layout()
    fig.savefig(exp.path("speed_fill.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
