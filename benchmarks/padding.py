"""The stencils' padded neighbour arrays: fused into their consumers or written once, in the
flow step, in one run.

    python benchmarks/padding.py [--quick] [--json-out FILE]

It prints figures and asserts nothing about them. ``jaxgran.core.stencils.face_neighbours``
pads a cell field (edge copies, or wrapped) and slices the padded array 2 or 4 times; with
``stencils.WRITE_PADS`` (the default) the padded array is written once behind
``lax.optimization_barrier`` before it is sliced, without it XLA fuses the padding's
concatenate into every consumer. For each case the composed flow step (``("mechanics", "convection")``,
float32, from its set-up state) is compiled both ways and timed in interleaved rounds:

1. the B1 drum (``benchmarks/flow.py``'s, D = 70 mm) at dx = 2 mm, 39^2 cells (2D);
2. the 3D box of ``benchmarks/flow.py`` (16^3 cells, no bodies);
3. B4's high-shear mixer (``jaxgran.setup.scenes.bladed_mixer`` with
   ``experiments/b4_high_shear_mixer.py``'s vessel, bed and three blades), 34 x 34 x 13 cells
   (without ``--quick`` only).

Printed per case and variant: ms per step (best of the rounds), the fused kernels in the
compiled loop, and the ratio fused / written; the largest relative difference of the two
variants' states after the same steps (round-off: XLA orders the arithmetic differently).
The last line printed is one JSON object with every figure.
"""

from __future__ import annotations

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
from common import emit, print_machine  # noqa: E402  (benchmarks/common.py)
from flow import FLOW, box_scene, composed, drum_scene, fusions, params_of, precision, setup_jit  # noqa: E402
from transport import Timer  # noqa: E402

from jaxgran.core import stencils  # noqa: E402
from jaxgran.setup.scenes import bladed_mixer  # noqa: E402

B4 = dict(diameter=0.15, shaft=0.016, fill_height=0.02, blades=3, blade_height=0.02, blade_thickness=0.01,
          rake_deg=45.0, bevel_deg=45.0, bottom_gap=0.005, tip_gap=0.005)  # as b4_high_shear_mixer.py


def scene_of(case: str):
    if case == "drum 2 mm (2D)":
        return drum_scene(2e-3, FLOW, "float32")
    if case == "box 16^3 (3D)":
        return box_scene(16, "float32")
    return bladed_mixer(effects=FLOW, precision="float32", **B4)


def timer_of(case: str, written: bool, target_s: float) -> Timer:
    """The compiled flow step of ``case`` with the padded arrays written (or fused);
    ``stencils.WRITE_PADS`` is read at trace time and restored after."""
    keep = stencils.WRITE_PADS
    stencils.WRITE_PADS = written
    try:
        scene = scene_of(case)
        with precision("float32"):
            params = params_of("float32")
            kin, state = setup_jit(scene, params)
            return Timer(composed(scene), state, params, kin, jnp.asarray(scene.dt, "float32"), target_s)
    finally:
        stencils.WRITE_PADS = keep


def largest_difference(a, b) -> float:
    """Largest difference of two states' float leaves, relative to each leaf's largest value."""
    out = 0.0
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        if jnp.issubdtype(x.dtype, jnp.floating) and x.size > 1:
            scale = max(float(jnp.max(jnp.abs(x))), 1e-30)
            out = max(out, float(jnp.max(jnp.abs(x - y))) / scale)
    return out


def compare(case: str, target_s: float, repeats: int) -> dict:
    timers = {"fused": timer_of(case, False, target_s), "written": timer_of(case, True, target_s)}
    steps = min(t.steps for t in timers.values())
    with precision("float32"):
        for t in timers.values():
            t.steps = steps  # the same work in both, so their states can be compared
        for _ in range(repeats):
            for t in timers.values():
                t.sample()
    out = {name: {"ms_per_step": 1e3 * t.figures()["s_per_step"],
                  "fusions": fusions(t)} for name, t in timers.items()}
    out["fused_over_written"] = out["fused"]["ms_per_step"] / out["written"]["ms_per_step"]
    out["steps"] = steps
    out["state_difference"] = largest_difference(timers["fused"].out, timers["written"].out)
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the drum and the box only, fewer repeats")
    ap.add_argument("--json-out", help="also write the JSON figures to this file")
    args = ap.parse_args(argv)
    cases = ["drum 2 mm (2D)", "box 16^3 (3D)"] + ([] if args.quick else ["B4 mixer 34x34x13 (3D)"])
    repeats, target_s = (3, 0.2) if args.quick else (7, 0.5)
    load = print_machine(args.quick)
    result = {"id": "padding", "quick": args.quick, "load": load, "cases": {}}
    print(f"\n{'case':>24} {'fused ms':>9} {'written ms':>11} {'fused / written':>16} "
          f"{'fusions f / w':>14} {'state diff':>11}")
    for case in cases:
        r = compare(case, target_s, repeats)
        result["cases"][case] = r
        print(f"{case:>24} {r['fused']['ms_per_step']:>9.3f} {r['written']['ms_per_step']:>11.3f} "
              f"{r['fused_over_written']:>16.2f} {r['fused']['fusions']:>6d} / {r['written']['fusions']:<6d} "
              f"{r['state_difference']:>11.1e}", flush=True)
    emit(result, args.json_out)
    return result


if __name__ == "__main__":
    main()
