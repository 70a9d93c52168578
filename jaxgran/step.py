"""Compose the effects a scene lists into one pure time step (operator splitting).

Only the listed effects are traced: an unused effect costs nothing. Each operator picks its
own sub-steps from its own stability limit.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .cahn_hilliard import cahn_hilliard, cahn_hilliard_dt
from .remap import convection, convection_dt
from .transport import diffusion, diffusion_dt, diffusivity, percolation, percolation_dt

EFFECTS = ("flow", "convection", "diffusion", "percolation", "cahn_hilliard")


def _convection(scene, state, params, kin, dt):
    s = scene.scheme
    evf, conc, ratio = convection(state.evf, state.conc, kin, scene.grid, dt, state.step,
                                  limiter=s.limiter, cfl=s.cfl, dilatation=s.dilatation,
                                  max_substeps=s.max_substeps)
    return evf, conc, ratio


def _diffusion(scene, state, params, kin, dt):
    s = scene.scheme
    D = diffusivity(kin.gamma_dot, params.chi, params.d_p)
    conc, ratio = diffusion(state.evf, state.conc, kin, scene.grid, dt, D,
                            safety=s.diffusion_safety, max_substeps=s.max_substeps)
    return state.evf, conc, ratio


def _percolation(scene, state, params, kin, dt):
    s = scene.scheme
    conc, ratio = percolation(state.evf, state.conc, kin, scene.grid, dt, params.l_seg,
                              up_axis=scene.up_axis, safety=s.diffusion_safety,
                              max_substeps=s.max_substeps)
    return state.evf, conc, ratio


def _ch_coefficients(params, kin):
    B = params.b_seg * kin.gamma_dot * params.d_p**2
    return B, params.zeta * params.d_p**2


def _cahn_hilliard(scene, state, params, kin, dt):
    s = scene.scheme
    B, kappa = _ch_coefficients(params, kin)
    conc, ratio = cahn_hilliard(state.evf, state.conc, kin, scene.grid, dt, B, kappa,
                                params.theta, safety=s.ch_safety, max_substeps=s.max_substeps)
    return state.evf, conc, ratio


_OPERATORS = {
    "convection": _convection,
    "diffusion": _diffusion,
    "percolation": _percolation,
    "cahn_hilliard": _cahn_hilliard,
}


def stable_substeps(scene, state, params, kin) -> dict:
    """Largest stable sub-step [s] of every effect of the scene, for the current state
    (``"flow"``: the flow step itself, which is not sub-stepped)."""
    s, g = scene.scheme, scene.grid
    out = {}
    for effect in scene.effects:
        if effect == "flow":
            out[effect] = scene.flow.dt_limit(params, g)
        elif effect == "convection":
            out[effect] = convection_dt(kin, g, s.cfl)
        elif effect == "diffusion":
            out[effect] = diffusion_dt(diffusivity(kin.gamma_dot, params.chi, params.d_p), g,
                                       s.diffusion_safety)
        elif effect == "percolation":
            out[effect] = percolation_dt(params.l_seg * kin.gamma_dot, g, s.diffusion_safety)
        elif effect == "cahn_hilliard":
            B, kappa = _ch_coefficients(params, kin)
            out[effect] = cahn_hilliard_dt(B, kappa, params.theta, state.conc[0], g, s.ch_safety)
    return out


def advance_time(t, step, dt):
    """The time [s] after step number ``step`` (int) of length ``dt`` [s] from time ``t`` [s]:
    ``(step + 1) dt`` when ``t`` is ``step dt`` (to a few ulp of t: a run that started
    at t = 0 with this dt, resumed or not), else ``t + dt`` (a run started at another time or
    continued with another dt keeps its offset and adds dt, drifting as before).

    Why: ``t + dt`` rounds once per step, so in float32 the time drifts by ~1e-7 per step
    relative (6e-4 after 1e5 steps): the bodies' angle and the save times walk away. From
    the step count it is one rounding, whatever the number of steps. (Recovering the start
    as ``t - step dt`` does not work: XLA fuses it into a multiply-add, which does not
    cancel exactly, and the offset drifts again.) The state keeps its ``t`` and ``step`` fields as before."""
    dtype = jnp.asarray(t).dtype
    n = jnp.asarray(step).astype(dtype)
    dt = jnp.asarray(dt, dtype)
    # a few ulp of t: the product may round either way (XLA may fuse it into a multiply-add)
    tol = 1e-3 * dt + 8 * jnp.finfo(dtype).eps * jnp.abs(t)
    on_grid = jnp.abs(t - n * dt) <= tol
    return jnp.where(on_grid, (n + 1) * dt, t + dt).astype(dtype)


def compose(scene):
    """The pure step ``step(state, params, kin, dt) -> state`` of ``scene``.

    Lie splitting applies the effects in the listed order over ``dt``; Strang splitting applies
    all but the last over ``dt / 2``, the last over ``dt``, then the others in reverse over
    ``dt / 2`` (second order in ``dt``; list the costliest effect last).

    With ``"flow"`` (always first) the step starts with the flow solver's Lagrangian phase and
    body contact, whose kinematics replace ``kin`` for the rest of the step; ``"convection"`` is
    then the flow's remap of the material and all its fields, and the transport operators see
    the conserved mass fraction ``flow.m`` as the material amount. Flow steps are split with
    Lie: the elastic wave limits their ``dt`` far below any transport limit.
    """
    coupled = "flow" in scene.effects
    effects = [e for e in scene.effects if e != "flow"]
    ops = [_OPERATORS[e] for e in effects]
    if coupled or scene.scheme.splitting == "lie" or len(ops) == 1:
        plan = [(e, op, 1.0) for e, op in zip(effects, ops)]
    else:
        plan = ([(e, op, 0.5) for e, op in zip(effects[:-1], ops[:-1])] + [(effects[-1], ops[-1], 1.0)]
                + [(e, op, 0.5) for e, op in zip(effects[-2::-1], ops[-2::-1])])
    s = scene.scheme

    def step(state, params, kin, dt):
        worst = jnp.zeros((), state.evf.dtype)
        if coupled:  # the flow runs in the state's precision, whatever the params' dtype
            params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, state.evf.dtype), params)
            flow, kin = scene.flow.lagrangian(state.flow, state.evf, params, scene.grid, state.t, dt)
            state = dataclasses.replace(state, flow=flow)
            worst = jnp.maximum(worst, (dt / scene.flow.dt_limit(params, scene.grid)).astype(worst.dtype))
        for effect, op, frac in plan:
            if coupled and effect == "convection":
                state, ratio = scene.flow.remap(state, params, kin, scene.grid, frac * dt, s.limiter, s.cfl)
            elif coupled:
                weighed = dataclasses.replace(state, evf=state.flow.m)
                _, conc, ratio = op(scene, weighed, params, kin, frac * dt)
                state = dataclasses.replace(state, conc=conc)
            else:
                evf, conc, ratio = op(scene, state, params, kin, frac * dt)
                state = dataclasses.replace(state, evf=evf, conc=conc)
            worst = jnp.maximum(worst, ratio.astype(worst.dtype))
        return dataclasses.replace(state, t=advance_time(state.t, state.step, dt), step=state.step + 1,
                                   substep_ratio=worst)

    return step
