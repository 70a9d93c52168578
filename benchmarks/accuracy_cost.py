"""What accuracy costs in time: error against wall-clock time over the numerical knobs, with
the Pareto front of each case marked (issue 13 item 1).

    python benchmarks/accuracy_cost.py [--quick] [--cases a1 a2 c1 c4 b1] [--figures DIR] [--json-out FILE]

Cases and knobs (every combination is one point; ``--quick`` the smaller sets in brackets):

- ``a1``: VALIDATION A1, the 2D Gaussian pulse (``jaxgran.scenes.pulse``, D = 1e-3 m^2/s, released
  10 s before the start, run 10 s, box [-1, 1]^2 m). Knobs: dx 0.08 / 0.04 / 0.02 / 0.01 m
  [0.08 / 0.04 / 0.02], the diffusion number r = D dt / dx^2 of the scene step 0.05 / 0.2,
  float32 / float64. Error: relative L2 of the final field against the exact pulse.
- ``a2``: VALIDATION A2, Zalesak's slotted disk turned once (``jaxgran.scenes.zalesak``, driver
  step 0.01 s, the remap sub-stepping to its CFL inside it). Knobs: n = 50 / 100 / 200 / 400
  cells per side [50 / 100], limiter upwind / minmod / vanleer / mc / superbee, float32 /
  float64. Error: L1 of c against the initial disk, sum |c - c0| dx^2 [m^2].
- ``c1``: VALIDATION C1 through the prediction pipeline (``experiments/predict_drum.py``): drum40's
  flow from the flow solver at the calibrated settings (``experiments/calibrated_params.json``),
  frozen as its mean over half a revolution after one revolution from rest (computed once; its
  cost, printed, is not part of the points), then tracers. Knobs: tracer count 534 / 1068 / 2136
  / 4272 [534 / 2136], tracer step 0.04 / 0.02 / 0.01 / 0.005 s [0.02 / 0.01] (the saves every
  0.05 s either way). Error: RMSE of M around P (the DEM's 5 mm bins) against
  ``drum40_mixing_extra.csv`` over 3 revolutions [1] at the DEM's dump times. The tracers' own
  sampling scatter is part of that error (a count's curve is one draw).

- ``c4``: VALIDATION C4's operator splitting: the prescribed rolling drum (``jaxgran.scenes.prescribed_drum``,
  D = 0.07 m, fill 0.4, 15 rpm, dx = 2 mm) with diffusion, percolation and convection (chi 0.1,
  l_seg 1 mm, d_p 2 mm) from a random bidisperse bed (seed 0), 2 revolutions. Knobs: splitting
  Lie / Strang, the driver step 0.08 / 0.04 / 0.02 / 0.01 s [0.04 / 0.02] (each operator
  sub-steps to its own limit inside it), float32 / float64 [float32]. Error: the RMS difference
  of the segregation index I(t) over the saves (every 0.08 s) against the Strang, 0.0025 s,
  float64 run [-].
- ``b1``: VALIDATION B1, the flow solver's drum40 as the prediction pipeline runs it
  (``experiments/predict_drum.py``: the calibrated mu(I) of ``experiments/calibrated_params.json``,
  fill 0.375, 15 rpm, wall friction 0.3), turned 1.5 revolutions from rest and measured over the
  last half as the DEM README defines it (``experiments/b1_drum.py`` ``flow_measures``). Knobs:
  dx 5 / 3.5 / 2.5 / 2 mm [5 / 3.5], the scaled stiffness E = 1e5 / 1e6 Pa (the step is 0.9 of
  its elastic limit) [1e5], float32 / float64 [float32], and at E = 1e5 Pa in float32 the remap
  every k = 2 / 4 / 8 steps (``GranularMechanics.remap_every``; k = 1 elsewhere) [none], and the
  step at safety 0.9 (0.81 dx / c_p, the presets' step; 0.45 elsewhere) with k = 1 and 4 [4]. Error:
  the RMS difference of the mean velocity against the DEM's 2.5 mm field over the DEM's RMS
  speed [-] (issue 11's measure);
  the table adds the same difference against the sweep's finest point (2 mm, 1e6 Pa, float64;
  in ``--quick`` the finest there is), the angle, layer, top speed, bed rotation ratio and the
  M(t) RMSE of 2136 tracers in this flow's mean over the half revolution, 3 revolutions, against
  the DEM (the pipeline's answer; its sampling floor is ~0.025, case C1; the mean over 4 tracer
  draws, with their spread), with its own Pareto
  front (the one ``jaxgran.setup.presets`` is chosen from). The wall time is the flow run's
  alone.

Wall time: the run compiled first (``jax.jit`` of ``jaxgran.simulate_pure``, or of the tracer run),
then the best of two calls (B1: one call, each point being a minute or more of flow). The flow
solver's cost per simulated second against the DEM is ``benchmarks/vs_dem.py``'s.

A point is on the Pareto front when no other point of its case is both faster and at least as
accurate. Figures: DIR/accuracy_cost_<case>.png (default DIR: docs/img; ``--quick``:
benchmarks/out). Prints one table per case and, last, one JSON object with every point.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from b1_drum import dem_velocity_error, flow_measures  # noqa: E402
from common import dem_csv, dem_fill  # noqa: E402  (experiments/common.py; switches on x64)
from predict_drum import CALIBRATION, TRACER_DT, frozen, mixing_curve  # noqa: E402

import jaxgran as jg  # noqa: E402
from jaxgran.analysis.tracers import binned_mixing_index  # noqa: E402
from jaxgran.core.scheme import LIMITERS  # noqa: E402
from jaxgran.mechanics.lagrangian import stable_dt  # noqa: E402
from jaxgran.setup.initial import gaussian_pulse  # noqa: E402
from jaxgran.transport import tracer_mixing as tm  # noqa: E402

_spec = importlib.util.spec_from_file_location("bench_common", Path(__file__).with_name("common.py"))
bench_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_common)  # benchmarks/common.py (emit, print_machine)

PULSE_D, PULSE_T0, PULSE_T = 1e-3, 10.0, 10.0  # [m^2/s], [s], [s]
ZALESAK_DT, ZALESAK_T = 0.01, 1.0  # [s]
DRUM_DIAMETER, DRUM_PERIOD, BIN = 0.07, 4.0, 5e-3  # [m], [s], [m]
SAVE = 0.05  # tracer save interval [s]
PRECISIONS = ("float32", "float64")


def timed(fn, *args):
    """(best of two calls' wall seconds after a compiling call, the last result)."""
    jax.block_until_ready(fn(*args))
    best, out = np.inf, None
    for _ in range(2):
        clock = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - clock)
    return best, out


