"""C1d: chi (and l_seg) fitted to the DEM with concentration carried by random-walk tracers on
the computed drum flow, sampled as the DEM's particles are.

Why tracers: at dx = 3.5 mm the Eulerian remap of a colour field with chi = 0 already mixes
faster than the DEM (its numerical diffusion), so a chi fitted through it measures the scheme.
Tracers (jaxgran.transport.tracer_mixing) have no numerical diffusion; binned on the DEM's 5 mm
bins with the DEM's particle density they carry its finite-sample variance.

Set-up: jg.scenes.drum (D = 0.07 m, 15 rpm, wall friction mu = 0.3, rho = 930, d_p = 2 mm;
filled with each DEM case's mass at that density, ``common.dem_fill``: 0.375 for drum40, 0.395
for seg40, whose 40 % chords hold looser packings than 0.62) with the flow material of
``--material-file`` (default ``mu_i_drum40.json``: mu(I)
with mu_s and I_0 fitted to drum40's flow by b1c_calibrate_mu_i.py, mu_2 Jop et al.'s, at the
converged setting of b1_convergence.py, dx = d_p = 2 mm, E = 1e5 Pa; ``mu_i_glass_beads.json``
is Jop et al.'s beads unfitted), one revolution to steady rolling, the flow frozen as its
mean over the next half revolution (velocity, shear rate of the mean velocity, evf). Tracers:
uniform over the bed (evf >= 1/2), as many as the DEM has particles (2136 for drum40;
2317 small + 273 large for seg40; one flow per case), tracer step 0.01 s (RK4 advection +
random walk), saves every 0.05 s (the DEM's dumps).

(a) drum40, coloured x < 0: M around P on hard 5 mm bins (the DEM's definition) for chi = 0 (the
flow's own stretching: the floor) and a chi scan. (b) chi fitted to the DEM's M_aroundP_5mm over 3
revolutions: optax Adam on log chi with the slope from central differences of step 0.1 (the
same noise at every chi: common random numbers; ``adam_smoothed`` says why not jax.jvp) of
the mean squared error of the hard-binned M, the DEM's own definition (a derivative-free
slope needs no smooth proxy). The fit is the iterate of lowest loss, reported with its RMSE
and with the forward-mode (pathwise) slope there of the soft-binned loss (bin edges ramped
over 1 mm, so M is continuous in the positions; it approaches the hard bins as the ramp
narrows) against its central differences (``slope_check``). (c) seg40: a random bidisperse
mixture of 2 and 4 mm grains (volumes 1 : 8) on its own frozen flow, chi fixed at (b)'s value,
D = chi gamma_dot dbar^2 with dbar the local volume-weighted mean diameter (Fan et al. 2014;
``tracer_mixing.mixture_diameter``: 3 mm in the random mixture, 1.5x drum40's grain), l_seg
fitted the same way to the DEM's I_5mm over 4 revolutions (I as seg40's postproc: small volume fraction per
bin, cbar the mean over bins). Like with like: a random mixture of point tracers gives I = 0.37
on these bins against the DEM's 0.30 (packed spheres have sub-Poisson counts per bin); sampling
noise adds in variance, so the tracers' I is corrected to sqrt(I^2 - (I_r^2 - I_r,DEM^2))
(``tracer_mixing.floor_corrected``) with I_r^2 their expected random-mixture I^2 (the mean over
64 random placements on the bed, ``random_mixture_index``; the one seeded placement scatters)
and I_r,DEM the DEM's first value (docs/theory.md section 9).

Measured (full run, 2 cores beside one other job, 16 min; the README's table; the default
material, van Leer fields): floor M = 0.15 / 0.36 / 0.47 at 1 / 2 / 3 rev (DEM 0.24 / 0.51 /
0.64), the flow's own stretching of the colours; chi = 0.0219, RMSE 0.027; l_seg = 0.457 mm,
RMSE 0.045 (the
hard-bin loss scatters by about 10 % between neighbouring iterates: the fit is the lowest of a
noisy, flat-bottomed loss). The scan brackets the minimum, Adam refines it.

Run:  python experiments/c1d_tracer_fit.py [--quick] [--out DIR] [--material-file FILE]
(FILE: default mu_i_drum40.json, b1c_calibrate_mu_i.py's calibrated.json; or mu_i_glass_beads.json,
nonlocal_glass_beads.json)
Writes DIR/c1d/result.json, flow.h5 (the mechanics run), tracers.h5 (index curves),
scan.png (M vs t for the chi scan), loss_chi.png (loss vs log10 chi, scan and Adam path),
fit.png (fitted vs DEM), seg.png / loss_lseg.png (seg40), seg_core.png (seg40's binned small
fraction at t = 0 and after 4 revolutions of the fit: the segregated core; the DEM data hold
no particle positions to draw beside it, only I(t) and the mean velocity).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import optax
from common import PRECISION, dem_csv, dem_fill, log, start

import jaxgran as jg
from jaxgran.analysis.tracers import binned_mixing_index
from jaxgran.io import plot
from jaxgran.mechanics.lagrangian import stable_dt
from jaxgran.transport import tracer_mixing as tm

MATERIAL_FILE = Path(__file__).resolve().parent / "mu_i_drum40.json"
PERIOD = 4.0  # [s] at 15 rpm
RADIUS = 0.035  # [m]
PARAMS = jg.Params(phi=25.0, rpm=15.0, E=1e5, mu=0.3, rho=930.0, d_p=2e-3)
N_DRUM40, N_SMALL, N_LARGE = 2136, 2317, 273
DEM_SEG40_DIAMETERS = (2e-3, 4e-3)  # [m], ../shared/dem/seg40/params.json
DT, PER_SAVE = 0.01, 5  # tracer step [s]; steps per save (0.05 s)
H, EDGE = 5e-3, 1e-3  # DEM bins [m]; soft-bin edge ramp [m]
CHI_SCAN = (0.0, 0.05, 0.1, 0.2, 0.4, 0.8)
SLOPE_STEP = 0.1  # central-difference step of the fits' slopes, in log chi / log l_seg
LSEG_SCAN = (0.0, 3e-5, 1e-4, 2e-4, 3e-4, 4.5e-4, 6.5e-4, 1e-3, 3e-3)


def flow_run(exp, dx, params, material, case):
    """The frozen mean flow of the drum filled with DEM ``case``'s mass (``common.dem_fill``)."""
    params = params.replace(fill=dem_fill(case))
    dt = 0.9 * float(stable_dt(params.E, params.nu, params.rho, dx, 0.5))
    scene = jg.scenes.drum(dx=dx, effects=("mechanics", "convection"), dt=dt, precision=PRECISION,
                           material=material)
    traj = exp.simulate(f"flow {case}", scene, params, 1.5 * PERIOD, 0.05, h5=f"flow_{case}.h5")
    return tm.frozen_flow(traj, 0.5 * PERIOD, radius=RADIUS)


