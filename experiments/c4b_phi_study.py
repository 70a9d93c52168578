"""C4b: radial segregation on the computed flow over the friction angle, as one vmapped study.

Shows: VALIDATION.md C4's trend "faster with lower phi", which the prescribed drum of C4 cannot
show (its flow does not depend on phi): the flow-solver drum (``jg.scenes.drum``) at C4's set-up,
D = 0.16 m, fill 0.45, 15 rpm, d_p 1 mm, chi 0.1, l_seg 1 mm, a well-mixed random bed
(``conc[0]`` the small species), Mohr-Coulomb phi = 20 / 25 / 30 deg, wall mu 0.5, E = 1e5 Pa,
the presets' step (safety 0.9, remap every step), float32, dx = 5 mm (a reduced mesh: C4's
1-2 mm cost about 30-250x more here), effects mechanics + convection + diffusion + percolation,
5 revolutions from rest; the three drums in one ``jg.sweep`` (outputs: the segregation index
I(t) at every 0.1 s save and the final fields), and the same runs as a loop of single runs for
the throughput ratio (each way with its one compilation).

Per drum: the plateau (the mean I over the last revolution), the time to reach half of it from
the start (interpolated linearly between the saves around the first crossing), the surface
angle of the final bed (``jg.bed.repose_angle`` on the chord's middle 60 %) and the small
species' share in the bed's core (full cells within a quarter radius of the bed's centre of
mass).

Run:  python experiments/c4b_phi_study.py [--quick] [--out DIR]
(--quick: half a revolution.) Writes DIR/c4b/phi_study.png and result.json; prints the table and,
last, one JSON line.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from common import bed_shares, log, start  # noqa: E402  (switches on x64)

import jaxgran as jg  # noqa: E402

DIAMETER, DX, RPM, SAVE = 0.16, 5e-3, 15.0, 0.1  # [m], [m], [rev/min], [s]
PHIS = (20.0, 25.0, 30.0)  # [deg]
BASE = jg.Params(E=1e5, mu=0.5, rpm=RPM, fill=0.45, chi=0.1, d_p=1e-3, l_seg=1e-3, rho=930.0)
EFFECTS = ("mechanics", "convection", "diffusion", "percolation")


def outputs(traj):
    return {"I": jg.metrics.segregation_index(traj), "evf": traj.evf[-1], "c": traj.conc[-1, 0]}


def main():
    exp = start(__file__, __doc__)
    revs = 0.5 if exp.quick else 5
    t_end = revs * 60.0 / RPM
    scene = jg.scenes.drum(diameter=DIAMETER, dx=DX, effects=EFFECTS, split="random", safety=0.9,
                           params=BASE)
    log(f"[c4b] {scene.grid.shape} cells, dt {scene.dt:.3g} s, {scene.precision}, {revs} revolutions")
    clock = time.perf_counter()
    study = jg.sweep(scene, BASE, {"phi": PHIS}, t_end, SAVE, outputs=outputs)
    sweep_s = time.perf_counter() - clock
    single = jax.jit(lambda p: outputs(jg.simulate_pure(scene, p, t_end, SAVE)))
    clock = time.perf_counter()
    diff = max(float(np.max(np.abs(np.asarray(single(BASE.replace(phi=phi))["I"]) - study["I"][i])))
               for i, phi in enumerate(PHIS))
    loop_s = time.perf_counter() - clock
    t = study.t
    R = 0.5 * DIAMETER
    rows = {}
    print(f"{'phi':>5} {'plateau I':>9} {'t_half s':>8} {'angle deg':>9} {'core share':>10}")
    for i, phi in enumerate(PHIS):
        seg = np.asarray(study["I"][i], float)
        last = t >= t[-1] - min(1.0, revs) * 60.0 / RPM - 1e-9
        plateau = float(seg[last].mean())
        half = seg[0] + 0.5 * (plateau - seg[0])
        k = int(np.argmax(seg >= half))  # the first save at or past half the plateau
        t_half = float(np.interp(half, seg[k - 1:k + 1], t[k - 1:k + 1])) if k > 0 else float(t[0])
        evf, c = np.asarray(study["evf"][i], float), np.asarray(study["c"][i], float)
        angle = float(jg.bed.repose_angle(jax.numpy.asarray(evf), scene.grid, (-0.3 * R, 0.3 * R)))
        core, _ = bed_shares(evf[None], c[None], scene.grid, 0.25 * R)
        rows[f"{phi:g}"] = {"phi_deg": phi, "I": seg, "plateau": plateau, "t_half_s": t_half,
                            "angle_deg": abs(angle), "core_share": float(core[0])}
        print(f"{phi:>5g} {plateau:>9.3f} {t_half:>8.2f} {abs(angle):>9.1f} {core[0]:>10.3f}")
    n_steps = int(round(t_end / scene.dt))
    cost = {"sweep_s": sweep_s, "loop_s": loop_s, "sweep_over_loop_throughput": loop_s / sweep_s,
            "drum_steps_per_s_sweep": len(PHIS) * n_steps / sweep_s,
            "drum_steps_per_s_loop": len(PHIS) * n_steps / loop_s, "max_I_difference": diff}
    print(f"one sweep {sweep_s:.1f} s against a loop of {len(PHIS)} single runs {loop_s:.1f} s (each with "
          f"its compilation): {cost['sweep_over_loop_throughput']:.2f}x the loop's throughput; I equal to "
          f"{diff:.1e}")
    figure(exp, t, rows, study, scene.grid)
    exp.finish({"revolutions": revs, "dx_m": DX, "diameter_m": DIAMETER, "params": BASE.to_dict(),
                "t_s": t, "cost": cost, "rows": rows})


def figure(exp, t, rows, study, grid) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 1 + len(rows), figsize=(4.2 * (1 + len(rows)), 3.6))
    lo, n = grid.origin, grid.lengths
    for i, (key, r) in enumerate(rows.items()):
        axes[0].plot(t, r["I"], label=f"phi = {key} deg")
        evf, c = np.asarray(study["evf"][i]), np.asarray(study["c"][i])
        axes[i + 1].imshow(np.where(evf > 0.05, c, np.nan).T, origin="lower", cmap="coolwarm", vmin=0.2,
                           vmax=0.8, extent=(lo[0], lo[0] + n[0], lo[1], lo[1] + n[1]))
        axes[i + 1].set(title=f"phi = {key} deg: small share at the end", xlabel="x [m]", ylabel="y [m]")
    axes[0].set(xlabel="t [s]", ylabel="segregation index I [-]")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(exp.path("phi_study.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
