"""jaxgran against LIGGGHTS on drum40, in one run: wall seconds per simulated second of each,
their ratio, and how close each jaxgran mode gets to the DEM's mixing curve (issue 13 item 4).

    python benchmarks/vs_dem.py [--quick] [--presets fast balanced accurate] [--json-out FILE]

1. The DEM: ``shared/dem/drum40``'s own input (``in.drum`` with the variables of its
   ``params.sh``) run by ``liggghts`` (serial, one core, as the reference was made) in a
   temporary folder for a short physical time: settling 0.4 s as in the reference, then
   ``DEM_SPIN_REVS`` revolutions of rotation (``--quick``: a quarter of it) and ``DEM_MIX_REVS`` of
   the coloured mixing stage (every dump of the reference kept, so the cost includes its
   output). LIGGGHTS prints ``Loop time of T on 1 procs for N steps`` after every ``run``:
   the rotating stages' sum of T over their simulated time is the DEM's cost per simulated
   second of the rolling drum; the whole process's wall clock over the whole simulated time is
   the reference README's definition (568 s for 16.5 s). The same at the literature's 1.3 mm
   grains (``dp = dp2 = 1.3 mm``, dt = 1e-5 s, the step scaled with the Rayleigh time;
   3.6 times the grains; the quick stage lengths), skipped with ``--quick``. Without
   ``liggghts`` on PATH this part prints why and is skipped (``apt-get install liggghts``:
   Debian's LIGGGHTS-PUBLIC 3.8.0, the reference's build).
2. jaxgran on the same drum, the prediction pipeline's settings (``experiments/predict_drum.py``:
   the calibrated flow material and chi of ``experiments/calibrated_params.json``, dx = d_p =
   2 mm, E = 1e5 Pa, float64, drum40's mass) through ``c1f_frozen_vs_unsteady.frozen_and_unsteady``:
   the flow solver turns one revolution from rest, then ``REVS`` revolutions (``--quick``: 1);
   two-way: tracers in the evolving flow, the flow solver's cost plus theirs; frozen: tracers
   in the mean flow of half a revolution, their cost alone (the flow they need is the spin-up's
   1.5 revolutions, counted in the time to the answer). M around P on the DEM's 5 mm bins against
   ``drum40_mixing_extra.csv`` over the revolutions followed: RMSE at the DEM's dump times.
   Also the flow step's cost at dx = 1.3 mm, the mesh that the rule dx = d_p gives 1.3 mm
   grains (timed over ``FINE_T`` s from rest after compiling; skipped with ``--quick``).
   ``--presets``: item 2 again (both tracer modes, no 1.3 mm mesh) on the drum of each named
   preset (``jaxgran.setup.presets``: its dx per d_p, precision, E, remap interval and step
   safety), each with its speed-up.
3. Time to the drum40 answer (settling or spin-up, then 3 revolutions of mixing): the DEM's
   16.5 s of simulated time at the rates measured here (settling at its own rate); jaxgran's
   spin-up (compilation included) plus 3 revolutions at the measured cost per revolution.

Targets (issue 13): two-way >= 10x faster than LIGGGHTS, frozen >= 300x. The last line printed
is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import numpy as np  # noqa: E402
from c1f_frozen_vs_unsteady import DIAMETER, PERIOD, frozen_and_unsteady  # noqa: E402  (switches on x64)
from common import dem_fill  # noqa: E402  (experiments/common.py: the experiments' module of that name)
from predict_drum import CALIBRATION, E, flow_scene  # noqa: E402

import jaxgran as jg  # noqa: E402
from jaxgran.setup import presets  # noqa: E402

DEM_DIR = ROOT.parent / "shared" / "dem" / "drum40"
DEM_SETTLE_S = 0.4  # settling as the reference [s]
DEM_SPIN_REVS, DEM_MIX_REVS = 0.25, 0.05  # rotating stages of the short DEM run [revolutions]
DEM_REFERENCE = {"settle_s": 0.45, "rotate_s": 16.05}  # the reference run's stages (16.5 s)
FINE_DP, FINE_DT = 1.3e-3, 1e-5  # the literature's grains [m], their step [s]
REVS = 3  # revolutions of mixing followed (the DEM curve's)
FINE_T = 0.2  # [s] simulated for the 1.3 mm mesh's flow-step cost
_spec = importlib.util.spec_from_file_location("bench_common", Path(__file__).with_name("common.py"))
bench_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_common)  # benchmarks/common.py (emit, print_machine), beside this script
LOOP = re.compile(r"Loop time of ([\d.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms")


def dem_variables(dp: float | None = None, dt: float | None = None, quick: bool = False) -> dict:
    """``params.sh``'s LIGGGHTS variables with the short run's stage lengths (and grain size
    ``dp`` [m], step ``dt`` [s] if given)."""
    text = (DEM_DIR / "params.sh").read_text()
    args = re.search(r'LIGARGS="([^"]*)"', text).group(1).split()
    var = {args[i + 1]: args[i + 2] for i in range(0, len(args), 3) if args[i] == "-var"}
    spin = DEM_SPIN_REVS * (0.25 if quick else 1.0)
    var.update(tsettle=str(DEM_SETTLE_S), nrevspin=str(spin), tavg=str(min(0.1, 0.5 * spin * PERIOD)),
               nrevmix=str(DEM_MIX_REVS))
    if dp is not None:
        var.update(dp=str(dp), dp2=str(dp))
    if dt is not None:
        var.update(dt=str(dt))
    return var


def run_dem(var: dict) -> dict:
    """LIGGGHTS on drum40's input with ``var`` in a temporary folder; the cost per simulated
    second of settling and of rotation, and the whole process's."""
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copy(DEM_DIR / "in.drum", tmp)
        os.makedirs(Path(tmp) / "post")
        cmd = ["liggghts", "-in", "in.drum", "-log", "log.liggghts"]
        for k, v in var.items():
            cmd += ["-var", k, v]
        clock = time.perf_counter()
        out = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        wall = time.perf_counter() - clock
    if out.returncode != 0:
        raise RuntimeError(f"liggghts failed ({out.returncode}): {out.stdout[-2000:]}{out.stderr[-2000:]}")
    loops = [(float(t), int(n), int(a)) for t, n, a in LOOP.findall(out.stdout)]
    dt = float(var["dt"])
    # the runs of in.drum: settle, after the cut, rotate, rotate with flow dumps, mix
    settle, cut, rotate = loops[0], loops[1], loops[2:]
    rot_wall, rot_sim = sum(t for t, _, _ in rotate), dt * sum(n for _, n, _ in rotate)
    sim = dt * sum(n for _, n, _ in loops)
    return {"dp_m": float(var["dp"]), "dt_s": dt, "grains": rotate[-1][2] if rotate else cut[2],
            "settle_s_per_sim_s": settle[0] / (dt * settle[1]),
            "rotate_s_per_sim_s": rot_wall / rot_sim, "rotate_sim_s": rot_sim,
            "process_wall_s": wall, "simulated_s": sim, "process_s_per_sim_s": wall / sim,
            "drum40_answer_s": (DEM_REFERENCE["settle_s"] * settle[0] / (dt * settle[1])
                                + DEM_REFERENCE["rotate_s"] * rot_wall / rot_sim)}


