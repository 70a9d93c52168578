"""What the host driver costs: the chunked ``jaxgran.simulate`` (a compiled chunk per group of
saves, NaN and sub-step checks, the saves copied to the host) against one compiled
``jaxgran.simulate_pure`` of the same run, on the drum that ``benchmarks/vs_dem.py`` races.

    python benchmarks/driver_overhead.py [--preset accurate] [--seconds 0.5] [--repeats 5] [--json-out FILE]

The drum: drum40's calibrated flow (``experiments/calibrated_params.json``, 15 rpm, drum40's
mass) on the drum of ``--preset``, first turned ``--seconds`` from rest (compiling both), then
both ways from that state for ``--seconds`` of simulated time with a save every 0.05 s (the
race's interval), ``simulate`` in 5 chunks (each a compiled call, checked and copied to the
host), in interleaved rounds. Prints the best
and median wall time of each and their ratio; the last line is one JSON object.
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
from common import dem_fill  # noqa: E402  (experiments/common.py; switches on x64)
from predict_drum import CALIBRATION, E  # noqa: E402

import jaxgran as jg  # noqa: E402
from jaxgran.setup import presets  # noqa: E402

SAVE = 0.05  # [s], the race's save interval
_spec = importlib.util.spec_from_file_location("bench_common", Path(__file__).with_name("common.py"))
bench_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_common)  # benchmarks/common.py (emit, print_machine), beside this script


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="accurate", choices=list(presets.PRESETS))
    ap.add_argument("--seconds", type=float, default=0.5, help="simulated time per timed run [s]")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json-out", default=None)
    a = ap.parse_args(argv)
    load = bench_common.print_machine(False)
    cal = json.loads(CALIBRATION.read_text())
    chosen = presets.preset(a.preset)
    params = chosen.params(jg.Params(**cal["params"]).replace(rpm=15.0, fill=dem_fill("drum40"), E=E))
    scene = jg.scenes.drum(diameter=0.07, effects=("mechanics", "convection"), params=params,
                           material=cal["numerical"]["material"], preset=a.preset)
    chunk = max(1, int(round(a.seconds / SAVE)) // 5)
    start = jg.simulate(scene, params, a.seconds, SAVE, chunk_saves=chunk, progress=False).final
    pure = jax.jit(lambda p, s: jg.simulate_pure(scene, p, a.seconds, SAVE, initial_state=s))
    pure = pure.lower(params, start).compile()
    walls: dict[str, list[float]] = {"simulate": [], "simulate_pure": []}
    for _ in range(a.repeats):
        clock = time.perf_counter()
        jg.simulate(scene, params, a.seconds, SAVE, chunk_saves=chunk, progress=False, initial_state=start)
        walls["simulate"].append(time.perf_counter() - clock)
        clock = time.perf_counter()
        jax.block_until_ready(pure(params, start))
        walls["simulate_pure"].append(time.perf_counter() - clock)
    out = {"preset": a.preset, "dx_m": scene.grid.dx, "simulated_s": a.seconds,
           "saves": int(round(a.seconds / SAVE)), "chunk_saves": chunk, "load_average": load[0],
           **{f"{k}_s": {"best": min(v), "median": float(np.median(v)), "all": v} for k, v in walls.items()}}
    out["ratio_best"] = out["simulate_s"]["best"] / out["simulate_pure_s"]["best"]
    out["ratio_median"] = out["simulate_s"]["median"] / out["simulate_pure_s"]["median"]
    print(f"preset {a.preset!r} drum, {a.seconds:g} s simulated, a save every {SAVE:g} s, "
          f"{chunk} saves per chunk: "
          f"simulate {out['simulate_s']['best']:.2f} s best / {out['simulate_s']['median']:.2f} median, "
          f"simulate_pure {out['simulate_pure_s']['best']:.2f} / {out['simulate_pure_s']['median']:.2f}; "
          f"ratio {out['ratio_best']:.3f} (best) / {out['ratio_median']:.3f} (median)")
    return bench_common.emit(out, a.json_out)


if __name__ == "__main__":
    main()
