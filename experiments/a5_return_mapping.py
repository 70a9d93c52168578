"""A5: the Mohr-Coulomb and Drucker-Prager return mapping over random trial stresses.

Shows, for seeded random 3D trial stresses (random principal values about a random mean, random
frames; 1e5 per case, 1e4 with --quick) and several (phi, psi, c, sigma_t): every returned state
is admissible and the plastic ones lie on the surface, max |F| / max(|p|, c) ~ 1e-15 (F the
shear yield function, p the mean stress); stresses beyond the cut-off sigma_t return to
s1 = sigma_t; elastic states come back bitwise unchanged; phi = 0 is Tresca (s1 - s3 = 2c); the
share of states per return region (main plane, the two edges, cut-off facets, apex); gradients
of the returned stresses w.r.t. the trial stresses and (phi, psi, c) are finite for every state;
returns per second of the jitted batch on this machine.

Figures: pi_plane.png, the deviatoric plane at a fixed mean stress with psi = 0 (so the return
keeps the mean stress): trial and returned states on the Mohr-Coulomb hexagon and the
Drucker-Prager circle; p_q.png, returned states of a cut-off case in the (p, q) plane, coloured
by region, with the compression and extension meridians and the cut-off lines.

Run:  python experiments/a5_return_mapping.py [--quick] [--out DIR]
Writes DIR/a5/result.json, pi_plane.png, p_q.png and return_mapping.h5.
"""

from __future__ import annotations

import time

import h5py
import jax
import jax.numpy as jnp
import numpy as np
from common import log, start
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jaxgran.mechanics import material as mat
from jaxgran.mechanics.principal import from_tensor

E, NU = 1e6, 0.3  # [Pa], [-]
K, G = mat.elastic_moduli(E, NU)
SCALE = 2e4  # spread of the random principal stresses [Pa]
REGIONS = ("elastic", "plane", "edge s1=s2", "edge s2=s3", "cut-off", "plane+cut-off", "cut-off edge",
           "corner s1=s2", "corner s2=s3", "apex s1=s2=s3")
# (label, yield surface, phi [deg], psi [deg], c [Pa], sigma_t as a fraction of the apex or None)
CASES = (
    ("MC phi30 psi30 c0", "mohr_coulomb", 30.0, 30.0, 0.0, None),
    ("MC phi30 psi0 c1e3", "mohr_coulomb", 30.0, 0.0, 1e3, None),
    ("MC phi20 psi5 c1e4", "mohr_coulomb", 20.0, 5.0, 1e4, None),
    ("MC phi30 psi10 c1e4 st0.3", "mohr_coulomb", 30.0, 10.0, 1e4, 0.3),
    ("MC phi0 (Tresca) c1e4", "mohr_coulomb", 0.0, 0.0, 1e4, None),
    ("DP phi30 psi30 c0", "drucker_prager", 30.0, 30.0, 0.0, None),
    ("DP phi30 psi0 c1e3", "drucker_prager", 30.0, 0.0, 1e3, None),
    ("DP phi20 psi5 c1e4", "drucker_prager", 20.0, 5.0, 1e4, None),
)
ret = jax.jit(mat.return_mapping, static_argnames="yield_surface")


def apex(phi, c):
    """c cot(phi) [Pa] (infinite for phi = 0 with c > 0; the package caps it, see tension_cutoff)."""
    return float(mat.tension_cutoff(phi, c))


def random_trials(rng, size, mean=None):
    """Principal values (size, 3) [Pa] in random order and random frames Q (size, 3, 3); the mean
    stress is random (about -SCALE/2) unless ``mean`` [Pa] fixes it."""
    p = rng.normal(size=(size, 3)) * SCALE
    if mean is None:
        p += rng.normal(size=(size, 1)) * SCALE - 0.5 * SCALE
    else:
        p += mean - p.mean(-1, keepdims=True)
    Q = np.linalg.qr(rng.normal(size=(size, 3, 3)))[0]
    return p, Q


