"""A4: the Cahn-Hilliard operator: linear growth of one mode, then spinodal decomposition.

Shows: (1) a small mode c = 0.5 + eps cos(k x) (mode 4 of a 64 mm periodic box, 1D and 2D)
grows at the rate B k^2 (-psi''(c0) - kappa k^2), B = b_seg gamma_dot d_p^2, kappa = zeta d_p^2
(measured from the Fourier amplitude by a log-linear fit; the rate of the discrete operator,
with k^2 replaced by the Laplacian eigenvalue (2 sin(k dx / 2) / dx)^2, and that rate after
forward Euler sub-steps h, ln(1 + rate h) / h, are reported too);
(2) from noise, the 2D mixture separates while its discrete free energy never rises and its
mass stays constant to round-off.

Run:  python experiments/a4_cahn_hilliard.py [--quick] [--out DIR]
Writes DIR/a4/result.json, growth.png, energy.png, spinodal.png and one HDF5 run.
"""

from __future__ import annotations

import numpy as np
from common import PRECISION, start

import jaxgran as jg
from jaxgran.io import plot
from jaxgran.transport.cahn_hilliard import cahn_hilliard_dt, d2psi, free_energy

N, LENGTH = 64, 0.064  # cells per side, box side [m]
MODE, AMPLITUDE = 4, 1e-3
DT = 0.5  # driver step [s]
PARAMS = jg.Params(b_seg=1.0, zeta=1.0, d_p=1e-3, shear_rate=1.0, theta=1.5)
B = PARAMS.b_seg * PARAMS.shear_rate * PARAMS.d_p**2  # mobility [m^2/s]
KAPPA = PARAMS.zeta * PARAMS.d_p**2  # gradient energy [m^2]


def rate(k2: float, c0: float = 0.5) -> float:
    """Linear growth rate [1/s] of a mode with (discrete or exact) wavenumber squared ``k2``."""
    return B * k2 * (-float(d2psi(c0, PARAMS.theta)) - KAPPA * k2)


def mode_growth(exp, dim: int):
    """Amplitude of mode ``MODE`` by Fourier projection at every save and its fitted rate."""
    scene = jg.scenes.cahn_hilliard_box(N, LENGTH, dim, AMPLITUDE, MODE, dt=DT,
                                        precision=PRECISION)
    traj = exp.simulate(f"mode {MODE} {dim}D", scene, PARAMS, 10.0, 0.5)
    x = scene.grid.cell_centers(np.float64)[0] - scene.grid.origin[0]
    k = 2 * np.pi * MODE / LENGTH
    c = np.asarray(traj.conc[:, 0])
    axes = tuple(range(1, dim + 1))
    amp = 2 * np.mean((c - c.mean(axis=axes, keepdims=True)) * np.cos(k * x), axis=axes)
    t = np.asarray(traj.t)
    fitted = float(np.polyfit(t, np.log(amp), 1)[0])
    k2_discrete = (2 * np.sin(k * scene.grid.dx / 2) / scene.grid.dx) ** 2
    exact, discrete = rate(k**2), rate(k2_discrete)
    # forward Euler sub-steps h multiply the mode by (1 + rate h) each: rate ln(1 + rate h) / h
    h_stable = cahn_hilliard_dt(B, KAPPA, PARAMS.theta, c[0], scene.grid, scene.scheme.ch_safety)
    h = DT / np.ceil(DT / float(h_stable))
    euler = float(np.log1p(discrete * h) / h)
    return t, amp, {"k": k, "rate_fit": fitted, "rate_exact": exact, "rate_discrete": discrete,
                    "substep": h, "rate_discrete_euler": euler,
                    "rel_error_exact": (fitted - exact) / exact,
                    "rel_error_discrete": (fitted - discrete) / discrete,
                    "rel_error_discrete_euler": (fitted - euler) / euler}


def spinodal(exp, t_end: float):
    """2D decomposition from c = 0.5 +- 0.05 noise: free energy and mass at every save."""
    scene = jg.scenes.cahn_hilliard_box(N, LENGTH, 2, 0.0, 1, noise=0.05, dt=DT,
                                        precision=PRECISION)
    traj = exp.simulate("spinodal 2D", scene, PARAMS, t_end, t_end / 40, h5="spinodal.h5")
    solid = scene.motion.solid(scene.grid)
    energy = np.array([float(free_energy(c[0], e, solid, scene.grid, PARAMS.theta, KAPPA))
                       for c, e in zip(traj.conc, traj.evf)])
    mass = np.asarray(traj.conc[:, 0]).sum(axis=(1, 2)) * scene.grid.cell_volume
    rises = np.diff(energy)
    c_end = np.asarray(traj.conc[-1, 0])
    return traj, energy, {
        "t_end": t_end, "energy_first": energy[0], "energy_last": energy[-1],
        "max_energy_rise": float(max(rises.max(), 0.0)),
        "energy_non_increasing": bool(np.all(rises <= 1e-12 * np.abs(energy).max())),
        "mass_rel_drift": float(np.max(np.abs(mass - mass[0])) / mass[0]),
        "c_min_final": float(c_end.min()), "c_max_final": float(c_end.max()),
    }


def main():
    exp = start(__file__, __doc__)
    growth, curves = {}, {}
    for dim in (1, 2):
        t, amp, growth[f"{dim}D"] = mode_growth(exp, dim)
        curves[f"{dim}D, fit {growth[f'{dim}D']['rate_fit']:.5f} 1/s"] = (t, amp)
    g = growth["1D"]
    curves[f"exact, rate {g['rate_exact']:.5f} 1/s"] = (t, AMPLITUDE * np.exp(g["rate_exact"] * t))
    plot.index_curves(exp.path("growth.png"), curves, ylabel=f"amplitude of mode {MODE} [-]",
                      logy=True, title="A4 linear growth of a Cahn-Hilliard mode")
    traj, energy, spin = spinodal(exp, 50.0 if exp.quick else 200.0)
    t = np.asarray(traj.t)
    plot.index_curves(exp.path("energy.png"), {"free energy": (t, energy)},
                      ylabel="F [m^2] (2D: energy per unit depth)",
                      title="A4 spinodal decomposition: discrete free energy")
    plot.concentration_snapshots(exp.path("spinodal.png"), traj)
    for name, v in growth.items():
        print(f"{name}: rate fit {v['rate_fit']:.6f} 1/s, exact {v['rate_exact']:.6f} "
              f"({100 * v['rel_error_exact']:+.2f} %), discrete {v['rate_discrete']:.6f} "
              f"({100 * v['rel_error_discrete']:+.2f} %), with Euler sub-steps of "
              f"{v['substep']:.4f} s {v['rate_discrete_euler']:.6f} "
              f"({100 * v['rel_error_discrete_euler']:+.3f} %)")
    print(f"spinodal: F {spin['energy_first']:.4e} -> {spin['energy_last']:.4e}, largest rise "
          f"{spin['max_energy_rise']:.2e}, mass drift {spin['mass_rel_drift']:.1e}, "
          f"c in [{spin['c_min_final']:.3f}, {spin['c_max_final']:.3f}]")
    exp.finish({"params": PARAMS.to_dict(), "B": B, "kappa": KAPPA, "growth": growth,
                "spinodal": spin})


if __name__ == "__main__":
    main()
