"""C1 (numerical mixing): how much the concentration transport mixes on its own (chi = 0) in
the coupled drum40 set-up, per transport option and mesh (issue 12, DESIGN.md section 8).

Shows: the coupled drum (``jg.scenes.drum``: D = 0.07 m, 15 rpm, fill 0.4, E = 1e5 Pa
(stiffness scaling), phi = 25 deg, mu = 0.3, d_p = 2 mm, rho = 930 kg/m^3, effects mechanics +
convection + diffusion with chi = 0) spins up one revolution, is coloured red where x < 0 as
the DEM does, and turns 3 more revolutions. M around P on the DEM's 5 mm bins
(``common.dem_mixing_index``) after 1, 2 and 3 revolutions measures the scheme's own mixing,
against the budget of 1/3 of the DEM's M (0.64 / 3 = 0.21), for each concentration transport
of ``GranularMechanics`` (``conc_transport``: ``every_step``, the baseline remap with the
stress at the elastic step's Courant number, and ``subcycled``, the accumulated-flux transport
at material Courant number ``conc_courant``, with its default MC limiter and with superbee, the
every-step remap's limiter in this scene) on dx = 5 and 3.5 mm (and 2.5 mm in the full
mode), with the wall time per revolution (compilation included) and, sub-cycled, the mean
number of mechanics steps per concentration move. The mechanics do not depend on the
option, so each mesh spins up once (every-step) and every option continues from that state.
Beside them, the row ``tracers_no_diffusion``: passive tracers (as many as the DEM's grains)
carried by the velocity averaged over half a revolution after the spin-up, binned as the DEM
bins its particles (``jaxgran.analysis.tracers``): the mixing the flow's stretching alone
shows, with no diffusion at all; what an Eulerian row adds above it is numerical.

Run:  python experiments/c1_numerical_mixing.py [--quick] [--out DIR]
Writes DIR/c1_numerical_mixing/result.json, numerical_mixing.png and one HDF5 run per row;
the last stdout line is the JSON result.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from common import PRECISION, colour_left, dem_csv, dem_mixing_index, log, start

import jaxgran as jg
from jaxgran.analysis import tracers
from jaxgran.io import plot
from jaxgran.mechanics.lagrangian import stable_dt

PERIOD = 4.0  # one revolution at 15 rpm [s]
E = 1e5
PARAMS_SET = {"phi": 25.0, "rpm": 15.0, "E": E, "mu": 0.3, "rho": 930.0, "fill": 0.4, "chi": 0.0, "d_p": 2e-3}
PARAMS = jg.Params(**PARAMS_SET)
OPTIONS = {  # row label -> GranularMechanics options
    "every_step": {"conc_transport": "every_step"},
    "subcycled": {"conc_transport": "subcycled"},
    "subcycled_superbee": {"conc_transport": "subcycled", "conc_limiter": "superbee"},
}
DEM_GRAINS = 2136  # drum40's particles (about 35 per 5 mm bin of its 10 mm slab)
RADIUS = 0.035  # drum radius [m]
BUDGET = 0.64 / 3  # 1/3 of the DEM's M around P (5 mm) after 3 revolutions


def drum(dx: float, option: str):
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, dx, 0.5))
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection", "diffusion"), dt=dt,
                           precision=PRECISION)
    return dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, **OPTIONS[option]))


def tracer_floor(exp, dx, spun, revs, window=2.0, seed=0):
    """M of passive tracers (no diffusion) carried by the velocity averaged over ``window`` [s]
    after the spin-up: the mixing the flow's stretching alone shows on the DEM's bins, with
    the DEM's ~35 particles per 5 mm bin (``shared/dem/drum40``: 2136 grains)."""
    scene = drum(dx, "every_step")
    avg = exp.simulate(f"averaging dx={1e3 * dx:g}mm", scene, PARAMS, window, 0.05, initial_state=spun)
    vel = np.asarray(avg.mechanics.vel[1:]).mean(0)
    rng = np.random.default_rng(seed)
    pts = tracers.seed(np.asarray(avg.evf[-1]), scene.grid, 64, rng)
    pts = pts[rng.choice(len(pts), size=min(DEM_GRAINS, len(pts)), replace=False)]
    red, out, dt = pts[:, 0] < 0, [pts], 2e-3
    per_save = int(round(PERIOD / 4 / dt))
    for _ in range(int(revs * 4)):
        out.append(np.asarray(tracers.advect(out[-1], vel, scene.grid, dt, per_save, radius=RADIUS)))
    M = tracers.binned_mixing_index(np.stack(out), red, 5e-3)
    rev = np.arange(len(M)) / 4.0
    return {"M": {f"{n}": float(M[4 * n]) for n in range(1, int(revs) + 1)}, "rev": rev, "M_t": M,
            "wall_s_per_rev": float("nan"), "steps_per_move": float("nan"), "tracers": len(pts)}