def stored(p, Q):
    """Stored 3D stress (xx, yy, zz, xy, xz, yz) with principal values p along the columns of Q."""
    return np.asarray(from_tensor(jnp.asarray(np.einsum("...ik,...k,...jk->...ij", Q, p, Q)), 6))


def tensor(s):
    """(..., 3, 3) tensors of stored 3D stresses s (..., 6)."""
    t = np.zeros(s.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        t[..., i, j] = t[..., j, i] = s[..., k]
    return t


def in_frame(s, Q):
    """Diagonal of Q^T s Q: principal values of a coaxial stress s in the trial's labelling."""
    return np.einsum("...ki,...kl,...li->...i", Q, tensor(s), Q)


def shear_F(sig, surface, phi, psi, c):
    """Shear yield function [Pa] of principal values sig (..., 3) (either order)."""
    if surface == "drucker_prager":
        eta, _, xi = (float(x) for x in mat.drucker_prager_parameters(phi, psi))
        p = sig.mean(-1)
        q = np.sqrt(0.5 * np.sum((sig - p[..., None]) ** 2, -1))
        return q + eta * p - xi * c
    s1, s3 = sig.max(-1), sig.min(-1)
    sf, cf = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(phi))
    return (s1 - s3) + (s1 + s3) * sf - 2 * c * cf


def run_case(rng, size, surface, phi, psi, c, st_frac):
    """Return ``size`` random trials; the A5 measures of the case and its arrays."""
    p, Q = random_trials(rng, size)
    trial = stored(p, Q)
    st = None if st_frac is None else st_frac * apex(phi, c)
    args = (jnp.asarray(trial), K, G, phi, psi, c, st)
    t0 = time.perf_counter()  # the first call compiles (once per surface and form of sigma_t)
    jax.block_until_ready(ret(*args, yield_surface=surface))
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(ret(*args, yield_surface=surface))
    run_s = time.perf_counter() - t0
    new, region = np.asarray(out.stress), np.asarray(out.region)
    sig = np.linalg.eigvalsh(tensor(new))  # ascending
    scale = np.maximum(np.abs(sig.mean(-1)), c)
    floor = 1e-6 * np.abs(p).max(-1)  # the cohesionless apex has p = c = 0
    F = shear_F(sig, surface, phi, psi, c) / np.maximum(scale, floor)
    elastic = region == mat.ELASTIC
    cut = np.isin(region, [mat.TENSION, mat.TENSION_EDGE]) | ((region == mat.APEX) & (st is not None))
    on_shear = ~elastic & ~cut
    # the tension cut-off: s1 <= min(sigma_t, apex) for all, = for the cut-off returns
    st_eff = apex(phi, c) if st is None else min(st, apex(phi, c))
    over = (sig[:, 2] - st_eff) / np.maximum(scale, floor)
    res = {
        "surface": surface, "phi": phi, "psi": psi, "c": c, "sigma_t": st, "n": size,
        "max_F_rel_plastic": float(np.abs(F[on_shear]).max()) if on_shear.any() else 0.0,
        "max_F_rel_all": float(F.max()),
        "max_elastic_change": float(np.abs(new[elastic] - trial[elastic]).max()) if elastic.any() else 0.0,
        "region_fraction": {REGIONS[k]: float(np.mean(region == k)) for k in np.unique(region)},
        "first_call_s": first_s, "returns_per_s": size / run_s,
    }
    if surface == "mohr_coulomb" and phi > 0:  # phi = 0: no finite apex, no cut-off to check
        res["max_s1_over_cutoff_rel"] = float(over.max())
        res["max_cutoff_miss_rel"] = float(np.abs(over[cut]).max()) if cut.any() else 0.0
    if phi == 0.0:
        res["tresca_max_rel_error"] = float(np.abs((sig[~elastic, 2] - sig[~elastic, 0]) / (2 * c) - 1).max())
    res["grad_finite"] = gradients_finite(trial, surface, phi, psi, c, st)
    return res, {"trial_principal": p, "returned_principal": in_frame(new, Q), "region": region, "F_rel": F}


