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
BUDGET = 0.64 / 3  # 1/3 of the DEM's M around P (5 mm) after 3 revolutions


def drum(dx: float, option: str):
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, dx, 0.5))
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection", "diffusion"), dt=dt,
                           precision=PRECISION)
    return dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, **OPTIONS[option]))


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for dx, rows in table.items():
        for option, r in rows.items():
            ax.plot(r["rev"], r["M_t"], ls="--" if option == "every_step" else "-",
                    label=f"{option}, dx = {dx} mm")
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    if dem is not None:
        ax.plot(dem["revolutions"], dem["M_aroundP_5mm"], "k", lw=2, label="DEM drum40")
    ax.axhline(BUDGET, color="grey", lw=0.8, ls=":", label="budget (DEM / 3)")
    ax.set(xlabel="revolutions after colouring", ylabel="M around P (5 mm bins)",
           title="numerical mixing, chi = 0 (coupled drum)")
    ax.legend(fontsize=7)
    fig.savefig(exp.path("numerical_mixing.png"), dpi=120, bbox_inches="tight")


if __name__ == "__main__":
    main()
