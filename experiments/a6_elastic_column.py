"""A6: an elastic column under gravity, and a pressure pulse in a confined column.

Shows: (1) a column of height H = 0.1 m on a fixed base between frictionless side walls
(rollers), brought to rest by dynamic relaxation (the nodal velocity damped by 2 % per step),
carries sigma_v = -rho g (H - z) and sigma_h / sigma_v = K0 = nu / (1 - nu); the script reports
the largest relative errors away from the ends (the outer tenth at each end excluded) and over
all cells at three resolutions in 2D (plane strain) and one in 3D, and the residual speed. The
one-point-quadrature elements with lumped nodal gravity carry this linear stress field exactly,
so the errors are round-off at every resolution; (2) a Gaussian
velocity pulse (width 0.01 m) in a laterally confined 0.6 m column travels at the P-wave speed
c = sqrt((K + 4G/3) / rho): the speed of its upward peak, measured over 0.075 m of travel,
against c at three cell sizes, and the velocity at a probe 0.1 m above the release against the
exact d'Alembert solution v(z, t) = (v0(z - ct) + v0(z + ct)) / 2.

Run:  python experiments/a6_elastic_column.py [--quick] [--out DIR]
Writes DIR/a6/result.json, column.png, pulse.png and elastic_column.h5.
"""

from __future__ import annotations

import time

import h5py
import jax
import jax.numpy as jnp
import numpy as np
from common import fit_order, log, start
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import jaxgran as jg
from jaxgran.core.grid import Grid
from jaxgran.mechanics import lagrangian

E, NU, RHO, G = 1e6, 0.3, 1500.0, 9.81  # [Pa], [-], [kg/m^3], [m/s^2]
PARAMS = jg.Params(E=E, nu=NU, rho=RHO)
HEIGHT = 0.1  # column height [m]
K0 = NU / (1 - NU)
C_P = float(lagrangian.elastic_wave_speed(E, NU, RHO))  # [m/s]
PULSE_AT, PULSE_WIDTH, PULSE_V = 0.3, 0.01, 1e-3  # release height [m], 1/e half-width [m], peak [m/s]
TRAVEL, PROBE = 0.075, 0.1  # peak travel per leg [m]; probe distance above the release [m]


