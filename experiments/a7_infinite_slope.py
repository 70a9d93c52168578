"""A7: a cohesionless Mohr-Coulomb layer on an infinite slope, static below the friction angle,
flowing above it.

Shows: a layer 0.05 m deep (20 cells), periodic along the slope, on a fixed base with a free top,
starts at rest under gravity tilted by theta. With associated flow (psi = phi) it stays static at
theta = phi - 3 deg and flows (the surface speed keeps growing) at phi + 3 deg, for phi = 20 and
30 deg. With psi = 0 the plane-strain layer can stand only up to the Davis (1968) angle
atan(sin phi cos psi / (1 - sin phi sin psi)) = atan(sin phi) (18.9 deg for phi = 20, 26.6 deg
for phi = 30), so phi - 3 = 27 deg flows for phi = 30; the full run adds the Davis angle +- 1.5 deg.
A flowing layer accelerates and, sheared, dilates: the ratio of the surface's normal to its
slope-parallel speed is printed next to tan(psi). With v_n = tan(psi) v_t at every height and
tau = sigma_n tan(phi_D) on the slope-parallel planes (phi_D the Davis angle, = phi for psi = phi)
the momentum balance of the layer gives the acceleration of its mass-averaged velocity
a = g (sin theta - cos theta tan phi_D) / (1 + tan phi_D tan psi), printed next to the one
measured over the last quarter of the run.

Run:  python experiments/a7_infinite_slope.py [--quick] [--out DIR]
Writes DIR/a7/result.json, speed.png, profile.png and infinite_slope.h5.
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

import jaxgran as jg
from jaxgran.core.grid import Grid
from jaxgran.mechanics import lagrangian

E, NU, RHO, G = 1e6, 0.3, 1500.0, 9.81  # [Pa], [-], [kg/m^3], [m/s^2]
DX, NZ = 2.5e-3, 20  # cell size [m], cells across the layer
STATIC_SPEED, FLOWING_SPEED = 1e-3, 1e-2  # [m/s] thresholds of the verdict
GRID = Grid((4, NZ), DX, periodic=(True, False))
DT = float(lagrangian.stable_dt(E, NU, RHO, DX, 0.5))


def davis(phi, psi):
    """The Davis (1968) angle atan(sin phi cos psi / (1 - sin phi sin psi)) [deg]."""
    sf, cg, sg = np.sin(np.deg2rad(phi)), np.cos(np.deg2rad(psi)), np.sin(np.deg2rad(psi))
    return float(np.degrees(np.arctan(sf * cg / (1 - sf * sg))))


def make_run(steps):
    """Jitted ``(params, gravity) -> (surface speed, mass-averaged speed, surface normal speed)
    per step [m/s], final nodal velocity``; one compilation serves every angle and material."""
    fixed = np.zeros(GRID.node_shape + (2,), bool)
    fixed[:, 0, :] = True
    evf = jnp.ones(GRID.shape)

    def run(params, gravity):
        mass = lagrangian.nodal_mass(evf, params.rho, GRID)[:-1]  # node 4 is node 0 (periodic)

        def body(s, _):
            s, _ = lagrangian.lagrangian_step(s, evf, GRID, DT, params, gravity, jnp.asarray(fixed),
                                        material="mohr_coulomb")
            vx = s.vel[:-1, :, 0]
            return s, (jnp.mean(vx[:, -1]), jnp.sum(mass * vx) / jnp.sum(mass), jnp.mean(s.vel[:-1, -1, 1]))

        rest = lagrangian.MechanicsState.at_rest(GRID, jnp.float64)
        final, out = jax.lax.scan(body, rest, None, length=steps)
        return *out, final.vel

    return jax.jit(run)


def verdict(speed):
    """"static" (final speed < 1e-3 m/s and below its value at a quarter of the run), "flowing"
    (> 1e-2 m/s and above 1.5 x its value at half the run: still accelerating) or "undecided"."""
    end = abs(speed[-1])
    if end < STATIC_SPEED and end < abs(speed[len(speed) // 4]):
        return "static"
    if end > FLOWING_SPEED and end > 1.5 * abs(speed[len(speed) // 2]):
        return "flowing"
    return "undecided"


def main():
    exp = start(__file__, __doc__)
    steps = 12000 if exp.quick else 24000
    cases = [(phi, psi, theta) for phi in (20.0, 30.0) for psi in (phi, 0.0) for theta in (phi - 3, phi + 3)]
    if not exp.quick:
        cases += [(phi, 0.0, round(davis(phi, 0.0) + d, 2)) for phi in (20.0, 30.0) for d in (-1.5, 1.5)]
    run = make_run(steps)
    t = DT * np.arange(1, steps + 1)
    results, series = {}, {}
    for phi, psi, theta in cases:
        params = jg.Params(E=E, nu=NU, rho=RHO, phi=phi, psi=psi, cohesion=0.0)
        th = np.deg2rad(theta)
        t0 = time.perf_counter()
        surface, mean, normal, vel = jax.block_until_ready(
            run(params, jnp.array([G * np.sin(th), -G * np.cos(th)])))
        label = f"phi={phi:g} psi={psi:g} theta={theta:g}"
        wall = time.perf_counter() - t0
        exp.runs.append({"run": label, "steps": steps, "wall_s": round(wall, 2)})
        log(f"[a7] {label}: {wall:.1f} s")
        surface, mean, normal = np.asarray(surface), np.asarray(mean), np.asarray(normal)
        limit = davis(phi, psi)
        got = verdict(surface)
        expected = "static" if theta < limit else "flowing"
        tan_d = np.tan(np.deg2rad(limit))
        rate = G * (np.sin(th) - np.cos(th) * tan_d) / (1 + tan_d * np.tan(np.deg2rad(psi)))
        last = slice(3 * steps // 4, None)
        accel = float(np.polyfit(t[last], mean[last], 1)[0])
        results[label] = {"phi": phi, "psi": psi, "theta": theta, "davis_angle": limit,
                          "surface_speed_end": float(surface[-1]), "mean_speed_end": float(mean[-1]),
                          "surface_normal_speed_end": float(normal[-1]),
                          "dilation_ratio_end": float(normal[-1] / surface[-1]) if got == "flowing" else None,
                          "verdict": got, "expected": expected, "agrees": got == expected,
                          "accel_last_quarter": accel, "accel_predicted": float(max(rate, 0.0))}
        series[label] = (surface, mean, np.asarray(vel[:-1, :, 0]).mean(0))

    z = GRID.axis_coords(1, "node")
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    for ax, psi_kind in zip(axes, ("psi = phi", "psi = 0")):
        shown = [(k, r) for k, r in results.items() if (r["psi"] == r["phi"]) == (psi_kind == "psi = phi")]
        for i, (label, r) in enumerate(shown):
            style = "-" if r["verdict"] == "flowing" else "--"
            ax.semilogy(t, np.abs(series[label][0]) + 1e-12, style, lw=1, color=f"C{i}",
                        label=f"phi {r['phi']:g}, theta {r['theta']:g} ({r['verdict']})")
        ax.axhline(STATIC_SPEED, color="0.6", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("|surface speed along the slope| [m/s]")
        ax.set_title(f"A7 infinite slope, {psi_kind}", fontsize=9)
        ax.legend(fontsize=7)
    fig.savefig(exp.path("speed.png"), dpi=120)

    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for i, label in enumerate(k for k, r in results.items() if r["verdict"] == "flowing"):
        r = results[label]
        ax.plot(series[label][2], z, "o-", ms=3, lw=1, color=f"C{i}",
                label=f"phi {r['phi']:g}, psi {r['psi']:g}, theta {r['theta']:g}")
    ax.set_xlabel(f"slope-parallel velocity at t = {t[-1]:.2f} s [m/s]")
    ax.set_ylabel("height above the base [m]")
    ax.set_title("A7 velocity profiles of the flowing layers", fontsize=9)
    ax.legend(fontsize=7)
    fig.savefig(exp.path("profile.png"), dpi=120)

    with h5py.File(exp.path("infinite_slope.h5"), "w") as h5:
        h5.attrs.update({"E": E, "nu": NU, "rho": RHO, "g": G, "dx": DX, "cells_deep": NZ, "dt": DT})
        h5["t"], h5["z_nodes"] = t, z
        for label, (surface, mean, profile) in series.items():
            g = h5.create_group(label)
            g.attrs.update({k: v for k, v in results[label].items() if isinstance(v, float)})
            g.attrs["verdict"] = results[label]["verdict"]
            g["surface_speed"], g["mean_speed"], g["profile_end"] = surface, mean, profile

    print(f"{'phi':>4s} {'psi':>4s} {'theta':>6s} {'Davis':>6s} {'v_surf end':>10s} {'verdict':>9s} "
          f"{'expected':>9s} {'a mean':>7s} {'a pred':>7s} {'v_n/v_t':>7s} {'tan psi':>7s}")
    for r in results.values():
        print(f"{r['phi']:4g} {r['psi']:4g} {r['theta']:6g} {r['davis_angle']:6.2f} "
              f"{r['surface_speed_end']:10.3e} {r['verdict']:>9s} {r['expected']:>9s} "
              f"{r['accel_last_quarter']:7.3f} {r['accel_predicted']:7.3f} "
              + ("      -" if r["dilation_ratio_end"] is None else f"{r['dilation_ratio_end']:7.3f}")
              + f" {np.tan(np.deg2rad(r['psi'])):7.3f}")
    exp.finish({"E": E, "nu": NU, "rho": RHO, "dx": DX, "cells_deep": NZ, "steps": steps, "t_end": t[-1],
                "cases": results, "all_agree": all(r["agrees"] for r in results.values())})


if __name__ == "__main__":
    main()
