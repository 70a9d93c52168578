"""B1e: a 3D flow drum between frictional end walls, and what the end walls do to the bed.

Shows: the 3D flow drum (``jg.scenes.drum(length=...)``; D = 0.07 m, length 35 mm = D / 2, fill
0.4, 15 rpm, E = 1e5 Pa, Mohr-Coulomb phi = 25 deg, cylinder friction mu = 0.5, float64,
dx = 5 mm: 18 x 18 x 7 cells, a reduced size that runs on this CPU; a longer drum is one flag
away, ``--length``) with end walls that turn with the drum and hold the bed with friction
mu_end = 0, 0.3 and 0.6. mu_end = 0 is the quasi-2D drum (plane strain: tests/test_drum3d.py
checks it node by node). Per run, over the last half of the time: the surface angle of every
axial plane of cells (``jg.bed.repose_angle`` on the chord's middle 60 %), its rise at the end
walls over the middle plane, and the largest axial speed on the nodes holding over 1 % of the
fullest node's mass (the end walls' secondary flow). The literature's end-wall effect (e.g.
Pohlman et al. 2006, J. Fluid Mech. 560): frictional end walls drag the bed higher beside
them, and drive an axial flow near them.

First it prints the plane-strain check of tests/test_drum3d.py (mu_end = 0 against the quasi-2D
drum node plane by node plane, 300 steps), ``--check-only`` that alone.

Run:  python experiments/b1e_end_walls.py [--quick] [--out DIR] [--length L] [--check-only]
(--quick: a quarter revolution of a 20 mm drum, mu_end 0 and 0.6, about 2 minutes; full: one
revolution, three mu_end, about 15 minutes). Writes
DIR/b1e/mu_end_<value>.h5, end_walls.png (angle against axial position, per mu_end) and
result.json; prints one row per run and, last, one JSON line.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from common import PRECISION, log, start  # noqa: E402  (switches on x64)

import jaxgran as jg  # noqa: E402
from jaxgran.mechanics.lagrangian import nodal_mass  # noqa: E402

DIAMETER, DX, RPM = 0.07, 5e-3, 15.0  # [m], [m], [rev/min]
BASE = jg.Params(E=1e5, phi=25.0, mu=0.5, rpm=RPM, fill=0.4)
SAVE = 0.25  # [s]


def options(parser):
    parser.add_argument("--length", type=float, default=0.035,
                        help="drum length [m] (a whole number of 5 mm)")
    parser.add_argument("--check-only", action="store_true",
                        help="only the plane-strain check (tests/test_drum3d.py's set-up)")


def plane_strain_check() -> dict:
    """tests/test_drum3d.py's set-up (20 mm long, 30 rpm, 300 steps, float64): the largest
    cross-section velocity difference between any node plane of the 3D drum with mu_end = 0 and
    the quasi-2D drum, and the largest axial speed, both over the top speed, on the nodes
    holding over 1 % of the fullest node's mass."""
    kw = dict(diameter=DIAMETER, dx=DX, effects=("mechanics", "convection"), precision=PRECISION,
              params=jg.Params(E=1e5))
    flat, drum3d = jg.scenes.drum(**kw), jg.scenes.drum(length=0.02, **kw)
    p = jg.Params(E=1e5, rpm=30.0, mu_end=0.0)
    t2, t3 = (jg.simulate_pure(s, p, 300 * s.dt, 300 * s.dt).final for s in (flat, drum3d))
    v2, v3 = np.asarray(t2.mechanics.vel), np.asarray(t3.mechanics.vel)
    m2 = np.asarray(nodal_mass(t2.mechanics.m, p.rho, flat.grid))
    m3 = np.asarray(nodal_mass(t3.mechanics.m, p.rho, drum3d.grid))
    heavy, heavy3 = m2 > 1e-2 * m2.max(), m3 > 1e-2 * m3.max()
    top = float(np.abs(v2[heavy]).max())
    planes = max(float(np.abs(v3[:, :, k, :2][heavy] - v2[heavy]).max()) for k in range(v3.shape[2]))
    out = {"top_speed": top, "plane_difference_over_top": planes / top,
           "axial_speed_over_top": float(np.abs(v3[..., 2][heavy3]).max()) / top}
    print(f"plane strain (mu_end = 0 against the quasi-2D drum, 300 steps): largest plane difference "
          f"{out['plane_difference_over_top']:.2g}, axial speed {out['axial_speed_over_top']:.2g} of the "
          f"top speed {top:.3f} m/s", flush=True)
    return out


