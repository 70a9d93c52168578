"""B5: the planar Couette shear cell (VALIDATION B5): velocity profile and the mixing layer.

Set-up: ``jg.scenes.shear_cell``, a layer H = 20 mm (10 grains of d_p = 2 mm) between a rough
bottom plate sliding at U = 0.66 or 1.55 m/s and a rough fixed top plate, periodic along the
flow over 20 mm, gravity along -y, dx = 1 mm, E = 1e5 Pa (stiffness-scaled), bulk density
930 kg/m^3, wall contact no-slip, float64; Mohr-Coulomb phi = 25 deg and mu(I) with Jop et al.'s
glass beads (nothing fitted); colours c = 1 below mid-height, effects mechanics + convection +
diffusion with chi = 0.1 (D = chi gamma_dot d_p^2).

Measured: the velocity profile u_x(y) [m/s] averaged along x and over the last 40 % of the run;
the mixing layer from the x-averaged colour profile cbar(y, t): its width w(t) [m], the
standard deviation of -d cbar / dy about its centre (for an erf front spreading with a
constant D, w^2 = w0^2 + 2 D t, i.e. w ~ sqrt(t) once w >> w0); the growth exponent n of
(w^2 - w0^2) ~ t^n while the front spreads freely (w <= H / 6, before the plates bound it;
n = 1: the sqrt(t) growth VALIDATION asks for); the effective D = d(w^2)/dt / 2 over the same
saves against chi gamma_dot d_p^2 with gamma_dot the shear rate of the mean profile at
mid-height. The plates hold an isotropic confining pressure of 1 kPa (the scene's default):
with gravity alone the pressure is least at the top plate, where a frictional layer shears
while the rest rides on the bottom plate as a plug.

Run:  python experiments/b5_shear_cell.py [--quick] [--out DIR] [--dx DX] [--E E] [--materials ...]
(the mesh and stiffness checks: ``--dx 2e-3 --materials mu_i``, ``--E 1e6 --materials mu_i``)
--quick: mu(I) at 0.66 m/s only, 0.1 s (full: 1 s per run). Writes DIR/b5/result.json, profiles.png (velocity
profiles), mixing_layer.png (w(t)) and one HDF5 file per run; prints a table and, last, JSON.
"""

from __future__ import annotations

import numpy as np
from common import PRECISION, start

import jaxgran as jg
from jaxgran.io import plot

HEIGHT, LENGTH, DX, E, CHI, D_P = 0.02, 0.02, 1e-3, 1e5, 0.1, 2e-3
SPEEDS = (0.66, 1.55)  # [m/s], VALIDATION B5
MATERIALS = {"mohr_coulomb": {"phi": 25.0}, "mu_i": {}}


def layer_width(y, c):
    """Width [m] of the colour front: the standard deviation of -dc/dy about its mean, from the
    x-averaged profile ``c`` at cell centres ``y`` (c falls from 1 below to 0 above)."""
    g = np.clip(-np.diff(c), 0.0, None)
    if g.sum() <= 0:
        return 0.0
    ym = 0.5 * (y[1:] + y[:-1])
    centre = (g * ym).sum() / g.sum()
    return float(np.sqrt((g * (ym - centre) ** 2).sum() / g.sum()))


