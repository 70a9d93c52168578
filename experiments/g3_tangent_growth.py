"""G3: how the forward-mode tangent of the flow drum grows with time, against finite differences.

Shows: the drum40 set-up with mu(I) (Jop et al.'s glass beads, 15 rpm, fill 0.4, wall
friction 0.3, float64, E = 1e5 Pa, dx = 2 mm, the converged setting) from rest for ``--revs``
revolutions; at every save (1/20 revolution) the surface angle's derivative with respect to
log I_0 by forward mode (one ``jax.jvp`` through the run) and by central differences of
+-``--step`` in log I_0 (two more runs). The flow itself becomes steady within a revolution
(the angle's spread over the last half revolution is printed). With the exact derivatives of
the step map (the default) the tangent grows exponentially from ~1.4 s, in the remap's
near-empty "vapour" cells and nodes first, then through the surface into the bed; with
``--vapour-fill 1e-4`` (``GranularMechanics.vapour_fill``: their derivatives cut, the flow
unchanged) it stays bounded. The e-folding time is fitted to log |tangent| over the second
half of the run (negative: no growth); the means of both derivatives over the last half
revolution are printed.

Run:  python experiments/g3_tangent_growth.py [--quick] [--out DIR] [--dx 2e-3] [--revs 1]
          [--step 0.02] [--vapour-fill 1e-4]
(--quick: dx 5 mm, 0.5 revolution). Writes DIR/g3/result.json; prints one row per save
(t, angle, AD, FD) and, last, one JSON line.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from b1_drum import X_RANGE
from common import PRECISION, log, start

import jaxgran as jg
from jaxgran import bed

PERIOD = 4.0  # [s] at 15 rpm


def extra(p):
    p.add_argument("--dx", type=float, default=2e-3, help="cell size [m]")
    p.add_argument("--revs", type=float, default=1.0, help="revolutions from rest")
    p.add_argument("--step", type=float, default=0.02, help="central-difference step in log I_0")
    p.add_argument("--vapour-fill", type=float, default=None,
                   help="GranularMechanics.vapour_fill [-] (default: the scene's, 0, the exact "
                        "derivatives, which grow; 1e-4 cuts the vapour's)")


def main():
    exp = start(__file__, __doc__, extra)
    dx = 5e-3 if exp.quick else exp.args.dx
    revs = 0.5 if exp.quick else exp.args.revs
    params = jg.Params(phi=25.0, rpm=15.0, E=1e5, mu=0.3, rho=930.0, fill=0.4)
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection"), precision=PRECISION,
                           params=params, material="mu_i")
    if exp.args.vapour_fill is not None:
        motion = dataclasses.replace(scene.motion, vapour_fill=exp.args.vapour_fill)
        scene = dataclasses.replace(scene, motion=motion)
    solid = scene.motion.solid(scene.grid)
    save = PERIOD / 20

    def angles(log_i0):
        p = params.replace(I_0=jnp.exp(log_i0))
        traj = jg.simulate_pure(scene, p, revs * PERIOD, save)
        return bed.repose_angle(traj.evf, scene.grid, X_RANGE, solid)

    x0 = jnp.log(jnp.asarray(params.I_0, jnp.float64))
    clock = time.perf_counter()
    a, tangent = jax.block_until_ready(jax.jit(lambda x: jax.jvp(angles, (x,), (jnp.ones_like(x),)))(x0))
    ad_s = time.perf_counter() - clock  # compilation included
    primal = jax.jit(angles)
    h = exp.args.step
    fd = (np.asarray(primal(x0 + h)) - np.asarray(primal(x0 - h))) / (2 * h)
    a, tangent = np.asarray(a), np.asarray(tangent)
    t = np.arange(len(a)) * save
    print(f"{'t [s]':>6} {'angle [deg]':>11} {'AD d/dlogI0':>13} {'FD d/dlogI0':>13}")
    for row in zip(t, a, tangent, fd):
        print(f"{row[0]:6.2f} {row[1]:11.3f} {row[2]:13.4g} {row[3]:13.4g}")
    late = t >= 0.5 * t[-1]
    growth = np.polyfit(t[late], np.log(np.abs(tangent[late]) + 1e-300), 1)[0]
    last = t >= t[-1] - 0.5 * PERIOD - 1e-9
    log(f"[g3] AD run {ad_s:.0f} s; |tangent| e-folds every {1 / growth:.3g} s over the second half")
    print(f"last half revolution: mean AD {tangent[last].mean():.4g}, mean FD {fd[last].mean():.4g}, "
          f"largest |AD - FD| at a save {np.abs(tangent - fd)[last].max():.3g}")
    exp.finish({"dx_m": dx, "revs": revs, "vapour_fill": scene.motion.vapour_fill, "step": h,
                "t_s": t, "angle_deg": a, "ad": tangent, "fd": fd,
                "efold_s": 1.0 / growth, "ad_mean_last_half_rev": float(tangent[last].mean()),
                "fd_mean_last_half_rev": float(fd[last].mean()),
                "angle_std_last_half_rev_deg": float(a[last].std()),
                "ad_wall_s": ad_s})


if __name__ == "__main__":
    main()
