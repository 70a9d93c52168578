"""A3: percolation against shear diffusion in a uniformly sheared layer (zero-flux walls).

Shows: from a mixed start (c = 0.5) the small species sinks until the percolation flux
-l_seg gamma_dot c (1 - c) balances the diffusive flux -chi gamma_dot d_p^2 dc/dz; the steady
profile is the logistic dc/dz = -(l_seg / (chi d_p^2)) c (1 - c), i.e.
c(z) = 1 / (1 + exp((z - z0) / L)) with L = chi d_p^2 / l_seg = 0.01 m, the same for every
shear rate (the rate only sets how fast it is reached); z0 follows from the conserved mean.

The two-point percolation flux a c_above (1 - c_below) balanced by central diffusion has the
exact discrete steady state c_i / (1 - c_i) ~ (1 + dx / L)^(-i): a logistic of length
L_discrete = dx / ln(1 + dx / L) = L (1 + dx / 2L + ...), so the error is first order in dx;
the script reports the length fitted to the profile next to L_discrete and L. At the scene
step dt = 10 dx^2 / D the Strang splitting of percolation and diffusion adds a bias of
O(dt^2) to the steady state; a short study at smaller dt shows the fit reaching L_discrete.

Run:  python experiments/a3_sheared_layer.py [--quick] [--out DIR]
Writes DIR/a3/result.json, profiles.png and one HDF5 run.
"""

from __future__ import annotations

import numpy as np
from common import PRECISION, fit_order, start

import jaxgran as jg
from jaxgran.io import plot

HEIGHT = 0.05  # [m]
CHI, D_P, L_SEG = 0.1, 2e-3, 4e-5
LENGTH = CHI * D_P**2 / L_SEG  # logistic length [m]
SHEAR_RATES = (10.0, 40.0)  # [1/s]


def logistic(z, z0):
    return 1.0 / (1.0 + np.exp((z - z0) / LENGTH))


def logistic_mean(z0):
    """Mean of the logistic over [0, H]: (1/H) int_0^H dz / (1 + exp((z - z0) / L))."""
    return 1.0 - LENGTH / HEIGHT * (np.logaddexp(0.0, (HEIGHT - z0) / LENGTH)
                                    - np.logaddexp(0.0, -z0 / LENGTH))


def offset_for_mean(mean: float) -> float:
    """z0 [m] giving the logistic the mean ``mean``, by bisection (the mean rises with z0)."""
    lo, hi = -HEIGHT, 2 * HEIGHT
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if logistic_mean(mid) < mean else (lo, mid)
    return 0.5 * (lo + hi)


def fitted_length(z, c) -> float:
    """L of the logistic through the profile: ln(c / (1 - c)) = (z0 - z) / L, fitted where
    0.01 < c < 0.99."""
    keep = (c > 0.01) & (c < 0.99)
    return float(-1.0 / np.polyfit(z[keep], np.log(c[keep] / (1 - c[keep])), 1)[0])


def steady_profile(exp, shear_rate: float, dx: float, dt_factor: float = 10.0,
                   h5: str | None = None):
    """Run with scene dt = dt_factor dx^2 / D to t = 2 H^2 / D and compare the final profile
    with the logistic."""
    params = jg.Params(chi=CHI, d_p=D_P, l_seg=L_SEG, shear_rate=shear_rate)
    D = CHI * shear_rate * D_P**2
    scene = jg.scenes.sheared_layer(HEIGHT, dx, dt_factor * dx**2 / D, precision=PRECISION)
    t_end = 2 * HEIGHT**2 / D
    label = f"shear {shear_rate:g}/s dx={dx:g} dt={dt_factor:g} dx^2/D"
    traj = exp.simulate(label, scene, params, t_end, t_end / 50, h5=h5)
    z = scene.grid.axis_coords(1) - scene.grid.origin[1]
    c = np.asarray(traj.conc[:, 0]).mean(axis=1)  # uniform along x: average the columns
    means = c.mean(axis=1)
    z0 = offset_for_mean(float(means[-1]))
    exact = logistic(z, z0)
    # distance from steady state: the largest change over the last tenth of the run
    drift = float(np.max(np.abs(c[-1] - c[-6])))
    return z, c[-1], exact, {
        "dx": dx, "dt": scene.dt, "D": D, "t_end": t_end, "z0": z0,
        "L_fit": fitted_length(z, c[-1]), "L_discrete": dx / np.log1p(dx / LENGTH),
        "max_abs_error": float(np.max(np.abs(c[-1] - exact))),
        "mean_drift": float(np.max(np.abs(means - means[0]))),
        "change_last_tenth": drift,
    }


def main():
    exp = start(__file__, __doc__)
    dxs = (1e-3,) if exp.quick else (1e-3, 5e-4)
    results, curves = {}, {}
    for dx in dxs:
        for gd in SHEAR_RATES:
            h5 = "sheared_layer.h5" if (dx == dxs[-1] and gd == SHEAR_RATES[0]) else None
            z, c, exact, stats = steady_profile(exp, gd, dx, h5=h5)
            results[f"gamma_dot={gd:g} dx={dx:g}"] = stats
            if dx == dxs[-1]:
                curves[f"gamma_dot = {gd:g} 1/s"] = (z, c)
    (_, c_lo), (_, c_hi) = curves.values()
    spread = float(np.max(np.abs(c_lo - c_hi)))
    # the splitting of percolation and diffusion biases the steady state by O(dt^2) (Strang)
    split = {}
    for f in (10.0, 2.0, 0.5):
        z, c, exact, split[f] = steady_profile(exp, SHEAR_RATES[0], dxs[-1], f)
    curves[f"gamma_dot = {SHEAR_RATES[0]:g} 1/s, dt = 0.5 dx^2/D"] = (z, c)
    plot.profile(exp.path("profiles.png"), z, curves, xlabel="height z [m]",
                 ylabel="small-species concentration c [-]",
                 reference={f"logistic, L = {LENGTH:g} m": exact},
                 title=f"A3 sheared layer, steady state, dx = {dxs[-1]:g} m, dt = 10 dx^2/D")
    for name, v in results.items():
        print(f"{name}: max |c - logistic| = {v['max_abs_error']:.3e}  L fit {v['L_fit']:.6f} "
              f"(discrete {v['L_discrete']:.6f}, exact {LENGTH:g}) "
              f"mean drift {v['mean_drift']:.1e}  "
              f"change over the last tenth {v['change_last_tenth']:.1e}")
    if len(dxs) > 1:
        errs = [results[f"gamma_dot={SHEAR_RATES[0]:g} dx={dx:g}"]["max_abs_error"] for dx in dxs]
        order = fit_order(dxs, errs)
        print(f"order of the max error in dx: {order:.3f}")
    else:
        order = None
    for f, v in split.items():
        print(f"dx {dxs[-1]:g}, dt = {f:g} dx^2/D: L fit {v['L_fit']:.6f} vs discrete "
              f"{v['L_discrete']:.6f}; max |c - logistic| {v['max_abs_error']:.3e}")
    print(f"max difference between the shear rates (dx {dxs[-1]:g}): {spread:.2e}")
    exp.finish({"L": LENGTH, "height": HEIGHT, "runs_stats": results,
                "max_abs_error": {k: v["max_abs_error"] for k, v in results.items()},
                "order_dx": order, "shear_rate_spread": spread,
                "splitting_dt_study": {f"{f:g} dx^2/D": v for f, v in split.items()}})


if __name__ == "__main__":
    main()