def plane_angles(traj, flat) -> np.ndarray:
    """Surface angle [deg] per save and axial plane of cells, ``(saves, planes)``."""
    chord = (-0.3 * DIAMETER, 0.3 * DIAMETER)
    solid = flat.motion.solid(flat.grid)
    evf = np.asarray(traj.evf)
    return np.abs(np.stack([np.asarray(jg.bed.repose_angle(evf[..., k], flat.grid, chord, solid))
                            for k in range(evf.shape[-1])], axis=-1))


def figure(path: str, results: dict, length: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for label, r in results.items():
        z = (np.arange(len(r["angle_per_plane_deg"])) + 0.5) * DX
        ax.plot(z * 1e3, r["angle_per_plane_deg"], "o-", label=label)
    ax.set_xlabel("axial position z [mm] (end walls at 0 and %.0f)" % (length * 1e3))
    ax.set_ylabel("surface angle [deg]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    exp = start(__file__, __doc__, options)
    check = plane_strain_check()
    if exp.args.check_only:
        exp.finish({"plane_strain": check})
        return
    length = 0.02 if exp.quick else exp.args.length
    revs = 0.25 if exp.quick else 1.0
    t_end = revs * 60.0 / RPM
    mus = (0.0, 0.6) if exp.quick else (0.0, 0.3, 0.6)
    flat = jg.scenes.drum(diameter=DIAMETER, dx=DX, effects=("mechanics", "convection"), precision=PRECISION,
                          params=BASE)
    scene = jg.scenes.drum(diameter=DIAMETER, dx=DX, effects=("mechanics", "convection"), precision=PRECISION,
                           params=BASE, length=length)
    results = {}
    print("| mu_end | angle, middle plane [deg] | at the end walls [deg] | rise [deg] | "
          "largest axial speed [m/s] | largest speed [m/s] |")
    print("|---|---|---|---|---|---|")
    for mu_end in mus:
        params = BASE.replace(mu_end=mu_end)
        traj = exp.simulate(f"mu_end = {mu_end:g}", scene, params, t_end, SAVE, h5=f"mu_end_{mu_end:g}.h5")
        late = np.asarray(traj.t) >= 0.5 * t_end
        angles = plane_angles(traj, flat)[late].mean(axis=0)
        mid = float(angles[len(angles) // 2])
        ends = float(0.5 * (angles[0] + angles[-1]))
        vel = np.asarray(traj.mechanics.vel)[late]
        mass = np.stack([np.asarray(nodal_mass(m, params.rho, scene.grid)) for m in traj.mechanics.m[late]])
        heavy = mass > 1e-2 * mass.max()
        axial = float(np.abs(vel[..., 2][heavy]).max())
        speed = float(np.linalg.norm(vel, axis=-1)[heavy].max())
        label = f"mu_end = {mu_end:g}"
        results[label] = {"mu_end": mu_end, "angle_per_plane_deg": angles, "angle_middle_deg": mid,
                          "angle_end_deg": ends, "axial_speed_max": axial, "speed_max": speed}
        print(f"| {mu_end:g} | {mid:.2f} | {ends:.2f} | {ends - mid:+.2f} | {axial:.4f} | {speed:.3f} |",
              flush=True)
    figure(exp.path("end_walls.png"), results, length)
    log(f"[b1e] figure {exp.path('end_walls.png')}")
    exp.finish({"length": length, "dx": DX, "t_end": t_end, "cells": scene.grid.shape, "results": results,
                "plane_strain": check})


if __name__ == "__main__":
    main()
