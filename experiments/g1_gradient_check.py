"""G1: gradients through the flow drum's switches against central finite differences (issue 16).

Shows: the flow drum (D = 0.07 m, dx = 5 mm, E = 1e5 Pa, 30 rpm, phi = 25 deg, mu = 0.3, fill
0.4, float64) spun up from rest through 2000 flow steps; for the final surface angle [deg] and
the final mixing index M [-], the derivative with respect to phi, mu, rpm and fill (and, for
the material "mu_i", mu_s, mu_2, I_0 and mu) by reverse mode (``jax.jacrev``, the rows of
``jax.grad``) and forward mode (``jax.jacfwd``, one ``jax.jvp`` per parameter) against
central differences with steps h and 2h; once with the sharp contact and loose-fill switches
(all widths 0) and once with the smooth forms (``--widths``, default ``SMOOTH``: 20 m/s^2 for
the approach and slip switches, 3.7 mm/s at this step, and 0.02 of fill for the loose-fill
corner; ``--widths 5 5 5e-3`` is the narrower set of docs/theory.md). The full mode also runs
B1's flow probe (15 rpm, 2 revolutions) with each set of widths: what the smoothing changes in
the angle, the flowing-layer thickness and the top downslope speed.

With ``--step-scan F [F ...]`` it prints, instead, jax.grad against central differences at
steps ``F x STEP`` for each of ``--names`` (default phi, mu) and ``--forms`` (``--material
mu_i`` for the mu(I) drum): where the
outputs jump by a little near the base point (a switch of the flow crossing), the central
differences of the larger steps straddle the jump and those of the smaller ones do not.

Run:  python experiments/g1_gradient_check.py [--quick] [--out DIR] [--widths A S L]
          [--forms sharp smooth] [--names phi rpm] [--motion bulk_viscosity=0 hourglass=0]
          [--step-scan 1 2 10 100 1000 [--material mu_i]]
(--quick: 400 flow steps, phi and mu only, no flow probe). Writes DIR/g1/result.json; prints
one table row per (form, material, parameter, output) and, last, one JSON line.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
from b1_fidelity_probe import probe
from common import PRECISION, log, start

import jaxgran as jg
from jaxgran import bed

DX, E, RPM = 5e-3, 1e5, 30.0
X_RANGE = (-0.02125, 0.02625)  # the DEM's angle-fit range [m]
SHARP = {"approach_width": 0.0, "slip_width": 0.0, "loose_width": 0.0}
SMOOTH = {"approach_width": 20.0, "slip_width": 20.0, "loose_width": 0.02}  # [m/s^2], [m/s^2], [-]
# central-difference steps h (2h also used): small enough not to straddle the outputs' small
# jumps where a switch of the flow crosses near the base point (--step-scan shows them); the
# float64 round-off of 2000 steps is far below these steps' differences
STEP = {"phi": 5e-5, "mu": 1e-6, "rpm": 5e-5, "fill": 2.5e-7, "mu_s": 1e-6, "mu_2": 1e-6, "I_0": 1e-6}


def drum(material: str, widths: dict, motion: dict | None = None):
    """The flow drum of this check, with the contact / loose-fill widths ``widths`` and other
    GranularMechanics fields ``motion`` (e.g. bulk_viscosity, to see which part biases AD)."""
    params = jg.Params(phi=25.0, rpm=RPM, E=E, mu=0.3, rho=930.0, fill=0.4)
    scene = jg.scenes.drum(dx=DX, effects=("mechanics", "convection"), precision=PRECISION,
                           params=params, material=material)
    flow = dataclasses.replace(scene.motion, **widths, **(motion or {}))
    return dataclasses.replace(scene, motion=flow), params


def outputs(scene, base, names, steps: int):
    """x -> (final surface angle [deg], final mixing index [-]) with ``base.names = x``."""
    solid = scene.motion.solid(scene.grid)
    t_end = steps * scene.dt

    def f(x):
        traj = jg.simulate_pure(scene, base.replace(**dict(zip(names, x))), t_end, t_end)
        angle = bed.repose_angle(traj.evf[-1], scene.grid, X_RANGE, solid)
        return jnp.stack([angle, jg.metrics.mixing_index(traj)[-1]])

    return f


def check(scene, base, names, steps: int) -> list[dict]:
    """Both outputs' derivatives w.r.t. every one of ``names``: reverse mode (``jax.jacrev``,
    the rows of ``jax.grad``), forward mode (``jax.jacfwd``, one ``jax.jvp`` per parameter) and
    central differences with steps h and 2h (``STEP``), each one compiled call for all names."""
    f = outputs(scene, base, names, steps)
    x0 = jnp.asarray([float(getattr(base, n)) for n in names])
    h = jnp.asarray([STEP[n] for n in names])
    t = time.perf_counter()
    grad = jax.jit(jax.jacrev(f))(x0)
    jvp = jax.jit(jax.jacfwd(f))(x0)
    eye = jnp.eye(len(names)) * h
    points = jnp.concatenate([x0 + k * eye for k in (1, -1, 2, -2)])
    y = jax.jit(jax.vmap(f))(points).reshape(4, len(names), 2)
    fd = {1: (y[0] - y[1]) / (2 * h[:, None]), 2: (y[2] - y[3]) / (4 * h[:, None])}
    wall = round(time.perf_counter() - t, 1)
    rows = []
    for p, name in enumerate(names):
        for i, out in enumerate(("angle", "M")):
            g, j, d1, d2 = (float(v) for v in (grad[i, p], jvp[i, p], fd[1][p, i], fd[2][p, i]))
            rows.append({"param": name, "output": out, "h": STEP[name], "grad": g, "jvp": j, "fd_h": d1,
                         "fd_2h": d2, "rel_h": abs(g - d1) / abs(d1), "rel_2h": abs(g - d2) / abs(d2),
                         "jvp_vs_grad": abs(j - g) / max(abs(g), 1e-300), "wall_s": wall})
    return rows


def step_scan(scene, base, names, steps: int, factors) -> list[dict]:
    """jax.grad of both outputs against central differences at steps ``factor x STEP`` for every
    one of ``names`` and ``factors`` (one compiled call for all points)."""
    f = outputs(scene, base, names, steps)
    x0 = jnp.asarray([float(getattr(base, n)) for n in names])
    grad = jax.jit(jax.jacrev(f))(x0)
    h = jnp.asarray([[k * STEP[n] for n in names] for k in factors])  # (factor, name)
    offsets = h[:, :, None] * jnp.eye(len(names))  # (factor, name, name)
    points = jnp.concatenate([(x0 + offsets).reshape(-1, len(names)), (x0 - offsets).reshape(-1, len(names))])
    y = jax.jit(jax.vmap(f))(points).reshape(2, len(factors), len(names), 2)
    fd = (y[0] - y[1]) / (2 * h[:, :, None])
    rows = []
    for k in range(len(factors)):
        for p, name in enumerate(names):
            for i, out in enumerate(("angle", "M")):
                g, d = float(grad[i, p]), float(fd[k, p, i])
                rows.append({"param": name, "output": out, "h": float(h[k, p]), "grad": g, "fd": d,
                             "rel": abs(g - d) / abs(d)})
    return rows


def main():
    def flags(p):
        p.add_argument("--widths", type=float, nargs=3, default=None, metavar=("A", "S", "L"),
                       help="approach and slip widths [m/s^2], loose-fill width [-] of the smooth form "
                       "(default SMOOTH)")
        p.add_argument("--forms", nargs="+", default=["sharp", "smooth"], choices=["sharp", "smooth"])
        p.add_argument("--names", nargs="+", default=None,
                       help="Mohr-Coulomb parameters to check only (e.g. phi rpm; no mu(I) case, no probe)")
        p.add_argument("--motion", nargs="+", default=[], metavar="FIELD=VALUE",
                       help="GranularMechanics fields to change (e.g. bulk_viscosity=0 hourglass=0)")
        p.add_argument("--step-scan", type=float, nargs="+", default=None, metavar="F",
                       help="only compare jax.grad with central differences at F x the default step")
        p.add_argument("--material", default="mohr_coulomb", choices=["mohr_coulomb", "mu_i"],
                       help="the drum's material in the step scan")

    exp = start(__file__, __doc__, flags)
    smooth = SMOOTH if exp.args.widths is None else dict(zip(SMOOTH, exp.args.widths))
    motion = {k: float(v) for k, v in (kv.split("=", 1) for kv in exp.args.motion)}
    steps = 400 if exp.quick else 2000
    cases = [("mohr_coulomb", ("phi", "mu") if exp.quick else ("phi", "mu", "rpm", "fill"))]
    if exp.args.names:
        cases = [("mohr_coulomb", tuple(exp.args.names))]
    elif not exp.quick:
        cases.append(("mu_i", ("mu_s", "mu_2", "I_0", "mu")))
    forms = [(f, SHARP if f == "sharp" else smooth) for f in exp.args.forms]
    if exp.args.step_scan:
        names = tuple(exp.args.names or ("phi", "mu"))
        print(f"{'form':>6} {'param':>5} {'out':>5} {'h':>8} {'grad':>12} {'fd(h)':>12} {'rel':>8}")
        rows = []
        for form, widths in forms:
            scene, base = drum(exp.args.material, widths, motion)
            for r in step_scan(scene, base, names, steps, exp.args.step_scan):
                r.update(form=form)
                rows.append(r)
                print(f"{form:>6} {r['param']:>5} {r['output']:>5} {r['h']:8.1e} {r['grad']:12.6g} "
                      f"{r['fd']:12.6g} {r['rel']:8.1e}", flush=True)
        exp.finish({"steps": steps, "dx_m": DX, "E_Pa": E, "rpm": RPM, "smooth_widths": smooth,
                    "motion": motion, "material": exp.args.material, "step_scan": rows})
        return
    print(f"{'form':>6} {'material':>12} {'param':>5} {'out':>5} {'h':>6} {'grad':>12} {'fd(h)':>12} "
          f"{'fd(2h)':>12} {'rel(h)':>8} {'rel(2h)':>8} {'|jvp-grad|':>10}")
    table = []
    for form, widths in forms:
        for material, names in cases:
            scene, base = drum(material, widths, motion)
            for r in check(scene, base, names, steps):
                r.update(form=form, material=material)
                table.append(r)
                print(f"{form:>6} {material:>12} {r['param']:>5} {r['output']:>5} {r['h']:6.0e} "
                      f"{r['grad']:12.6g} {r['fd_h']:12.6g} {r['fd_2h']:12.6g} {r['rel_h']:8.1e} "
                      f"{r['rel_2h']:8.1e} {r['jvp_vs_grad']:10.1e}", flush=True)
            log(f"[g1] {form} {material}: {r['wall_s']} s")
    flow = []
    if not exp.quick and not exp.args.names:
        print(f"{'form':>6} {'angle[deg]':>10} {'layer[mm]':>9} {'u_top[m/s]':>10}"
              "   (B1 probe: 15 rpm, 2 revolutions)")
        for form, widths in forms:
            r = probe(DX, E, 2.0, 25.0, 0.3, **widths)
            flow.append({"form": form, **widths, "angle_deg": r["angle_deg"], "layer_m": r["layer_m"],
                         "u_top_m_s": r["u_top_m_s"], "bed_rotation_ratio": r["bed_rotation_ratio"]})
            print(f"{form:>6} {r['angle_deg']:10.3f} {r['layer_m'] * 1e3:9.3f} {r['u_top_m_s']:10.5f}",
                  flush=True)
    exp.finish({"steps": steps, "dx_m": DX, "E_Pa": E, "rpm": RPM, "smooth_widths": smooth, "motion": motion,
                "table": table, "flow_probe": flow})


if __name__ == "__main__":
    main()
