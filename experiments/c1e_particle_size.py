"""C1e: the particle size in D = chi gamma_dot d_p^2 (issue 12 item 7), chi fixed.

The drum40 set-up (filled with its mass, ``common.dem_fill``) through the calibrated
prediction pipeline of ``predict_drum.py`` (flow
solver to steady rolling, frozen mean flow, random-walk tracers, M around P on the DEM's 5 mm
bins) for grains of d_p = 1.3 mm (the literature drum that drum40 enlarged) and 2 mm (drum40)
with the material and chi of ``experiments/calibrated_params.json`` unchanged. The grain size
enters twice: the flow (mu(I)'s inertial number and its mesh rule dx = d_p: one flow per size)
and D = chi gamma_dot d_p^2. Two samplings: as the DEM would count each size (as many tracers
as a 10 mm slab holds grains, so 1.3 mm grains give 3.6 times more), and with the same tracer
count for both.

Expectation: D scales with d_p^2, so 1.3 mm grains diffuse about 0.42 times as fast (times the
ratio of their shear rates); how much the flow (hence convection) changes with d_p is what the
two flows show.

Run:  python experiments/c1e_particle_size.py [--quick] [--out DIR]
(--quick: one revolution, on meshes 2.5 x coarser than the mesh rule's)
Writes DIR/c1e/result.json and mixing.png; prints M at 1 / 2 / 3 revolutions and, last, JSON.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from common import dem_fill, start  # noqa: E402  (switches on x64)
from predict_drum import CALIBRATION, frozen, grains, mixing_curve  # noqa: E402

import jaxgran as jg  # noqa: E402
from jaxgran.io import plot  # noqa: E402

SIZES = (1.3e-3, 2e-3)  # [m]
DEPTH = 0.01  # drum40's slab depth [m]


def main():
    exp = start(__file__, __doc__)
    cal = json.loads(CALIBRATION.read_text())
    params = jg.Params(**cal["params"])
    numerical = dict(cal["numerical"], **({"dx_per_d_p": 2.5} if exp.quick else {}))
    revs = 1.0 if exp.quick else 3.0
    same_depth = DEPTH * (SIZES[0] / SIZES[1]) ** 3  # the 2 mm count, in 1.3 mm grains
    curves, rows = {}, {}
    for d in SIZES:
        p = params.replace(d_p=d)
        flow, period = frozen(0.07, dem_fill("drum40"), 15.0, p, numerical)
        for label, depth in (("DEM count", DEPTH), ("equal count", same_depth if d == SIZES[0] else DEPTH)):
            if label == "equal count" and d == SIZES[1]:
                continue  # the same run as its DEM count
            t, M = mixing_curve(flow, period, p, d, depth, 5e-3, revs)
            name = f"d_p = {d * 1e3:g} mm, {label} ({grains(flow, d, depth)} tracers)"
            curves[name] = (t / period, M)
            rows[name] = {f"{n:g}": float(np.interp(n * period, t, M)) for n in np.arange(1, revs + 0.5)}
            print(f"{name:>46}: " + "  ".join(f"M({k}) {v:.3f}" for k, v in rows[name].items()), flush=True)
    plot.index_curves(exp.path("mixing.png"), curves, ylabel="M around P, 5 mm bins", xlabel="revolutions",
                      title=f"drum40 set-up, chi = {params.chi:.3g} fixed: particle size")
    exp.finish({"chi": params.chi, "sizes_m": SIZES, "M_at_revolutions": rows,
                "D_ratio_expected": (SIZES[0] / SIZES[1]) ** 2})


if __name__ == "__main__":
    main()
