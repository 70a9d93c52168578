"""C2: drums of three cross-sections with the flow solver, and how their colour interface grows.

Shows: the flow-solver drum (``jg.scenes.drum``; D = 0.1 m across, fill 0.4, 15 rpm, E = 1e5 Pa,
Mohr-Coulomb phi = 25 deg, wall friction mu = 0.3, dx = 5 mm, float64) with a circular, an
elliptic (aspect 0.6) and a square cross-section, coloured left / right, chi = 0 (the colours
move by the remap alone: the interface is stretched by the flow and smeared by the scheme).
Per save: the number of interface cells (0.49 < c < 0.51, ``jg.metrics.interface_cells``, as
VALIDATION.md C2 counts them: a handful of cells at this mesh, where the remap keeps c sharp),
the length of the c = 1/2 contour inside the bed (:func:`interface_length`), the mixing index M,
the share of the bed in cells whose centre is more than half a cell inside the turning wall
(the grid contact's penetration) and the bed's centre of mass.

The same interface as a material line (``jaxgran.transport.material_line``): the vertical line
through the drum's axis within the bed at t = 0 (the colours' boundary), carried by the run's own
nodal velocity (each save interval's snapshot, the running mean over 0.1 s, RK4 in 10 steps per
save, chords refined to 1 mm), with no diffusion: its length is the flow's stretching, what the
interface count would follow on a mesh fine enough to keep striations sharp. Control: the
circle's line in its frozen flow (the mean of its last half revolution), steady by construction.

Fits each length after the first half revolution with a line and with an exponential (least
squares on the length and on its logarithm) and prints the R^2 of each: VALIDATION.md expects
linear growth in the circle and exponential growth in the ellipse. The non-circular drums' flow
is periodic (half a turn for the ellipse, a quarter for the square), and their lengths swing
within each period as the bed changes shape: their fits take the stroboscopic samples, one per
period (:func:`strobe`); the circle's every save.

Run:  python experiments/c2_drum_shapes.py [--quick] [--out DIR] [--dx M] [--shapes S ...] [--revs N]
      [--fill F]
(--quick: one revolution; full: eight). Writes DIR/c2/<shape>.h5, interface.png, snapshots.png
and result.json; prints one row per shape and, last, one JSON line.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import PRECISION, log, start  # noqa: E402  (switches on x64)

import jaxgran as jg  # noqa: E402
from jaxgran.transport import material_line as ml  # noqa: E402
from jaxgran.transport import tracer_mixing as tm  # noqa: E402

SHAPES = (("circle", 1.0), ("ellipse", 0.6), ("square", 1.0))
DIAMETER, DX, RPM = 0.1, 5e-3, 15.0  # [m], [m], [rev/min]
SAVE = 0.05  # [s]
LINE_SPACING, LINE_STEPS, LINE_SMOOTH = 1e-3, 10, 0.1  # [m], RK4 steps per save, [s]


def fits(t, n) -> dict:
    """R^2 of a line and of an exponential fitted to the interface length ``n`` over ``t``."""
    t, n = np.asarray(t, float), np.asarray(n, float)

    def r2(y, fit):
        return 1.0 - float(np.sum((y - fit) ** 2) / np.sum((y - y.mean()) ** 2))

    line = np.polyval(np.polyfit(t, n, 1), t)
    ok = n > 0
    rate, log0 = np.polyfit(t[ok], np.log(n[ok]), 1)
    return {"linear_r2": r2(n, line), "exponential_r2": r2(n[ok], np.exp(log0 + rate * t[ok])),
            "exponential_rate_per_s": float(rate), "linear_slope_m_per_s": float(np.polyfit(t, n, 1)[0])}


def interface_length(c, evf, grid) -> float:
    """Length [m] of the c = 1/2 contour of the cell field ``c`` within the bed (cells with
    evf > 1/2; c is set to NaN elsewhere, so the contour stops at the free surface and the wall)."""
    from matplotlib import contour, figure

    x, y = (np.asarray(a) for a in grid.cell_centers(jnp.float64)[:2])
    field = np.where(np.asarray(evf) > 0.5, np.asarray(c), np.nan)
    ax = figure.Figure().add_subplot()
    cs = contour.QuadContourSet(ax, x, y, field, levels=[0.5])
    return float(sum(np.sum(np.hypot(*np.diff(seg, axis=0).T)) for seg in cs.allsegs[0]))


def axis_line(flow, spacing: float) -> np.ndarray:
    """The vertical line through the drum's axis (x = 0, the colours' boundary) within the bed of
    ``flow``'s first snapshot: points every ``spacing`` / 4 [m], its longest run inside the bed."""
    first = tm.flow_at(flow, 0) if flow.vel.ndim == 4 else flow
    lo, n = flow.grid.origin[1], flow.grid.lengths[1]
    y = np.arange(lo, lo + n, 0.25 * spacing)
    pts = np.stack([np.zeros_like(y), y], -1)
    inside = np.concatenate([[False], np.asarray(tm.inside_bed(first, jnp.asarray(pts))), [False]])
    edges = np.flatnonzero(np.diff(inside.astype(int)))
    starts, ends = edges[::2], edges[1::2]
    k = int(np.argmax(ends - starts))
    return pts[starts[k]:ends[k]]