def flow_settings(exp):
    """(dx [m], Params, material, numerical settings for the calibration file, origin): the
    flow material of ``--material-file`` (default ``mu_i_drum40.json``, the ``calibrated.json``
    of b1c_calibrate_mu_i.py: mu(I) fitted to drum40's flow at dx = d_p = 2 mm, E = 1e5 Pa,
    b1_convergence's converged setting) at its dx and E (5 mm with --quick)."""
    m = json.loads(Path(exp.args.material_file).read_text())
    params = PARAMS.replace(E=m["E_Pa"], mu_s=m["mu_s"], mu_2=m["mu_2"], I_0=m["I_0"],
                            **({"A_nl": m["A_nl"]} if "A_nl" in m else {}))
    dx = 5e-3 if exp.quick else m["dx_m"]
    numerical = {"material": m["material"], "dx_per_d_p": m["dx_m"] / params.d_p}
    return dx, params, m["material"], numerical, m["origin"]


def at_rev(t, y, revs):
    return {str(n): float(np.interp(n * PERIOD, t, y)) for n in revs}


def rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def adam_smoothed(loss, x0: float, steps: int, lr: float, h: float = SLOPE_STEP):
    """Adam on a scalar x (a log parameter) with the slope of ``loss`` (a float function of x)
    from central differences of step ``h`` (the same noise at every x: common random numbers),
    the step halving every 8 iterations (a constant step circles the minimum of this noisy,
    flat-bottomed loss). So the loss needs no derivative: it is the DEM's own hard-bin index.

    Why not jax.jvp: for one draw of the noise the loss is rough on small scales (bin
    selections and mirrorings that flip with the parameter, and tangents of single tracers that
    grow over a revolution), so the pathwise slope of 3 revolutions is not the loss's (on
    drum40's soft-bin loss at the fit: -5.9e-5 against central differences of 2.0e-3 / 3.0e-3
    with h = 0.1 / 0.03; seg40's 4.4 against 0.011 / 0.010, ``slope_check``); on the scale
    ``h`` it is smooth. Returns the history and ``x_best``, the iterate of lowest loss (the fit)."""
    opt = optax.adam(optax.exponential_decay(lr, 8, 0.5))
    x = jnp.asarray(x0, jnp.float64)
    state = opt.init(x)
    xs, losses, slopes = [], [], []
    t = time.perf_counter()
    for _ in range(steps):
        g = jnp.asarray((loss(x + h) - loss(x - h)) / (2 * h), jnp.float64)
        xs.append(float(x))
        losses.append(float(loss(x)))
        slopes.append(float(g))
        update, state = opt.update(g, state)
        x = optax.apply_updates(x, update)
    best = int(np.argmin(losses))
    return {"x": xs, "loss": losses, "slope": slopes, "x_final": float(x), "x_best": xs[best],
            "wall_s": time.perf_counter() - t}


