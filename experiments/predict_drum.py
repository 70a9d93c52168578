"""Predict a quasi-2D rotating drum's mixing (M around P) or radial segregation (I) with the
material parameters calibrated on drum40 and seg40 (``experiments/calibrated_params.json``,
written by a full run of ``c1d_tracer_fit.py``), unchanged: the numerical settings are fixed
here, never tuned per case.

Pipeline (the one c1d fits through): the flow solver (``jg.scenes.drum``, E = 1e5 Pa
stiffness-scaled; the material and mesh rule of the calibration file's "numerical" entry:
mu(I) at dx = d_p, so a drum of smaller grains runs on a finer mesh) turns one revolution
from rest to steady rolling; the flow
is frozen as its mean over the next half revolution; tracers carry the colours (or the two
sizes) with the random walk D = chi gamma_dot d^2 (d: d_p, or for --seg the local
volume-weighted mean diameter, as c1d fits; and percolation l_seg for --seg), as many
as a DEM slab of ``--depth`` holds grains at solid fraction 0.62, binned as the DEM's particles
on ``--bin`` squares. Mixing: coloured x < 0 after the spin-up, M around P over ``--revs``
revolutions. Segregation: a random mixture of d_p and ``--large`` grains in equal volume, I
corrected for the tracers' excess random-mixture variance as in c1d (their expected I^2 over
random placements replaced by ``--random-floor``, the DEM's; 0.30 for seg40's bins).

The bed: ``--fill`` is the continuum's, at the bulk density 0.62 x 1500 kg/m^3; a DEM bed cut at
a chord packs looser than that near the wall and in the flowing layer, so give the DEM case's
particle count with ``--grains`` to fill with its mass (drum40: 2136 grains -> 0.375; the fill
the calibration ran at, experiments/common.py ``dem_fill``).

Run:  python experiments/predict_drum.py --diameter 0.07 --fill 0.4 --rpm 15 --d_p 2e-3 [--seg]
          [--grains 2136] [--depth 0.01]
Writes DIR/predict/result.json and curve.png; prints the curve as JSON last.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import BULK_SOLID_FRACTION, PRECISION, fill_of  # noqa: E402  (switches on x64)

import jaxgran as jg  # noqa: E402
from jaxgran.analysis.tracers import binned_mixing_index  # noqa: E402
from jaxgran.io import plot  # noqa: E402
from jaxgran.mechanics.lagrangian import stable_dt  # noqa: E402
from jaxgran.transport import tracer_mixing as tm  # noqa: E402

CALIBRATION = Path(__file__).resolve().parent / "calibrated_params.json"
E = 1e5  # [Pa], the stiffness for every case
TRACER_DT, PER_SAVE = 0.01, 5  # [s], steps per save


def flow_scene(diameter, params, numerical):
    """The flow solver's drum of ``diameter`` [m] with the calibration file's numerical settings
    ``numerical`` (material, dx per grain size d_p): (scene, dx [m])."""
    dx = numerical["dx_per_d_p"] * float(params.d_p)
    dt = 0.9 * float(stable_dt(E, params.nu, params.rho, dx, 0.5))
    scene = jg.scenes.drum(diameter=diameter, dx=dx, effects=("mechanics", "convection"), dt=dt,
                           precision=PRECISION, material=numerical["material"])
    return scene, dx


def frozen(diameter, fill, rpm, params, numerical):
    """The flow solver's drum (:func:`flow_scene`) turned one revolution from rest to steady
    rolling, and its mean flow over the next half revolution; with the period [s]."""
    p = params.replace(rpm=rpm, fill=fill, E=E)
    scene, _ = flow_scene(diameter, p, numerical)
    period = 60.0 / rpm
    traj = jg.simulate(scene, p, 1.5 * period, period / 80, progress=False)
    return tm.frozen_flow(traj, 0.5 * period, radius=0.5 * diameter), period


def mass_fill(n, diameter, depth, d, large=None):
    """The fill [-] of a drum of ``diameter`` [m] holding ``n`` grains of ``d`` [m] in a slab of
    ``depth`` [m] at solid fraction 0.62 (``common.fill_of``); with ``large`` [m], ``n`` small
    and large grains in equal total volume (the --seg mixture: n_large = n_small (d / large)^3)."""
    if large is None:
        return fill_of(((n, d),), diameter / 2, depth)
    n_small = n / (1.0 + (d / large) ** 3)
    return fill_of(((n_small, d), (n - n_small, large)), diameter / 2, depth)


def grains(flow, d, depth):
    """How many grains of diameter ``d`` [m] a slab of ``depth`` [m] holds over the bed."""
    return int(round(tm.bed_area(flow) * depth * BULK_SOLID_FRACTION / (np.pi / 6 * d**3)))


def mixing_curve(flow, period, params, d_p, depth, bin_side, revs, seed=0):
    """M around P [-] per save and its times [s] of tracers coloured x < 0 in the frozen
    ``flow``, as many as a DEM slab of ``depth`` [m] holds grains of ``d_p`` [m]."""
    n_saves = int(round(revs * period / (TRACER_DT * PER_SAVE)))
    rng, key = np.random.default_rng(seed), jax.random.PRNGKey(seed)
    pts = tm.seed_bed(flow, grains(flow, d_p, depth), rng)
    traj = np.asarray(tm.run(pts, flow, key, TRACER_DT, PER_SAVE, n_saves, params.chi, d_p))
    t = np.arange(n_saves + 1) * TRACER_DT * PER_SAVE
    return t, np.asarray(binned_mixing_index(traj, pts[:, 0] < 0, bin_side))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--diameter", type=float, default=0.07, help="drum diameter [m]")
    ap.add_argument("--fill", type=float, default=0.4,
                    help="the continuum's fill fraction of the cross-section at solid fraction 0.62 [-]")
    ap.add_argument("--grains", type=int, default=None,
                    help="the DEM case's particle count in its slab of --depth (with --seg: small + large); "
                         "sets --fill to the fill holding their volume at 0.62 (drum40: 2136 -> 0.375)")
    ap.add_argument("--rpm", type=float, default=15.0, help="rotation speed [rev/min]")
    ap.add_argument("--d_p", type=float, default=2e-3, help="grain diameter (the small one with --seg) [m]")
    ap.add_argument("--seg", action="store_true", help="radial segregation of a bidisperse mixture")
    ap.add_argument("--large", type=float, default=4e-3, help="large grain diameter with --seg [m]")
    ap.add_argument("--depth", type=float, default=0.01, help="DEM slab depth the bins hold [m]")
    ap.add_argument("--bin", type=float, default=5e-3, help="bin side [m]")
    ap.add_argument("--random-floor", type=float, default=0.30, help="the DEM's random-mixture I (--seg)")
    ap.add_argument("--revs", type=float, default=None, help="revolutions (3; 4 with --seg)")
    ap.add_argument("--out", default=None, help="output folder (default out/)")
    a = ap.parse_args(argv)
    if a.grains is not None:
        a.fill = mass_fill(a.grains, a.diameter, a.depth, a.d_p, a.large if a.seg else None)
    cal = json.loads(CALIBRATION.read_text())
    params = jg.Params(**cal["params"]).replace(d_p=a.d_p)
    flow, period = frozen(a.diameter, a.fill, a.rpm, params, cal["numerical"])
    revs = a.revs or (4.0 if a.seg else 3.0)
    if not a.seg:
        t, index = mixing_curve(flow, period, params, a.d_p, a.depth, a.bin, revs)
        name = "M_aroundP"
    else:
        n_saves = int(round(revs * period / (TRACER_DT * PER_SAVE)))
        t = np.arange(n_saves + 1) * TRACER_DT * PER_SAVE
        rng, key = np.random.default_rng(0), jax.random.PRNGKey(0)
        # equal total volume: n_large = n_small (d / D_large)^3
        n_small = grains(flow, a.d_p, a.depth) // 2
        n_large = int(round(n_small * (a.d_p / a.large) ** 3))
        pts = tm.seed_bed(flow, n_small + n_large, rng)
        small = np.zeros(len(pts), bool)
        small[rng.permutation(len(pts))[:n_small]] = True
        vol = np.where(small, 1.0, (a.large / a.d_p) ** 3)
        diameter = np.where(small, a.d_p, a.large)  # D takes the local mean diameter
        traj = np.asarray(tm.run(pts, flow, key, TRACER_DT, PER_SAVE, n_saves, params.chi, diameter,
                                 params.l_seg, small, vol))
        floor = tm.random_mixture_index(tm.random_placements(flow, len(pts), rng), small, vol, a.bin)
        index = np.asarray(tm.floor_corrected(tm.hard_segregation_index(traj, small, vol, a.bin), floor,
                                              a.random_floor))
        name = "I"
    at = {f"{n:g}": float(np.interp(n * period, t, index)) for n in np.arange(1, revs + 0.5)}
    folder = Path(a.out or "out") / "predict"
    folder.mkdir(parents=True, exist_ok=True)
    plot.index_curves(folder / "curve.png", {f"{name}, jaxgran (calibrated)": (t / period, index)},
                      ylabel=f"{name}, {a.bin * 1e3:g} mm bins", xlabel="revolutions",
                      title=f"D = {a.diameter:g} m, fill {a.fill:g}, {a.rpm:g} rpm, d_p = {a.d_p * 1e3:g} mm")
    result = {"id": "predict_drum", "case": vars(a), "params": cal["params"], "index": name,
              "at_revolutions": at, "t_s": t.tolist(), "value": np.asarray(index).tolist()}
    (folder / "result.json").write_text(json.dumps(result))
    print(json.dumps({k: v for k, v in result.items() if k not in ("t_s", "value")}))


if __name__ == "__main__":
    main()
