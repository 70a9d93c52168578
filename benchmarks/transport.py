"""Throughput of one transport step (percolation + diffusion + convection) against memory bandwidth.

    python benchmarks/transport.py [--quick] [--json-out FILE]

For each grid (256^2, 512^2, 1024^2, 128^3; ``--quick``: the two smallest) and each precision
(float32, float64) it times many steps in one jitted ``lax.fori_loop`` of the three operators
``jaxgran.transport.diffusion.percolation``, ``jaxgran.transport.diffusion`` and
``jaxgran.transport.advection.convection``, applied once each per step (the Lie step ``compose`` builds for
these effects), and reports:

- cell-updates per second: one cell advanced by one full step (all three operators);
- the bytes a step must move at the least (see :func:`min_bytes_per_step`) per second, and that
  rate as a fraction of the best STREAM triad bandwidth (NumPy or JAX) measured in the same run;
- the compile time, and the sub-steps each operator took over the timed steps (from the ratio
  needed / cap the operators return; each must take exactly one).

A breakdown at one size times ``jaxgran.run.step.compose(scene)`` steps of each effect alone and of
all three, relative to a diffusion-only step, in interleaved rounds; the full run adds Strang
splitting (the scheme's default) and a sub-step cap of 1 (what the skipped sub-steps cost).

The state is a bed filling the lower 60 % of a walled box (evf = 1 below, 0 above), coloured
left/right, turned by a divergence-free vortex confined to the bed (stream function sampled at
the nodes; the bed surface is a streamline, so it flows along it as a drum's flowing layer does),
with a shear rate that decays with depth below the surface. In 3D the flow is extruded along a
periodic third axis. The last line printed is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import jax

jax.config.update("jax_enable_x64", True)  # before any array exists; every array below names its dtype

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import emit, print_machine  # noqa: E402  (benchmarks/common.py, beside this script)
from jax import lax  # noqa: E402

from jaxgran import Grid, Kinematics, Params, Scheme, State  # noqa: E402
from jaxgran.run.step import compose, stable_substeps  # noqa: E402
from jaxgran.setup.prescribed import face_velocity_from_streamfunction  # noqa: E402
from jaxgran.setup.scenes import Scene  # noqa: E402
from jaxgran.transport.advection import convection  # noqa: E402
from jaxgran.transport.diffusion import diffusion, diffusivity, percolation  # noqa: E402

EFFECTS = ("percolation", "diffusion", "convection")
SIZES_FULL = ((256, 256), (512, 512), (1024, 1024), (128, 128, 128))
SIZES_QUICK = ((256, 256), (512, 512))
DTYPES = ("float32", "float64")

BOX = 0.1  # side of the box [m]
FILL = 0.6  # bed height / box height [-]
U_SURFACE = 0.1  # largest speed of the bed vortex [m/s]
LAYER = 0.1  # e-folding depth of the shear rate below the bed surface / bed height [-]
D_P = 1e-3  # particle diameter [m]
CHI = 0.04  # shear-diffusion coefficient [-]
L_SEG = 1e-4  # percolation length [m]
DT_SAFETY = 0.9  # dt = DT_SAFETY * (smallest stable sub-step of the three operators)


# ----------------------------------------------------------------------------------------------
# The state


def bed(shape, dtype):
    """Grid, params, kinematics, initial state and step dt [s] of the benchmark bed."""
    dim = len(shape)
    dx = BOX / shape[0]
    periodic = (False, False) + (True,) * (dim - 2)
    grid = Grid(shape, dx, periodic=periodic)
    height = round(FILL * shape[1]) * dx  # on a node line: the bed surface is a streamline
    width = shape[0] * dx

    xn, yn = grid.nodes(dtype)[:2]
    amp = U_SURFACE * height / math.pi  # max |u| = U_SURFACE
    psi = jnp.where(yn <= height,
                    amp * jnp.sin(math.pi * xn / width) * jnp.sin(math.pi * yn / height), 0.0)
    solid = jnp.zeros(shape, bool)
    faces = face_velocity_from_streamfunction(psi.astype(dtype), grid, solid, 0.0)

    xc, yc = grid.cell_centers(dtype)[:2]
    in_bed = yc < height
    depth = height - yc
    delta = LAYER * height
    gamma_dot = jnp.where(in_bed, (U_SURFACE / delta) * jnp.exp(-depth / delta), 0.0)
    kin = Kinematics(tuple(u.astype(dtype) for u in faces), gamma_dot.astype(dtype), solid)

    evf = in_bed.astype(dtype)
    conc = jnp.where(in_bed & (xc < 0.5 * width), 1.0, 0.0).astype(dtype)
    state = State.create(evf, conc)
    params = Params(chi=jnp.asarray(CHI, dtype), d_p=jnp.asarray(D_P, dtype),
                    l_seg=jnp.asarray(L_SEG, dtype))

    probe = scene_of(grid, EFFECTS, Scheme(splitting="lie"), dtype)
    limits = stable_substeps(probe, state, params, kin)
    dt = DT_SAFETY * min(float(h) for h in limits.values())
    return grid, params, kin, state, dt


def scene_of(grid, effects, scheme, dtype):
    """A scene for ``compose``: flow and initial recipe are unused here (the state is built
    directly), so they are None."""
    return Scene("transport_bench", grid, None, None, tuple(effects), 1.0, scheme,
                 up_axis=1, precision=jnp.dtype(dtype).name)


def min_bytes_per_step(state, kin) -> int:
    """Least bytes one step must move: each array touched once, in one fused pass.

    Counted: the state read and written (evf, and conc of every species: both change), and the
    kinematics read (every face-velocity array, gamma_dot, the boolean solid mask at one byte
    per cell). Not counted: t, step, params (scalars) and any temporaries. In 2D with one
    species this is 7 arrays of the dtype + 1 byte per cell (29 B in float32, 57 B in float64).
    """
    state_bytes = state.evf.nbytes + state.conc.nbytes
    kin_bytes = sum(u.nbytes for u in kin.face_vel) + kin.gamma_dot.nbytes + kin.solid.nbytes
    return 2 * state_bytes + kin_bytes


def transport_step(grid, scheme):
    """One Lie step of the three operators, in the order ``compose`` would apply ``EFFECTS``.

    Carries, per operator, the largest sub-step ratio (needed / cap) seen so far, so the sub-steps
    are measured on every timed step. Same calls as ``jaxgran.run.step.compose`` with Lie splitting
    (the breakdown times that too); the sweep parity is the step index.
    """
    cap = scheme.max_substeps

    def step(carry, params, kin, dt, k):
        evf, conc, worst = carry
        conc, r_p = percolation(evf, conc, kin, grid, dt, params.l_seg, up_axis=1,
                                safety=scheme.diffusion_safety, max_substeps=cap)
        D = diffusivity(kin.gamma_dot, params.chi, params.d_p)
        conc, r_d = diffusion(evf, conc, kin, grid, dt, D, safety=scheme.diffusion_safety,
                              max_substeps=cap)
        evf, conc, r_c = convection(evf, conc, kin, grid, dt, k, limiter=scheme.limiter,
                                    cfl=scheme.cfl, dilatation=scheme.dilatation,
                                    max_substeps=cap)
        ratios = jnp.stack([r_p, r_d, r_c]).astype(worst.dtype)
        return evf, conc, jnp.maximum(worst, ratios)

    return step


def composed_step(scene):
    """``compose(scene)`` in the carry form of :class:`Timer` (the state is the carry)."""
    step = compose(scene)
    return lambda state, params, kin, dt, k: step(state, params, kin, dt)


# ----------------------------------------------------------------------------------------------
# Timing


class Timer:
    """Times ``carry = step(carry, params, kin, dt, k)``: many steps per call of one jitted
    ``fori_loop``, after a warm-up, best of several calls.

    The step count is traced, so one compilation serves the warm-up, the calibration and the
    timed calls; every call starts from the same carry, so every call does the same work.
    """

    def __init__(self, step, carry, params, kin, dt, target_s: float):
        def run(carry, params, kin, dt, n):
            return lax.fori_loop(0, n, lambda k, c: step(c, params, kin, dt, k), carry)

        self.args = (carry, params, kin, dt)
        t0 = time.perf_counter()
        self.compiled = jax.jit(run).lower(*self.args, jnp.int32(1)).compile()  # trace+lower+compile
        self.compile_s = time.perf_counter() - t0
        self.call(1)  # warm-up: first touch of the buffers, thread pool start
        probe = 4
        t, _ = self.call(probe)
        self.steps = max(probe, int(target_s * probe / max(t, 1e-9)))
        self.times = []
        self.out = None

    def call(self, n: int):
        t = time.perf_counter()
        out = jax.block_until_ready(self.compiled(*self.args, jnp.int32(n)))
        return time.perf_counter() - t, out

    def sample(self) -> None:
        t, self.out = self.call(self.steps)
        self.times.append(t)

    def figures(self) -> dict:
        return {"compile_s": self.compile_s, "steps_per_call": self.steps, "calls": len(self.times),
                "s_per_step": min(self.times) / self.steps,
                "s_per_step_median": float(np.median(self.times)) / self.steps}


def time_steps(step, carry, params, kin, dt, target_s: float, repeats: int):
    """Figures of :class:`Timer` after ``repeats`` calls, and the carry after the last call."""
    timer = Timer(step, carry, params, kin, dt, target_s)
    for _ in range(repeats):
        timer.sample()
    return timer.figures(), timer.out


def numpy_triad(a, b, c, s, block: int) -> None:
    """``a = b + s c`` in place, in blocks of ``block`` elements (a multiply and an add per
    block into ``a``): each block of the three arrays stays in cache between the two, so each
    array crosses memory once, as in STREAM."""
    for i in range(0, b.size, block):
        j = slice(i, i + block)
        np.multiply(c[j], s, out=a[j])
        np.add(a[j], b[j], out=a[j])


def triad(dtype, n: int, repeats: int, loops: int) -> dict:
    """STREAM triad ``a = b + s c`` bandwidth [GB/s], counting 3 arrays per element.

    NumPy: :func:`numpy_triad`. JAX: a jitted fori_loop of ``loops`` triads whose scalar picks
    up ``0 * a[0]`` of the last result, so the loop cannot collapse to one triad; a loop also
    keeps its output buffer, where single calls would page in a fresh one each time.
    """
    itemsize = np.dtype(dtype).itemsize
    moved = 3 * itemsize * n
    s = np.asarray(3.0, dtype)
    b = np.full(n, 1.0, dtype)
    c = np.full(n, 2.0, dtype)
    block = (1 << 18) // itemsize  # 256 KiB per array and block: all three stay in L2

    a = np.empty(n, dtype)
    numpy_triad(a, b, c, s, block)  # warm-up, and first touch of a
    t_np = []
    for _ in range(repeats):
        t = time.perf_counter()
        numpy_triad(a, b, c, s, block)
        t_np.append(time.perf_counter() - t)
    ok_np = bool(a[0] == 7.0 and a[-1] == 7.0)
    bj, cj = jnp.asarray(b), jnp.asarray(c)
    del a, b, c

    @jax.jit
    def jax_triad(a, b, c):
        return lax.fori_loop(0, loops, lambda i, a: b + (s + 0 * a[0]) * c, a)

    aj = jnp.zeros(n, dtype)
    jax.block_until_ready(jax_triad(aj, bj, cj))
    t_jx = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(jax_triad(aj, bj, cj))
        t_jx.append((time.perf_counter() - t) / loops)
    ok_jx = bool(out[0] == 7.0 and out[-1] == 7.0)
    gbs_np, gbs_jx = moved / min(t_np) / 1e9, moved / min(t_jx) / 1e9
    return {"dtype": np.dtype(dtype).name, "n": n, "mib_per_array": itemsize * n / 2**20,
            "numpy_gbs": gbs_np, "jax_gbs": gbs_jx, "best_gbs": max(gbs_np, gbs_jx),
            "correct": ok_np and ok_jx}


def llc_bytes() -> int:
    """Size of the largest CPU cache [bytes] as the OS reports it (0 if unknown)."""
    base = "/sys/devices/system/cpu/cpu0/cache"
    best = 0
    for entry in os.listdir(base) if os.path.isdir(base) else ():
        try:
            with open(os.path.join(base, entry, "size")) as f:
                text = f.read().strip()
            scale = {"K": 2**10, "M": 2**20, "G": 2**30}.get(text[-1:], 1)
            best = max(best, int(text.rstrip("KMG")) * scale)
        except (OSError, ValueError):
            continue  # not a cache-level folder
    return best


# ----------------------------------------------------------------------------------------------
# The benchmark


def bench_size(shape, dtype, target_s, repeats, triads) -> dict:
    """Cell-updates/s, bandwidth and sub-steps of the transport step on one grid."""
    dtype = jnp.dtype(dtype)
    grid, params, kin, state, dt = bed(shape, dtype)
    scheme = Scheme(splitting="lie")
    carry = (state.evf, state.conc, jnp.zeros(3, dtype))
    res, (evf, conc, worst) = time_steps(transport_step(grid, scheme), carry, params, kin,
                                         jnp.asarray(dt, dtype), target_s, repeats)
    # worst ratio over every timed step, times the cap: the sub-steps each operator took
    subs = {e: int(round(float(r) * scheme.max_substeps))
            for e, r in zip(("percolation", "diffusion", "convection"), worst)}
    finite = bool(jnp.all(jnp.isfinite(evf)) & jnp.all(jnp.isfinite(conc)))
    nbytes = min_bytes_per_step(state, kin)
    gbs = nbytes / res["s_per_step"] / 1e9
    return {"shape": list(shape), "dtype": dtype.name, "cells": grid.n_cells, "dt_s": dt,
            "substeps": subs, "finite": finite, **res,
            "cell_updates_per_s": grid.n_cells / res["s_per_step"],
            "min_bytes_per_step": nbytes, "bytes_per_cell": nbytes / grid.n_cells,
            "gbs": gbs, "fraction_of_triad": gbs / triads[dtype.name]["best_gbs"]}


def breakdown(shape, dtype, target_s, repeats, quick: bool) -> dict:
    """Time of a ``compose(scene)`` step of each effect alone and of compositions, relative to
    a diffusion-only step; the cases are timed in interleaved rounds.

    An effect alone runs with evf frozen, so XLA hoists its evf-dependent face weights out of
    the time loop: alone it costs less than its share of the composition.
    """
    dtype = jnp.dtype(dtype)
    grid, params, kin, state, dt = bed(shape, dtype)
    lie = Scheme(splitting="lie")
    cases = {
        "diffusion": (("diffusion",), lie),
        "percolation": (("percolation",), lie),
        "convection": (("convection",), lie),
        "lie (all three)": (EFFECTS, lie),
    }
    if not quick:
        cases["strang (all three, default)"] = (EFFECTS, Scheme())
        cases["lie, max_substeps=1"] = (EFFECTS, Scheme(splitting="lie", max_substeps=1))
        cases["convection, max_substeps=1"] = (("convection",),
                                               Scheme(splitting="lie", max_substeps=1))
    dt = jnp.asarray(dt, dtype)
    timers = {name: Timer(composed_step(scene_of(grid, effects, scheme, dtype)), state, params,
                          kin, dt, target_s)
              for name, (effects, scheme) in cases.items()}
    # the table's step (the operators called directly), to check it costs what compose does
    timers["table's step (operators)"] = Timer(transport_step(grid, lie),
                                               (state.evf, state.conc, jnp.zeros(3, dtype)),
                                               params, kin, dt, target_s)
    for _ in range(repeats):  # interleaved, so every case sees the same spells of machine load
        for timer in timers.values():
            timer.sample()
    rows = {name: timer.figures() for name, timer in timers.items()}
    base = rows["diffusion"]["s_per_step"]
    for r in rows.values():
        r["vs_diffusion"] = r["s_per_step"] / base
        r["cell_updates_per_s"] = grid.n_cells / r["s_per_step"]
    return {"shape": list(shape), "dtype": dtype.name, "cases": rows}


def fmt_shape(shape) -> str:
    return f"{shape[0]}^{len(shape)}" if len(set(shape)) == 1 else "x".join(map(str, shape))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two small grids, fewer repeats (< 1 min)")
    ap.add_argument("--json-out", help="also write the JSON figures to this file")
    args = ap.parse_args(argv)
    quick = args.quick
    sizes = SIZES_QUICK if quick else SIZES_FULL
    # short calls, many repeats: the best of many is robust to a noisy (shared) machine
    target_s, repeats = (0.1, 5) if quick else (0.25, 9)
    t_start = time.perf_counter()
    load = print_machine(quick)

    # 256 MiB per array (768 MiB in all), several times any private cache; a shared
    # last-level cache a VM reports may be larger, but the in-cache line below shows where
    # the bandwidth cliff lies.
    llc = llc_bytes()
    reps, loops = (3, 4) if quick else (5, 8)
    triads = {d: triad(d, 2**28 // np.dtype(d).itemsize, reps, loops) for d in DTYPES}
    in_cache = triad("float64", 2**20, reps, 64)  # 8 MiB per array: the transport's sizes
    print(f"\nSTREAM triad a = b + s c, 3 arrays counted (largest cache {llc / 2**20:.0f} MiB)")
    print(f"{'dtype':>8} {'MiB/array':>10} {'NumPy GB/s':>11} {'JAX GB/s':>9}")
    for t in (*triads.values(), in_cache):
        print(f"{t['dtype']:>8} {t['mib_per_array']:>10.0f} {t['numpy_gbs']:>11.2f} "
              f"{t['jax_gbs']:>9.2f}" + ("" if t["correct"] else "  WRONG RESULT"))

    print("\nTransport step: percolation, diffusion, convection (Lie), "
          "bytes at the least per cell (see min_bytes_per_step)")
    print(f"{'grid':>7} {'dtype':>8} {'compile s':>9} {'steps':>6} {'ms/step':>8} "
          f"{'Mcell/s':>8} {'B/cell':>6} {'GB/s':>6} {'of triad':>8} {'sub-steps p/d/c':>15}")
    runs = []
    for shape in sizes:
        for dtype in DTYPES:
            r = bench_size(shape, dtype, target_s, repeats, triads)
            runs.append(r)
            s = r["substeps"]
            print(f"{fmt_shape(shape):>7} {dtype:>8} {r['compile_s']:>9.2f} "
                  f"{r['steps_per_call']:>6d} {1e3 * r['s_per_step']:>8.3f} "
                  f"{r['cell_updates_per_s'] / 1e6:>8.2f} {r['bytes_per_cell']:>6.0f} "
                  f"{r['gbs']:>6.2f} {r['fraction_of_triad']:>8.3f} "
                  f"{s['percolation']:>11d}/{s['diffusion']}/{s['convection']}"
                  + ("" if r["finite"] else "  NON-FINITE"))
    off = [r for r in runs if set(r["substeps"].values()) != {1} or not r["finite"]]
    if off:
        print(f"WARNING: {len(off)} run(s) not at one sub-step per operator, or non-finite")

    b_shape = SIZES_QUICK[0] if quick else SIZES_QUICK[1]
    bd = breakdown(b_shape, "float32", target_s, repeats, quick)
    print(f"\nCost per step of each effect, compose(scene), {fmt_shape(b_shape)} float32")
    print(f"{'step':>28} {'ms/step':>8} {'Mcell/s':>8} {'x diffusion':>11} {'compile s':>9}")
    for name, r in bd["cases"].items():
        print(f"{name:>28} {1e3 * r['s_per_step']:>8.3f} {r['cell_updates_per_s'] / 1e6:>8.2f} "
              f"{r['vs_diffusion']:>11.2f} {r['compile_s']:>9.2f}")
    composition = bd["cases"]["lie (all three)"]["vs_diffusion"]

    figures = {
        "benchmark": "transport", "quick": quick, "jax": jax.__version__,
        "backend": jax.default_backend(), "cpus": os.cpu_count(), "llc_bytes": llc,
        "load_avg_start": load[0], "load_avg_end": os.getloadavg()[0],
        "step": "percolation, diffusion, convection (Lie), one sub-step each",
        "cell_update": "one cell advanced by one full step (all three operators)",
        "triad": {**triads, "in_cache_float64": in_cache},
        "runs": runs, "breakdown": bd, "composition_vs_diffusion": composition,
        "wall_s": time.perf_counter() - t_start,
    }
    print(f"\ncomposition (all three) / diffusion-only step time: {composition:.2f}; "
          f"wall {figures['wall_s']:.1f} s")
    return emit(figures, args.json_out)


if __name__ == "__main__":
    main()