def slope_check(loss, x: float, steps=(SLOPE_STEP, 0.03)) -> dict:
    """The forward-mode (pathwise) slope of ``loss`` at ``x`` against central differences with
    each step in ``steps`` (the same noise: common random numbers): what jax.jvp would give
    Adam, against the smoothed slope it follows."""
    v = jax.jit(loss)
    ad = float(jax.jit(lambda y: jax.jvp(loss, (y,), (jnp.ones_like(y),))[1])(jnp.asarray(x)))
    fd = {f"{h:g}": (float(v(x + h)) - float(v(x - h))) / (2 * h) for h in steps}
    return {"at": x, "ad": ad, "fd": fd}


def drum40(exp, flow, n_saves, fit_steps):
    dem = dem_csv("drum40/drum40_mixing_extra.csv")
    n = int(round(N_DRUM40 * tm.bed_area(flow) / (dem_fill("drum40") * np.pi * RADIUS**2)))
    pts = jnp.asarray(tm.seed_bed(flow, n, np.random.default_rng(0)))
    red = np.asarray(pts[:, 0] < 0)
    key = jax.random.PRNGKey(0)
    t = np.arange(n_saves + 1) * DT * PER_SAVE
    M_dem = np.interp(t, dem["t_since_colour_s"], dem["M_aroundP_5mm"])
    revs = [r for r in (1, 2, 3) if r * PERIOD <= t[-1] + 1e-9]
    traj_of = jax.jit(lambda chi: tm.run(pts, flow, key, DT, PER_SAVE, n_saves, chi, PARAMS.d_p))

    def soft_M(chi):
        return tm.soft_mixing_index(traj_of(chi), red, H, EDGE)

    scan, curves = {}, {}
    for chi in CHI_SCAN:
        traj = traj_of(chi)
        M_hard = binned_mixing_index(np.asarray(traj), red, H)
        M_soft = np.asarray(tm.soft_mixing_index(traj, red, H, EDGE))
        scan[f"{chi:g}"] = {"M_hard_at_rev": at_rev(t, M_hard, revs), "rmse_hard": rmse(M_hard, M_dem),
                            "loss_soft": float(np.mean((M_soft - M_dem) ** 2)),
                            "in_bed_end": float(np.mean(np.asarray(tm.inside_bed(flow, traj[-1]))))}
        curves[f"chi = {chi:g}"] = (t / PERIOD, M_hard)
        row = scan[f"{chi:g}"]
        log(f"[c1d] chi {chi:g}: M hard {row['M_hard_at_rev']}, RMSE {row['rmse_hard']:.4f}")

    def loss(log_chi):  # the fit's: hard bins, as the DEM's M
        M = binned_mixing_index(np.asarray(traj_of(jnp.exp(log_chi))), red, H)
        return float(np.mean((M - M_dem) ** 2))

    def soft_loss(log_chi):  # differentiable, for slope_check only
        return jnp.mean((soft_M(jnp.exp(log_chi)) - M_dem) ** 2)

    # start from the best scanned chi (the scan brackets the minimum; Adam refines it)
    best = min((c for c in CHI_SCAN if c > 0), key=lambda c: scan[f"{c:g}"]["rmse_hard"])
    hist = adam_smoothed(loss, np.log(best), fit_steps, 0.1)
    chi_fit = float(np.exp(hist["x_best"]))
    check = slope_check(soft_loss, np.log(chi_fit))
    log(f"[c1d] d loss / d log chi at the fit: forward mode {check['ad']:.4g}, central {check['fd']}")
    M_fit = binned_mixing_index(np.asarray(traj_of(chi_fit)), red, H)
    fit = {"chi": chi_fit, "rmse_hard": rmse(M_fit, M_dem),
           "rmse_soft": float(np.sqrt(soft_loss(jnp.log(chi_fit)))), "iterations": fit_steps,
           "slope_check": check,
           "wall_s": hist["wall_s"], "M_hard_at_rev": at_rev(t, M_fit, revs),
           "chi_history": np.exp(hist["x"]), "loss_history": hist["loss"], "slope_history": hist["slope"]}
    log(f"[c1d] chi fit {chi_fit:.4g}, RMSE hard {fit['rmse_hard']:.4f}, {hist['wall_s']:.1f} s")

    plot.index_curves(exp.path("scan.png"), curves, ylabel="M around P, 5 mm bins (tracers, hard bins)",
                      xlabel="revolutions after colouring",
                      reference=("DEM drum40", dem["revolutions"], dem["M_aroundP_5mm"]),
                      title="C1d: tracer M for a chi scan (chi = 0: the floor)")
    chis = np.array([c for c in CHI_SCAN if c > 0])
    plot.profile(exp.path("loss_chi.png"), None,
                 {"scan (soft-bin loss)": (np.log10(chis), [scan[f"{c:g}"]["loss_soft"] for c in chis]),
                  "scan (hard-bin MSE)": (np.log10(chis), [scan[f"{c:g}"]["rmse_hard"] ** 2 for c in chis]),
                  "Adam path (hard bins)": (np.log10(fit["chi_history"]), hist["loss"])},
                 xlabel="log10 chi", ylabel="mean squared error of M vs DEM",
                 title="C1d: loss vs chi, and the Adam path")
    plot.index_curves(exp.path("fit.png"),
                      {f"tracers, chi = {chi_fit:.3g} (fit)": (t / PERIOD, M_fit),
                       "tracers, chi = 0 (floor)": curves["chi = 0"]},
                      ylabel="M around P, 5 mm bins", xlabel="revolutions after colouring",
                      reference=("DEM drum40", dem["revolutions"], dem["M_aroundP_5mm"]),
                      title="C1d: fitted tracer M vs DEM drum40")
    dem_rev = at_rev(dem["t_since_colour_s"], dem["M_aroundP_5mm"], revs)
    return {"n_tracers": n, "dem_M_at_rev": dem_rev, "scan": scan, "fit": fit}, (t, M_fit, M_dem)


