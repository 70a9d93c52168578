"""Throughput of the flow solver's step against memory bandwidth, the split of a coupled step
between its parts, and wall-clock time per simulated second of the B1 drum beside the DEM.

    python benchmarks/flow.py [--quick] [--json-out FILE]

It prints figures and asserts nothing about them. It reports:

1. cell-updates per second of the flow step (``compose`` of ``("mechanics", "convection")``: the
   Lagrangian phase with body contact, then the remap) on the B1 drum
   (``jaxgran.setup.scenes.drum``, D = 70 mm) at dx = 3.5, 2 and 1 mm, and on a 3D box of 16^3 and
   32^3 cells (``--quick``: 3.5 and 2 mm, 16^3), in float32 and float64. A cell update is one
   cell of the whole grid (the drum's wall cells too) advanced by one step. The box
   (:func:`box_scene`) is periodic along x and y with stick walls at floor and lid, no bodies,
   and a bed filling its lower half at rest with its at-rest stress;
2. the split of one coupled step (``("mechanics", "convection", "diffusion")``, drum at dx = 2 mm,
   float32) between ``lagrangian_step``, contact (``apply_contact`` and its torque, with the
   nodal mass it needs), the remap and diffusion, each timed alone, as fractions of the
   composed step; in the same rounds the flow step of item 1 (what diffusion adds inside the
   composed step) and, without ``--quick``, the whole Lagrangian phase
   (``GranularMechanics.lagrangian``: the first two plus the masking and the face velocities of the
   kinematics);
3. the bytes a flow step must move at the least (:func:`min_bytes_per_step`) per second, as a
   fraction of the best STREAM triad (``transport.triad``: NumPy or JAX) of the same run, with
   arrays far beyond the caches and with arrays of 8 MiB;
4. wall-clock seconds per simulated second (``s_per_step / scene.dt``) of the B1 drum at
   dx = 2 mm, float32 and float64, at E = 1 MPa and with the stiffness scaling E = 0.1 MPa of
   the B1 experiment (``dt = 0.9 stable_dt(1e5, ...)``: 3.2 times the step), beside the DEM's
   34.5 s per simulated second (LIGGGHTS, one core, ``shared/dem/drum40``);
5. the flow step of item 1 (drum 2 mm, float32) with the remap every k = 1, 2, 4, 8 steps
   (``GranularMechanics.remap_every``), and without ``--quick`` B4's 3D high-shear mixer
   (34 x 34 x 13 cells) at k = 1, 4: ms per step over a multiple of 8 steps (the remap's cost
   shared by its k steps), in interleaved rounds, and the speed-up over k = 1.

Timing: ``transport.Timer``, many steps in one jitted ``lax.fori_loop`` with a traced step count
(XLA runs it as the same while loop as a ``lax.scan`` of fixed length; one compilation serves
the warm-up, the calibration and every timed call), best of several calls from the same state.
The parts of item 2 are timed in interleaved rounds from the state after one call of the
composed step. Each part carries what the coupled step would change between its calls behind
``lax.optimization_barrier``: XLA would otherwise hoist the work on arrays a part passes
through unchanged (the nodal mass, face weights, diffusivity) out of the time loop.

Precision: ``jax_enable_x64`` is switched on at the start (float64 runs). Each float32 case is
set up, compiled and run with x64 switched off for its duration (``jax.enable_x64(False)``): with
x64 on, the float32 flow step promotes eps_p (hence the remapped stress and concentrations) to
float64 (the NumPy float64 constant ``np.sqrt(2 / 3)`` in ``jaxgran.mechanics.material``'s plastic
return), and the time loop refuses the changed carry. Every case checks that its carry keeps
its dtypes and stays finite.

Params: ``jaxgran.Params()`` (E = 1 MPa, nu = 0.3, rho = 930 kg/m^3, phi = 20 deg, mu = 0.3,
15 rpm; chi = 0, so diffusion takes its single sub-step with D = 0: the same work as any
D within one sub-step). The last line printed is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # before any array exists; float32 cases switch it off

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import emit, print_machine  # noqa: E402  (benchmarks/common.py, beside this script)
from jax import lax  # noqa: E402
from transport import Timer, llc_bytes, triad  # noqa: E402  (benchmarks/transport.py)

from jaxgran import Grid, Params, Scheme  # noqa: E402
from jaxgran.geometry.shapes import Box  # noqa: E402
from jaxgran.mechanics.contact import apply_contact, torque  # noqa: E402
from jaxgran.mechanics.granular import GranularMechanics  # noqa: E402
from jaxgran.mechanics.lagrangian import lagrangian_step, nodal_mass, stable_dt  # noqa: E402
from jaxgran.run.driver import setup  # noqa: E402
from jaxgran.run.step import compose  # noqa: E402
from jaxgran.setup.initial import Region  # noqa: E402
from jaxgran.setup.scenes import Scene, bladed_mixer, drum  # noqa: E402
from jaxgran.transport.diffusion import diffusion, diffusivity  # noqa: E402

FLOW = ("mechanics", "convection")  # the flow step
COUPLED = ("mechanics", "convection", "diffusion")  # the coupled step of the B1 mixing run
DTYPES = ("float32", "float64")

DIAMETER = 0.07  # drum diameter [m] (B1, drum40)
DRUM_DX_FULL = (3.5e-3, 2e-3, 1e-3)  # [m]
DRUM_DX_QUICK = (3.5e-3, 2e-3)
BOX_N_FULL = (16, 32)  # cells per side of the 3D box
BOX_N_QUICK = (16,)
BOX_DX = 2e-3  # cell size of the 3D box [m]
BOX_FILL = 0.5  # bed height / box height [-]
B1_DX = 2e-3  # the drum of items 2 and 4 [m]
E_SCALED = 1e5  # stiffness scaling of the B1 experiment [Pa]
DT_SAFETY = 0.9  # dt = DT_SAFETY * stable_dt(E, nu, rho, dx, 0.5), as scenes.drum picks it
DEM_S_PER_SIM_S = 34.5  # LIGGGHTS drum40, one core: 569.4 s for 16.5 s simulated
DEM_SUMMARY = Path(__file__).resolve().parents[2] / "shared" / "dem" / "drum40" / "drum40_summary.json"


# ----------------------------------------------------------------------------------------------
# Scenes and states


def precision(name: str):
    """The x64 setting a case of dtype ``name`` runs under (see the module docstring)."""
    return jax.enable_x64(name == "float64")


def params_of(name: str, **changes) -> Params:
    """``Params(**changes)`` with every field an array of dtype ``name``."""
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, name), Params(**changes))


setup_jit = jax.jit(setup, static_argnums=0)  # one small program: faster than op by op


def flow_dt(dx: float, E: float = 1e6) -> float:
    """``DT_SAFETY`` times the elastic step limit [s] of the default material with modulus E."""
    p = Params()
    return DT_SAFETY * float(stable_dt(E, p.nu, p.rho, dx, 0.5))


def drum_scene(dx: float, effects, name: str, dt: float | None = None) -> Scene:
    return drum(diameter=DIAMETER, dx=dx, effects=effects, dt=dt, precision=name)


def box_scene(n: int, name: str) -> Scene:
    """3D flow box of ``n``^3 cells of ``BOX_DX``: periodic along x and y, stick walls at
    z = 0 and at the lid, gravity along -z, a bed below ``BOX_FILL`` of the height (coloured
    c = 1 for x below half the side), no bodies."""
    side = n * BOX_DX
    grid = Grid((n, n, n), BOX_DX, periodic=(True, True, False))
    flow = GranularMechanics(gravity=(0.0, 0.0, -9.81), walls="stick")
    bed = Region(Box((-side, -side, -side), (2 * side, 2 * side, BOX_FILL * side)),
                 split_axis=0, split_at=0.5 * side)
    return Scene("flow_box", grid, flow, bed, FLOW, flow_dt(BOX_DX), Scheme(limiter="superbee"),
                 up_axis=2, precision=name)


def min_bytes_per_step(state) -> int:
    """Least bytes one flow step must move: the state arrays it changes, each read and written
    once in one fused pass: the nodal velocity (dim components per node), the stress
    components (4 per cell in 2D, 6 in 3D), eps_p, the mass fraction m and the concentrations.

    Not counted: evf (= min(m, 1), written), the contact force, the kinematics, the masks and
    every temporary. Per cell (nodes ~ cells) that is 2 x 9 values in 2D (72 B in float32,
    144 B in float64) and 2 x 12 in 3D (96 B, 192 B).
    """
    f = state.mechanics
    return 2 * (f.vel.nbytes + f.stress.nbytes + f.eps_p.nbytes + f.m.nbytes + state.conc.nbytes)


def check(carry, before) -> tuple[bool, bool]:
    """(every float leaf finite, every leaf of the dtype it started with)."""
    leaves = jax.tree_util.tree_leaves(carry)
    finite = all(bool(jnp.all(jnp.isfinite(x))) for x in leaves if jnp.issubdtype(x.dtype, jnp.floating))
    kept = [x.dtype for x in leaves] == [x.dtype for x in jax.tree_util.tree_leaves(before)]
    return finite, kept


# ----------------------------------------------------------------------------------------------
# Steps in the carry form of transport.Timer: carry = step(carry, params, kin, dt, k)


def composed(scene):
    """``compose(scene)``; the state is the carry (the kinematics come from the flow)."""
    step = compose(scene)
    return lambda state, params, kin, dt, k: step(state, params, kin, dt)


def behind_barrier(step):
    """``step`` on its carry behind an optimisation barrier: nothing computed from a carried
    array is hoisted out of the loop, also where the part passes the array through unchanged."""
    return lambda carry, params, kin, dt, k: step(lax.optimization_barrier(carry), params, kin, dt, k)


def lagrangian_phase(scene):
    """``GranularMechanics.advance`` (Lagrangian step, contact, kinematics); carry (state, kin)."""

    def step(carry, params, _, dt, k):
        state, kin = carry
        state, kin = scene.motion.advance(state, params, kin, scene.grid, dt)
        return dataclasses.replace(state, t=(state.t + dt).astype(state.t.dtype)), kin

    return behind_barrier(step)


def lagrangian_part(scene):
    """``jaxgran.mechanics.lagrangian.lagrangian_step`` as ``GranularMechanics.advance`` calls it; carry
    (MechanicsState, evf, gamma_dot)."""
    gf, grid = scene.motion, scene.grid

    def step(carry, params, _, dt, k):
        flow, evf, _ = carry
        new, gamma_dot = lagrangian_step(flow, evf, grid, dt, params, gf.gravity, jnp.asarray(gf.fixed(grid)),
                                         material=gf.material, hourglass=gf.hourglass,
                                         damping=gf.damping, mass_fraction=flow.m)
        return new, evf, gamma_dot

    return behind_barrier(step)


def contact_part(scene):
    """Contact with every body as ``GranularMechanics.advance`` applies it (the nodal mass,
    ``apply_contact`` at mid-step, the force and its torque); carry (vel, m, t, force, torque)."""
    gf, grid = scene.motion, scene.grid

    def step(carry, params, _, dt, k):
        vel, m, t, _, _ = carry
        mass = nodal_mass(m, params.rho, grid)
        x = grid.nodes(vel.dtype)
        tb = t + 0.5 * dt
        force, torques = jnp.zeros_like(vel), []
        for body in gf.bodies:
            vel, f, _ = apply_contact(vel, mass, grid, lambda y, b=body: b.distance(y, tb, params),
                                      body.velocity(x, tb, params), params.mu, dt)
            force = force + f
            torques.append(torque(f, grid, body.motion.center, body.motion.axis))
        out = jnp.stack(torques).astype(vel.dtype) if torques else jnp.zeros((0,), vel.dtype)
        return vel, m, (t + dt).astype(t.dtype), force, out

    return behind_barrier(step)


def remap_part(scene):
    """``GranularMechanics.advect`` (the coupled ``"convection"``); carry (state, kin)."""

    def step(carry, params, _, dt, k):
        state, kin = carry
        state, ratio = scene.motion.advect(state, params, kin, scene.grid, dt, scene.scheme)
        return dataclasses.replace(state, step=state.step + 1,
                                   substep_ratio=ratio.astype(state.substep_ratio.dtype)), kin

    return behind_barrier(step)


def diffusion_part(scene):
    """``jaxgran.transport.diffusion`` as ``compose`` calls it in a coupled step (material
    amount ``flow.m``); carry (state, kin)."""
    s = scene.scheme

    def step(carry, params, _, dt, k):
        state, kin = carry
        D = diffusivity(kin.gamma_dot, params.chi, params.d_p)
        conc, ratio = diffusion(state.mechanics.m, state.conc, kin, scene.grid, dt, D,
                                safety=s.diffusion_safety, max_substeps=s.max_substeps)
        ratio = ratio.astype(state.substep_ratio.dtype)
        return dataclasses.replace(state, conc=conc, substep_ratio=ratio), kin

    return behind_barrier(step)


def fusions(timer: Timer) -> int:
    """Fused kernels in the compiled loop (nearly all of them in its body, run once a step)."""
    return timer.compiled.as_text().count(", kind=k")


PART_NAMES = ("lagrangian_step", "apply_contact", "torque", "nodal_mass", "face_velocities", "remap_step",
              "solid")


def hlo_counts(timer: Timer) -> dict:
    """Fused kernels and custom calls in the compiled loop, and the fusions per part of the step
    (by the ``jax.named_call`` names the mechanics carry in the HLO metadata: the first part
    named on a fusion's op path; ``other``: none), counting both branches of each ``lax.cond``
    (the remap's two sweep orders: one of them runs per step)."""
    import re

    text = timer.compiled.as_text()
    parts: dict[str, int] = {}
    for line in text.splitlines():
        if " fusion(" not in line or ", kind=k" not in line:
            continue
        m = re.search(r'op_name="([^"]*)"', line)
        path = m.group(1).split("/") if m else []
        part = next((p for p in path if p in PART_NAMES), "other")
        parts[part] = parts.get(part, 0) + 1
    return {"fusions": sum(parts.values()), "custom_calls": text.count("custom-call("),
            "fusions_per_part": parts}


def rebind(timer: Timer, args) -> Timer:
    """``timer``'s compiled loop on other arguments of the same shapes and dtypes (here another
    E and dt): the same executable, no recompilation, no samples yet."""
    other = copy.copy(timer)
    other.args, other.times, other.out = args, [], None
    return other


# ----------------------------------------------------------------------------------------------
# The benchmark


def bench_scene(scene, target_s, repeats, triads) -> tuple[dict, Timer, tuple]:
    """Cell-updates/s and bandwidth of ``compose(scene)``; also its Timer and arguments."""
    name = scene.precision
    with precision(name):
        params = params_of(name)
        kin, state = setup_jit(scene, params)
        dt = jnp.asarray(scene.dt, name)
        timer = Timer(composed(scene), state, params, kin, dt, target_s)
        for _ in range(repeats):
            timer.sample()
    res = timer.figures()
    finite, kept = check(timer.out, state)
    nbytes = min_bytes_per_step(state)
    gbs = nbytes / res["s_per_step"] / 1e9
    n = scene.grid.n_cells
    return ({"scene": scene.name, "shape": list(scene.grid.shape), "dx_m": scene.grid.dx, "dtype": name,
             "effects": list(scene.effects), "cells": n, "dt_s": scene.dt, "finite": finite,
             "dtype_kept": kept, **res, "fusions": fusions(timer),
             "cell_updates_per_s": n / res["s_per_step"],
             "wall_s_per_sim_s": res["s_per_step"] / scene.dt,
             "min_bytes_per_step": nbytes, "bytes_per_cell": nbytes / n, "gbs": gbs,
             "fraction_of_triad": gbs / triads[name]["best_gbs"],
             "fraction_of_in_cache_triad": gbs / triads["in_cache_" + name]["best_gbs"]},
            timer, (state, params, kin, dt))


PHASE = "Lagrangian phase"  # GranularMechanics.lagrangian: lagrangian_step + contact + kinematics
PARTS = ("lagrangian_step", "contact", "remap", "diffusion")
FLOW_ONLY = "flow step (composed, no diffusion)"


def breakdown(dx, target_s, repeats, flow_timer: Timer, with_phase: bool) -> tuple[dict, Timer, tuple]:
    """Time of each part of the coupled step, each alone, against the composed step (drum at
    ``dx``, float32), in interleaved rounds, with the flow step of item 1 (``flow_timer``, the
    same drum without diffusion) for reference; ``with_phase`` adds the whole Lagrangian phase
    (whose kinematics the parts then see; else the kinematics at rest from ``setup``: the
    parts' work does not depend on the velocities, one sub-step each)."""
    name = "float32"
    scene = drum_scene(dx, COUPLED, name)
    with precision(name):
        params = params_of(name)
        kin, state0 = setup_jit(scene, params)
        dt = jnp.asarray(scene.dt, name)
        full = Timer(composed(scene), state0, params, kin, dt, target_s)
        full.sample()
        state = full.out  # the state the parts start from
        full = rebind(full, full.args)  # every row timed in the same rounds only
        timers = {"composed step": full}
        timers[FLOW_ONLY] = rebind(flow_timer, flow_timer.args)  # fresh samples of item 1's step
        if with_phase:
            timers[PHASE] = Timer(lagrangian_phase(scene), (state, kin), params, kin, dt, target_s)
            timers[PHASE].sample()
            kin = timers[PHASE].out[1]  # the kinematics of a Lagrangian phase from that state
        flow, evf = state.mechanics, state.evf
        carries = {
            "lagrangian_step": (lagrangian_part, (flow, evf, kin.gamma_dot)),
            "contact": (contact_part, (flow.vel, flow.m, state.t, flow.force, flow.torque)),
            "remap": (remap_part, (state, kin)),
            "diffusion": (diffusion_part, (state, kin)),
        }
        for label, (part, carry) in carries.items():
            timers[label] = Timer(part(scene), carry, params, kin, dt, target_s)
        for _ in range(repeats):  # interleaved: every part sees the same spells of machine load
            for timer in timers.values():
                timer.sample()
    rows = {}
    base = full.figures()["s_per_step"]
    for label, timer in timers.items():
        r = timer.figures()
        finite, kept = check(timer.out, timer.args[0])
        rows[label] = {**r, "fraction_of_composed": r["s_per_step"] / base, "finite": finite,
                       "dtype_kept": kept, "fusions": fusions(timer)}
    frac = {label: r["fraction_of_composed"] for label, r in rows.items()}
    out = {"scene": "drum", "dx_m": dx, "shape": list(scene.grid.shape), "dtype": name,
           "effects": list(COUPLED), "dt_s": scene.dt, "parts": rows,
           "fractions": {p: frac[p] for p in PARTS},
           "sum_of_parts_vs_composed": sum(frac[p] for p in PARTS),
           "cell_updates_per_s": scene.grid.n_cells / base, "wall_s_per_sim_s": base / scene.dt}
    out["diffusion_in_composed_vs_composed"] = 1.0 - frac[FLOW_ONLY]
    if with_phase:
        out["kinematics_and_masking_vs_composed"] = frac[PHASE] - frac["lagrangian_step"] - frac["contact"]
    return out, full, (state0, params, kin, dt)


REMAP_EVERY = {"drum": (1, 2, 4, 8), "mixer": (1, 4)}


def remap_interval(target_s: float, repeats: int, quick: bool) -> dict:
    """Item 5: the flow step (float32) with the remap every k steps, timed over the same
    multiple of 8 steps in interleaved rounds, per case: the B1 drum at ``B1_DX`` (k of
    :data:`REMAP_EVERY`) and, without ``quick``, B4's high-shear mixer (``benchmarks/padding.py``'s
    ``B4``, 34 x 34 x 13 cells, 3D)."""
    from padding import B4  # (padding imports this module)

    def drum_every(k):
        scene = drum_scene(B1_DX, FLOW, "float32")
        return dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, remap_every=k))

    cases = {"drum": drum_every}
    if not quick:
        cases["mixer"] = lambda k: bladed_mixer(effects=FLOW, precision="float32", remap_every=k, **B4)
    out = {}
    with precision("float32"):
        for case, make in cases.items():
            timers = {}
            for k in REMAP_EVERY[case]:
                scene = make(k)
                params = params_of("float32")
                kin, state = setup_jit(scene, params)
                timers[k] = Timer(composed(scene), state, params, kin, jnp.asarray(scene.dt, "float32"),
                                  target_s)
            steps = 8 * max(1, min(t.steps for t in timers.values()) // 8)
            for t in timers.values():
                t.steps = steps
            for _ in range(repeats):
                for t in timers.values():
                    t.sample()
            base = timers[1].figures()["s_per_step"]
            out[case] = {k: {**t.figures(), "fusions": fusions(t), "finite": check(t.out, t.args[0])[0],
                             "speedup_vs_k1": base / t.figures()["s_per_step"]} for k, t in timers.items()}
    return out


def dem_seconds() -> tuple[float, str]:
    """Wall-clock seconds per simulated second of the DEM drum40 and where the figure is from."""
    try:
        d = json.loads(DEM_SUMMARY.read_text())
        return d["liggghts_wall_clock_s"] / d["physical_time_total_simulated_s"], str(DEM_SUMMARY)
    except (OSError, KeyError, ValueError, ZeroDivisionError):
        return DEM_S_PER_SIM_S, "constant (shared/dem/drum40 not found)"


def e_label(E: float) -> str:
    return f"{E:.0e}".replace("e+0", "e")  # 1e6, 1e5


def fmt_case(r) -> str:
    if r["scene"] == "drum":
        return f"drum {1e3 * r['dx_m']:g} mm"
    return f"box {r['shape'][0]}^3"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two drums, one box, fewer repeats (< 2 min)")
    ap.add_argument("--json-out", help="also write the JSON figures to this file")
    args = ap.parse_args(argv)
    quick = args.quick
    target_s, repeats = (0.1, 5) if quick else (0.25, 9)
    t_start = time.perf_counter()
    load = print_machine(quick)

    # as benchmarks/transport.py: 256 MiB per array, and 8 MiB per array (in the caches)
    llc = llc_bytes()
    reps, loops = (3, 4) if quick else (5, 8)
    triads = {d: triad(d, 2**28 // np.dtype(d).itemsize, reps, loops) for d in DTYPES}
    for d in DTYPES:
        triads["in_cache_" + d] = triad(d, 2**23 // np.dtype(d).itemsize, reps, 64)
    print(f"\nSTREAM triad a = b + s c, 3 arrays counted (largest cache {llc / 2**20:.0f} MiB)")
    print(f"{'dtype':>8} {'MiB/array':>10} {'NumPy GB/s':>11} {'JAX GB/s':>9}")
    for t in triads.values():
        print(f"{t['dtype']:>8} {t['mib_per_array']:>10.0f} {t['numpy_gbs']:>11.2f} "
              f"{t['jax_gbs']:>9.2f}" + ("" if t["correct"] else "  WRONG RESULT"))

    print("\nFlow step compose(('mechanics', 'convection')): bytes at the least per cell "
          "(see min_bytes_per_step), fractions of the big / in-cache triad")
    print(f"{'case':>12} {'grid':>9} {'dtype':>8} {'compile s':>9} {'steps':>6} {'ms/step':>8} "
          f"{'Mcell/s':>8} {'B/cell':>6} {'GB/s':>6} {'of triad':>8} {'in-cache':>8} {'fusions':>7}")
    scenes = [drum_scene(dx, FLOW, d) for dx in (DRUM_DX_QUICK if quick else DRUM_DX_FULL) for d in DTYPES]
    scenes += [box_scene(n, d) for n in (BOX_N_QUICK if quick else BOX_N_FULL) for d in DTYPES]
    runs, b1_flow = [], {}
    for scene in scenes:
        r, timer, targs = bench_scene(scene, target_s, repeats, triads)
        runs.append(r)
        if r["scene"] == "drum" and r["dx_m"] == B1_DX:
            b1_flow[r["dtype"]] = (r, timer, targs)
        print(f"{fmt_case(r):>12} {'x'.join(map(str, r['shape'])):>9} {r['dtype']:>8} "
              f"{r['compile_s']:>9.2f} {r['steps_per_call']:>6d} {1e3 * r['s_per_step']:>8.3f} "
              f"{r['cell_updates_per_s'] / 1e6:>8.3f} {r['bytes_per_cell']:>6.0f} {r['gbs']:>6.3f} "
              f"{r['fraction_of_triad']:>8.4f} {r['fraction_of_in_cache_triad']:>8.4f} {r['fusions']:>7d}"
              + ("" if r["finite"] else "  NON-FINITE") + ("" if r["dtype_kept"] else "  DTYPE CHANGED"))

    counts = hlo_counts(b1_flow["float32"][1])
    print(f"\nFlow step, drum {1e3 * B1_DX:g} mm float32: {counts['fusions']} fusions (both branches of each "
          f"cond), {counts['custom_calls']} custom calls; per part: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts["fusions_per_part"].items(),
                                                     key=lambda kv: -kv[1])))

    bd, b1_coupled, b1_args = breakdown(B1_DX, target_s, 2 * repeats, b1_flow["float32"][1],
                                        with_phase=not quick)
    print(f"\nCoupled step {COUPLED}, drum {1e3 * B1_DX:g} mm {'x'.join(map(str, bd['shape']))} float32: "
          "each part alone")
    print(f"{'part':>54} {'ms/step':>8} {'of composed':>11} {'compile s':>9} {'fusions':>7}")
    for label, r in bd["parts"].items():
        print(f"{label:>54} {1e3 * r['s_per_step']:>8.3f} {r['fraction_of_composed']:>11.3f} "
              f"{r['compile_s']:>9.2f} {r['fusions']:>7d}"
              + ("" if r["finite"] and r["dtype_kept"] else "  NOT FINITE/DTYPE"))
    print(f"{'sum of ' + ', '.join(PARTS):>54} {'':>8} {bd['sum_of_parts_vs_composed']:>11.3f}")
    print(f"{'composed - flow step (diffusion inside the step)':>54} {'':>8} "
          f"{bd['diffusion_in_composed_vs_composed']:>11.3f}")
    if "kinematics_and_masking_vs_composed" in bd:
        print(f"{'phase - lagrangian_step - contact (kinematics, masks)':>54} {'':>8} "
              f"{bd['kinematics_and_masking_vs_composed']:>11.3f}")

    # item 4: seconds per simulated second at E = 1 MPa and E = 0.1 MPa: the same executables,
    # called on either params and dt in alternation
    dem_s, dem_from = dem_seconds()
    dt_default = drum_scene(B1_DX, COUPLED, "float32").dt
    dt_scaled = drum_scene(B1_DX, COUPLED, "float32", dt=flow_dt(B1_DX, E_SCALED)).dt
    cases = [(f"flow step {d}", *b1_flow[d][1:]) for d in DTYPES]
    cases.insert(1, ("coupled step float32", b1_coupled, b1_args))
    if not quick:
        _, t64, a64 = bench_scene(drum_scene(B1_DX, COUPLED, "float64"), target_s, repeats, triads)
        cases.append(("coupled step float64", t64, a64))
    b1 = {"dx_m": B1_DX, "dem_s_per_sim_s": dem_s, "dem_from": dem_from, "E_scaled_Pa": E_SCALED,
          "dt_s": {f"E={e_label(1e6)}": dt_default, f"E={e_label(E_SCALED)}": dt_scaled}, "cases": {}}
    print(f"\nB1 drum {1e3 * B1_DX:g} mm: wall-clock s per simulated second (DEM drum40: {dem_s:.1f} s, "
          "LIGGGHTS, one core)")
    print(f"{'step':>22} {'E Pa':>7} {'dt us':>7} {'steps/sim s':>11} {'ms/step':>8} {'wall s/sim s':>12} "
          f"{'vs DEM':>7}")
    for label, timer, (state, params, kin, dt) in cases:
        name = str(state.evf.dtype)
        with precision(name):
            timer = rebind(timer, timer.args)  # fresh samples: both E timed in the same rounds
            scaled = rebind(timer, (state, params_of(name, E=E_SCALED), kin, jnp.asarray(dt_scaled, name)))
            for _ in range(repeats):
                timer.sample()
                scaled.sample()
        rows = {}
        for E, t, h in ((e_label(1e6), timer, dt_default), (e_label(E_SCALED), scaled, dt_scaled)):
            r = t.figures()
            wall = r["s_per_step"] / h
            rows[f"E={E}"] = {"dt_s": h, "steps_per_sim_s": 1.0 / h, "s_per_step": r["s_per_step"],
                                "calls": r["calls"], "wall_s_per_sim_s": wall, "vs_dem": wall / dem_s,
                                "finite": check(t.out, state)[0]}
            print(f"{label:>22} {E:>7} {1e6 * h:>7.2f} {1.0 / h:>11.0f} {1e3 * r['s_per_step']:>8.3f} "
                  f"{wall:>12.2f} {wall / dem_s:>7.2f}")
        b1["cases"][label] = rows

    remap = remap_interval(target_s, repeats, quick)
    print(f"\nFlow step float32 with the remap every k steps (GranularMechanics.remap_every): drum "
          f"{1e3 * B1_DX:g} mm, B4 mixer 34x34x13")
    print(f"{'case':>6} {'k':>3} {'ms/step':>8} {'speed-up':>9} {'fusions':>7}")
    for case, rows in remap.items():
        for k, r in rows.items():
            print(f"{case:>6} {k:>3} {1e3 * r['s_per_step']:>8.3f} {r['speedup_vs_k1']:>9.2f} "
                  f"{r['fusions']:>7d}" + ("" if r["finite"] else "  NON-FINITE"))

    figures = {
        "benchmark": "mechanics", "quick": quick, "jax": jax.__version__,
        "backend": jax.default_backend(), "cpus": os.cpu_count(), "llc_bytes": llc,
        "load_avg_start": load[0], "load_avg_end": os.getloadavg()[0],
        "params": "jaxgran.Params() (E=1e6, nu=0.3, rho=930, phi=20, mu=0.3, rpm=15, chi=0)",
        "cell_update": "one cell of the whole grid advanced by one step",
        "bytes_counted": "2 x (nodal vel + stress components + eps_p + m + conc) per step: each state "
                         "array the flow step changes read and written once; 72 B/cell (2D) and 96 B/cell "
                         "(3D) in float32, twice that in float64",
        "float32_runs": "with jax_enable_x64 off (under x64 the float32 flow step promotes eps_p to float64)",
        "triad": triads, "runs": runs, "b1_flow_step_hlo": counts, "breakdown": bd, "b1": b1,
        "remap_every": remap,
        "summary": {
            "mcell_updates_per_s": {f"{fmt_case(r)} {r['dtype']}": r["cell_updates_per_s"] / 1e6
                                    for r in runs},
            "fraction_of_triad": {f"{fmt_case(r)} {r['dtype']}": r["fraction_of_triad"] for r in runs},
            "coupled_step_fractions": {**bd["fractions"], "sum": bd["sum_of_parts_vs_composed"]},
            "wall_s_per_sim_s": {f"{label}, {E}": row["wall_s_per_sim_s"]
                                 for label, rows in b1["cases"].items() for E, row in rows.items()},
            "dem_s_per_sim_s": dem_s,
        },
        "wall_s": time.perf_counter() - t_start,
    }
    print(f"\nwall {figures['wall_s']:.1f} s")
    return emit(figures, args.json_out)


if __name__ == "__main__":
    main()