def material_lines(scene, traj, circle: bool) -> dict:
    """The axis line carried by the run's unsteady flow (module docstring); for the circle also
    by its frozen flow of the last half revolution. Returns {label: LineHistory}."""
    radius = 0.5 * DIAMETER if circle else float("inf")
    n_saves = len(traj.t) - 1
    flows = {"unsteady": tm.unsteady_flow(traj, float(traj.t[0]), LINE_SMOOTH, radius=radius)}
    if circle:
        flows["frozen"] = tm.frozen_flow(traj, 0.5 * 60.0 / RPM, radius=radius)
    out = {}
    for label, flow in flows.items():
        line = axis_line(flows["unsteady"], LINE_SPACING)
        out[label] = ml.advect_line(line, flow, SAVE, n_saves, LINE_STEPS, LINE_SPACING)
    return out


def strobe(t, period: float | None) -> np.ndarray:
    """Which save times ``t`` [s] to fit: those after the first half revolution (the start-up)
    and, for a flow periodic in ``period`` [s] (None: steady), only those at whole periods
    (stroboscopic samples, which skip the length's oscillation within a period)."""
    t = np.asarray(t)
    late = t >= 0.5 * 60.0 / RPM - 1e-9
    if period is None:
        return late
    phase = np.abs(t / period - np.round(t / period))
    return late & (phase < 1e-6)


def measure(scene, params, traj, shape: str, aspect: float) -> dict:
    circle = shape == "circle"
    # a turning cross-section repeats itself after 1/2 turn (ellipse, rectangle) or 1/4 (square)
    period = None if circle else 60.0 / RPM / (4 if shape == "square" and aspect == 1 else 2)
    grid, wall = scene.grid, scene.motion.bodies[0]
    x = grid.cell_centers(jnp.float64)
    t = np.asarray(traj.t)

    @jax.jit
    def in_wall_and_centre(evf, tk):
        inside_wall = wall.distance(x, tk, params) < -0.5 * grid.dx
        mass = jnp.sum(evf)
        return jnp.sum(evf * inside_wall) / mass, jnp.stack([jnp.sum(evf * xi) / mass for xi in x])

    deep, com = [], []
    for k, tk in enumerate(t):
        share, centre = in_wall_and_centre(traj.evf[k], tk)
        deep.append(float(share))
        com.append(np.asarray(centre))
    cells = np.asarray(jg.metrics.interface_cells(traj))
    n = np.asarray([interface_length(traj.conc[k, 0], traj.evf[k], grid) for k in range(len(t))])
    m = np.asarray(traj.mechanics.m).sum(axis=(1, 2))
    late = strobe(t, period)
    lines = {}
    for label, hist in material_lines(scene, traj, circle).items():
        keep = strobe(hist.t, period)
        lines[label] = {"t_s": hist.t, "length_m": hist.length, "points": hist.points,
                        "truncated": hist.truncated, "final_line_m": hist.final,
                        **fits(hist.t[keep], hist.length[keep])}
    return {"t_s": t, "interface_cells": cells, "interface_length_m": n,
            "M": np.asarray(jg.metrics.mixing_index(traj)),
            "in_wall_fraction": np.asarray(deep), "centre_of_mass_m": np.asarray(com),
            "mass_drift": float(np.max(np.abs(m / m[0] - 1.0))), **fits(t[late], n[late]),
            "material_line": lines}


def flags(parser):
    parser.add_argument("--dx", type=float, default=DX, help="cell size [m] (default 5e-3)")
    parser.add_argument("--shapes", nargs="+", choices=[s for s, _ in SHAPES], default=None,
                        help="only these cross-sections")
    parser.add_argument("--revs", type=int, default=None, help="revolutions (default 8, --quick 1)")
    parser.add_argument("--fill", type=float, default=0.4, help="fill fraction (default 0.4)")


