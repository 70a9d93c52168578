"""A2: Zalesak's slotted disk turned once by the flux-form remap, for four limiters.

Shows: after one full turn (60 rpm, t = 1 s) the mass is conserved to round-off and
0 <= c <= 1 (no over- or undershoot), and the L1 error sum |c - c0| dx^2 against the initial
pattern falls with the resolution, faster for the second-order limited schemes than for
first-order upwind (measured orders are below the formal ones because the disk has
discontinuous edges).

Run:  python experiments/a2_zalesak.py [--quick] [--out DIR]
Writes DIR/a2/result.json, convergence.png, final_patterns.png and one HDF5 run.
"""

from __future__ import annotations

import numpy as np
from common import PRECISION, fit_order, start

import jaxgran as jg
from jaxgran.core.scheme import LIMITERS
from jaxgran.io import plot

T_END = 1.0  # one turn at 60 rpm [s]
DT = 0.01  # driver step [s]; the remap sub-steps to its CFL limit inside it


def one_turn(exp, n: int, limiter: str, h5: str | None = None):
    scene = jg.scenes.zalesak(n, limiter, DT, precision=PRECISION)
    traj = exp.simulate(f"n={n} {limiter}", scene, jg.Params(rpm=60.0), T_END, 0.1, h5=h5)
    c = np.asarray(traj.conc[:, 0])
    cell = scene.grid.cell_volume
    mass = np.sum(np.asarray(traj.evf) * c, axis=(1, 2)) * cell
    stats = {"l1": float(np.sum(np.abs(c[-1] - c[0])) * cell),
             "mass_rel_error": float(np.max(np.abs(mass - mass[0])) / mass[0]),
             "c_min": float(c.min()), "c_max": float(c.max()),
             "evf_max_dev": float(np.max(np.abs(np.asarray(traj.evf) - 1.0)))}
    return traj, stats


def main():
    exp = start(__file__, __doc__)
    ns = (50, 100) if exp.quick else (50, 100, 200)
    table, finals = {}, {}
    for limiter in LIMITERS:
        rows = []
        for n in ns:
            h5 = f"zalesak_n{n}_{limiter}.h5" if (n == ns[-1] and limiter == "vanleer") else None
            traj, stats = one_turn(exp, n, limiter, h5)
            rows.append(stats)
        finals[limiter] = np.asarray(traj.conc[-1, 0])
        table[limiter] = {"n": list(ns), **{k: [r[k] for r in rows] for k in rows[0]},
                          "order_l1": fit_order([1.0 / n for n in ns], [r["l1"] for r in rows])}
        exact = np.asarray(traj.conc[0, 0])
    grid = traj.scene.grid
    panels = {"initial (exact after one turn)": exact,
              **{f"{lim}, n = {ns[-1]}": c for lim, c in finals.items()}}
    plot.concentration_maps(exp.path("final_patterns.png"), grid, panels, ncols=5)
    plot.convergence(exp.path("convergence.png"), {k: [1.0 / n for n in ns] for k in table},
                     {k: v["l1"] for k, v in table.items()},
                     orders={k: v["order_l1"] for k, v in table.items()},
                     ylabel="L1 error after one turn [-]", title="A2 Zalesak slotted disk")
    print(f"{'limiter':>9} " + " ".join(f"{'L1 n=' + str(n):>12}" for n in ns)
          + f" {'order':>6} {'mass err':>9} {'c min':>10} {'c max':>10}")
    for lim, v in table.items():
        print(f"{lim:>9} " + " ".join(f"{e:12.4e}" for e in v["l1"])
              + f" {v['order_l1']:6.3f} {max(v['mass_rel_error']):9.2e}"
              f" {min(v['c_min']):10.3e} {max(v['c_max']):10.6f}")
    exp.finish({"t_end": T_END, "dt": DT, "limiters": table,
                "orders": {k: v["order_l1"] for k, v in table.items()},
                "mass_rel_error_max": max(max(v["mass_rel_error"]) for v in table.values()),
                "c_min": min(min(v["c_min"]) for v in table.values()),
                "c_max": max(max(v["c_max"]) for v in table.values())})


if __name__ == "__main__":
    main()