def run_scene(scene, params, t_end, save_every):
    """Wall seconds and trajectory of ``simulate_pure`` on ``scene``."""
    fn = jax.jit(lambda p: jg.simulate_pure(scene, p, t_end, save_every))
    return timed(fn, params)


def case_a1(quick: bool) -> list[dict]:
    params = jg.Params(chi=1.0, d_p=float(np.sqrt(PULSE_D)), shear_rate=1.0)
    rows = []
    for dx in (0.08, 0.04, 0.02) if quick else (0.08, 0.04, 0.02, 0.01):
        half = (2 * round(1.0 / dx) + 1) * dx / 2  # odd cell count: one cell at the centre
        for r in (0.05, 0.2):
            for prec in PRECISIONS:
                scene = jg.scenes.pulse(2, dx, half, PULSE_T0, r * dx**2 / PULSE_D, precision=prec)
                wall, traj = run_scene(scene, params, PULSE_T, PULSE_T)
                c = np.asarray(traj.conc[-1, 0], np.float64)
                x = scene.grid.cell_centers(np.float64)
                pulse = gaussian_pulse(x, PULSE_T, PULSE_D, PULSE_T0, (0.0, 0.0))
                exact = scene.initial.scale * np.asarray(pulse)
                err = float(np.sqrt(np.sum((c - exact) ** 2) / np.sum(exact**2)))
                rows.append({"dx_m": dx, "r": r, "precision": prec, "wall_s": wall, "error": err,
                             "label": f"dx {dx:g}, r {r:g}, {prec[-2:]}"})
    return rows


def case_a2(quick: bool) -> list[dict]:
    rows = []
    for n in (50, 100) if quick else (50, 100, 200, 400):
        for lim in LIMITERS:
            for prec in PRECISIONS:
                scene = jg.scenes.zalesak(n, lim, ZALESAK_DT, precision=prec)
                wall, traj = run_scene(scene, jg.Params(rpm=60.0), ZALESAK_T, ZALESAK_T)
                c = np.asarray(traj.conc[:, 0], np.float64)
                err = float(np.sum(np.abs(c[-1] - c[0])) * scene.grid.cell_volume)
                rows.append({"n": n, "limiter": lim, "precision": prec, "wall_s": wall, "error": err,
                             "label": f"n {n}, {lim}, {prec[-2:]}"})
    return rows