def cell(exp, material: str, speed: float, t_end: float, dx: float = DX, stiffness: float = E):
    params = jg.Params(E=stiffness, rho=930.0, mu=0.3, chi=CHI, d_p=D_P, **MATERIALS[material])
    scene = jg.scenes.shear_cell(height=HEIGHT, length=LENGTH, dx=dx, wall_speed=speed, material=material,
                                 params=params, precision=PRECISION)
    traj = exp.simulate(f"{material}, U = {speed:g} m/s", scene, params, t_end, t_end / 50,
                        h5=f"{material}_{speed:g}_{dx * 1e3:g}mm_{stiffness:g}Pa.h5")
    grid = scene.grid
    y_cells = np.asarray(grid.axis_coords(1, "cell"))
    y_nodes = np.asarray(grid.axis_coords(1, "node"))
    inside = (y_cells > 0) & (y_cells < HEIGHT)
    t = np.asarray(traj.t)
    evf = np.asarray(traj.evf)
    conc = np.asarray(traj.conc)[:, 0]
    cbar = (conc * evf).sum(1) / np.maximum(evf.sum(1), 1e-30)  # x-average weighted by material
    widths = np.array([layer_width(y_cells[inside], cb[inside]) for cb in cbar])
    late = t >= 0.6 * t[-1] - 1e-12
    u = np.asarray(traj.mechanics.vel)[late, :, :, 0].mean(axis=(0, 1))  # nodal u_x, x- and t-averaged
    keep = (y_nodes >= 0) & (y_nodes <= HEIGHT)
    mid = int(np.argmin(np.abs(y_nodes - 0.5 * HEIGHT)))
    shear_mid = float(-(u[mid + 1] - u[mid - 1]) / (y_nodes[mid + 1] - y_nodes[mid - 1]))
    # the front spreads freely until the plates bound it: fit while w <= H / 6
    grow = widths**2 - widths[0] ** 2
    window = (t > 0) & (widths <= HEIGHT / 6) & (grow > 0)
    n = d_eff = float("nan")
    if window.sum() >= 3:
        n = float(np.polyfit(np.log(t[window]), np.log(grow[window]), 1)[0])
        d_eff = float(np.polyfit(t[window], widths[window] ** 2, 1)[0] / 2)
    m = np.asarray(traj.mechanics.m).sum((1, 2))
    return {"material": material, "wall_speed": speed, "dx_m": dx, "E_Pa": stiffness,
            "t": t.tolist(), "width_m": widths.tolist(),
            "y_nodes_m": y_nodes[keep].tolist(), "u_m_s": u[keep].tolist(), "shear_rate_mid": shear_mid,
            "growth_exponent": n, "D_eff": d_eff, "D_model_mid": CHI * abs(shear_mid) * D_P**2,
            "fit_until_s": float(t[window].max()) if window.any() else 0.0,
            "u_over_U_at_mid": float(u[mid] / speed), "mass_error": float(np.abs(m / m[0] - 1).max())}


def main():
    def extra(p):
        p.add_argument("--dx", type=float, default=DX, help="cell size [m] (1e-3)")
        p.add_argument("--E", type=float, default=E, help="Young's modulus [Pa] (1e5, stiffness-scaled)")
        p.add_argument("--materials", nargs="+", default=list(MATERIALS), help="mohr_coulomb and / or mu_i")

    exp = start(__file__, __doc__, extra)
    t_end = 0.1 if exp.quick else 1.0
    cases = [("mu_i", 0.66)] if exp.quick else [(m, s) for m in exp.args.materials for s in SPEEDS]
    rows = [cell(exp, m, s, t_end, exp.args.dx, exp.args.E) for m, s in cases]
    print(f"{'material':>13} {'U[m/s]':>6} {'u_mid/U':>7} {'shear_mid[1/s]':>14} {'w_end[mm]':>9} "
          f"{'n':>5} {'fit to [s]':>10} {'D_eff[m2/s]':>11} {'chi*g*d2':>9} {'mass err':>8}")
    for r in rows:
        print(f"{r['material']:>13} {r['wall_speed']:6.2f} {r['u_over_U_at_mid']:7.3f} "
              f"{r['shear_rate_mid']:14.2f} "
              f"{r['width_m'][-1] * 1e3:9.3f} {r['growth_exponent']:5.2f} {r['fit_until_s']:10.2f} "
              f"{r['D_eff']:11.3e} "
              f"{r['D_model_mid']:9.3e} {r['mass_error']:8.1e}")
    plot.profile(exp.path("profiles.png"), None,
                 {f"{r['material']}, U = {r['wall_speed']:g} m/s": (np.asarray(r["u_m_s"]) / r["wall_speed"],
                                                                   np.asarray(r["y_nodes_m"]) * 1e3)
                  for r in rows},
                 xlabel="u_x / U (x- and time-averaged over the last 40 %)", ylabel="height y [mm]",
                 title="B5: Couette cell velocity profiles (bottom plate moving)")
    plot.profile(exp.path("mixing_layer.png"), None,
                 {f"{r['material']}, U = {r['wall_speed']:g} m/s":
                  (np.asarray(r["t"]), np.asarray(r["width_m"]) * 1e3) for r in rows},
                 xlabel="t [s]", ylabel="mixing-layer width w [mm]",
                 title="B5: mixing-layer width (std of -dc/dy); sqrt(t) growth means w^2 linear in t")
    exp.finish({"rows": rows, "chi": CHI, "d_p_m": D_P, "dx_m": exp.args.dx, "E_Pa": exp.args.E,
                "height_m": HEIGHT})


if __name__ == "__main__":
    main()
