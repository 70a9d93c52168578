"""A small built-in timing of the solver, for ``jaxgran bench`` where ``benchmarks/transport.py``
(the full benchmark, in a source checkout) is not at hand.

It times the steps of the prescribed rolling drum (diffusion + convection, Strang splitting, the
default scheme) in one jitted ``lax.fori_loop``, best of several calls, in the scene's precision.
"""

from __future__ import annotations

import time

import jax
import numpy as np


def timing(quick: bool = True) -> dict:
    """Compile time [s], time per step [ms] and cell-updates per second of the drum step.

    ``quick``: dx = 1.5 mm (49^2 cells), 50 steps per call, best of 3; otherwise dx = 0.75 mm
    (97^2 cells), 200 steps per call, best of 5.
    """
    from ..core.params import Params
    from ..setup.scenes import prescribed_drum
    from .driver import setup
    from .step import compose

    dx, steps, repeats = (1.5e-3, 50, 3) if quick else (0.75e-3, 200, 5)
    scene = prescribed_drum(dx=dx, effects=("diffusion", "convection"))
    params = Params(chi=0.1, d_p=2e-3, rpm=15.0, fill=0.4, repose=29.0, layer_depth=9.5e-3)
    kin, state = jax.jit(setup, static_argnums=0)(scene, params)
    step = compose(scene)

    @jax.jit
    def run(state, params, kin):
        return jax.lax.fori_loop(0, steps, lambda i, s: step(s, params, kin, scene.dt), state)

    start = time.perf_counter()
    out = jax.block_until_ready(run(state, params, kin))
    compile_s = time.perf_counter() - start
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        out = jax.block_until_ready(run(state, params, kin))
        best = min(best, time.perf_counter() - start)
    per_step = best / steps
    return {
        "benchmark": "built-in drum step (diffusion + convection, Strang)",
        "grid": list(scene.grid.shape),
        "dtype": scene.precision,
        "steps_per_call": steps,
        "compile_s": round(compile_s, 3),
        "ms_per_step": round(1e3 * per_step, 4),
        "cell_updates_per_s": round(scene.grid.n_cells / per_step, 1),
        "finite": bool(np.isfinite(np.asarray(out.conc)).all()),
        "backend": jax.default_backend(),
    }
