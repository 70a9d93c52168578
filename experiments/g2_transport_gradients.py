"""G2: gradients of the mixing calibration's outputs through both transports against central
finite differences (issue 12: 1e-4 relative in float64).

Shows: (a) the Eulerian route, sub-cycled concentration transport (GranularMechanics
conc_transport = "subcycled") in the coupled flow drum (D = 0.07 m, dx = 5 mm, E = 1e5 Pa,
15 rpm, a random bidisperse bed, diffusion + percolation, float64) from rest through 2000 flow
steps: d(final segregation index)/d(chi) and d/d(l_seg) by ``jax.grad``; (b) the frozen-flow
route the calibration uses (random-walk tracers, jaxgran.transport.tracer_mixing) on the
steady simple shear u = (20 y, 0) 1/s with d_p = 1 mm: the soft-binned mixing index (colours
x < 0) in chi and the soft segregation index (volumes 1 : 8) in l_seg after 40 tracer steps, by
``jax.jvp`` (forward mode; c1d_tracer_fit.py checks it at its fits, over 3 revolutions
in a drum, where it is not the slope of the loss). Each against central differences with
steps h and h / 10 (the same noise at every value: common random numbers).

Run:  python experiments/g2_transport_gradients.py [--quick] [--out DIR]
(--quick: 400 flow steps). Writes DIR/g2/result.json; prints one row per derivative and, last,
one JSON line.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from common import log, start

import jaxgran as jg
from jaxgran.core.grid import Grid
from jaxgran.mechanics.lagrangian import stable_dt
from jaxgran.transport import tracer_mixing as tm

DX, E = 5e-3, 1e5


def central(f, x0, i, h):
    e = np.zeros(len(x0))
    e[i] = h
    return float((f(x0 + e) - f(x0 - e)) / (2 * h))


def subcycled_rows(steps: int, thinc: float = jg.scenes.FLOW_THINC) -> list[dict]:
    """(a): jax.grad of the final segregation index in (chi, l_seg) and central differences.

    ``thinc``: the flow's free-surface steepness (default the flow scenes'). The l_seg steps
    are 1e-7 and 1e-8: on the THINC flow central differences with 1e-5 / 1e-6 / 1e-7 / 1e-8 give
    29.8507 / 29.8392 / 29.83593 / 29.83599 against jax.grad's 29.83597 (the limiter's kinks in
    the concentration sweeps, which larger steps straddle), so jax.grad is their h -> 0 limit."""
    dt = 0.9 * float(stable_dt(E, 0.3, 930.0, DX, 0.5))
    scene = jg.scenes.drum(dx=DX, effects=("mechanics", "convection", "diffusion", "percolation"), dt=dt,
                           precision="float64", split="random",
                           scheme=jg.Scheme(limiter="superbee", thinc=thinc))
    scene = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, conc_transport="subcycled"))
    t_end = steps * dt

    def index(x):
        params = jg.Params(E=E, rpm=15.0, chi=x[0], l_seg=x[1], d_p=2e-3)
        return jg.metrics.segregation_index(jg.simulate_pure(scene, params, t_end, t_end / 2))[-1]

    x0 = np.array([0.1, 1e-3])
    t = time.perf_counter()
    grad = np.asarray(jax.jit(jax.grad(index))(x0))
    f = jax.jit(index)
    rows = []
    for i, (name, h) in enumerate((("chi", 1e-3), ("l_seg", 1e-7))):
        d1, d2 = central(f, x0, i, h), central(f, x0, i, h / 10)
        rows.append({"route": "subcycled", "output": "I", "param": name, "at": float(x0[i]), "h": h,
                     "ad": float(grad[i]), "fd_h": d1, "fd_h10": d2, "rel_h": abs(grad[i] / d1 - 1),
                     "rel_h10": abs(grad[i] / d2 - 1)})
    log(f"[g2] subcycled, {steps} flow steps: {time.perf_counter() - t:.0f} s")
    return rows


def tracer_rows() -> list[dict]:
    """(b): jax.jvp of the soft indices of tracers in a steady shear and central differences."""
    box = Grid((20, 20), 1e-3, (-0.01, -0.01))
    yn = np.asarray(box.nodes()[1])
    vel = jnp.asarray(np.stack([20.0 * yn, 0 * yn], -1))
    flow = tm.FrozenFlow(vel, tm.shear_rate(vel, box), jnp.ones(box.shape), box)
    rng = np.random.default_rng(6)
    pts = jnp.asarray(rng.uniform(-0.004, 0.004, (3000, 2)))
    red = pts[:, 0] < 0
    small = jnp.asarray(rng.uniform(size=3000) < 0.9)
    vol = jnp.where(small, 1.0, 8.0)

    def M_end(x):
        traj = tm.run(pts, flow, jax.random.PRNGKey(4), 2e-3, 10, 4, x[0], 1e-3)
        return tm.soft_mixing_index(traj, red, h=2e-3, edge=2e-3, n_bins=10)[-1]

    def I_end(x):
        traj = tm.run(pts, flow, jax.random.PRNGKey(6), 2e-3, 10, 4, 0.1, 1e-3, x[0], small, vol)
        return tm.soft_segregation_index(traj, small, vol, h=2e-3, edge=2e-3, n_bins=10)[-1]

    rows = []
    for f, out, name, x, h in ((M_end, "M", "chi", 0.3, 1e-5), (I_end, "I", "l_seg", 1e-3, 1e-8)):
        x0 = np.array([x])
        _, ad = jax.jvp(f, (jnp.asarray(x0),), (jnp.ones(1),))
        fj = jax.jit(f)
        d1, d2 = central(fj, x0, 0, h), central(fj, x0, 0, h / 10)
        rows.append({"route": "tracers", "output": out, "param": name, "at": x, "h": h, "ad": float(ad),
                     "fd_h": d1, "fd_h10": d2, "rel_h": abs(float(ad) / d1 - 1),
                     "rel_h10": abs(float(ad) / d2 - 1)})
    return rows


def main():
    exp = start(__file__, __doc__)
    rows = subcycled_rows(400 if exp.quick else 2000) + tracer_rows()
    print(f"{'route':>9} {'out':>3} {'param':>5} {'at':>7} {'h':>6} {'AD':>12} {'FD(h)':>12} "
          f"{'FD(h/10)':>12} {'rel(h)':>8} {'rel(h/10)':>9}")
    for r in rows:
        print(f"{r['route']:>9} {r['output']:>3} {r['param']:>5} {r['at']:7.3g} {r['h']:6.0e} "
              f"{r['ad']:12.6g} {r['fd_h']:12.6g} {r['fd_h10']:12.6g} {r['rel_h']:8.1e} {r['rel_h10']:9.1e}")
    exp.finish({"id": "g2_transport_gradients", "quick": exp.quick, "rows": rows})


if __name__ == "__main__":
    main()
