"""Cost of gradients through a run, by AD mode and checkpointing, and of vmapped sweeps.

    python benchmarks/gradients.py [--quick] [--parts prescribed flow sweep] [--json-out FILE]

The run: the prescribed drum at dx = 3.5 mm (22 x 22 cells, float64), diffusion + convection
(Strang), chi = 0.1, dt = 10 ms, 100 saves; the scalar is the sum of the mixing index over the
saves. For 1e3, 1e4 and 1e5 steps (``--quick``: 1e3, 1e4) it times

- ``primal``: the jitted run;
- ``jvp``: forward mode, ``jax.jvp`` in chi (one tangent);
- ``grad``: reverse mode through ``jaxgran.simulate_pure``, whose save interval is
  ``jax.checkpoint``-ed (the carry of each save is kept; an interval is recomputed backwards);
- ``grad_no_checkpoint``: reverse mode through the same scan of ``jaxgran.run.step.compose`` steps
  built here without ``jax.checkpoint`` (every step's residuals are kept).

The flow part: the flow drum (dx = 5 mm, E = 1e5 Pa, 30 rpm, float64) from rest through 1e4
flow steps in 10 saves (1e3 steps per save; ``--quick``: 2e3), the scalar its final surface
angle, the parameter phi: the primal run, forward mode, and reverse mode with each
``Scheme.checkpoint`` (``"save"``: one save interval's per-step residuals at a time;
``"nested"``: about sqrt(steps) checkpointed blocks per interval), each with the memory the
run adds to the compiled process (peak minus the resident memory after compiling: XLA's
compilation of the reverse pass itself takes 1-2 GB here and is the same order either way).

Each case runs in a fresh subprocess, so its peak resident memory (``ru_maxrss``) is its own;
the figures are the compile time, the run time (best of up to 3 calls after compiling), the
ratio to the primal run, the resident memory after compiling and the peak. A reverse-mode case
whose memory, extrapolated linearly in the steps from the smaller cases, would exceed half the
machine's memory is skipped and says so.

The scene's ``max_substeps`` is 2 (what convection needs here). A cap of 16 (the default)
costs the primal nothing (skipped sub-steps are a ``lax.cond``), but reverse mode pays for
every capped sub-step: the ``cap16`` cases show it at 1e3 steps.

The sweep part compares ``jaxgran.fit.sweep`` over 16 and 64 chi values (one vmapped call) with a
Python loop of one jitted run per value, for caps 2 and 16 (under ``vmap`` every run pays the
full cap), 100 steps each: runs per second. The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

from common import emit  # benchmarks/common.py, beside this script

DX, DT, SAVES, CHI = 3.5e-3, 0.01, 100, 0.1
FLOW_SAVES = 10  # the flow cases: 1e3 flow steps per save at 1e4 steps


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def _case(spec: dict) -> dict:
    """Run one case in this (fresh) process."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxgran as jg
    from jaxgran.run.driver import plan, setup
    from jaxgran.run.step import compose

    if spec["kind"].startswith("flow"):
        return _flow_case(jax, jg, spec)
    scene = jg.scenes.prescribed_drum(
        dx=DX,
        effects=("diffusion", "convection"),
        dt=DT,
        scheme=jg.Scheme(max_substeps=spec["cap"]),
        precision="float64",
    )
    base = jg.Params(chi=CHI)
    if spec["kind"] == "sweep":
        return _sweep_case(jax, jg, scene, base, spec)
    steps = spec["steps"]
    t_end = steps * DT
    save_every = t_end / SAVES

    def loss_checkpointed(chi):
        traj = jg.simulate_pure(scene, base.replace(chi=chi), t_end, save_every)
        return jnp.sum(jg.metrics.mixing_index(traj))

    def loss_plain(chi):
        # the driver's scan of scans, without jax.checkpoint on the save interval
        params = base.replace(chi=chi)
        n_saves, per_save, dt = plan(scene, t_end, save_every)
        step = compose(scene)
        kin, s0 = setup(scene, params)

        def interval(s, _):
            s, _ = jax.lax.scan(lambda s, _: (step(s, params, kin, dt), None), s, None, length=per_save)
            return s, (s.t, s.evf, s.conc)

        final, (t, evf, conc) = jax.lax.scan(interval, s0, None, length=n_saves)
        cat = lambda a, b: jnp.concatenate([a[None], b])  # noqa: E731
        traj = jg.Trajectory(cat(s0.t, t), cat(s0.evf, evf), cat(s0.conc, conc), final, scene)
        return jnp.sum(jg.metrics.mixing_index(traj))

    fn = {
        "primal": loss_checkpointed,
        "jvp": lambda c: jax.jvp(loss_checkpointed, (c,), (jnp.ones_like(c),)),
        "grad": jax.grad(loss_checkpointed),
        "grad_no_checkpoint": jax.grad(loss_plain),
    }[spec["kind"]]
    row = _timed(jax, fn, jnp.asarray(CHI))
    out = row.pop("out")
    value = out[1] if isinstance(out, tuple) else out
    row["derivative"] = float(value) if spec["kind"] != "primal" else None
    return row