def bin_fractions(pts, small, volume, bins):
    """(small volume fraction, 1 where counted) per DEM bin of ``bins`` (a Grid of the 5 mm bins,
    edges on multiples of h), bins of >= 3 tracers counted, as seg40's postproc."""
    ij = np.floor((np.asarray(pts) - np.asarray(bins.origin)) / bins.dx).astype(int)
    flat = np.ravel_multi_index(tuple(np.clip(ij, 0, np.asarray(bins.shape) - 1).T), bins.shape)
    size = int(np.prod(bins.shape))
    count = np.bincount(flat, minlength=size)
    vt = np.bincount(flat, weights=volume, minlength=size)
    vs = np.bincount(flat, weights=volume * small, minlength=size)
    ok = count >= 3
    c = np.where(ok, vs / np.where(ok, vt, 1.0), 0.0)
    return c.reshape(bins.shape), ok.astype(float).reshape(bins.shape)


def seg40(exp, flow, chi, n_saves, fit_steps):
    dem = dem_csv("seg40/seg40_segregation.csv")
    scale = tm.bed_area(flow) / (dem_fill("seg40") * np.pi * RADIUS**2)
    ns, nl = int(round(N_SMALL * scale)), int(round(N_LARGE * scale))
    pts = jnp.asarray(tm.seed_bed(flow, ns + nl, np.random.default_rng(1)))
    small = np.zeros(ns + nl, bool)
    small[np.random.default_rng(2).permutation(ns + nl)[:ns]] = True
    d_small, d_large = DEM_SEG40_DIAMETERS
    vol = np.where(small, 1.0, (d_large / d_small) ** 3)
    small_j, vol_j = jnp.asarray(small), jnp.asarray(vol)
    diameter = jnp.where(small_j, d_small, d_large)  # D takes the local mean diameter
    key = jax.random.PRNGKey(1)
    t = np.arange(n_saves + 1) * DT * PER_SAVE
    I_dem = np.interp(t, dem["t_s"], dem["I_5mm"])
    revs = [r for r in (1, 2, 3, 4) if r * PERIOD <= t[-1] + 1e-9]
    traj_of = jax.jit(lambda l_seg: tm.run(pts, flow, key, DT, PER_SAVE, n_saves, chi, diameter,
                                            l_seg, small_j, vol_j))
    # like with like: point tracers placed at random fluctuate more per bin than packed spheres,
    # and sampling noise adds in variance, so the tracers' expected random-mixture I^2 (over
    # tm.RANDOM_DRAWS placements, not the one seeded: one placement scatters) is replaced by
    # the DEM's (its t0 value, the only random state it has): tm.floor_corrected
    placements = tm.random_placements(flow, ns + nl, np.random.default_rng(3))
    floor = tm.random_mixture_index(placements, small, vol, H)
    per_draw = tm.hard_segregation_index(placements, small, vol, H)
    floor_soft = float(jnp.sqrt(jnp.mean(
        tm.soft_segregation_index(jnp.asarray(placements), small_j, vol_j, H, EDGE) ** 2)))
    floor_dem = float(dem["I_5mm"][0])
    I_seeded = float(tm.hard_segregation_index(np.asarray(pts)[None], small, vol, H)[0])

    def corrected(index):
        return np.asarray(tm.floor_corrected(index, floor, floor_dem))

    def soft_corrected(traj):
        soft = tm.soft_segregation_index(traj, small_j, vol_j, H, EDGE)
        return tm.floor_corrected(soft, floor_soft, floor_dem)

    scan, curves = {}, {}
    for l_seg in LSEG_SCAN:
        traj = traj_of(l_seg)
        I_hard = corrected(tm.hard_segregation_index(np.asarray(traj), small, vol, H))
        I_soft = soft_corrected(traj)
        scan[f"{l_seg:g}"] = {"I_hard_at_rev": at_rev(t, I_hard, revs), "rmse_hard": rmse(I_hard, I_dem),
                              "loss_soft": float(np.mean((I_soft - I_dem) ** 2))}
        curves[f"l_seg = {l_seg * 1e3:g} mm"] = (t / PERIOD, I_hard)
        log(f"[c1d] l_seg {l_seg:g}: I {scan[f'{l_seg:g}']['I_hard_at_rev']}")

    def loss(log_l):  # the fit's: hard bins, as the DEM's I
        I_hard = corrected(tm.hard_segregation_index(np.asarray(traj_of(jnp.exp(log_l))), small, vol, H))
        return float(np.mean((I_hard - I_dem) ** 2))

    def soft_loss(log_l):  # differentiable, for slope_check only
        return jnp.mean((soft_corrected(traj_of(jnp.exp(log_l))) - I_dem) ** 2)

    best = min((v for v in LSEG_SCAN if v > 0), key=lambda v: scan[f"{v:g}"]["rmse_hard"])
    hist = adam_smoothed(loss, np.log(best), fit_steps, 0.1)
    l_fit = float(np.exp(hist["x_best"]))
    check = slope_check(soft_loss, np.log(l_fit))
    log(f"[c1d] d loss / d log l_seg at the fit: forward mode {check['ad']:.4g}, central {check['fd']}")
    traj_fit = np.asarray(traj_of(l_fit))
    I_fit = corrected(tm.hard_segregation_index(traj_fit, small, vol, H))
    curves[f"l_seg = {l_fit * 1e3:.3g} mm (fit)"] = (t / PERIOD, I_fit)
    bins = jg.Grid((int(round(2 * RADIUS / H)),) * 2, H, origin=(-RADIUS, -RADIUS))
    plot.concentration_maps(exp.path("seg_core.png"), bins,
                            {"t = 0: the random mixture": bin_fractions(traj_fit[0], small, vol, bins),
                             f"{t[-1] / PERIOD:g} rev, l_seg = {l_fit * 1e3:.3g} mm":
                                 bin_fractions(traj_fit[-1], small, vol, bins)},
                            clabel="small volume fraction per 5 mm bin [-]")
    plot.index_curves(exp.path("seg.png"), curves, ylabel="I, 5 mm bins (tracers, floor-corrected)",
                      xlabel="revolutions", reference=("DEM seg40", dem["revolutions"], dem["I_5mm"]),
                      title=f"C1d: seg40 tracers (chi = {chi:.3g})")
    ls = np.array([v for v in LSEG_SCAN if v > 0])
    plot.profile(exp.path("loss_lseg.png"), None,
                 {"scan (soft-bin loss)": (np.log10(ls), [scan[f"{v:g}"]["loss_soft"] for v in ls]),
                  "scan (hard-bin MSE)": (np.log10(ls), [scan[f"{v:g}"]["rmse_hard"] ** 2 for v in ls]),
                  "Adam path (hard bins)": (np.log10(np.exp(hist["x"])), hist["loss"])},
                 xlabel="log10 l_seg [m]", ylabel="mean squared error of I vs DEM",
                 title="C1d: seg40 loss vs l_seg")
    fit = {"l_seg_m": l_fit, "rmse_hard": rmse(I_fit, I_dem), "iterations": fit_steps, "slope_check": check,
           "wall_s": hist["wall_s"], "I_hard_at_rev": at_rev(t, I_fit, revs),
           "l_seg_history": np.exp(hist["x"]), "loss_history": hist["loss"]}
    path = np.sqrt(hist["loss"])
    log(f"[c1d] l_seg fit {l_fit:.3g} m, I {fit['I_hard_at_rev']}; RMSE along the Adam path "
        f"{path.min():.3f}-{path.max():.3f}")
    return {"n_small": ns, "n_large": nl, "chi": chi, "I_random_mixture": floor,
            "I_random_mixture_soft": floor_soft, "I_seeded_t0": I_seeded, "random_draws": tm.RANDOM_DRAWS,
            "random_spread": float(np.std(per_draw) / np.mean(per_draw)),
            "finite_sample_variance_excess": floor**2 - floor_dem**2,
            "dem_I_t0": float(dem["I_5mm"][0]), "dem_I_at_rev": at_rev(dem["t_s"], dem["I_5mm"], revs),
            "scan": scan, "fit": fit}, (t, I_fit, I_dem)


