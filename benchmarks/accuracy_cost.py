"""What accuracy costs in time: error against wall-clock time over the numerical knobs, with
the Pareto front of each case marked (issue 13 item 1).

    python benchmarks/accuracy_cost.py [--quick] [--cases a1 a2 c1] [--figures DIR] [--json-out FILE]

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

Wall time: the run compiled first (``jax.jit`` of ``jaxgran.simulate_pure``, or of the tracer run),
then the best of two calls. B1 (the flow solver's drum: dx, E, float32 / float64 against the DEM)
is not swept here: its error-and-cost table is ``experiments/b1_convergence.py``'s (each point is
minutes of flow), and the flow solver's cost per simulated second against the DEM is
``benchmarks/vs_dem.py``'s.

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
from common import dem_csv, dem_fill  # noqa: E402  (experiments/common.py; switches on x64)
from predict_drum import CALIBRATION, TRACER_DT, frozen  # noqa: E402

import jaxgran as jg  # noqa: E402
from jaxgran.analysis.tracers import binned_mixing_index  # noqa: E402
from jaxgran.core.scheme import LIMITERS  # noqa: E402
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


def pareto(rows: list[dict]) -> None:
    """Mark ``on_front``: no other row is faster and at least as accurate (errors within 0.1 %
    of each other count as equal, so float64 does not join the front by round-off alone)."""
    best = np.inf
    for r in sorted(rows, key=lambda r: (r["wall_s"], r["error"])):
        r["on_front"] = r["error"] < best * (1.0 - 1e-3)
        best = min(best, r["error"])


ERRORS = {"a1": "relative L2 error [-]", "a2": "L1 error [m^2]", "c1": "RMSE of M(t) against the DEM [-]"}
TITLES = {"a1": "A1 2D pulse: error against cost", "a2": "A2 Zalesak disk, one turn",
          "c1": "C1 drum40 mixing, tracers on the frozen flow"}


def figure(path: Path, case: str, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    t = np.array([r["wall_s"] for r in rows])
    e = np.array([r["error"] for r in rows])
    ax.loglog(t, e, "o", color="0.6", ms=4, label="settings")
    front = sorted((r for r in rows if r["on_front"]), key=lambda r: r["wall_s"])
    ax.loglog([r["wall_s"] for r in front], [r["error"] for r in front], "-o", color="C3", ms=5,
              label="Pareto front")
    for r in front:
        ax.annotate(r["label"], (r["wall_s"], r["error"]), fontsize=6, xytext=(3, 3),
                    textcoords="offset points")
    ax.set(xlabel="wall-clock time of the run [s] (this 2-core CPU)", ylabel=ERRORS[case], title=TITLES[case])
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def table(case: str, rows: list[dict]) -> None:
    print(f"\n{TITLES[case]} ({ERRORS[case]}); * = on the Pareto front")
    print("| setting | wall [s] | error | front |")
    print("|---|---|---|---|")
    for r in sorted(rows, key=lambda r: r["wall_s"]):
        print(f"| {r['label']} | {r['wall_s']:.3g} | {r['error']:.3g} | {'*' if r['on_front'] else ''} |")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the smaller knob sets (under 5 minutes)")
    ap.add_argument("--cases", nargs="+", default=["a1", "a2", "c1"], choices=["a1", "a2", "c1"])
    ap.add_argument("--figures", default=None,
                    help="figure folder (default docs/img; --quick: benchmarks/out)")
    ap.add_argument("--json-out", default=None)
    a = ap.parse_args(argv)
    load = bench_common.print_machine(a.quick)
    figdir = Path(a.figures) if a.figures else ROOT / ("benchmarks/out" if a.quick else "docs/img")
    out: dict = {"quick": a.quick, "load_average": load[0], "cases": {}}
    for case in a.cases:
        clock = time.perf_counter()
        if case == "c1":
            rows, extra = case_c1(a.quick)
        else:
            rows, extra = (case_a1 if case == "a1" else case_a2)(a.quick), {}
        pareto(rows)
        table(case, rows)
        figure(figdir / f"accuracy_cost_{case}.png", case, rows)
        out["cases"][case] = {"rows": rows, **extra, "case_wall_s": time.perf_counter() - clock}
        print(f"({case}: {time.perf_counter() - clock:.0f} s; figure {figdir / f'accuracy_cost_{case}.png'})",
              flush=True)
    return bench_common.emit(out, a.json_out)


if __name__ == "__main__":
    main()
