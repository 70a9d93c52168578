"""C4 / C5: radial segregation in the rolling drum, percolation and Cahn-Hilliard, as vmap studies.

Shows: VALIDATION.md's C4 (a core of small particles forms; I(t) = sigma / sigma0 rises to a
plateau, faster with larger l_seg, lower with larger chi; mesh-independent below ~1.5 mm) and
C5 (a core forms; the rate rises with b_seg; the plateau falls with zeta) on the prescribed
rolling drum (``jg.scenes.prescribed_drum``: the kinematic flow of a rolling bed, transport
only), float64, dt = 0.01 s, a well-mixed bed (``split="random"``: c = 1/2 plus seeded noise,
conc[0] the small species):

* C4: D = 0.16 m, fill 0.45, 15 rpm, d_p = 1 mm, dynamic angle 29 deg (drum40's), flowing layer
  9.5 mm x D / 0.07 m deep (drum40's scaled with the diameter: our choice), dx = 2 mm, effects
  diffusion + percolation + convection, 20 revolutions; one ``jg.sweep`` over l_seg in {0.1, 1,
  5} mm x chi in {0.1, 0.3, 1}, the same nine runs as a loop of single compiled runs (their
  outputs must agree, and their wall times give the batch's throughput against the loop), and
  the base case (l_seg 1 mm, chi 0.1) at dx = 2, 1.5 and 1 mm.
* C5: D = 0.15 m, 10 rpm, the same bed and layer scaling, chi = 0.1, effects diffusion +
  cahn_hilliard + convection, 10 revolutions; one ``jg.sweep`` over b_seg in {0.1, 0.3, 1} x zeta
  in {1, 8}. A small mode grows at gamma_dot d_p^2 k^2 (b_seg (-psi''(1/2) - zeta d_p^2 k^2) - chi)
  (``jaxgran.transport.cahn_hilliard`` with the shear diffusion), -psi''(1/2) = 2 - 2 / theta =
  2/3 at theta = 1.5: at b_seg below 1.5 chi no mode grows and the bed mixes.

Per run: I(t) (``jg.metrics.segregation_index``), its plateau (the mean over the last quarter of
the run), t_half (the first time I reaches half-way from its start to its plateau, linear
between saves: smaller is faster) and the small species' share in the bed's core (full cells
within R / 4 of the bed's centre of mass) at the end. VALIDATION.md's "faster with lower phi"
is not shown: the prescribed flow has no phi (its angle and layer are given), and the flow-solver
drum at D = 0.16 m and 2 mm costs ~5 min per revolution here.

Run:  python experiments/c4_radial_segregation.py [--quick] [--out DIR]
Writes DIR/c4/result.json, c4_radial_segregation.png, sweeps.h5 (every I(t) and final c field)
and one HDF5 run per mesh. --quick: dx 4 mm, 3 revolutions, 2 x 2 grids, no mesh study.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import h5py
import jax
import numpy as np
from common import PRECISION, bed_shares, log, start

import jaxgran as jg
from jaxgran.run.driver import setup
from jaxgran.run.step import stable_substeps

C4 = dict(diameter=0.16, rpm=15.0, revolutions=20)
C5 = dict(diameter=0.15, rpm=10.0, revolutions=10)
FILL, REPOSE, D_P = 0.45, 29.0, 1e-3  # [-], [deg], [m]
DT = 0.01  # [s]
SAVES_PER_REV = 4
C4_GRID = {"l_seg": [1e-4, 1e-3, 5e-3], "chi": [0.1, 0.3, 1.0]}
C5_GRID = {"b_seg": [0.1, 0.3, 1.0], "zeta": [1.0, 8.0]}
MESHES = (2e-3, 1.5e-3, 1e-3)  # [m]


def drum(case, dx, effects, **changes):
    """The case's scene and Params (C4 or C5 above), with ``changes`` to the Params."""
    D = case["diameter"]
    params = jg.Params(rpm=case["rpm"], fill=FILL, repose=REPOSE, layer_depth=9.5e-3 * D / 0.07, d_p=D_P,
                       chi=0.1, **changes)
    scene = jg.scenes.prescribed_drum(diameter=D, dx=dx, effects=effects, split="random", dt=DT,
                                      precision=PRECISION)
    return scene, params


def tight_cap(scene, params, grid_values):
    """The scene with ``scheme.max_substeps`` twice the most sub-steps any operator needs at the
    start of any combination of ``grid_values``, plus one: under ``vmap`` every member pays the
    whole cap (``jaxgran.fit.sweep``); twice, as percolation's speed l_seg gamma_dot (1 - c)
    doubles where c falls from 1/2 to 0."""
    need = 1
    for values in itertools.product(*grid_values.values()):
        p = params.replace(**dict(zip(grid_values, values)))
        kin, state = setup(scene, p)
        for effect, h in stable_substeps(scene, state, p, kin).items():
            if effect != "mechanics" and float(h) > 0:
                need = max(need, math.ceil(scene.dt / float(h)))
    return dataclasses.replace(scene, scheme=dataclasses.replace(scene.scheme, max_substeps=2 * need + 1))


