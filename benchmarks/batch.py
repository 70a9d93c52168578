"""Throughput of batched flow drums: N drums under ``jax.vmap`` in one call against a loop of N
single runs (issue 13 item 6: the calibration and sweep case).

    python benchmarks/batch.py [--quick] [--json-out FILE]

The flow-solver drum (``jaxgran.setup.scenes.drum``, D = 70 mm, effects mechanics + convection,
E = 1e5 Pa, float32) at dx = 5 mm (``--quick``) or 3.5 mm, ``STEPS`` flow steps from rest, for
N = 1, 8 and 32 drums that differ in rpm (10 to 20 rpm): one jitted ``vmap`` of
``jg.simulate_pure`` over the N parameter sets, against a Python loop of N calls of one jitted
single run (compiled once). Both are compiled before timing; each figure is the best of
``REPEATS`` calls, the batched and looped calls interleaved in the same rounds so that the
machine's load touches both alike. It prints drums x steps per second of each and their ratio
(batched / looped), and asserts nothing about them; last line: JSON.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
from common import emit, print_machine

import jaxgran as jg

STEPS, REPEATS = 200, 3
SIZES = (1, 8, 32)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="dx 5 mm, N = 1 and 8")
    ap.add_argument("--json-out", default=None, help="also write the JSON line to this file")
    a = ap.parse_args(argv)
    load = print_machine(a.quick)
    dx = 5e-3 if a.quick else 3.5e-3
    sizes = SIZES[:2] if a.quick else SIZES
    base = jg.Params(phi=25.0, E=1e5, mu=0.3, rho=930.0, fill=0.4)
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection"), params=base, precision="float32")
    t_end = STEPS * scene.dt

    def final_evf(rpm):
        return jg.simulate_pure(scene, base.replace(rpm=rpm), t_end, t_end).evf[-1]

    single = jax.jit(final_evf)
    batched = jax.jit(jax.vmap(final_evf))
    rows = []
    for n in sizes:
        rpms = jnp.linspace(10.0, 20.0, n, dtype=jnp.float32)
        batched(rpms).block_until_ready()  # compile
        single(rpms[0]).block_until_ready()
        best_b = best_l = float("inf")
        for _ in range(REPEATS):
            t = time.perf_counter()
            batched(rpms).block_until_ready()
            best_b = min(best_b, time.perf_counter() - t)
            t = time.perf_counter()
            for r in rpms:
                single(r).block_until_ready()
            best_l = min(best_l, time.perf_counter() - t)
        row = {"drums": n, "batched_drum_steps_per_s": n * STEPS / best_b,
               "looped_drum_steps_per_s": n * STEPS / best_l, "batched_over_looped": best_l / best_b}
        rows.append(row)
        print(f"N = {n:3d}: vmap {row['batched_drum_steps_per_s']:9.0f} drum-steps/s, loop "
              f"{row['looped_drum_steps_per_s']:9.0f}, ratio {row['batched_over_looped']:.2f}", flush=True)
    emit({"benchmark": "batch", "quick": a.quick, "dx_m": dx, "cells": scene.grid.n_cells, "steps": STEPS,
          "load_average": load[0], "rows": rows}, a.json_out)


if __name__ == "__main__":
    main()
