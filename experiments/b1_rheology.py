"""B1 rheology: does the drum's flowing layer obey its own mu(I) law in the mean, and what
sets its shear rate?

Shows: the drum40 set-up (15 rpm, fill 0.4, wall friction 0.3, bulk density 930 kg/m^3,
float64, E = 1e5 Pa, dx = 2 mm, mu(I) with Jop et al.'s glass beads unless flags say
otherwise) for 2 revolutions, saves every 1/160 revolution; over the last half revolution, in
2 mm depth bins on a 5 mm strip along the normal to the mean surface through the axis (depth 0
where the strip's mean evf falls through 1/2): the evf-weighted mean pressure p, stress ratio
tau/p (tau = sqrt(J2)), the mean per-step plastic shear rate, the mean shear rate of the
instantaneous velocity, the shear rate of the time-mean velocity, and the rate mu(I) gives at
the bin's mean p and tau/p, gamma_dot = I(tau/p) sqrt(p / rho_s) / d_p with
I = I_0 (mu - mu_s) / (mu_2 - mu). Where the last four agree the flow is steady and the
rheology holds in the mean; the stress ratio against tan(angle) shows how far the layer is
from a uniform inclined flow.

Run:  python experiments/b1_rheology.py [--quick] [--out DIR] [--mu-s X] [--mu-2 X] [--I-0 X]
(--quick: dx 5 mm, 1 revolution). Writes DIR/b1/rheology.json; prints the table and, last,
one JSON line.
"""

from __future__ import annotations

import json
import time

import numpy as np
from b1_drum import flow_measures
from common import PRECISION, log, start

import jaxgran as jg

PERIOD = 4.0  # [s] at 15 rpm


def extra(p):
    for name in ("mu_s", "mu_2", "I_0"):
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, default=None,
                       help=f"mu(I) {name} (default: Jop et al.'s glass beads)")


def shear_rate(v, dx):
    """sqrt((du/dx - dv/dy)^2 + (du/dy + dv/dx)^2) [1/s] per cell of nodal velocities (..., nx+1, ny+1, 2)."""
    ddx = 0.5 * ((v[..., 1:, :-1, :] - v[..., :-1, :-1, :]) + (v[..., 1:, 1:, :] - v[..., :-1, 1:, :])) / dx
    ddy = 0.5 * ((v[..., :-1, 1:, :] - v[..., :-1, :-1, :]) + (v[..., 1:, 1:, :] - v[..., 1:, :-1, :])) / dx
    return np.sqrt((ddx[..., 0] - ddy[..., 1]) ** 2 + (ddy[..., 0] + ddx[..., 1]) ** 2)


def main():
    exp = start(__file__, __doc__, extra)
    dx, revs = (5e-3, 1.0) if exp.quick else (2e-3, 2.0)
    material = {n: getattr(exp.args, n) for n in ("mu_s", "mu_2", "I_0") if getattr(exp.args, n) is not None}
    params = jg.Params(phi=25.0, rpm=15.0, E=1e5, mu=0.3, rho=930.0, fill=0.4).replace(**material)
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection"), precision=PRECISION,
                           params=params, material="mu_i")
    clock = time.perf_counter()
    traj = jg.simulate(scene, params, revs * PERIOD, PERIOD / 160, progress=False)
    log(f"[b1 rheology] run {time.perf_counter() - clock:.0f} s")
    fm = flow_measures(scene, traj, PERIOD)
    t = np.asarray(traj.t)
    last = t >= t[-1] - 0.5 * PERIOD - 1e-9
    st = np.asarray(traj.mechanics.stress)[last]  # stored form xx, yy, zz, xy (tension positive)
    evf = np.asarray(traj.evf)[last]
    p = -(st[..., 0] + st[..., 1] + st[..., 2]) / 3.0
    mean = (st[..., :3].sum(-1) / 3.0)[..., None]
    dev = st[..., :3] - mean
    tau = np.sqrt(0.5 * (dev**2).sum(-1) + st[..., 3] ** 2)

    def wmean(f):
        return (f * evf).sum(0) / np.maximum(evf.sum(0), 1e-300)

    fields = {"p": wmean(p), "ratio": wmean(np.where(p > 0, tau / np.where(p > 0, p, 1.0), 0.0)),
              "plastic": wmean(np.asarray(traj.mechanics.gamma_dot)[last]),
              "instant": wmean(shear_rate(np.asarray(traj.mechanics.vel)[last], dx)),
              "of_mean": shear_rate(fm["vel"], dx), "evf": evf.mean(0)}
    beta = np.deg2rad(fm["angle_deg"])
    xc, yc = (np.asarray(c) for c in scene.grid.cell_centers())
    height = xc * -np.sin(beta) + yc * np.cos(beta)  # along the outward normal, from the axis
    along = xc * np.cos(beta) + yc * np.sin(beta)
    strip = np.abs(along) < 2.5e-3
    surf = height[strip & (fields["evf"] > 0.5)].max()
    rows = []
    print(f"angle {fm['angle_deg']:.2f} deg (tan {np.tan(beta):.3f}); mu_s {params.mu_s}, "
          f"mu_2 {params.mu_2}, I_0 {params.I_0}, d_p {params.d_p} m, rho_s {params.rho_s} kg/m^3")
    print(f"{'depth[mm]':>9} {'evf':>5} {'p[Pa]':>7} {'tau/p':>6} {'plastic':>8} {'instant':>8} "
          f"{'of mean':>8} {'mu(I)':>8}   (shear rates [1/s])")
    for lo in np.arange(-2e-3, 26e-3, 2e-3):
        sel = strip & (surf - height >= lo) & (surf - height < lo + 2e-3)
        if not sel.any():
            continue
        r = {k: float(v[sel].mean()) for k, v in fields.items()}
        mu = r["ratio"]
        i = params.I_0 * max(mu - params.mu_s, 0.0) / max(params.mu_2 - mu, 1e-12)
        r["mu_i_rate"] = i * np.sqrt(max(r["p"], 0.0) / params.rho_s) / params.d_p
        r["depth_m"] = float(lo + 1e-3)
        rows.append(r)
        print(f"{r['depth_m'] * 1e3:9.1f} {r['evf']:5.2f} {r['p']:7.1f} {mu:6.3f} {r['plastic']:8.2f} "
              f"{r['instant']:8.2f} {r['of_mean']:8.2f} {r['mu_i_rate']:8.2f}")
    result = {"dx_m": dx, "revs": revs, "material": params.to_dict(), "angle_deg": fm["angle_deg"],
              "rows": rows}
    (exp.dir / "rheology.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    exp.finish(result)


if __name__ == "__main__":
    main()