def _timed(jax, fn, x) -> dict:
    """Compile ``fn`` at ``x``, then time up to 3 calls; memory after compiling and at the peak."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(x).compile()
    compile_s = time.perf_counter() - t0
    rss_compiled = _rss_mb()
    times = []
    while len(times) < 3 and sum(times) < 20.0:
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(x))
        times.append(time.perf_counter() - t0)
    return {"compile_s": compile_s, "run_s": min(times), "calls": len(times),
            "rss_after_compile_mb": rss_compiled, "peak_rss_mb": _peak_mb(), "out": out}


def _flow_case(jax, jg, spec) -> dict:
    """The flow drum (dx 5 mm, E 1e5 Pa, 30 rpm, float64) from rest through ``steps`` flow steps
    in FLOW_SAVES saves; the scalar is the final surface angle [deg], the parameter phi."""
    import dataclasses

    from jaxgran import bed

    params = jg.Params(phi=25.0, rpm=30.0, E=1e5, mu=0.3, rho=930.0, fill=0.4)
    scene = jg.scenes.drum(dx=5e-3, effects=("mechanics", "convection"), precision="float64", params=params)
    checkpoint = "nested" if spec["kind"] == "flow_grad_nested" else "save"
    scene = dataclasses.replace(scene, scheme=dataclasses.replace(scene.scheme, checkpoint=checkpoint))
    solid = scene.motion.solid(scene.grid)
    t_end = spec["steps"] * scene.dt

    def angle(phi):
        traj = jg.simulate_pure(scene, params.replace(phi=phi), t_end, t_end / FLOW_SAVES)
        return bed.repose_angle(traj.evf[-1], scene.grid, (-0.02125, 0.02625), solid)

    fn = {"flow_primal": angle, "flow_jvp": lambda p: jax.jvp(angle, (p,), (jax.numpy.ones_like(p),)),
          "flow_grad_save": jax.grad(angle), "flow_grad_nested": jax.grad(angle)}[spec["kind"]]
    row = _timed(jax, fn, jax.numpy.asarray(25.0))
    out = row.pop("out")
    value = out[1] if isinstance(out, tuple) else out
    row["derivative"] = None if spec["kind"] == "flow_primal" else float(value)
    return row


def _sweep_case(jax, jg, scene, base, spec) -> dict:
    import numpy as np

    n, t_end, save_every = spec["runs"], 100 * DT, 10 * DT
    chis = np.linspace(0.02, 0.5, n)
    jg.sweep(scene, base, {"chi": chis}, t_end, save_every)  # compile
    t0 = time.perf_counter()
    swept = jg.sweep(scene, base, {"chi": chis}, t_end, save_every)
    sweep_s = time.perf_counter() - t0
    single = jax.jit(lambda p: jg.metrics.mixing_index(jg.simulate_pure(scene, p, t_end, save_every)))
    jax.block_until_ready(single(base))  # compile
    t0 = time.perf_counter()
    looped = [np.asarray(single(base.replace(chi=float(c)))) for c in chis]
    loop_s = time.perf_counter() - t0
    return {
        "sweep_s": sweep_s,
        "loop_s": loop_s,
        "sweep_runs_per_s": n / sweep_s,
        "loop_runs_per_s": n / loop_s,
        "speedup": loop_s / sweep_s,
        "max_diff": float(np.max(np.abs(swept.outputs - np.stack(looped)))),
    }


def _spawn(spec: dict) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--case", json.dumps(spec)], capture_output=True, text=True
    )
    if out.returncode != 0:
        return {
            "error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "failed",
            "returncode": out.returncode,
        }
    return json.loads(out.stdout.strip().splitlines()[-1])


def _total_memory_mb() -> float:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20


def _extrapolated_mb(results: list, kind: str, steps: int) -> float | None:
    """Peak memory of ``kind`` at ``steps`` by a line through its two largest measured cases."""
    done = sorted(
        (r["steps"], r["peak_rss_mb"])
        for r in results
        if r["kind"] == kind and r["cap"] == 2 and "peak_rss_mb" in r
    )
    if len(done) < 2:
        return None
    (s1, m1), (s2, m2) = done[-2:]
    return m2 + (m2 - m1) / (s2 - s1) * (steps - s2)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1e3 and 1e4 steps only")
    ap.add_argument("--json-out", help="also write the JSON figures to this file")
    ap.add_argument("--parts", nargs="+", default=["prescribed", "flow", "sweep"],
                    choices=["prescribed", "flow", "sweep"], help="which parts to run (default: all)")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.case:
        print(json.dumps(_case(json.loads(args.case))))
        return {}

    started = time.perf_counter()
    steps_list = (1000, 10000) if args.quick else (1000, 10000, 100000)
    limit_mb = 0.5 * _total_memory_mb()
    results = []
    print(
        f"{'case':>20} {'steps':>7} {'cap':>4} {'compile s':>10} {'run s':>9} {'x primal':>9} "
        f"{'RSS MB':>8} {'peak MB':>8}",
        flush=True,
    )
    cases = [(k, s, 2) for s in steps_list for k in ("primal", "jvp", "grad", "grad_no_checkpoint")]
    cases += [(k, 1000, 16) for k in ("primal", "jvp", "grad")]
    cases = cases if "prescribed" in args.parts else []
    for kind, steps, cap in cases:
        spec = {"kind": kind, "steps": steps, "cap": cap}
        projected = _extrapolated_mb(results, kind, steps) if kind.startswith("grad") else None
        if projected is not None and projected > limit_mb:
            row = {
                **spec,
                "skipped": f"projected peak {projected:.0f} MB > {limit_mb:.0f} MB "
                "(half the machine's memory)",
            }
        else:
            row = {**spec, **_spawn(spec)}
        primal = next(
            (
                r
                for r in results
                if r["kind"] == "primal" and r["steps"] == steps and r["cap"] == cap and "run_s" in r
            ),
            None,
        )
        if primal is not None and "run_s" in row:
            row["ratio_to_primal"] = row["run_s"] / primal["run_s"]
        results.append(row)
        if "run_s" in row:
            print(
                f"{kind:>20} {steps:>7} {cap:>4} {row['compile_s']:10.2f} {row['run_s']:9.3f} "
                f"{row.get('ratio_to_primal', 1.0):9.2f} {row['rss_after_compile_mb']:8.0f} "
                f"{row['peak_rss_mb']:8.0f}",
                flush=True,
            )
        else:
            print(f"{kind:>20} {steps:>7} {cap:>4}  {row.get('skipped') or row.get('error')}", flush=True)

    flow = []
    flow_steps = 2000 if args.quick else 10000
    flow_kinds = ("flow_primal", "flow_jvp", "flow_grad_save", "flow_grad_nested")
    for kind in flow_kinds if "flow" in args.parts else ():
        row = {"kind": kind, "steps": flow_steps, **_spawn({"kind": kind, "steps": flow_steps})}
        if "run_s" in row and flow and "run_s" in flow[0]:
            row["ratio_to_primal"] = row["run_s"] / flow[0]["run_s"]
        if "run_s" in row:
            row["run_mb"] = row["peak_rss_mb"] - row["rss_after_compile_mb"]  # what the run adds
        flow.append(row)
        if "run_s" in row:
            print(f"{kind:>20} {flow_steps:>7} {'-':>4} {row['compile_s']:10.2f} {row['run_s']:9.3f} "
                  f"{row.get('ratio_to_primal', 1.0):9.2f} {row['rss_after_compile_mb']:8.0f} "
                  f"{row['peak_rss_mb']:8.0f}   run adds {row['run_mb']:.0f} MB, "
                  f"d(angle)/d(phi) {row['derivative']}", flush=True)
        else:
            print(f"{kind:>20} {flow_steps:>7}  {row.get('error')}", flush=True)

    sweeps = []
    for cap in (2, 16) if "sweep" in args.parts else ():
        for runs in (16, 64):
            row = {"cap": cap, "runs": runs, **_spawn({"kind": "sweep", "cap": cap, "runs": runs})}
            sweeps.append(row)
            if "sweep_s" in row:
                print(
                    f"sweep cap {cap:2d}, {runs:2d} runs x 100 steps: vmapped "
                    f"{row['sweep_runs_per_s']:.1f} runs/s, loop {row['loop_runs_per_s']:.1f} "
                    f"runs/s, speedup {row['speedup']:.2f}, max diff {row['max_diff']:.1e}",
                    flush=True,
                )
            else:
                print(f"sweep cap {cap}, {runs} runs: {row.get('error')}", flush=True)

    import jax

    figures = {
        "benchmark": "gradients",
        "quick": args.quick,
        "scene": {
            "name": "prescribed_drum",
            "dx": DX,
            "cells": [22, 22],
            "dt": DT,
            "saves": SAVES,
            "effects": ["diffusion", "convection"],
            "precision": "float64",
        },
        "machine": {
            "cpus": os.cpu_count(),
            "memory_mb": round(_total_memory_mb()),
            "platform": platform.platform(),
            "jax": jax.__version__,
        },
        "gradients": results,
        "flow_scene": {"name": "drum", "dx": 5e-3, "E": 1e5, "rpm": 30.0, "saves": FLOW_SAVES,
                       "precision": "float64", "scalar": "final surface angle", "parameter": "phi"},
        "flow": flow,
        "sweeps": sweeps,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    return emit(figures, args.json_out)


if __name__ == "__main__":
    main()