def follow(exp, dx, spun, revs):
    """Every option from the spun-up state ``spun`` (concentrations up to date, as at any
    save), coloured x < 0, over ``revs`` revolutions."""
    rows = {}
    for option in OPTIONS:
        scene = drum(dx, option)
        mech = dataclasses.replace(spun.mechanics, **scene.motion.cycle_start(scene.grid, spun.evf.dtype))
        state = colour_left(dataclasses.replace(spun, mechanics=mech), scene.grid)
        label = f"{option} dx={1e3 * dx:g}mm"
        t0 = time.perf_counter()
        traj = exp.simulate(label, scene, PARAMS, revs * PERIOD, PERIOD / 4,
                            h5=f"mix_{option}_{1e3 * dx:g}mm.h5", initial_state=state)
        wall = time.perf_counter() - t0
        M = np.asarray(dem_mixing_index(traj))
        rev = (np.asarray(traj.t) - float(traj.t[0])) / PERIOD
        m, c = np.asarray(traj.mechanics.m), np.asarray(traj.conc)
        species = (m[:, None] * c).sum(axis=(2, 3))
        moves = traj.final.mechanics.conc_moves  # None: every step
        steps = int(traj.final.step) - int(spun.step)
        rows[option] = {
            "M": {f"{n}": float(M[int(np.argmin(np.abs(rev - n)))]) for n in range(1, int(revs) + 1)},
            "wall_s_per_rev": wall / revs, "rev": rev, "M_t": M,
            "species_error": float(np.abs(species / species[0] - 1).max()),
            "c_min": float(c.min()), "c_max": float(c.max()),
            "steps_per_move": 1.0 if moves is None else steps / max(int(moves), 1),
        }
        log(f"[c1] {label}: M {rows[option]['M']}, {wall / revs:.1f} s/rev")
    return rows


def main():
    exp = start(__file__, __doc__)
    # its own folder: start() names it by the prefix "c1", which c1_prescribed_drum writes
    exp = dataclasses.replace(exp, id="c1_numerical_mixing", dir=exp.dir.parent / "c1_numerical_mixing")
    exp.dir.mkdir(parents=True, exist_ok=True)
    dxs = (5e-3,) if exp.quick else (5e-3, 3.5e-3, 2.5e-3)
    spin_revs, revs = (0.5, 1) if exp.quick else (1.0, 3)
    table = {}
    for dx in dxs:
        spun = exp.simulate(f"spin-up dx={1e3 * dx:g}mm", drum(dx, "every_step"), PARAMS,
                            spin_revs * PERIOD, spin_revs * PERIOD).final
        table[f"{1e3 * dx:g}"] = follow(exp, dx, spun, revs)
        table[f"{1e3 * dx:g}"]["tracers_no_diffusion"] = tracer_floor(exp, dx, spun, revs)
        print_table(table)  # each mesh as it finishes (the finer ones take longest)
    figure(exp, table)
    exp.finish({"budget_M_3rev": BUDGET, "params": PARAMS_SET, "spin_up_rev": spin_revs, "table": table})


def print_table(table):
    print("option              dx[mm]   M(1 rev)  M(2 rev)  M(3 rev)  s/rev  steps/move  (chi = 0; budget "
          f"M(3) <= {BUDGET:.2f})")
    for dx, rows in table.items():
        for option, r in rows.items():
            ms = "  ".join(f"{r['M'].get(str(n), float('nan')):8.3f}" for n in (1, 2, 3))
            print(f"{option:19s} {dx:>6s}  {ms}  {r['wall_s_per_rev']:6.1f}  {r['steps_per_move']:8.1f}")


def figure(exp, table):
    curves = {f"{option}, dx = {dx} mm": (r["rev"], r["M_t"]) for dx, rows in table.items()
              for option, r in rows.items()}
    curves["budget (DEM / 3)"] = ([0.0, 3.0], [BUDGET, BUDGET])
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    reference = None if dem is None else ("DEM drum40", dem["revolutions"], dem["M_aroundP_5mm"])
    plot.index_curves(exp.path("numerical_mixing.png"), curves, ylabel="M around P (5 mm bins)",
                      xlabel="revolutions after colouring", reference=reference,
                      title="numerical mixing, chi = 0 (coupled drum); tracers: no diffusion")


if __name__ == "__main__":
    main()