def case_c1(quick: bool) -> tuple[list[dict], dict]:
    cal = json.loads(CALIBRATION.read_text())
    params = jg.Params(**cal["params"])
    clock = time.perf_counter()
    flow, period = frozen(DRUM_DIAMETER, dem_fill("drum40"), 15.0, params, cal["numerical"])
    flow_s = time.perf_counter() - clock
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    revs = 1 if quick else 3
    keep = np.asarray(dem["revolutions"]) <= revs + 1e-9
    t_dem, m_dem = np.asarray(dem["revolutions"])[keep] * period, np.asarray(dem["M_aroundP_5mm"])[keep]
    n_saves = int(round(revs * period / SAVE))
    key = jax.random.PRNGKey(0)
    rows = []
    for count in (534, 2136) if quick else (534, 1068, 2136, 4272):
        pts = tm.seed_bed(flow, count, np.random.default_rng(0))
        red = pts[:, 0] < 0
        for dt in (0.02, 0.01) if quick else (0.04, 0.02, 0.01, 0.005):
            per_save = int(round(SAVE / dt))
            fn = jax.jit(lambda p, dt=dt, k=per_save: tm.run(p, flow, key, dt, k, n_saves, params.chi,
                                                             params.d_p))
            wall, traj = timed(fn, pts)
            M = np.asarray(binned_mixing_index(np.asarray(traj), red, BIN))
            ours = np.interp(t_dem, np.arange(n_saves + 1) * SAVE, M)
            err = float(np.sqrt(np.mean((ours - m_dem) ** 2)))
            rows.append({"tracers": count, "tracer_dt_s": dt, "wall_s": wall, "error": err, "revs": revs,
                         "label": f"{count} tracers, dt {dt:g} s"})
    return rows, {"frozen_flow_s": flow_s, "pipeline_tracer_dt_s": TRACER_DT, "revs": revs}


C4_SAVE, C4_T = 0.08, 8.0  # [s]


def c4_scene(splitting: str, dt: float, prec: str):
    """C4's drum with ``splitting`` at the driver step ``dt`` [s] in ``prec``."""
    return jg.scenes.prescribed_drum(diameter=DRUM_DIAMETER, dx=2e-3, split="random", dt=dt, precision=prec,
                                     effects=("diffusion", "percolation", "convection"),
                                     scheme=jg.Scheme(splitting=splitting, max_substeps=256))


def case_c4(quick: bool) -> tuple[list[dict], dict]:
    params = jg.Params(rpm=15.0, fill=0.4, repose=29.0, layer_depth=9.5e-3, d_p=2e-3, chi=0.1, l_seg=1e-3)

    def index(scene):
        wall, traj = run_scene(scene, params, C4_T, C4_SAVE)
        return wall, np.asarray(jg.metrics.segregation_index(traj), np.float64)

    ref_wall, ref = index(c4_scene("strang", 0.0025, "float64"))
    rows = []
    for splitting in ("lie", "strang"):
        for dt in (0.04, 0.02) if quick else (0.08, 0.04, 0.02, 0.01):
            for prec in ("float32",) if quick else PRECISIONS:
                wall, seg = index(c4_scene(splitting, dt, prec))
                rows.append({"splitting": splitting, "dt_s": dt, "precision": prec, "wall_s": wall,
                             "error": float(np.sqrt(np.mean((seg - ref) ** 2))), "I_end": float(seg[-1]),
                             "label": f"{splitting}, dt {dt:g} s, {prec[-2:]}"})
    return rows, {"reference": "strang, dt 0.0025 s, float64", "reference_wall_s": ref_wall,
                  "reference_I_end": float(ref[-1])}


B1_REMAP_EVERY = (2, 4, 8)  # remap intervals swept at E = 1e5 Pa, float32 (k = 1 in the main grid)
B1_SAFETY = 0.9  # the longer step swept (GranularMechanics.safety; 0.5 elsewhere), with k = 1 and 4
B1_SEEDS = 4  # tracer draws per B1 point: M(t)'s RMSE is their mean (the table gives their spread)
B1_DEM = {"angle_deg": 29.0, "layer_m": 0.00987, "u_top_m_s": 0.185, "bed_rotation_ratio": 0.97}


