"""C3b: the cheap axial method (C3) against a full 3D flow drum.

Shows: a short 3D flow drum (``jg.scenes.drum(length=...)``: D = 0.07 m, 40 mm long, 18 x 18 x 8
cells of 5 mm, a reduced size; ``--length`` for another), fill 0.4, 15 rpm, Mohr-Coulomb
phi = 25 deg, cylinder mu = 0.5, frictionless end walls (mu_end = 0: every plane flows as the
quasi-2D drum, B1e, so nothing but the shear diffusion moves colour along the axis), E = 1e5 Pa,
the presets' step (safety 0.9), float32, effects mechanics + convection + diffusion with
chi = 0.1 and d_p = 5 mm (our choice: a grain as large as a cell, so that the colour spreads
over cells within two revolutions), coloured by an axial step at mid-length (``split="axial"``),
two revolutions from rest, saved every 0.1 s.

The cheap method says the cross-section mean colour c(z, t) diffuses with D_ax = chi d_p^2 times
the bed-mean shear rate (``jaxgran.analysis.axial.axial_shear_rate``). Per save: the 3D run's
c(z) (material-weighted mean over each plane of cells) and the bed-mean of the shear rate its
diffusion sees (``MechanicsState.gamma_dot``), integrated in time (trapezoids) to
tau(t) = int D_ax dt [m^2]; against it the same 1D problem on the same axial cells (zero flux at
the end walls; the cell Laplacian's exact solution in tau, :func:`axial_solution`). Prints the
largest difference over every save and plane, and the ratio s of the 3D run's spreading to
D_ax: the s for which the 1D solution at s tau fits the 3D profiles best (least squares).
s = 1 is the cheap method exact.

Run:  python experiments/c3b_axial_3d.py [--quick] [--out DIR] [--length M] [--revs N]
(--quick: 20 mm long, half a revolution.) Writes DIR/c3b/profiles.png and result.json; prints
the table and, last, one JSON line.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import log, start  # noqa: E402  (switches on x64)

import jaxgran as jg  # noqa: E402
from jaxgran.analysis import axial  # noqa: E402

DIAMETER, DX, RPM, SAVE = 0.07, 5e-3, 15.0, 0.1  # [m], [m], [rev/min], [s]


def flags(parser):
    parser.add_argument("--length", type=float, default=None, help="drum length [m] (default 0.04)")
    parser.add_argument("--revs", type=float, default=None, help="revolutions (default 2)")


def plane_means(traj) -> tuple[np.ndarray, np.ndarray]:
    """Per save, the cross-section mean colour of each plane of cells ``(n_saves, nz)`` and the
    bed-mean shear rate [1/s] ``(n_saves,)`` (evf-weighted, as ``axial_shear_rate``)."""
    evf = np.asarray(traj.evf, float)
    c = np.asarray(traj.conc[:, 0], float)
    g = np.asarray(traj.mechanics.gamma_dot, float)
    profile = (evf * c).sum(axis=(1, 2)) / evf.sum(axis=(1, 2))
    rate = np.asarray([float(axial.axial_shear_rate(jnp.asarray(gk), jnp.asarray(ek)))
                       for gk, ek in zip(g, evf)])
    return profile, rate


def axial_solution(c0, dx: float, tau) -> np.ndarray:
    """c(z) [-] on ``len(c0)`` cells of ``dx`` [m] after diffusing ``c0`` by ``tau`` = int D dt
    [m^2] with zero flux at both ends: exp(-L tau) c0 for the cell Laplacian L (second
    differences over dx^2, the end cells with one neighbour), by its eigenvectors (exact in tau)."""
    n = len(c0)
    lap = np.diag(np.full(n, 2.0)) - np.diag(np.ones(n - 1), 1) - np.diag(np.ones(n - 1), -1)
    lap[0, 0] = lap[-1, -1] = 1.0
    lam, vec = np.linalg.eigh(lap / dx**2)
    coef = vec.T @ np.asarray(c0, float)
    tau = np.atleast_1d(np.asarray(tau, float))
    return (vec[None] * (np.exp(-lam[None] * tau[:, None]) * coef[None])[:, None, :]).sum(-1)


def spreading_ratio(profile, tau, dx: float) -> tuple[float, float]:
    """(s, RMS misfit): the factor s on tau that best fits the 1D solution to the 3D profiles
    (golden-section search on log s over [0.05, 20])."""
    def misfit(log_s):
        return float(np.sqrt(np.mean((axial_solution(profile[0], dx, np.exp(log_s) * tau) - profile) ** 2)))

    a, b = np.log(0.05), np.log(20.0)
    g = (np.sqrt(5) - 1) / 2
    for _ in range(80):
        c1, c2 = b - g * (b - a), a + g * (b - a)
        if misfit(c1) < misfit(c2):
            b = c2
        else:
            a = c1
    return float(np.exp(0.5 * (a + b))), misfit(0.5 * (a + b))


def main():
    exp = start(__file__, __doc__, flags)
    length = exp.args.length or (0.02 if exp.quick else 0.04)
    revs = exp.args.revs or (0.5 if exp.quick else 2.0)
    params = jg.Params(fill=0.4, E=1e5, rpm=RPM, phi=25.0, mu=0.5, mu_end=0.0, rho=930.0, chi=0.1, d_p=5e-3)
    scene = jg.scenes.drum(diameter=DIAMETER, dx=DX, length=length, split="axial", safety=0.9,
                           effects=("mechanics", "convection", "diffusion"), params=params)
    traj = exp.simulate("3D drum", scene, params, revs * 60.0 / RPM, SAVE)
    t = np.asarray(traj.t)
    profile, rate = plane_means(traj)
    d_ax = params.chi * params.d_p**2 * rate  # [m^2/s] per save
    tau = np.concatenate([[0.0], np.cumsum(0.5 * (d_ax[1:] + d_ax[:-1]) * np.diff(t))])
    cheap = axial_solution(profile[0], DX, tau)
    s, rms = spreading_ratio(profile, tau, DX)
    m = np.asarray(traj.mechanics.m, float)
    species = (np.asarray(traj.conc[:, 0], float) * m).sum(axis=(1, 2, 3))
    mass = m.sum(axis=(1, 2, 3))
    late = t >= 0.5 * 60.0 / RPM - 1e-9
    out = {"length_m": length, "revolutions": revs, "cells": list(scene.grid.shape), "dx_m": DX,
           "params": params.to_dict(), "t_s": t, "profile": profile, "cheap_profile": cheap,
           "bed_mean_shear_rate_1_s": rate, "D_ax_m2_s": d_ax, "tau_m2": tau,
           "D_ax_mean_after_half_rev_m2_s": float(d_ax[late].mean()),
           "max_difference": float(np.abs(profile - cheap).max()),
           "rms_difference": float(np.sqrt(np.mean((profile - cheap) ** 2))),
           "spreading_ratio": s, "spreading_ratio_rms": rms,
           "species_drift": float(np.abs(species / species[0] - 1).max()),
           "mass_drift": float(np.abs(mass / mass[0] - 1).max())}
    log(f"[c3b] bed-mean shear rate after the first half revolution {rate[late].mean():.2f} 1/s")
    print(f"{'rev':>5} {'D_ax m2/s':>10} {'tau mm2':>8} {'3D c(z)':>40}   cheap c(z)")
    for k in np.linspace(0, len(t) - 1, 5).astype(int):
        row = " ".join(f"{v:.3f}" for v in profile[k])
        cheap_row = " ".join(f"{v:.3f}" for v in cheap[k])
        print(f"{t[k] * RPM / 60:>5.2f} {d_ax[k]:>10.2e} {1e6 * tau[k]:>8.3f} {row:>40}   {cheap_row}")
    print(f"largest |3D - cheap| {out['max_difference']:.4f}, RMS {out['rms_difference']:.4f}; spreading of "
          f"the 3D run / D_ax: s = {s:.3f} (RMS misfit {rms:.4f}); species drift {out['species_drift']:.1e}")
    figure(exp, out)
    exp.finish(out)


def figure(exp, out) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, profile, cheap = out["t_s"], out["profile"], out["cheap_profile"]
    z = (np.arange(profile.shape[1]) + 0.5) * out["dx_m"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, k in enumerate(np.linspace(0, len(t) - 1, 5).astype(int)):
        ax[0].plot(1e3 * z, profile[k], "o", color=f"C{i}", label=f"3D, {t[k] * RPM / 60:.2f} rev")
        ax[0].plot(1e3 * z, cheap[k], "-", color=f"C{i}")
    ax[0].set(xlabel="z [mm]", ylabel="cross-section mean colour [-]",
              title="3D drum (dots) against the cheap 1D method (lines)")
    ax[0].legend(fontsize=7)
    ax[1].plot(t, 1e6 * out["D_ax_m2_s"])
    ax[1].set(xlabel="t [s]", ylabel="D_ax = chi d_p^2 x bed-mean shear rate [mm^2/s]")
    fig.tight_layout()
    fig.savefig(exp.path("profiles.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
