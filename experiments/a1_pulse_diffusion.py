"""A1: a Gaussian pulse diffusing in 1D, 2D and 3D against the exact solution.

Shows: (1) the error at t = 10 s (the pulse released t0 = 10 s before the start) falls at
second order in dx, at a fixed diffusion number r = D dt / dx^2 = 0.1 / dim; (2) at a fixed
dx it does not depend on dt below the stability limit; (3) the peak c(0, t) follows the exact
curve for D = 1e-3 m^2/s, while for D = 1e-4 m^2/s the coarse grids (dx 0.04 and 0.08 m)
under-resolve the narrow pulse (sigma0 = sqrt(2 D t0) = 0.045 m) and deviate.

Run:  python experiments/a1_pulse_diffusion.py [--quick] [--out DIR]
Writes DIR/a1/result.json, convergence.png, dt_independence.png, peak.png, profile_1e-4.png
and one HDF5 run (pulse2d_dx0.02.h5).
"""

from __future__ import annotations

import math

import numpy as np
from common import PRECISION, fit_order, start

import jaxgran as jg
from jaxgran.io import plot
from jaxgran.run.driver import plan
from jaxgran.setup.initial import gaussian_pulse

D_MAIN = 1e-3  # [m^2/s]
D_NARROW = 1e-4  # [m^2/s]
T0 = 10.0  # age of the pulse at t = 0 [s]
T_END = 10.0  # [s]
PEAK_DIM = 2


def params_for(D: float) -> jg.Params:
    """D = chi * shear_rate * d_p^2 with chi = shear_rate = 1."""
    return jg.Params(chi=1.0, d_p=math.sqrt(D), shear_rate=1.0)


def odd_half_width(half_width: float, dx: float) -> float:
    """The half width nearest ``half_width`` [m] giving an odd cell count, so one cell sits at 0."""
    return (2 * round(half_width / dx) + 1) * dx / 2


def run(exp, dim, dx, half_width, D, r, save_every, h5=None):
    """The pulse with scene dt = r dx^2 / D; returns (trajectory, effective r)."""
    scene = jg.scenes.pulse(dim, dx, half_width, T0, r * dx**2 / D, precision=PRECISION)
    traj = exp.simulate(f"{dim}D dx={dx:g} D={D:g} r={r:.3g}", scene, params_for(D), T_END,
                        save_every, h5=h5)
    _, _, dt = plan(scene, T_END, save_every)
    return traj, D * dt / dx**2


def exact(scene, D, t):
    """The exact pulse at time ``t`` [s] on the cell centres."""
    x = scene.grid.cell_centers(np.float64)
    center = (0.0,) * scene.grid.dim
    return scene.initial.scale * np.asarray(gaussian_pulse(x, t, D, T0, center))


def final_errors(traj, D) -> dict:
    """Relative L2 and max-norm errors of the final save."""
    c = np.asarray(traj.conc[-1, 0])
    e = exact(traj.scene, D, float(traj.t[-1]))
    return {"l2_rel": float(np.sqrt(np.sum((c - e) ** 2) / np.sum(e**2))),
            "linf_rel": float(np.max(np.abs(c - e)) / np.max(e))}


def convergence_study(exp):
    if exp.quick:
        meshes = {1: (0.04, 0.02, 0.01), 2: (0.04, 0.02), 3: (0.08, 0.04)}
    else:
        meshes = {1: (0.04, 0.02, 0.01), 2: (0.04, 0.02, 0.01), 3: (0.08, 0.04, 0.02)}
    out = {}
    for dim, dxs in meshes.items():
        hw = 0.8 if dim == 3 else 1.0
        rows = [(*run(exp, dim, dx, hw, D_MAIN, 0.1 / dim, T_END), dx) for dx in dxs]
        errs = [final_errors(traj, D_MAIN) for traj, _, _ in rows]
        out[dim] = {"dx": list(dxs), "r": [r for _, r, _ in rows],
                    "l2_rel": [e["l2_rel"] for e in errs],
                    "linf_rel": [e["linf_rel"] for e in errs],
                    "order_l2": fit_order(dxs, [e["l2_rel"] for e in errs]),
                    "order_linf": fit_order(dxs, [e["linf_rel"] for e in errs])}
    plot.convergence(exp.path("convergence.png"), {f"{d}D": v["dx"] for d, v in out.items()},
                     {f"{d}D": v["l2_rel"] for d, v in out.items()},
                     orders={f"{d}D": v["order_l2"] for d, v in out.items()},
                     ylabel="relative L2 error at t = 10 s",
                     title=f"A1 Gaussian pulse, D = {D_MAIN:g} m^2/s, r = 0.1/dim")
    return {f"{d}D": v for d, v in out.items()}