def b1_point(cal: dict, dx: float, E: float, prec: str, period: float, m_dem,
             remap_every: int = 1, safety: float = 0.5) -> tuple[dict, tuple]:
    """One B1 setting: its row and (its mean velocity on the DEM's cells, where it counts)."""
    params = jg.Params(**cal["params"]).replace(rpm=60.0 / period, fill=dem_fill("drum40"), E=E)
    dt = 0.9 * float(stable_dt(E, params.nu, params.rho, dx, safety))
    scene = jg.scenes.drum(diameter=DRUM_DIAMETER, dx=dx, effects=("mechanics", "convection"), dt=dt,
                           precision=prec, material=cal["numerical"]["material"], remap_every=remap_every,
                           safety=safety)
    fn = jax.jit(lambda p: jg.simulate_pure(scene, p, 1.5 * period, period / 80))
    clock = time.perf_counter()
    compiled = fn.lower(params).compile()
    compile_s = time.perf_counter() - clock
    clock = time.perf_counter()
    traj = jax.block_until_ready(compiled(params))
    wall = time.perf_counter() - clock
    fm = flow_measures(scene, traj, period)
    err, (_, _, ours, _, ok) = dem_velocity_error(scene.grid, fm["vel"], fm["evf"], fm["nodal_m"])
    flow = tm.frozen_flow(traj, 0.5 * period, radius=0.5 * DRUM_DIAMETER)
    t_dem, m_ref = m_dem
    rmse = []
    for seed in range(B1_SEEDS):
        t, M = mixing_curve(flow, period, params, float(params.d_p), 0.01, BIN, 3.0, seed=seed)
        rmse.append(float(np.sqrt(np.mean((np.interp(t_dem, t, M) - m_ref) ** 2))))
    row = {"dx_m": dx, "E_Pa": E, "precision": prec, "remap_every": remap_every, "safety": safety,
           "wall_s": wall,
           "compile_s": compile_s,
           "steps": int(round(1.5 * period / dt)), "error": err["rms_m_s"] / err["dem_rms_speed_m_s"],
           "angle_deg": fm["angle_deg"], "layer_m": fm["layer_m"], "u_top_m_s": fm["u_top_m_s"],
           "bed_rotation_ratio": fm["bed_rotation_ratio"],
           "M_rmse": float(np.mean(rmse)), "M_rmse_seeds": rmse,
           "label": f"dx {dx * 1e3:g} mm, E {E:.0e}, {prec[-2:]}"
                    + (f", remap k={remap_every}" if remap_every > 1 else "")
                    + (f", safety {safety:g}" if safety != 0.5 else "")}
    print(f"  b1 {row['label']}: {wall:.1f} s, error {row['error']:.3f}", flush=True)
    return row, (ours, ok)


def case_b1(quick: bool) -> tuple[list[dict], dict]:
    cal = json.loads(CALIBRATION.read_text())
    period = 60.0 / 15.0
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    keep = np.asarray(dem["revolutions"]) <= 3 + 1e-9
    m_dem = np.asarray(dem["revolutions"])[keep] * period, np.asarray(dem["M_aroundP_5mm"])[keep]
    meshes = (5e-3, 3.5e-3) if quick else (5e-3, 3.5e-3, 2.5e-3, 2e-3)
    points = [b1_point(cal, dx, E, prec, period, m_dem)
              for E in ((1e5,) if quick else (1e5, 1e6))
              for prec in (("float32",) if quick else PRECISIONS)
              for dx in meshes]
    points += [b1_point(cal, dx, 1e5, "float32", period, m_dem, remap_every=k)
               for k in (() if quick else B1_REMAP_EVERY) for dx in meshes]
    points += [b1_point(cal, dx, 1e5, "float32", period, m_dem, remap_every=k, safety=B1_SAFETY)
               for k in ((4,) if quick else (1, 4)) for dx in meshes]
    rows = [row for row, _ in points]
    finest = max(range(len(rows)), key=lambda i: (-rows[i]["dx_m"], rows[i]["E_Pa"], rows[i]["precision"],
                                                  -rows[i]["remap_every"], -rows[i]["safety"]))
    ours_ref, ok_ref = points[finest][1]
    for row, (ours, ok) in points:
        both = ok & ok_ref
        diff = np.sqrt(np.mean(np.sum((ours[both] - ours_ref[both]) ** 2, -1)))
        row["error_vs_finest"] = float(diff / np.sqrt(np.mean(np.sum(ours_ref[both] ** 2, -1))))
    return rows, {"finest": rows[finest]["label"], "simulated_s": 1.5 * period, "dem": B1_DEM}


def pareto(rows: list[dict], error: str = "error", flag: str = "on_front") -> None:
    """Mark ``flag``: no other row is faster and at least as accurate in ``error`` (errors
    within 0.1 % of each other count as equal, so float64 does not join the front by round-off
    alone)."""
    best = np.inf
    for r in sorted(rows, key=lambda r: (r["wall_s"], r[error])):
        r[flag] = r[error] < best * (1.0 - 1e-3)
        best = min(best, r[error])