def main():
    def options(p):
        p.add_argument("--material-file", default=str(MATERIAL_FILE),
                       help="the flow material: mu_i_drum40.json (default; b1c's fit), "
                            "mu_i_glass_beads.json or nonlocal_glass_beads.json")
        p.add_argument("--no-install", action="store_true",
                       help="leave experiments/calibrated_params.json as it is (a comparison run)")

    exp = start(__file__, __doc__, options)
    quick = exp.quick
    dx, params, material, numerical, origin = flow_settings(exp)
    flow = flow_run(exp, dx, params, material, "drum40")
    res40, (t, M_fit, M_dem) = drum40(exp, flow, 80 if quick else 240, 4 if quick else 25)
    flow = flow_run(exp, dx, params, material, "seg40")
    res_seg, (ts, I_fit, I_dem) = seg40(exp, flow, res40["fit"]["chi"], 80 if quick else 320,
                                        3 if quick else 15)
    with h5py.File(exp.path("tracers.h5"), "w") as f:
        for name, arr in (("drum40/t", t), ("drum40/M_fit", M_fit), ("drum40/M_dem", M_dem),
                          ("seg40/t", ts), ("seg40/I_fit", I_fit), ("seg40/I_dem", I_dem)):
            f[name] = arr
    print(f"drum40: chi = 0 floor M at 1/2/3 rev {res40['scan']['0']['M_hard_at_rev']}, "
          f"DEM {res40['dem_M_at_rev']}")
    print(f"drum40: chi fit {res40['fit']['chi']:.4g}, RMSE {res40['fit']['rmse_hard']:.4f}, "
          f"M {res40['fit']['M_hard_at_rev']}")
    print(f"seg40: random-mixture I {res_seg['I_random_mixture']:.3f} over {tm.RANDOM_DRAWS} placements "
          f"(one scatters by {100 * res_seg['random_spread']:.1f} %; "
          f"the seeded one {res_seg['I_seeded_t0']:.3f}), "
          f"DEM t0 {res_seg['dem_I_t0']:.3f}; "
          f"l_seg fit {res_seg['fit']['l_seg_m']:.3g} m, I {res_seg['fit']['I_hard_at_rev']}, "
          f"DEM {res_seg['dem_I_at_rev']}")
    keys = ("phi", "mu", "rho", "nu", "psi", "cohesion") + (
        ("mu_s", "mu_2", "I_0", "rho_s", "d_p") if material in ("mu_i", "nonlocal") else ()) + (
        ("A_nl",) if material == "nonlocal" else ())
    solid = {k: params.to_dict()[k] for k in keys}
    calibration = {"params": {**solid, "chi": res40["fit"]["chi"], "l_seg": res_seg["fit"]["l_seg_m"]},
                   "fitted_on": f"drum40 (chi), seg40 (l_seg); {origin}",
                   "numerical": {**numerical, "E_Pa": params.E, "tracer_dt_s": DT}}
    (exp.dir / "calibrated_params.json").write_text(json.dumps(calibration, indent=1))
    if not (quick or exp.args.no_install):  # the file experiments/predict_drum.py predicts with
        target = Path(__file__).resolve().parent / "calibrated_params.json"
        target.write_text(json.dumps(calibration, indent=1))
    exp.finish({"dx": dx, "material": material, "params": params.to_dict(), "tracer_dt": DT, "bins_m": H,
                "soft_edge_m": EDGE, "drum40": res40, "seg40": res_seg})


if __name__ == "__main__":
    main()