def main():
    exp = start(__file__, __doc__, flags)
    revs = exp.args.revs or (1 if exp.quick else 8)
    dx = exp.args.dx
    t_end = revs * 60.0 / RPM
    params = jg.Params(fill=exp.args.fill, E=1e5, rpm=RPM, phi=25.0, mu=0.3, rho=930.0, chi=0.0)
    rows, trajs = {}, {}
    for shape, aspect in SHAPES:
        if exp.args.shapes and shape not in exp.args.shapes:
            continue
        scene = jg.scenes.drum(diameter=DIAMETER, dx=dx, shape=shape, aspect=aspect,
                               effects=("mechanics", "convection"), precision=PRECISION, params=params)
        traj = exp.simulate(shape, scene, params, t_end, SAVE, h5=f"{shape}.h5")
        rows[shape] = {"aspect": aspect, **measure(scene, params, traj, shape, aspect)}
        trajs[shape] = (scene, traj)
        r = rows[shape]
        log(f"[c2] {shape}: interface {1e3 * r['interface_length_m'][0]:.0f} -> "
            f"{1e3 * r['interface_length_m'][-1]:.0f} mm, {r['interface_cells'][-1]} cells at 0.49-0.51, "
            f"M {r['M'][-1]:.3f}, in wall {100 * r['in_wall_fraction'].max():.1f} %")
    print(f"{'shape':>8} {'aspect':>6} {'L0 mm':>6} {'L end mm':>8} {'cells end':>9} {'lin R2':>7} "
          f"{'exp R2':>7} {'exp rate 1/s':>12} {'M end':>6} {'in wall %':>9} {'mass drift':>10}")
    for shape, r in rows.items():
        print(f"{shape:>8} {r['aspect']:>6.2f} {1e3 * r['interface_length_m'][0]:>6.1f} "
              f"{1e3 * r['interface_length_m'][-1]:>8.1f} {r['interface_cells'][-1]:>9d} "
              f"{r['linear_r2']:>7.3f} {r['exponential_r2']:>7.3f} {r['exponential_rate_per_s']:>12.3f} "
              f"{r['M'][-1]:>6.3f} {100 * r['in_wall_fraction'].max():>9.2f} {r['mass_drift']:>10.1e}")
    print("material line (no diffusion), fitted after the first half revolution (stroboscopic samples of "
          "the ellipse and square):")
    print(f"{'shape':>8} {'flow':>9} {'L0 mm':>6} {'L end mm':>9} {'points':>7} {'lin R2':>7} {'exp R2':>7} "
          f"{'exp rate 1/s':>12} {'slope mm/s':>10}")
    for shape, r in rows.items():
        for label, line in r["material_line"].items():
            length = 1e3 * line["length_m"]
            print(f"{shape:>8} {label:>9} {length[0]:>6.1f} {length[-1]:>9.1f} "
                  f"{line['points'][-1]:>7d} {line['linear_r2']:>7.3f} {line['exponential_r2']:>7.3f} "
                  f"{line['exponential_rate_per_s']:>12.3f} {1e3 * line['linear_slope_m_per_s']:>10.1f}"
                  + (f"  (stopped at t = {line['t_s'][-1]:g} s: {line['points'][-1]} points)"
                     if line["truncated"] else ""))
    figures(exp, rows, trajs, dx)
    for r in rows.values():  # the final polylines go to the figure, not to result.json
        for line in r["material_line"].values():
            line.pop("final_line_m")
    exp.finish({"revolutions": revs, "dx_m": dx, "diameter_m": DIAMETER, "params": params.to_dict(),
                "line_spacing_m": LINE_SPACING, "line_smooth_s": LINE_SMOOTH, "shapes": rows})


def figures(exp, rows, trajs, dx) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 3.8))
    for k, (shape, r) in enumerate(rows.items()):
        colour = f"C{k}"
        ax[0].plot(r["t_s"], 1e3 * r["interface_length_m"], "-", color=colour,
                   label=f"{shape}, c = 1/2 contour")
        for label, line in r["material_line"].items():
            ax[0].plot(line["t_s"], 1e3 * line["length_m"], "--" if label == "unsteady" else ":",
                       color=colour, label=f"{shape}, material line ({label} flow)")
            ax[1].plot(line["t_s"], 1e3 * line["length_m"], "--" if label == "unsteady" else ":",
                       color=colour, label=f"{shape} ({label})")
        ax[2].plot(r["t_s"], r["M"], "-", color=colour, label=shape)
    ax[0].set(xlabel="t [s]", ylabel="interface length [mm]", yscale="log")
    ax[1].set(xlabel="t [s]", ylabel="material line length [mm] (linear axis)")
    ax[2].set(xlabel="t [s]", ylabel="mixing index M [-]")
    ax[0].legend(fontsize=6)
    ax[1].legend(fontsize=7)
    fig.suptitle(f"flow-solver drums, D = {DIAMETER * 1e3:.0f} mm, dx = {dx * 1e3:g} mm, chi = 0")
    fig.tight_layout()
    fig.savefig(exp.path("interface.png"), dpi=110)
    fig, axes = plt.subplots(1, len(trajs), figsize=(4 * len(trajs), 4), squeeze=False)
    for a, (shape, (scene, traj)) in zip(axes[0], trajs.items()):
        lo = scene.grid.origin
        hi = [o + n for o, n in zip(lo, scene.grid.lengths)]
        img = np.where(np.asarray(traj.evf[-1]) > 0.5, np.asarray(traj.conc[-1, 0]), np.nan)
        a.imshow(img.T, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), cmap="coolwarm",
                 vmin=0, vmax=1)
        line = rows[shape]["material_line"]["unsteady"]["final_line_m"]
        a.plot(line[:, 0], line[:, 1], "k-", lw=0.3)
        a.set(title=f"{shape}, t = {float(traj.t[-1]):g} s (black: the material line)", xlabel="x [m]",
              ylabel="y [m]")
    fig.tight_layout()
    fig.savefig(exp.path("snapshots.png"), dpi=110)
    plt.close("all")


if __name__ == "__main__":
    main()