def outputs(traj):
    """What each sweep member keeps: I(t) and the final fields."""
    return {"I": jg.metrics.segregation_index(traj), "c": traj.conc[-1, 0], "evf": traj.evf[-1]}


def summary(t, index, evf, c, grid):
    """Plateau, t_half [s] and the final core share of one run with segregation index ``index``."""
    s = np.asarray(index, np.float64)
    n = len(s)
    plateau = float(s[-max(1, n // 4):].mean())
    half = s[0] + 0.5 * (plateau - s[0])
    reached = (s >= half) if plateau >= s[0] else (s <= half)  # rising to, or mixing down to, the plateau
    k = int(np.argmax(reached)) if np.any(reached) else n - 1
    t_half = float(t[k] if k == 0 else t[k - 1] + (half - s[k - 1]) / (s[k] - s[k - 1]) * (t[k] - t[k - 1]))
    radius = 0.25 * 0.5 * (grid.lengths[0] - 2 * grid.dx)  # R / 4 (the box is the drum and a cell a side)
    core, _ = bed_shares(np.asarray(evf)[None], np.asarray(c)[None], grid, radius)
    return {"plateau": plateau, "t_half_s": t_half, "core_share": float(core[0])}


def study(case, dx, effects, grid_values, label, h5):
    """One sweep over ``grid_values``, the same runs as a loop, and their summaries."""
    scene, params = drum(case, dx, effects)
    scene = tight_cap(scene, params, grid_values)
    t_end = case["revolutions"] * 60.0 / case["rpm"]
    save = 60.0 / case["rpm"] / SAVES_PER_REV
    log(f"[c4] {label}: sweep {grid_values}, {scene.grid.shape} cells, {round(t_end / DT)} steps, "
        f"sub-step cap {scene.scheme.max_substeps}")
    res = jg.sweep(scene, params, grid_values, t_end, save, outputs=outputs)
    names = list(grid_values)
    single = jax.jit(lambda p: outputs(jg.simulate_pure(scene, p, t_end, save)))
    wall = time.perf_counter()
    loop = {}
    for idx in np.ndindex(*res.shape):
        p = params.replace(**{n: grid_values[n][i] for n, i in zip(names, idx)})
        loop[idx] = jax.tree_util.tree_map(np.asarray, single(p))
    loop_wall = time.perf_counter() - wall
    agree = max(float(np.abs(loop[idx]["I"] - res["I"][idx]).max()) for idx in loop)
    rows, finals = {}, {}
    grp = h5.create_group(label)
    for idx in np.ndindex(*res.shape):
        key = ", ".join(f"{n} {grid_values[n][i]:g}" for n, i in zip(names, idx))
        s = summary(res.t, res["I"][idx], res["evf"][idx], res["c"][idx], scene.grid)
        rows[key] = {**s, "I": res["I"][idx], **{n: grid_values[n][i] for n, i in zip(names, idx)}}
        finals[key] = (res["evf"][idx], res["c"][idx])
        g = grp.create_group(key)
        g["I"], g["c"], g["evf"] = res["I"][idx], res["c"][idx], res["evf"][idx]
    grp["t"] = res.t
    n = int(np.prod(res.shape))
    log(f"[c4] {label}: sweep {res.wall_s:.1f} s, loop {loop_wall:.1f} s (compilation included in both)")
    out = {"t": res.t, "rows": rows, "names": names, "grid": grid_values, "dx": dx,
           "sweep_wall_s": res.wall_s, "loop_wall_s": loop_wall, "batch_speedup": loop_wall / res.wall_s,
           "runs": n, "loop_vs_sweep_max_abs_I": agree, "max_substeps": scene.scheme.max_substeps}
    return out, finals, scene.grid


def mesh_study(exp, case, t_end):
    out = {}
    for dx in MESHES:
        scene, params = drum(case, dx, ("diffusion", "percolation", "convection"), l_seg=1e-3)
        traj = exp.simulate(f"mesh {1e3 * dx:g} mm", scene, params, t_end, 60.0 / case["rpm"] / SAVES_PER_REV,
                            h5=f"mesh{1e3 * dx:g}mm.h5")
        index, t = np.asarray(jg.metrics.segregation_index(traj)), np.asarray(traj.t)
        out[f"{1e3 * dx:g}"] = {"t": t, "I": index,
                                **summary(t, index, traj.evf[-1], traj.conc[-1, 0], scene.grid)}
    return out


def figure(path, c4, c5, meshes, finals, grid):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 3, figsize=(15, 8.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styles = ("-", "--", ":")
    ls_vals, chi_vals = c4["grid"]["l_seg"], c4["grid"]["chi"]
    for key, r in c4["rows"].items():
        i, j = ls_vals.index(r["l_seg"]), chi_vals.index(r["chi"])
        axs[0, 0].plot(c4["t"], r["I"], color=colours[i], ls=styles[j % 3], label=key)
    for j, chi in enumerate(chi_vals):
        rows = [c4["rows"][f"l_seg {ls:g}, chi {chi:g}"] for ls in ls_vals]
        axs[0, 1].plot(1e3 * np.asarray(ls_vals), [r["plateau"] for r in rows], "o-", label=f"chi {chi:g}")
        axs[0, 2].plot(1e3 * np.asarray(ls_vals), [r["t_half_s"] for r in rows], "o-", label=f"chi {chi:g}")
    for name, r in meshes.items():
        axs[1, 0].plot(r["t"], r["I"], label=f"dx = {name} mm")
    b_vals, z_vals = c5["grid"]["b_seg"], c5["grid"]["zeta"]
    for key, r in c5["rows"].items():
        i, j = b_vals.index(r["b_seg"]), z_vals.index(r["zeta"])
        axs[1, 1].plot(c5["t"], r["I"], color=colours[i], ls=styles[j % 3], label=key)
    evf, c = finals
    (x0, y0), (lx, ly) = grid.origin[:2], grid.lengths[:2]
    img = axs[1, 2].imshow(np.where(evf > 0.05, c, np.nan).T, origin="lower", cmap="coolwarm", vmin=0, vmax=1,
                           extent=(x0, x0 + lx, y0, y0 + ly))
    fig.colorbar(img, ax=axs[1, 2], label="c (small species)")
    axs[0, 0].set(xlabel="t [s]", ylabel="I = sigma / sigma0", title="C4: percolation, I(t)")
    axs[0, 1].set(xlabel="l_seg [mm]", ylabel="plateau of I", xscale="log", title="C4: plateau")
    axs[0, 2].set(xlabel="l_seg [mm]", ylabel="t_half [s]", xscale="log", yscale="log",
                  title="C4: time to half the plateau")
    axs[1, 0].set(xlabel="t [s]", ylabel="I", title="C4 base (l_seg 1 mm, chi 0.1): mesh")
    axs[1, 1].set(xlabel="t [s]", ylabel="I", title="C5: Cahn-Hilliard, I(t)")
    axs[1, 2].set(xlabel="x [m]", ylabel="y [m]", title="C4 base: c at the end")
    for ax in (axs[0, 0], axs[0, 1], axs[0, 2], axs[1, 0], axs[1, 1]):
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def table(title, st):
    print(f"\n{title}: sweep of {st['runs']} runs {st['sweep_wall_s']:.1f} s, the same as a loop "
          f"{st['loop_wall_s']:.1f} s ({st['batch_speedup']:.2f}x; compilation included in both); loop and "
          f"sweep I(t) agree to {st['loop_vs_sweep_max_abs_I']:.1e}")
    print("| run | I start / least / end | I plateau | t_half [s] | small share in the core at the end |")
    print("|---|---|---|---|---|")
    for key, r in st["rows"].items():
        s = r["I"]
        print(f"| {key} | {s[0]:.3g} / {s.min():.3g} / {s[-1]:.3g} | {r['plateau']:.3f} | "
              f"{r['t_half_s']:.1f} | {r['core_share']:.3f} |", flush=True)


def main():
    exp = start(__file__, __doc__)
    c4_case, c5_case = dict(C4), dict(C5)
    dx, c4_grid, c5_grid = 2e-3, C4_GRID, C5_GRID
    if exp.quick:
        dx = 4e-3
        c4_case["revolutions"] = c5_case["revolutions"] = 3
        c4_grid = {"l_seg": [1e-3, 5e-3], "chi": [0.1, 1.0]}
        c5_grid = {"b_seg": [0.3, 1.0], "zeta": [1.0, 8.0]}
    with h5py.File(exp.path("sweeps.h5"), "w") as h5:
        c4, finals, grid = study(c4_case, dx, ("diffusion", "percolation", "convection"), c4_grid, "c4", h5)
        table("C4 (percolation)", c4)
        c5, _, _ = study(c5_case, dx, ("diffusion", "cahn_hilliard", "convection"), c5_grid, "c5", h5)
        table("C5 (Cahn-Hilliard)", c5)
    meshes = {}
    if not exp.quick:
        meshes = mesh_study(exp, c4_case, c4_case["revolutions"] * 60.0 / c4_case["rpm"])
        print("\nC4 base (l_seg 1 mm, chi 0.1) against the mesh")
        print("| dx [mm] | I plateau | t_half [s] | core share at the end |")
        print("|---|---|---|---|")
        for name, r in meshes.items():
            print(f"| {name} | {r['plateau']:.3f} | {r['t_half_s']:.1f} | {r['core_share']:.3f} |",
                  flush=True)
    base = "l_seg 0.001, chi 0.1"
    path = exp.path("c4_radial_segregation.png")
    figure(path, c4, c5, meshes, finals[base], grid)
    log(f"[c4] figure {path}")
    exp.finish({"c4": {**c4_case, "fill": FILL, "repose": REPOSE, "d_p": D_P, **c4},
                "c5": {**c5_case, **c5}, "meshes": meshes})


if __name__ == "__main__":
    main()