def dt_study(exp):
    """1D, dx = 0.02 m, r from small up to 0.4 (the explicit limit with the 0.9 safety is 0.45).

    Forward Euler in time with central differences has the leading error
    D dx^2 (1/12 - r/2) u_xxxx (modified equation), so the error at a fixed dx tends to the
    spatial one as r -> 0, vanishes near r = 1/6 and grows again towards the limit.
    """
    dx = 0.02
    rs = (0.025, 0.1, 0.2, 0.4) if exp.quick else (0.0125, 0.025, 0.05, 0.1, 0.2, 0.3, 0.4)
    rows = [run(exp, 1, dx, 1.0, D_MAIN, r, T_END) for r in rs]
    r_eff = np.array([r for _, r in rows])
    errs = np.array([final_errors(traj, D_MAIN)["l2_rel"] for traj, _ in rows])
    model = np.abs(1 / 12 - r_eff / 2)
    predicted = errs[0] * model / model[0]
    plot.profile(exp.path("dt_independence.png"), r_eff, {"1D, dx = 0.02 m": errs},
                 xlabel="diffusion number r = D dt / dx^2", ylabel="relative L2 error at t = 10 s",
                 reference={"|1/12 - r/2| (modified equation)": predicted},
                 title="A1: error at a fixed dx against the time step")
    return {"dx": dx, "r": r_eff, "l2_rel": errs, "modified_equation_prediction": predicted,
            "max_rel_misfit_to_prediction": float(np.max(np.abs(errs - predicted) / predicted))}


def peak_study(exp):
    """c(0, t) of the 2D pulse against the exact peak, on grids with a cell centred at 0."""
    cases = [(D_MAIN, 0.04), (D_MAIN, 0.02), (D_NARROW, 0.08), (D_NARROW, 0.04)]
    curves, dev, narrow = {}, {}, {}
    t = None
    for D, dx in cases:
        h5 = "pulse2d_dx0.02.h5" if (D, dx) == (D_MAIN, 0.02) else None
        traj, _ = run(exp, PEAK_DIM, dx, odd_half_width(1.0, dx), D, 0.1 / PEAK_DIM, 0.5, h5=h5)
        mid = tuple(n // 2 for n in traj.scene.grid.shape)
        t = np.asarray(traj.t)
        num = np.asarray(traj.conc[(slice(None), 0) + mid])
        ex = traj.scene.initial.scale * (4 * np.pi * D * (t + T0)) ** (-PEAK_DIM / 2)
        label = f"D = {D:g}, dx = {dx:g}"
        curves[label] = (t, num / num[0])
        dev[label] = float(np.max(np.abs(num - ex) / ex))
        if D == D_NARROW:
            x = traj.scene.grid.axis_coords(0)
            narrow[f"dx = {dx:g}"] = (x, np.asarray(traj.conc[-1, 0])[(slice(None),) + mid[1:]])
    # normalised by the initial peak, the exact curve (t0 / (t + t0))^(dim/2) is the same for both D
    exact_peak = {f"exact (t0 / (t + t0))^{PEAK_DIM / 2:g}": (T0 / (t + T0)) ** (PEAK_DIM / 2)}
    plot.profile(exp.path("peak.png"), t, curves, xlabel="t [s]", ylabel="c(0, t) / c(0, 0)",
                 reference=exact_peak, title=f"A1 peak of the {PEAK_DIM}D pulse")
    xf = np.linspace(-0.6, 0.6, 401)
    scale = jg.scenes.pulse(PEAK_DIM, 0.04).initial.scale
    exact_line = scale * np.asarray(gaussian_pulse((xf, 0 * xf), T_END, D_NARROW, T0, (0.0, 0.0)))
    plot.profile(exp.path("profile_1e-4.png"), None, narrow, xlabel="x [m] (y = 0)",
                 ylabel=f"c(x, 0, t = {T_END:g} s)", reference={"exact": (xf, exact_line)},
                 title=f"A1 D = {D_NARROW:g} m^2/s on coarse grids (sigma0 = "
                       f"{math.sqrt(2 * D_NARROW * T0):.3f} m)")
    return {"dim": PEAK_DIM, "max_rel_deviation": dev}


def main():
    exp = start(__file__, __doc__)
    conv = convergence_study(exp)
    dts = dt_study(exp)
    peak = peak_study(exp)
    for name, v in conv.items():
        print(f"{name}: dx {v['dx']}  L2 {[f'{e:.3e}' for e in v['l2_rel']]}  "
              f"order {v['order_l2']:.3f} (max-norm {v['order_linf']:.3f})")
    print(f"dt study (1D, dx 0.02): r {[f'{r:.3g}' for r in dts['r']]}  "
          f"L2 {[f'{e:.3e}' for e in dts['l2_rel']]}  "
          f"misfit to |1/12 - r/2|: {dts['max_rel_misfit_to_prediction']:.3f}")
    print("peak max relative deviation:",
          {k: round(v, 4) for k, v in peak["max_rel_deviation"].items()})
    exp.finish({"D": D_MAIN, "t0": T0, "t_end": T_END,
                "convergence": conv, "orders": {k: v["order_l2"] for k, v in conv.items()},
                "dt_independence": dts, "peak": peak})


if __name__ == "__main__":
    main()