def _total(s, m, st, surface):
    return jnp.sum(mat.return_mapping(s, K, G, m[0], m[1], m[2], st, yield_surface=surface).stress)


_grad = jax.jit(jax.grad(_total, (0, 1)), static_argnums=3)


def gradients_finite(trial, surface, phi, psi, c, st):
    """Whether d(sum of returned stresses)/d(trial, phi, psi, c) is finite for every state (the
    states are independent, so the trial gradient is each state's own row sum)."""
    g_s, g_m = _grad(jnp.asarray(trial), jnp.array([phi, psi, c]), st, surface)
    return bool(np.all(np.isfinite(np.asarray(g_s))) and np.all(np.isfinite(np.asarray(g_m))))


PI_AXES = np.array([[2.0, -1.0, -1.0], [0.0, 1.0, -1.0]]) / np.sqrt([[6.0], [2.0]])


def surface_in_pi_plane(surface, phi, psi, c, mean, n=721):
    """The yield locus at mean stress ``mean`` [Pa] in pi-plane coordinates (2, n): radius along
    each deviatoric direction from F linear in the radius."""
    a = np.linspace(0, 2 * np.pi, n)
    d = np.cos(a)[:, None] * PI_AXES[0] + np.sin(a)[:, None] * PI_AXES[1]  # unit deviators (n, 3)
    f0 = shear_F(np.full((1, 3), mean), surface, phi, psi, c)
    f1 = shear_F(mean + d, surface, phi, psi, c) - f0  # F(mean + r d) = f0 + r f1
    r = -f0 / f1
    return r * np.cos(a), r * np.sin(a)


