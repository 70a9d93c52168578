"""B2: the rigid-rotation limit of the two-blade mixer.

Shows: a full vessel (D = 0.1 m, shaft 16 mm, two opposed blades 10 mm thick, 30 rpm, top view
with gravity along the shaft) in three cases: phi = 89 deg (wall mu = 0.3), mu = 1e-4 (phi =
20 deg: the bed slips on the wall) and, for contrast, phi = 20 deg with mu = 0.3. For each,
the bed's angular speed omega_b (least-squares fit of v_theta = omega_b r over the bed
between the shaft and the wall) against the blade speed, and the mass-weighted speed PDF
against the rigid-rotation PDF f(v) = 2 v / (omega_b^2 (R^2 - r_s^2)) on [omega_b r_s,
omega_b R] (the 2 v / (omega_b^2 R^2) of a full disk, less the shaft), with its L1 distance.

Run:  python experiments/b2_rigid_rotation.py [--quick] [--out DIR]
Writes DIR/b2/result.json, pdf.png, fields.png and one HDF5 run per case.
"""

from __future__ import annotations

import numpy as np
from common import PRECISION, start

import jaxgran as jg
from jaxgran.analysis.bed import cell_velocity

CASES = {"phi89": dict(phi=89.0, mu=0.3), "mu1e-4": dict(phi=20.0, mu=1e-4),
         "phi20_mu0.3": dict(phi=20.0, mu=0.3)}
R, R_SHAFT, RPM = 0.05, 0.008, 30.0


def analyse(scene, traj, params):
    v = cell_velocity(np.asarray(traj.mechanics.vel[-1]))
    x, y = (np.asarray(c) for c in scene.grid.cell_centers())
    r = np.hypot(x, y)
    m = np.asarray(traj.mechanics.m[-1])
    # the bed away from the rotor's and wall's contact cells
    ok = (m > 0.5) & (r > R_SHAFT + 1.5 * scene.grid.dx) & (r < R - 1.5 * scene.grid.dx)
    vt = (-y * v[..., 0] + x * v[..., 1]) / np.maximum(r, 1e-12)
    w_b = float(np.sum(vt[ok] * r[ok]) / np.sum(r[ok] ** 2))
    speed = np.hypot(v[..., 0], v[..., 1])
    bed = (m > 0.5) & (r < R)
    bins = np.linspace(0.0, 1.2 * abs(float(params.omega)) * R, 25)
    hist, edges = np.histogram(speed[bed], bins=bins, weights=m[bed], density=True)
    mid = 0.5 * (edges[1:] + edges[:-1])
    lo, hi = abs(w_b) * R_SHAFT, abs(w_b) * R
    exact = np.where((mid >= lo) & (mid <= hi), 2 * mid / (w_b**2 * (R**2 - R_SHAFT**2)), 0.0)
    l1 = float(np.sum(np.abs(hist - exact)) * (edges[1] - edges[0]))
    # the PDF's mean speed against the rigid one, 2/3 omega (R^3 - r_s^3) / (R^2 - r_s^2)
    mean_rigid = 2 / 3 * abs(w_b) * (R**3 - R_SHAFT**3) / (R**2 - R_SHAFT**2)
    mean = float(np.sum(speed[bed] * m[bed]) / np.sum(m[bed]))
    return {"omega_b": w_b, "omega_blade": float(params.omega), "ratio": w_b / float(params.omega),
            "pdf_L1": l1, "mean_speed": mean, "mean_speed_rigid": mean_rigid,
            "mean_speed_rel_err": mean / mean_rigid - 1}, (mid, hist, exact, speed, m)


def main():
    exp = start(__file__, __doc__)
    dx = 4e-3 if exp.quick else 2.5e-3
    t_end = 0.6 if exp.quick else 1.5
    cases = dict(list(CASES.items())[:2]) if exp.quick else CASES
    scene = jg.scenes.two_blade_mixer(diameter=2 * R, shaft=2 * R_SHAFT, dx=dx, precision=PRECISION)
    result, curves = {"dx": dx, "t_end": t_end, "rpm": RPM}, {}
    for name, kw in cases.items():
        params = jg.Params(rpm=RPM, **kw)
        traj = exp.simulate(name, scene, params, t_end, t_end / 6, h5=f"{name}.h5")
        result[name], curves[name] = analyse(scene, traj, params)
        m = np.asarray(traj.mechanics.m).sum((1, 2))
        result[name]["mass_error"] = float(np.max(np.abs(m / m[0] - 1)))
        r = result[name]
        print(f"{name:>12}: omega_b / omega_blade = {r['ratio']:.3f}, PDF L1 = {r['pdf_L1']:.3f}, "
              f"mean speed vs rigid {r['mean_speed_rel_err']:+.3f}")
    figures(exp, scene, curves)
    exp.finish(result)


def figures(exp, scene, curves):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(curves), figsize=(5 * len(curves), 4))
    for ax, (name, (mid, hist, exact, _, _)) in zip(np.atleast_1d(axs), curves.items()):
        ax.bar(mid, hist, width=mid[1] - mid[0], alpha=0.6, label="jaxgran")
        ax.plot(mid, exact, "k-", label="rigid rotation")
        ax.set(xlabel="speed [m/s]", ylabel="PDF [s/m]", title=f"B2 {name}")
        ax.legend()
    fig.savefig(exp.path("pdf.png"), dpi=120, bbox_inches="tight")
    fig, axs = plt.subplots(1, len(curves), figsize=(5 * len(curves), 4.5))
    x, y = (np.asarray(c) for c in scene.grid.cell_centers())
    for ax, (name, (*_, speed, m)) in zip(np.atleast_1d(axs), curves.items()):
        im = ax.pcolormesh(x, y, np.where(m > 0.5, speed, np.nan), shading="auto")
        fig.colorbar(im, ax=ax, label="speed [m/s]")
        ax.set(aspect="equal", title=name)
    fig.savefig(exp.path("fields.png"), dpi=120, bbox_inches="tight")


if __name__ == "__main__":
    main()