def timed(exp, label, fn, *args):
    """``fn(*args)`` with its wall time (compilation included) logged and recorded."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    wall = time.perf_counter() - t0
    exp.runs.append({"run": label, "wall_s": round(wall, 2)})
    log(f"[a6] {label}: {wall:.1f} s")
    return out


def column(exp, dim, ny, steps):
    """Relax the column of ``ny`` cells in height (4 across) under gravity; returns the cell
    heights z [m], sigma_v, sigma_h [Pa] along the middle column and the largest final speed."""
    dx = HEIGHT / ny
    grid = Grid((4,) * (dim - 1) + (ny,), dx)
    fixed = np.zeros(grid.node_shape + (dim,), bool)
    for a in range(dim - 1):  # rollers on the side walls
        for end in (0, -1):
            idx = [slice(None)] * dim
            idx[a] = end
            fixed[tuple(idx) + (a,)] = True
    fixed[(slice(None),) * (dim - 1) + (0,)] = True  # fixed base
    gravity = (0.0,) * (dim - 1) + (-G,)
    dt = float(lagrangian.stable_dt(E, NU, RHO, dx, 0.5))
    evf = jnp.ones(grid.shape)

    def body(s, _):
        out = lagrangian.lagrangian_step(s, evf, grid, dt, PARAMS, gravity, jnp.asarray(fixed), damping=0.02)
        return out[0], None

    run = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps)[0])
    final = timed(exp, f"column {dim}D ny={ny}, {steps} steps", run,
                  lagrangian.MechanicsState.at_rest(grid, jnp.float64))
    line = np.asarray(final.stress[(1,) * (dim - 1)])  # (ny, components) up the middle column
    return grid.axis_coords(dim - 1), line[:, dim - 1], line[:, 0], float(jnp.abs(final.vel).max())


def column_errors(z, sv, sh):
    """Largest relative errors of sigma_v and of sigma_h / sigma_v away from the ends."""
    ny = len(z)
    inner = slice(ny // 10, ny - ny // 10)
    exact = -RHO * G * (HEIGHT - z)
    return {"sigma_v_max_rel_error": float(np.max(np.abs(sv[inner] / exact[inner] - 1))),
            "K0_max_rel_error": float(np.max(np.abs(sh[inner] / sv[inner] / K0 - 1))),
            "sigma_v_max_rel_error_all_cells": float(np.max(np.abs(sv / exact - 1)))}


def pulse(exp, dx):
    """The confined pulse at cell size ``dx`` [m]: peak speed over two legs of TRAVEL and the
    probe velocity history; returns (speed [m/s], t [s], probe v [m/s], exact probe v [m/s])."""
    grid = Grid((2, round(0.6 / dx)), dx)
    fixed = np.zeros(grid.node_shape + (2,), bool)
    fixed[0, :, 0] = fixed[-1, :, 0] = True
    dt = float(lagrangian.stable_dt(E, NU, RHO, dx, 0.5))
    legs = round(TRAVEL / (C_P * dt))
    z = grid.axis_coords(1, "node")
    v0 = lambda x: PULSE_V * np.exp(-(((x - PULSE_AT) / PULSE_WIDTH) ** 2))  # noqa: E731
    vel = np.zeros(grid.node_shape + (2,))
    vel[..., 1] = v0(z)
    probe = int(np.argmin(np.abs(z - (PULSE_AT + PROBE))))
    evf = jnp.ones(grid.shape)

    def body(s, _):
        s = lagrangian.lagrangian_step(s, evf, grid, dt, PARAMS, (0.0, 0.0), jnp.asarray(fixed),
                                       hourglass=0.0)[0]
        return s, s.vel[1, probe, 1]

    run = jax.jit(lambda s: jax.lax.scan(body, s, None, length=legs))
    s0 = lagrangian.MechanicsState(jnp.asarray(vel), jnp.zeros(grid.shape + (4,)), jnp.zeros(grid.shape))
    s1, h1 = timed(exp, f"pulse dx={dx:g}, leg 1 ({legs} steps)", run, s0)
    s2, h2 = timed(exp, f"pulse dx={dx:g}, leg 2", run, s1)

    def front(s):  # sub-cell position of the peak of the upward-running half
        v = np.where(z > PULSE_AT, np.asarray(s.vel[1, :, 1]), -np.inf)
        i = int(np.argmax(v))
        a, b, d = v[i - 1], v[i], v[i + 1]
        return z[i] + 0.5 * dx * (a - d) / (a - 2 * b + d)

    speed = (front(s2) - front(s1)) / (legs * dt)
    t = dt * np.arange(1, 2 * legs + 1)
    exact = 0.5 * (v0(z[probe] - C_P * t) + v0(z[probe] + C_P * t))
    return speed, t, np.concatenate([np.asarray(h1), np.asarray(h2)]), exact


def main():
    exp = start(__file__, __doc__)
    resolutions = (20, 40) if exp.quick else (20, 40, 80)
    steps = {20: 8000, 40: 20000, 80: 40000}
    cols, stats = {}, {}
    for ny in resolutions:
        cols[f"2D ny={ny}"] = column(exp, 2, ny, steps[ny])
    ny3 = 20 if exp.quick else 40
    cols[f"3D ny={ny3}"] = column(exp, 3, ny3, steps[ny3])
    for name, (z, sv, sh, vmax) in cols.items():
        stats[name] = {"dx": HEIGHT / len(z), **column_errors(z, sv, sh), "residual_speed": vmax}
    dxs = (2e-3, 1e-3) if exp.quick else (2e-3, 1e-3, 5e-4)
    pulses = {dx: pulse(exp, dx) for dx in dxs}
    speed_err = [pulses[dx][0] / C_P - 1 for dx in dxs]

    fig = Figure(figsize=(10, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_err = fig.subplots(1, 2)
    zf = np.linspace(0, HEIGHT, 200)
    ax.plot(-RHO * G * (HEIGHT - zf), zf, "k-", lw=1, label="exact -rho g (H - z)")
    ax.plot(-K0 * RHO * G * (HEIGHT - zf), zf, "k--", lw=1, label="K0 x exact")
    for i, (name, (z, sv, sh, _)) in enumerate(cols.items()):
        ax.plot(sv, z, "o", ms=3, color=f"C{i}", label=f"sigma_v, {name}")
        ax.plot(sh, z, "x", ms=3, color=f"C{i}")
        exact = -RHO * G * (HEIGHT - z)
        ax_err.semilogx(np.abs(sv / exact - 1) + 1e-17, z, "o-", ms=3, lw=0.8, color=f"C{i}", label=name)
    ax.set_xlabel("stress [Pa] (o: vertical, x: horizontal)")
    ax.set_ylabel("z [m]")
    ax.set_title(f"A6 column at rest, E = {E:g} Pa, nu = {NU:g}, rho = {RHO:g} kg/m^3", fontsize=9)
    ax.legend(fontsize=7)
    ax_err.set_xlabel("|sigma_v / exact - 1| (+1e-17)")
    ax_err.set_ylabel("z [m]")
    ax_err.set_title("relative error of sigma_v per cell", fontsize=9)
    ax_err.legend(fontsize=7)
    fig.savefig(exp.path("column.png"), dpi=120)

    fig = Figure(figsize=(10, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    for i, dx in enumerate(dxs):
        _, t, v, exact = pulses[dx]
        ax1.plot(t * 1e3, v * 1e3, color=f"C{i}", lw=1, label=f"dx = {dx:g} m")
    ax1.plot(t * 1e3, exact * 1e3, "k--", lw=1, label="exact (d'Alembert)")
    ax1.axvline(PROBE / C_P * 1e3, color="0.6", lw=0.8, label=f"z / c, c = {C_P:.2f} m/s")
    ax1.set_xlabel("t [ms]")
    ax1.set_ylabel("v_z at the probe [mm/s]")
    ax1.set_title(f"A6 pulse arrival {PROBE:g} m above the release", fontsize=9)
    ax1.legend(fontsize=7)
    ax2.loglog(dxs, np.abs(speed_err), "o-", label="|measured / c - 1|")
    ax2.set_xlabel("dx [m]")
    ax2.set_ylabel("relative error of the peak speed")
    ax2.set_title(f"peak speed, pulse width {PULSE_WIDTH:g} m", fontsize=9)
    ax2.grid(True, which="both", lw=0.3)
    ax2.legend(fontsize=8)
    fig.savefig(exp.path("pulse.png"), dpi=120)

    with h5py.File(exp.path("elastic_column.h5"), "w") as h5:
        h5.attrs.update({"E": E, "nu": NU, "rho": RHO, "g": G, "height": HEIGHT, "c_p": C_P})
        for name, (z, sv, sh, _) in cols.items():
            g = h5.create_group(f"column/{name}")
            g["z"], g["sigma_v"], g["sigma_h"] = z, sv, sh
            g["sigma_v_exact"] = -RHO * G * (HEIGHT - z)
        for dx, (speed, t, v, exact) in pulses.items():
            g = h5.create_group(f"pulse/dx={dx:g}")
            g.attrs["speed"] = speed
            g["t"], g["probe_v"], g["probe_v_exact"] = t, v, exact

    print(f"{'column':12s} {'dx [m]':>8s} {'sigma_v err':>11s} {'K0 err':>9s} {'sv err, all':>11s} "
          f"{'|v| end':>9s}")
    for name, s in stats.items():
        print(f"{name:12s} {s['dx']:8.2g} {s['sigma_v_max_rel_error']:11.2e} {s['K0_max_rel_error']:9.2e} "
              f"{s['sigma_v_max_rel_error_all_cells']:11.2e} {s['residual_speed']:9.1e}")
    order = fit_order(dxs, np.abs(speed_err)) if len(dxs) > 1 else None
    print(f"P-wave speed c = {C_P:.4f} m/s; measured " + ", ".join(
        f"{pulses[dx][0]:.4f} (dx {dx:g}, {e:+.2e})" for dx, e in zip(dxs, speed_err))
        + (f"; order {order:.2f}" if order is not None else ""))
    exp.finish({"E": E, "nu": NU, "rho": RHO, "height": HEIGHT, "K0": K0, "c_p": C_P, "columns": stats,
                "pulse": {f"{dx:g}": {"speed": pulses[dx][0], "rel_error": e}
                          for dx, e in zip(dxs, speed_err)},
                "pulse_speed_order": order})


if __name__ == "__main__":
    main()