def pi_plane_figure(path, rng, size, shown=4000):
    """Trials at a fixed mean stress returned with psi = 0 (no plastic volume change); ``shown``
    of them drawn."""
    mean, phi, c = -2e4, 30.0, 2e3
    p, Q = random_trials(rng, size, mean)
    trial = stored(p, Q)
    fig = Figure(figsize=(10, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    out = {}
    for ax, surface in zip(fig.subplots(1, 2), mat.SURFACES):
        res = ret(jnp.asarray(trial), K, G, phi, 0.0, c, yield_surface=surface)
        back = in_frame(np.asarray(res.stress), Q)
        out[surface] = float(np.abs(back.mean(-1) - mean).max())
        plastic = np.asarray(res.region)[:shown] != mat.ELASTIC
        for pts, style in ((p[:shown], dict(s=2, c="0.8", label="trial")),
                           (back[:shown][plastic], dict(s=2, c="C3", label="returned (plastic)"))):
            xy = pts @ PI_AXES.T
            ax.scatter(xy[:, 0], xy[:, 1], rasterized=True, **style)
        x, y = surface_in_pi_plane(surface, phi, 0.0, c, mean)
        ax.plot(x, y, "k-", lw=1, label="yield surface")
        ax.set_aspect("equal")
        lim = 2.5 * SCALE
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_title(f"{surface}, phi = {phi:g}, psi = 0, c = {c:g} Pa, p = {mean:g} Pa", fontsize=9)
        ax.set_xlabel("(2 s1 - s2 - s3) / sqrt 6 [Pa]")
        ax.set_ylabel("(s2 - s3) / sqrt 2 [Pa]")
        ax.legend(fontsize=8, markerscale=4, loc="upper right")
    fig.savefig(path, dpi=120)
    return out


def p_q_figure(path, data, phi, c, st):
    """Returned states of a cut-off case in the (p, q) plane, q = sqrt(3 J2)."""
    sig = data["returned_principal"]
    p = sig.mean(-1)
    q = np.sqrt(1.5 * np.sum((sig - p[:, None]) ** 2, -1))
    sf, cf = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(phi))
    fig = Figure(figsize=(8.0, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for k in np.unique(data["region"]):
        sel = data["region"] == k
        ax.scatter(p[sel], q[sel], s=2, label=REGIONS[k], rasterized=True)
    pp = np.linspace(p.min(), st, 400)
    # on the meridians s1 = p + q/3 (s1 = s2) and p + 2q/3 (s2 = s3); the cut-off caps s1 at sigma_t
    ax.plot(pp, np.minimum(6 * (c * cf - pp * sf) / (3 - sf), 3 * (st - pp)), "k-", lw=1,
            label="surface, s1 = s2 meridian")
    ax.plot(pp, np.minimum(6 * (c * cf - pp * sf) / (3 + sf), 1.5 * (st - pp)), "k--", lw=1,
            label="surface, s2 = s3 meridian")
    ax.set_ylim(0, 1.1 * q.max())
    ax.set_xlabel("p = tr(sigma) / 3 [Pa] (tension positive)")
    ax.set_ylabel("q = sqrt(3 J2) [Pa]")
    ax.set_title(f"returned states, MC phi = {phi:g}, c = {c:g} Pa, sigma_t = {st:.0f} Pa", fontsize=9)
    ax.legend(fontsize=7, markerscale=4, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, dpi=120)


def main():
    exp = start(__file__, __doc__)
    size = 10_000 if exp.quick else 100_000
    rng = np.random.default_rng(2024)
    results = {}
    with h5py.File(exp.path("return_mapping.h5"), "w") as h5:
        h5.attrs["E"], h5.attrs["nu"] = E, NU
        for label, *case in CASES:
            t0 = time.perf_counter()
            results[label], data = run_case(rng, size, *case)
            log(f"[a5] {label}: {time.perf_counter() - t0:.1f} s")
            exp.runs.append({"run": label, "states": size, "wall_s": round(time.perf_counter() - t0, 2)})
            group = h5.create_group(label)
            for key in ("phi", "psi", "c"):
                group.attrs[key] = results[label][key]
            st = results[label]["sigma_t"]
            group.attrs["sigma_t"] = np.inf if st is None else st
            group.attrs["surface"] = case[0]
            for key, value in data.items():
                group.create_dataset(key, data=value, compression="gzip")
            if label == CASES[3][0]:
                p_q_figure(exp.path("p_q.png"), data, case[1], case[3], results[label]["sigma_t"])
    mean_drift = pi_plane_figure(exp.path("pi_plane.png"), rng, size)
    print("max |F| / max(|p|, c) of the plastic returns on the shear surface; max F / max(|p|, c) of all"
          " (admissibility); max (s1 - cut-off) / max(|p|, c); max |change| of the elastic states [Pa]")
    print(f"{'case':28s} {'|F| plastic':>11s} {'F all':>9s} {'s1-st':>9s} {'elastic':>7s} {'grad':>5s} "
          f"{'returns/s':>9s}  regions")
    for label, r in results.items():
        regions = ", ".join(f"{k} {v:.3f}" for k, v in r["region_fraction"].items())
        over = r.get("max_s1_over_cutoff_rel")
        over = "-" if over is None else f"{over:.1e}"
        print(f"{label:28s} {r['max_F_rel_plastic']:11.1e} {r['max_F_rel_all']:9.1e} {over:>9s} "
              f"{r['max_elastic_change']:7.1e} {str(r['grad_finite']):>5s} {r['returns_per_s']:9.2e}  "
              f"{regions}")
    tresca = results[CASES[4][0]]["tresca_max_rel_error"]
    print(f"Tresca (phi = 0): max |(s1 - s3) / 2c - 1| = {tresca:.1e}; pi-plane, psi = 0: mean stress "
          f"kept to {max(mean_drift.values()):.1e} Pa")
    worst = max(r["max_F_rel_plastic"] for r in results.values())
    exp.finish({"E": E, "nu": NU, "states_per_case": size, "cases": results,
                "max_F_rel_plastic": worst,
                "max_elastic_change": max(r["max_elastic_change"] for r in results.values()),
                "all_gradients_finite": all(r["grad_finite"] for r in results.values()),
                "tresca_max_rel_error": tresca, "pi_plane_mean_drift_Pa": mean_drift})


if __name__ == "__main__":
    main()
