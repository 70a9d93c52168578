"""The 3D return mapping's eigen-solver: cyclic Jacobi (``principal.eigh3``) against LAPACK's
batched ``jnp.linalg.eigh``, alone and inside the 3D flow step, in one run.

    python benchmarks/eigen3.py [--quick] [--json-out FILE]

It prints figures and asserts nothing about them:

1. one eigen-decomposition of n^3 symmetric 3x3 tensors (random, float32 and float64), n = 16,
   32 (``--quick``: 16): ms per call of each solver and their ratio;
2. the 3D flow step of ``benchmarks/flow.py``'s box (n^3 cells, periodic along x and y, a bed
   at rest in its lower half, float32) with each solver: ms per step, fused kernels and custom
   calls in the compiled loop, and the ratio. The LAPACK variant is the same code with
   ``principal.eigh3`` replaced by ``jnp.linalg.eigh`` before tracing.

Timing: ``transport.Timer`` (many steps in one jitted loop, best of several calls), the two
variants in interleaved rounds. The last line printed is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import emit, print_machine  # noqa: E402  (benchmarks/common.py)
from flow import box_scene, composed, params_of, precision, setup_jit  # noqa: E402
from transport import Timer  # noqa: E402

from jaxgran.mechanics import principal  # noqa: E402

JACOBI = principal.eigh3


def solve_times(n: int, dtype: str, repeats: int) -> dict:
    """ms per call of each solver on n^3 random symmetric tensors."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(n**3, 3, 3))
    with precision(dtype):
        t = jnp.asarray(a + np.swapaxes(a, -1, -2), dtype)
        out = {}
        for name, fn in (("jacobi", jax.jit(JACOBI)), ("lapack", jax.jit(jnp.linalg.eigh))):
            jax.block_until_ready(fn(t))
            best = np.inf
            for _ in range(repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(fn(t))
                best = min(best, time.perf_counter() - t0)
            out[name] = 1e3 * best
    out["lapack_over_jacobi"] = out["lapack"] / out["jacobi"]
    return out


def step_times(n: int, target_s: float, repeats: int) -> dict:
    """ms per 3D flow step with each solver (float32), interleaved."""
    timers = {}
    for name, solver in (("jacobi", JACOBI), ("lapack", jnp.linalg.eigh)):
        principal.eigh3 = solver  # read at trace time by the custom-JVP maps
        try:
            scene = box_scene(n, "float32")
            with precision("float32"):
                params = params_of("float32")
                kin, state = setup_jit(scene, params)
                timers[name] = Timer(composed(scene), state, params, kin, jnp.asarray(scene.dt, "float32"),
                                     target_s)
                timers[name].sample()
        finally:
            principal.eigh3 = JACOBI
    with precision("float32"):
        for _ in range(repeats):
            for timer in timers.values():
                timer.sample()
    out = {}
    for name, timer in timers.items():
        text = timer.compiled.as_text()
        out[name] = {"ms_per_step": 1e3 * timer.figures()["s_per_step"], "fusions": text.count(", kind=k"),
                     "custom_calls": text.count("custom-call(")}
    out["lapack_over_jacobi"] = out["lapack"]["ms_per_step"] / out["jacobi"]["ms_per_step"]
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n = 16 only, fewer repeats")
    ap.add_argument("--json-out", help="also write the JSON figures to this file")
    args = ap.parse_args(argv)
    sizes = (16,) if args.quick else (16, 32)
    repeats, target_s = (3, 0.1) if args.quick else (7, 0.25)
    load = print_machine(args.quick)
    result = {"id": "eigen3", "quick": args.quick, "load": load, "solve": {}, "step": {}}
    print(f"\n{'tensors':>8} {'dtype':>8} {'Jacobi ms':>10} {'LAPACK ms':>10} {'LAPACK / Jacobi':>16}")
    for n in sizes:
        for dtype in ("float32", "float64"):
            r = solve_times(n, dtype, repeats)
            result["solve"][f"{n}^3 {dtype}"] = r
            print(f"{n**3:>8} {dtype:>8} {r['jacobi']:>10.2f} {r['lapack']:>10.2f} "
                  f"{r['lapack_over_jacobi']:>16.2f}")
    print(f"\n3D flow step (box n^3, float32): {'ms/step':>8} {'fusions':>8} {'custom calls':>13}")
    for n in sizes:
        r = step_times(n, target_s, repeats)
        result["step"][f"{n}^3"] = r
        for name in ("jacobi", "lapack"):
            q = r[name]
            print(f"{n:>3}^3 {name:>8}: {q['ms_per_step']:>8.2f} {q['fusions']:>8d} {q['custom_calls']:>13d}")
        print(f"      LAPACK / Jacobi: {r['lapack_over_jacobi']:.2f}")
    emit(result, args.json_out)
    return result


if __name__ == "__main__":
    main()
