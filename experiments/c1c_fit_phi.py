"""C1c: recover the friction angle phi from a dynamic angle of repose by gradient descent.

Shows: a drum (D = 0.07 m, dx = 5 mm, fill 40 %, 30 rpm, stiffness-scaled E = 1e5 Pa) spun up
from rest through 2000 flow steps, during which the bed turns past its angle of repose and
fails; the surface angle at the saves (the ``"surface_angle"`` calibration target) generated
with phi = 25 deg is fitted with ``jaxgran.fit.calibrate`` (forward mode) from phi = 20 deg. Reports
the fitted phi, its error, the iterations and wall time, and the loss history; then checks
the loss gradient against a central finite difference.

The full mode then fits phi to the DEM's dynamic angle (29.0 deg at 15 rpm, shared/dem/drum40)
on the same mesh: the angle over the second half of 1.25 revolutions.

Run:  python experiments/c1c_fit_phi.py [--quick] [--out DIR]
Writes DIR/c1c/result.json and fit.png.
"""

from __future__ import annotations

import time

import jax
import numpy as np
import optax
from common import PRECISION, start

import jaxgran as jg
from jaxgran.fit import targets
from jaxgran.mechanics.lagrangian import stable_dt

DX, E, RPM = 5e-3, 1e5, 30.0


def main():
    exp = start(__file__, __doc__)
    steps = 1000 if exp.quick else 2000
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, DX, 0.5))
    scene = jg.scenes.drum(dx=DX, effects=("mechanics", "convection"), dt=dt, precision=PRECISION)
    t_end = steps * dt
    save_every = t_end / 5
    true = jg.Params(phi=25.0, rpm=RPM, E=E)
    traj = jg.simulate_pure(scene, true, t_end, save_every)
    t = np.asarray(traj.t)
    angle_true = np.asarray(targets.surface_angle(traj))
    target = jg.Target("surface_angle", tuple(t.tolist()), tuple(angle_true.tolist()))
    start_params = true.replace(phi=20.0)
    clock = time.perf_counter()
    decaying = optax.adam(optax.exponential_decay(0.05, 10, 0.5))  # plain Adam overshoots and rings
    fit = jg.calibrate(scene, start_params, target, fit=("phi",), optimizer=decaying,
                       steps=12 if exp.quick else 60, t_end=t_end, save_every=save_every, mode="forward",
                       progress=True)
    wall = time.perf_counter() - clock
    phi = float(fit.params.phi)
    hist = np.asarray(fit.loss)
    close = np.abs(np.asarray(fit.history["phi"]) - 25.0) <= 0.5  # within 2 %
    iters = int(np.argmax(close)) if close.any() else None
    res = {"phi_true": 25.0, "phi_start": 20.0, "phi_fit": phi, "rel_error": abs(phi - 25.0) / 25.0,
           "iterations": fit.iterations, "phi_history": np.asarray(fit.history["phi"]),
           "iterations_to_2pct": iters, "wall_s_fit": wall, "steps_per_run": steps,
           "angle_target": angle_true, "t": t, "loss_history": hist}
    res.update(gradient_check(scene, start_params, t_end, save_every, angle_true))
    if not exp.quick:
        res["dem"] = fit_to_dem(exp)
    figures(exp, fit, res)
    print(f"phi: 20 -> {phi:.3f} (true 25, error {100 * res['rel_error']:.2f} %) in {fit.iterations} steps, "
          f"{wall:.0f} s; d loss/d phi {res['grad']:.4g} vs FD {res['fd']:.4g}")
    exp.finish(res)


def fit_to_dem(exp):
    """phi such that the steady angle at 15 rpm is the DEM's 29.0 deg (shared/dem/drum40): the
    angle at the saves of the last half of 1.25 revolutions (dx = 5 mm, E = 1e5 Pa, mu = 0.3)."""
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, DX, 0.5))
    scene = jg.scenes.drum(dx=DX, effects=("mechanics", "convection"), dt=dt, precision=PRECISION)
    t_end, save_every = 5.0, 0.25
    t = np.arange(3.0, 5.0 + 1e-9, 0.25)
    target = jg.Target("surface_angle", tuple(t.tolist()), (29.0,) * len(t))
    params = jg.Params(phi=20.0, rpm=15.0, E=E, mu=0.3)
    clock = time.perf_counter()
    fit = jg.calibrate(scene, params, target, fit=("phi",), steps=15, t_end=t_end, save_every=save_every,
                       optimizer=optax.adam(optax.exponential_decay(0.1, 5, 0.5)), mode="forward",
                       progress=True)
    x, y = fit.curves[0]
    sel = np.asarray(x) >= 3.0
    return {"phi_fit": float(fit.params.phi), "angle_fit": float(np.mean(np.asarray(y)[sel])),
            "rmse_deg": float(np.sqrt(fit.loss[-1])), "iterations": fit.iterations,
            "wall_s": time.perf_counter() - clock, "phi_history": np.asarray(fit.history["phi"])}


def gradient_check(scene, params, t_end, save_every, values):
    def loss(phi):
        traj = jg.simulate_pure(scene, params.replace(phi=phi), t_end, save_every)
        return jax.numpy.mean((targets.surface_angle(traj) - values) ** 2)

    f = jax.jit(loss)
    g = float(jax.jit(jax.grad(loss))(22.0))
    h = 0.05
    fd = (float(f(22.0 + h)) - float(f(22.0 - h))) / (2 * h)
    return {"grad": g, "fd": fd, "grad_rel_diff": abs(g - fd) / abs(fd)}


def figures(exp, fit, res):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    axs[0].plot(res["t"], res["angle_target"], "ko", label="target (phi = 25)")
    x, y = fit.curves[0]
    axs[0].plot(np.asarray(x), np.asarray(y), "-", label=f"fitted (phi = {res['phi_fit']:.2f})")
    axs[0].set(xlabel="t [s]", ylabel="surface angle [deg]", title="C1c: angle of repose target")
    axs[0].legend()
    axs[1].semilogy(res["loss_history"])
    axs[1].set(xlabel="iteration", ylabel="loss [deg^2]", title="loss")
    fig.savefig(exp.path("fit.png"), dpi=120, bbox_inches="tight")


if __name__ == "__main__":
    main()