def rmse_against_dem(t, M, revs: int) -> float | None:
    """RMSE of our M(t) (t [s] from colouring) at the DEM's dump times up to ``revs``."""
    path = DEM_DIR / "drum40_mixing_extra.csv"
    if not path.exists():
        return None
    dem = np.genfromtxt(path, delimiter=",", names=True)
    keep = dem["revolutions"] <= revs + 1e-9
    ours = np.interp(dem["revolutions"][keep] * PERIOD, t, M)
    return float(np.sqrt(np.mean((ours - dem["M_aroundP_5mm"][keep]) ** 2)))


def jaxgran_side(revs: int, fine: bool, preset: str | None = None) -> dict:
    """Both tracer modes on the calibrated drum, and the 1.3 mm mesh's flow cost if ``fine``
    (module docstring, item 2); with ``preset``, the drum of that preset (dx, precision, E)
    instead of the pipeline's settings."""
    cal = json.loads(CALIBRATION.read_text())
    params = jg.Params(**cal["params"]).replace(rpm=15.0, fill=dem_fill("drum40"), E=E)
    if preset is None:
        scene, dx = flow_scene(DIAMETER, params, cal["numerical"])
    else:
        params = presets.preset(preset).params(params)
        scene = jg.scenes.drum(diameter=DIAMETER, effects=("mechanics", "convection"), params=params,
                               material=cal["numerical"]["material"], preset=preset)
        dx = scene.grid.dx
    res = frozen_and_unsteady(scene, params, revs)
    flow_rev, tracer_rev = res["flow_s_per_rev"], res["tracer_s_per_rev"]
    out = {"dx_m": dx, "precision": scene.precision, "revs": revs, "spin_s": res["spin_s"],
           "flow_s_per_rev": flow_rev,
           "tracer_s_per_rev": tracer_rev,
           "two_way_s_per_sim_s": (flow_rev + tracer_rev["unsteady"]) / PERIOD,
           "frozen_s_per_sim_s": tracer_rev["frozen"] / PERIOD,
           "M_rmse": {k: rmse_against_dem(t, M, revs) for k, (t, M) in res["curves"].items()},
           "drum40_answer_s": {
               "two_way": res["spin_s"] + REVS * (flow_rev + tracer_rev["unsteady"]),
               "frozen": res["spin_s"] + 0.5 * flow_rev + REVS * tracer_rev["frozen"]}}
    if fine:
        p = params.replace(d_p=FINE_DP)
        scene, dx = flow_scene(DIAMETER, p, cal["numerical"])
        jg.simulate(scene, p, FINE_T, FINE_T, progress=False)  # compile
        clock = time.perf_counter()
        jg.simulate(scene, p, FINE_T, FINE_T, progress=False)
        out["fine_mesh"] = {"dx_m": dx, "flow_s_per_sim_s": (time.perf_counter() - clock) / FINE_T,
                            "cells": list(scene.grid.shape)}
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short DEM run, 1 revolution, no 1.3 mm cases")
    ap.add_argument("--presets", nargs="*", default=[], choices=list(presets.PRESETS),
                    help="also race the drum of each of these presets (jaxgran.setup.presets)")
    ap.add_argument("--json-out", default=None)
    a = ap.parse_args(argv)
    load = bench_common.print_machine(a.quick)
    figures: dict = {"quick": a.quick, "load_average": load[0], "dem": None}
    if shutil.which("liggghts") is None:
        print("DEM: skipped, no liggghts on PATH (apt-get install liggghts: LIGGGHTS-PUBLIC 3.8.0)")
    else:
        figures["dem"] = {"2mm": run_dem(dem_variables(quick=a.quick))}
        if not a.quick:
            figures["dem"]["1.3mm"] = run_dem(dem_variables(FINE_DP, FINE_DT, quick=True))
        for size, d in figures["dem"].items():
            print(f"DEM {size} ({d['grains']} grains, dt {d['dt_s']:g} s): rotating "
                  f"{d['rotate_s_per_sim_s']:.1f} s per simulated s, settling {d['settle_s_per_sim_s']:.1f}, "
                  f"whole process {d['process_s_per_sim_s']:.1f} ({d['process_wall_s']:.0f} s for "
                  f"{d['simulated_s']:.2f} s); drum40's 16.5 s at these rates: {d['drum40_answer_s']:.0f} s",
                  flush=True)
    ours = jaxgran_side(1 if a.quick else REVS, fine=not a.quick)
    figures["jaxgran"] = ours
    print(f"jaxgran, dx {ours['dx_m'] * 1e3:g} mm: flow solver {ours['flow_s_per_rev'] / PERIOD:.1f} s per "
          f"simulated s; two-way (flow + tracers) {ours['two_way_s_per_sim_s']:.2f}, frozen tracers "
          f"{ours['frozen_s_per_sim_s']:.3f}; M RMSE against the DEM over {ours['revs']} rev: two-way "
          f"{ours['M_rmse']['unsteady']:.3f}, frozen {ours['M_rmse']['frozen']:.3f}")
    figures["presets"] = {}
    for name in a.presets:
        row = jaxgran_side(1 if a.quick else REVS, fine=False, preset=name)
        figures["presets"][name] = row
        print(f"jaxgran preset {name!r} (dx {row['dx_m'] * 1e3:g} mm, {row['precision']}): flow solver "
              f"{row['flow_s_per_rev'] / PERIOD:.1f} s per simulated s; two-way "
              f"{row['two_way_s_per_sim_s']:.2f}, frozen {row['frozen_s_per_sim_s']:.3f}; M RMSE two-way "
              f"{row['M_rmse']['unsteady']:.3f}, frozen {row['M_rmse']['frozen']:.3f}", flush=True)
    if "fine_mesh" in ours:
        print(f"jaxgran flow solver at dx = 1.3 mm ({ours['fine_mesh']['cells']} cells): "
              f"{ours['fine_mesh']['flow_s_per_sim_s']:.1f} s per simulated s")
    if figures["dem"]:
        dem = figures["dem"]["2mm"]["rotate_s_per_sim_s"]
        ratios = {"two_way": dem / ours["two_way_s_per_sim_s"], "frozen": dem / ours["frozen_s_per_sim_s"]}
        answer = figures["dem"]["2mm"]["drum40_answer_s"]
        to_answer = {k: answer / v for k, v in ours["drum40_answer_s"].items()}
        figures.update(speedup_per_sim_s=ratios, speedup_to_answer=to_answer)
        print(f"faster than LIGGGHTS per simulated second of rolling: two-way {ratios['two_way']:.1f}x "
              f"(target 10x), frozen {ratios['frozen']:.0f}x (target 300x); to drum40's answer "
              f"({answer:.0f} s for the DEM): two-way {to_answer['two_way']:.1f}x, frozen "
              f"{to_answer['frozen']:.1f}x")
        for name, row in figures["presets"].items():
            row["speedup_per_sim_s"] = {"two_way": dem / row["two_way_s_per_sim_s"],
                                        "frozen": dem / row["frozen_s_per_sim_s"]}
            row["speedup_to_answer"] = {k: answer / v for k, v in row["drum40_answer_s"].items()}
            print(f"  preset {name!r}: two-way {row['speedup_per_sim_s']['two_way']:.1f}x, frozen "
                  f"{row['speedup_per_sim_s']['frozen']:.0f}x per simulated second; to the answer "
                  f"{row['speedup_to_answer']['two_way']:.1f}x / {row['speedup_to_answer']['frozen']:.1f}x")
        if "1.3mm" in figures["dem"]:
            fine = figures["dem"]["1.3mm"]["rotate_s_per_sim_s"]
            figures["dem_1.3mm_over_2mm"] = fine / dem
            print(f"DEM at 1.3 mm grains: {fine / dem:.1f}x its 2 mm cost; jaxgran at the same 2 mm mesh: "
                  f"unchanged, at the mesh rule's 1.3 mm: "
                  f"{ours['fine_mesh']['flow_s_per_sim_s'] / (ours['flow_s_per_rev'] / PERIOD):.1f}x")
    return bench_common.emit(figures, a.json_out)


if __name__ == "__main__":
    main()
