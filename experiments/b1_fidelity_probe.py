"""B1 fidelity probe: the flow solver's drum40 set-up on small grids, one row per (dx, E).

Measures what issue 11 ("flow fidelity") tracks as drum40's postproc.py measures particles
(experiments/b1_drum.py, ``flow_measures``), over the last half revolution (a save every 1/80
revolution): the dynamic angle of repose (least-squares line through the column heights over
the DEM's x range, mean over the saves); the flowing-layer thickness and the top downslope
speed from the mass-weighted mean velocity, binned in 1 mm depth bins on a 5 mm strip along the
normal through the axis, depth 0 where the strip's mean evf falls through 1/2 (where the DEM's
line of top-most particle centres sits in its own particle density), bins counted when their
mean evf reaches the DEM's 20-sample floor (0.056 of a bulk bin); the bed rotation ratio 2-6
mm above the wall; the RMS difference against the DEM's 2.5 mm velocity field.
DEM drum40: 29.0 deg, 9.9 mm, 0.185 m/s, 0.97.

Set-up: D = 0.07 m, 15 rpm, 40 % fill, bulk density 930 kg/m^3, float64, dt = 0.9 of the
elastic limit at the E of the row (so dt follows E, see scenes.drum).

Run:  python experiments/b1_fidelity_probe.py [--quick] [--dx 5e-3 3.5e-3] [--E 1e5 1e6]
          [--revs 2] [--phi 25] [--mu 0.3] [--stick] [--material mu_i] [--hourglass 0]
          [--bulk-viscosity 0] [--field-limiter superbee] [--dt-factor 0.316]
          [--approach-width 0] [--slip-width 0] [--loose-width 0] [--saves-per-rev 80] [--fill 0.4]
          [--thinc 3.5]
Prints a table (under each row: how the bed more than 15 mm below the surface turns,
b1_drum.passive_bed) and, last, one JSON line with every row.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from b1_drum import (  # noqa: E402
    dem_passive_bed,
    dem_surface_reference,
    dem_velocity_error,
    flow_measures,
    passive_bed,
)
from common import dem_fill  # noqa: E402

import jaxgran as jg  # noqa: E402


def probe(*args, **kw) -> dict:
    """The row of :func:`run` (SI units)."""
    return run(*args, **kw)[0]


def run(dx: float, E: float, revs: float, phi: float, mu: float, rpm: float = 15.0,
        stick: bool = False, staircase: bool = False, material: str = "mohr_coulomb",
        hourglass: float = 0.05, bulk_viscosity: float = 0.06, field_limiter: str = "vanleer",
        dt_factor: float = 1.0, material_params: dict | None = None, approach_width: float = 0.0,
        slip_width: float = 0.0, loose_width: float = 0.0, saves_per_rev: int = 80, fill: float = 0.4,
        thinc: float = jg.scenes.FLOW_THINC):
    """One drum run of ``revs`` revolutions: (row of the table, b1_drum.flow_measures' dict with
    the mean fields of the last half revolution). ``material_params``: Params fields of the material set
    beside phi (e.g. mu(I)'s mu_s, I_0). The numerical knobs (hourglass, bulk viscosity, field
    limiter, a step ``dt_factor`` times the default, the smoothing widths of contact [m/s^2]
    and loose fill [-]; 0: the sharp switches, the default; ``thinc``, the steepness of the free
    surface's THINC reconstruction, 0 for the superbee-only surface of the rows measured before
    THINC) are there to show what each changes, never to fit the DEM."""
    import dataclasses

    params = jg.Params(phi=phi, rpm=rpm, E=E, mu=mu, rho=930.0, fill=fill).replace(**(material_params or {}))
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection"), precision="float64", params=params,
                           material=material, hourglass=hourglass,
                           scheme=jg.Scheme(limiter="superbee", thinc=thinc))
    scene = dataclasses.replace(scene, dt=scene.dt * dt_factor, motion=dataclasses.replace(
        scene.motion, bulk_viscosity=bulk_viscosity, field_limiter=field_limiter,
        approach_width=approach_width, slip_width=slip_width, loose_width=loose_width))
    if staircase:
        scene = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion, staircase_contact=True))
    if stick:
        flow = dataclasses.replace(scene.motion, body_contact="stick")
        scene = dataclasses.replace(scene, motion=flow)
    period = 60.0 / rpm
    t0 = time.perf_counter()
    traj = jg.simulate(scene, params, revs * period, period / saves_per_rev, progress=False)
    wall = time.perf_counter() - t0
    fm = flow_measures(scene, traj, period)
    m = np.asarray(traj.mechanics.m)
    err, _ = dem_velocity_error(scene.grid, fm["vel"], fm["evf"], fm["nodal_m"])
    front_h, front_last = surface_front(scene.grid, traj.evf[-1], fm["angle_deg"])
    front_mean = surface_front(scene.grid, fm["evf"], fm["angle_deg"])[1]
    return {"dx_m": dx, "E_Pa": E, "revs": revs, "phi_deg": phi, "mu": mu, "stick": stick,
            "staircase_contact": staircase, "material": material, "hourglass": hourglass,
            "bulk_viscosity": bulk_viscosity, "field_limiter": field_limiter, "dt_factor": dt_factor,
            "approach_width": approach_width, "slip_width": slip_width, "loose_width": loose_width,
            "dt_s": scene.dt, "saves_per_rev": saves_per_rev, "thinc": thinc,
            "angle_deg": fm["angle_deg"], "angle_std_deg": fm["angle_std_deg"],
            "layer_m": fm["layer_m"], "u_top_m_s": fm["u_top_m_s"],
            "bed_rotation_ratio": fm["bed_rotation_ratio"],
            "vel_rms_m_s": err["rms_m_s"] if err else None,
            "dem_rms_speed_m_s": err["dem_rms_speed_m_s"] if err else None,
            "mass_error": float(abs(m.sum((1, 2)) / m[0].sum() - 1).max()),
            "evf_max": float(np.asarray(traj.evf).max()), "wall_s": round(wall, 1),
            "material_params": material_params or {}, "fill": fill,
            "passive_bed": passive_bed(scene, traj, period),
            "front": {"h_m": front_h.tolist(), "evf_last_save": front_last.tolist(),
                      "evf_mean": front_mean.tolist()},
            "profile": {"depth_m": fm["depth_m"].tolist(), "u_down_m_s": fm["u_down_m_s"].tolist(),
                        "fill": fm["fill"].tolist()}}, fm


def surface_front(grid, evf, angle_deg, strip=5e-3):
    """The free surface's front on the normal through the axis: (normal distance of each bin
    from the axis [m], mean evf [-] of the cells of the ``strip``-wide strip [m] whose centres
    fall in each bin, one cell size deep) of one evf field, from 13 mm below the axis to it
    (the DEM's line of top-most centres lies 4.9 mm below the axis)."""
    a = np.deg2rad(angle_deg)
    xc, yc = (np.asarray(c) for c in grid.cell_centers())
    h = -np.sin(a) * xc + np.cos(a) * yc
    s = -np.cos(a) * xc - np.sin(a) * yc
    centres = np.arange(-0.013, 0.0, grid.dx)
    e = np.asarray(evf)
    cells = [(np.abs(s) < strip) & (np.abs(h - c) < grid.dx / 2) for c in centres]
    return centres, np.array([e[k].mean() if k.any() else np.nan for k in cells])


def rms_ratio(row) -> float:
    """The row's RMS velocity difference over the DEM field's RMS speed (nan without the DEM)."""
    return row["vel_rms_m_s"] / row["dem_rms_speed_m_s"] if row["vel_rms_m_s"] is not None else float("nan")


def print_dem_reference():
    """One line: what the profile measure takes from drum40 (b1_drum.dem_surface_reference)."""
    ref = dem_surface_reference()
    if ref is None:
        print("(no shared/dem/drum40: the DEM's count floor 20/357 is assumed)")
        return
    print(f"DEM drum40 profile: a bulk 1 mm bin holds {ref['bulk_count']:.0f} particle samples; bins count "
          f"from 20 = mean evf >= {ref['min_fill']:.3f}; its particle density is half the bulk's "
          f"{ref['half_density_depth_m'] * 1e3:.2f} mm below its line of top-most centres (our depth 0: "
          "the mean evf's 1/2 level)")
    fill = dem_fill("drum40")
    print(f"DEM drum40 mass: the fill {fill:.4f} at 930 kg/m^3 (its 40 % chord at 0.62 would hold "
          f"{(0.4 / fill - 1) * 100:.1f} % more; common.dem_fill)")
    print("DEM drum40 bed > 15 mm below its surface, per radial band [mm]: v_t / (omega r): "
          + "; ".join(f"{lo * 1e3:.0f}-{hi * 1e3:.0f}: {q:.3f}" for lo, hi, q, _ in dem_passive_bed()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="dx 5 mm, E 1e5 only, 1.5 revolutions")
    ap.add_argument("--dx", type=float, nargs="+", default=[5e-3], help="cell sizes [m]")
    ap.add_argument("--E", type=float, nargs="+", default=[1e5, 1e6], help="Young's moduli [Pa]")
    ap.add_argument("--revs", type=float, default=2.0, help="revolutions per run")
    ap.add_argument("--phi", type=float, default=25.0, help="friction angle [deg]")
    ap.add_argument("--mu", type=float, default=0.3, help="wall friction [-]")
    ap.add_argument("--stick", action="store_true",
                    help="no-slip wall (GranularMechanics.body_contact = 'stick')")
    ap.add_argument("--staircase", action="store_true",
                    help="staircase nodes in contact too (GranularMechanics.staircase_contact)")
    ap.add_argument("--material", default="mohr_coulomb",
                    help="mohr_coulomb, drucker_prager, mu_i or nonlocal")
    ap.add_argument("--hourglass", type=float, default=0.05, help="viscous hourglass coefficient [-]")
    ap.add_argument("--bulk-viscosity", type=float, default=0.06, help="linear bulk viscosity b1 [-]")
    ap.add_argument("--field-limiter", default="vanleer",
                    help="remap limiter of the fields (default vanleer; superbee until 2026-12-24)")
    ap.add_argument("--dt-factor", type=float, default=1.0, help="step = this times the default step")
    ap.add_argument("--thinc", type=float, default=jg.scenes.FLOW_THINC,
                    help="THINC steepness of the free surface (0: superbee only, the rows before THINC)")
    ap.add_argument("--fill", type=float, default=0.4,
                    help="filled fraction [-]: 0.4, drum40's chord (b1_convergence's rows); 0.375 holds "
                         "drum40's mass at 930 kg/m^3 (common.dem_fill, what b1c fits at)")
    ap.add_argument("--saves-per-rev", type=int, default=80,
                    help="saves per revolution (the samples of the means)")
    ap.add_argument("--approach-width", type=float, default=0.0,
                    help="contact approach/separation width [m/s^2] (0: sharp; 5: the smooth option)")
    ap.add_argument("--slip-width", type=float, default=0.0,
                    help="contact stick/slip width [m/s^2] (0: sharp; 5: the smooth option)")
    ap.add_argument("--loose-width", type=float, default=0.0,
                    help="loose-fill corner width [-] (0: sharp; 5e-3: the smooth option)")
    for name, help_ in (("mu_s", "mu(I) static friction"), ("mu_2", "mu(I) limiting friction"),
                        ("I_0", "mu(I) inertial-number scale"), ("A_nl", "nonlocal amplitude")):
        ap.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, default=None,
                        help=f"{help_} [-] (--material mu_i / nonlocal; default: Params)")
    a = ap.parse_args(argv)
    material_params = {n: getattr(a, n) for n in ("mu_s", "mu_2", "I_0", "A_nl") if getattr(a, n) is not None}
    if a.quick:
        a.dx, a.E, a.revs = [5e-3], [1e5], 1.5
    rows = []
    print_dem_reference()
    print(f"{'dx[mm]':>6} {'E[Pa]':>7} {'angle':>6} {'+-':>4} {'layer[mm]':>9} {'u_top':>6} "
          f"{'bed_ratio':>9} {'v_rms/DEM':>9} {'wall[s]':>7}   (DEM: 29.0 deg, 9.9 mm, 0.185 m/s, 0.97)")
    for dx in a.dx:
        for E in a.E:
            r = probe(dx, E, a.revs, a.phi, a.mu, stick=a.stick, staircase=a.staircase, material=a.material,
                      hourglass=a.hourglass, bulk_viscosity=a.bulk_viscosity,
                      field_limiter=a.field_limiter, dt_factor=a.dt_factor,
                      approach_width=a.approach_width, slip_width=a.slip_width, loose_width=a.loose_width,
                      material_params=material_params or None, saves_per_rev=a.saves_per_rev, fill=a.fill,
                      thinc=a.thinc)
            rows.append(r)
            print(f"{dx * 1e3:6.1f} {E:7.0e} {r['angle_deg']:6.1f} {r['angle_std_deg']:4.1f} "
                  f"{r['layer_m'] * 1e3:9.1f} {r['u_top_m_s']:6.3f} {r['bed_rotation_ratio']:9.2f} "
                  f"{rms_ratio(r):9.2f} {r['wall_s']:7.1f}", flush=True)
            print("    bed > 15 mm below the surface, per radial band [mm]: v_t / (omega r), plastic shear "
                  "rate [1/s]: " + "; ".join(f"{lo * 1e3:.0f}-{hi * 1e3:.0f}: {q:.3f}, {g:.2f}"
                                             for lo, hi, q, g, _ in r["passive_bed"]), flush=True)
            f = r["front"]
            bins = "; ".join(f"{h * 1e3:.0f}: {x:.2f} / {y:.2f}"
                             for h, x, y in zip(f["h_m"], f["evf_last_save"], f["evf_mean"]))
            print("    free-surface front on the normal through the axis, one-cell bins [mm from the axis]: "
                  f"evf at the last save / mean: {bins}", flush=True)
    print(json.dumps({"id": "b1_fidelity_probe", "quick": a.quick, "phi": a.phi, "mu": a.mu,
                      "material": a.material, "hourglass": a.hourglass, "bulk_viscosity": a.bulk_viscosity,
                      "field_limiter": a.field_limiter, "dt_factor": a.dt_factor,
                      "approach_width": a.approach_width, "slip_width": a.slip_width,
                      "loose_width": a.loose_width, "material_params": material_params,
                      "stick": a.stick, "staircase_contact": a.staircase, "revs": a.revs, "fill": a.fill,
                      "rows": rows}))


if __name__ == "__main__":
    main()