ERRORS = {"a1": "relative L2 error [-]", "a2": "L1 error [m^2]", "c1": "RMSE of M(t) against the DEM [-]",
          "c4": "RMS difference of I(t) from Strang at 0.0025 s [-]",
          "b1": "RMS velocity difference / DEM RMS speed [-]"}
TITLES = {"a1": "A1 2D pulse: error against cost", "a2": "A2 Zalesak disk, one turn",
          "c1": "C1 drum40 mixing, tracers on the frozen flow",
          "c4": "C4 splitting: percolation + diffusion + convection, prescribed drum",
          "b1": "B1 drum40, flow solver (calibrated mu(I)), 1.5 rev"}


def figure(path: Path, case: str, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("error", "on_front", ERRORS[case])]
    if case == "b1":
        panels.append(("M_rmse", "on_front_M", "RMSE of M(t) against the DEM, 2136 tracers [-]"))
    fig, axes = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 4.6), squeeze=False)
    for ax, (error, flag, label) in zip(axes[0], panels):
        t = np.array([r["wall_s"] for r in rows])
        e = np.array([r[error] for r in rows])
        ax.loglog(t, e, "o", color="0.6", ms=4, label="settings")
        front = sorted((r for r in rows if r[flag]), key=lambda r: r["wall_s"])
        ax.loglog([r["wall_s"] for r in front], [r[error] for r in front], "-o", color="C3", ms=5,
                  label="Pareto front")
        for r in front:
            ax.annotate(r["label"], (r["wall_s"], r[error]), fontsize=6, xytext=(3, 3),
                        textcoords="offset points")
        ax.set(xlabel="wall-clock time of the run [s] (this 2-core CPU)", ylabel=label, title=TITLES[case])
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def table(case: str, rows: list[dict]) -> None:
    print(f"\n{TITLES[case]} ({ERRORS[case]}); * = on the Pareto front")
    if case == "b1":
        print("| setting | wall [s] | error vs DEM | vs finest | angle [deg] | layer [mm] | top speed [m/s] "
              f"| bed ratio | M(t) RMSE (mean +- std, {B1_SEEDS} tracer draws) | front (error) | front (M) |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in sorted(rows, key=lambda r: r["wall_s"]):
            print(f"| {r['label']} | {r['wall_s']:.3g} | {r['error']:.3f} | {r['error_vs_finest']:.3f} "
                  f"| {r['angle_deg']:.1f} | {r['layer_m'] * 1e3:.1f} | {r['u_top_m_s']:.3f} "
                  f"| {r['bed_rotation_ratio']:.2f} | {r['M_rmse']:.3f} +- {np.std(r['M_rmse_seeds']):.3f} "
                  f"| {'*' if r['on_front'] else ''} "
                  f"| {'*' if r['on_front_M'] else ''} |")
        print("| DEM drum40 | 568 (its README) | 0 | - | 29.0 | 9.9 | 0.185 | 0.97 | 0 | | |")
        return
    print("| setting | wall [s] | error | front |")
    print("|---|---|---|---|")
    for r in sorted(rows, key=lambda r: r["wall_s"]):
        print(f"| {r['label']} | {r['wall_s']:.3g} | {r['error']:.3g} | {'*' if r['on_front'] else ''} |")


def _without_extra(case):
    return lambda quick: (case(quick), {})


CASES = {"a1": _without_extra(case_a1), "a2": _without_extra(case_a2), "c1": case_c1, "c4": case_c4,
         "b1": case_b1}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the smaller knob sets (under 5 minutes)")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--figures", default=None,
                    help="figure folder (default docs/img; --quick: benchmarks/out)")
    ap.add_argument("--json-out", default=None)
    a = ap.parse_args(argv)
    load = bench_common.print_machine(a.quick)
    figdir = Path(a.figures) if a.figures else ROOT / ("benchmarks/out" if a.quick else "docs/img")
    out: dict = {"quick": a.quick, "load_average": load[0], "cases": {}}
    for case in a.cases:
        clock = time.perf_counter()
        rows, extra = CASES[case](a.quick)
        pareto(rows)
        if case == "b1":
            pareto(rows, "M_rmse", "on_front_M")
        table(case, rows)
        figure(figdir / f"accuracy_cost_{case}.png", case, rows)
        out["cases"][case] = {"rows": rows, **extra, "case_wall_s": time.perf_counter() - clock}
        print(f"({case}: {time.perf_counter() - clock:.0f} s; figure {figdir / f'accuracy_cost_{case}.png'})",
              flush=True)
    return bench_common.emit(out, a.json_out)


if __name__ == "__main__":
    main()
