"""The explicit flow step's stability limit, measured against the analytic one.

With one-point (cell-centre) quadrature the largest nodal frequency of the elastic grid is
omega_max = 2 c_p / dx in 2D and 3D alike (the gradient at a cell centre averages its nodes in
the other directions, so the stiffest mode is a one-dimensional sawtooth; the zero-energy
hourglass modes carry only the viscous hourglass force), so the central-difference step is
stable for dt < 2 / omega_max = dx / c_p, with c_p the P-wave speed. ``GranularMechanics.safety``
(the scenes' dt is 0.9 safety dx / c_p, safety <= 1) keeps every step below it; the presets step
at 0.81 dx / c_p. Here an elastic bed in a turning drum runs past and short of the limit with the
step called directly (the driver refuses a dt above safety dx / c_p before compiling).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import jaxgran as jg
from jaxgran.mechanics.lagrangian import elastic_wave_speed
from jaxgran.run.driver import setup
from jaxgran.run.step import compose

DX = 5e-3
PARAMS = jg.Params(rpm=15.0, fill=0.4, E=1e5)


def _largest_speed(courant: float, steps: int, length: float | None = None) -> np.ndarray:
    """max |v| [m/s] after each of ``steps`` steps of dt = ``courant`` dx / c_p of an elastic
    drum bed (quasi-2D, or 3D of ``length`` [m]) from rest."""
    c_p = float(elastic_wave_speed(PARAMS.E, PARAMS.nu, PARAMS.rho))
    dt = courant * DX / c_p
    scene = jg.scenes.drum(dx=DX, effects=("mechanics",), safety=1.0, precision="float64",
                           material="elastic", length=length)
    scene = dataclasses.replace(scene, dt=dt)
    kin, state = jax.jit(setup, static_argnums=0)(scene, PARAMS)
    step = compose(scene)

    def body(s, _):
        s = step(s, PARAMS, kin, dt)
        return s, jnp.max(jnp.abs(s.mechanics.vel))

    return np.asarray(jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps)[1])(state))


def test_the_2d_step_is_stable_short_of_dx_over_c_p_and_not_past_it():
    short = _largest_speed(0.95, 3000)
    assert np.isfinite(short).all() and short.max() < 0.2  # the wall's speed is 0.055 m/s
    past = _largest_speed(1.05, 3000)
    assert not (np.isfinite(past).all() and past.max() < 0.2)


def test_the_3d_step_is_stable_short_of_dx_over_c_p_and_not_past_it():
    short = _largest_speed(0.95, 1500, length=4 * DX)
    assert np.isfinite(short).all() and short.max() < 0.2
    past = _largest_speed(1.05, 1500, length=4 * DX)
    assert not (np.isfinite(past).all() and past.max() < 0.2)
