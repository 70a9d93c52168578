"""The driver: time loop in chunks of jitted ``lax.scan``, saving, checks, progress, HDF5.

``simulate`` is the host loop users call; ``simulate_pure`` is one pure function of the params,
which ``jax.grad``, ``jax.jvp`` and ``jax.vmap`` see. Both take the same scene and params and
give the same saves.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .errors import InstabilityError, ParameterError, is_number, require
from .flow import elastic_wave_speed
from .state import State
from .step import compose, stable_substeps


class Trajectory(eqx.Module):
    """Saved states of a run.

    Attributes:
        t: save times [s], ``(n_saves,)``; evf: ``(n_saves, *grid.shape)``;
        conc: ``(n_saves, n_species, *grid.shape)``; final: the last State;
        scene: the Scene (static); flow: in scenes with the ``"flow"`` effect, the saved
        :class:`jaxgran.flow.FlowState` fields with a leading save axis, else None.
    """

    t: jnp.ndarray
    evf: jnp.ndarray
    conc: jnp.ndarray
    final: State
    scene: object = eqx.field(static=True)
    flow: object = None


def plan(scene, t_end: float, save_every: float):
    """Static time plan: (number of saves after t = 0, steps per save, step dt [s]).

    The step is ``scene.dt`` shortened so that a whole number of steps fits a save interval.
    """
    require(is_number(t_end) and t_end > 0, "t_end", t_end, "finite t_end > 0 [s]")
    require(is_number(save_every) and 0 < save_every <= t_end, "save_every", save_every,
            "0 < save_every <= t_end [s]")
    require(t_end / save_every < 2**31, "save_every", save_every, "fewer than 2^31 saves")
    n_saves = int(round(t_end / save_every))
    require(abs(n_saves * save_every - t_end) <= 1e-9 * t_end, "save_every", save_every,
            f"a divisor of t_end = {t_end:g} s")
    require(t_end / scene.dt < 2**31, "t_end", t_end, f"fewer than 2^31 steps of dt = {scene.dt:g} s")
    steps = max(1, math.ceil(save_every / scene.dt - 1e-9))
    return n_saves, steps, save_every / steps


def setup(scene, params):
    """Kinematics and initial state of a run (pure in the params)."""
    dtype = scene.dtype
    kin = scene.flow.kinematics(params, scene.grid, dtype)
    state = scene.initial.state(params, scene.grid, kin, dtype)
    if "flow" in scene.effects:
        state = dataclasses.replace(state, flow=scene.flow.initial(params, scene.grid, state.evf))
    return kin, state


def _advance(scene, state, params, kin, n_saves: int, steps: int, dt: float):
    """``n_saves`` save intervals of ``steps`` steps each; the body of one interval is
    checkpointed, so reverse-mode memory grows with saves, not steps."""
    step = compose(scene)

    @jax.checkpoint
    def interval(s, _):
        s, _ = jax.lax.scan(lambda s, _: (step(s, params, kin, dt), None), s, None, length=steps)
        return s, (s.t, s.evf, s.conc, s.substep_ratio, s.flow)

    return jax.lax.scan(interval, state, None, length=n_saves)


def simulate_pure(scene, params, t_end: float, save_every: float) -> Trajectory:
    """The whole run as one pure function of ``params`` (jit / grad / jvp / vmap friendly)."""
    n_saves, steps, dt = plan(scene, t_end, save_every)
    kin, s0 = setup(scene, params)
    final, (t, evf, conc, _, flow) = _advance(scene, s0, params, kin, n_saves, steps, dt)
    cat = lambda a, b: jnp.concatenate([a[None], b])  # noqa: E731
    return Trajectory(cat(s0.t, t), cat(s0.evf, evf), cat(s0.conc, conc), final, scene,
                      jax.tree_util.tree_map(cat, s0.flow, flow))


@partial(jax.jit, static_argnames=("scene", "n_saves", "steps", "dt"))
def _chunk(scene, state, params, kin, n_saves, steps, dt):
    return _advance(scene, state, params, kin, n_saves, steps, dt)


_setup = jax.jit(setup, static_argnums=0)


def check_stability(scene, state, params, kin, dt: float) -> None:
    """Refuse, before compiling, a non-finite initial state or kinematics, and a step that an
    operator could not sub-step stably."""
    for name, value in (("evf", state.evf), ("conc", state.conc)):
        if not bool(np.isfinite(np.asarray(value)).all()):
            raise InstabilityError(0, float(state.t), name, "non-finite in the initial state")
    cap = scene.scheme.max_substeps
    for effect, h in stable_substeps(scene, state, params, kin).items():
        h = float(h)
        if np.isnan(h):
            raise ParameterError("kinematics", "NaN", f"finite velocities and shear rates ({effect})")
        if effect == "flow":
            if dt > h * (1 + 1e-9):
                raise ParameterError("dt", dt, f"dt <= {h:.4g} s: the flow step's limit "
                                     f"{scene.flow.safety:g} dx / c_p (elastic wave speed; lower dt, "
                                     "or E for a softer material)")
            continue
        need = float(np.ceil(dt / h)) if h > 0 else math.inf
        if need > cap:
            raise ParameterError(
                "dt", dt, f"dt <= {cap * h:.4g} s: {effect} needs {need:.0f} sub-steps per "
                f"step, more than scheme.max_substeps = {cap} (lower dt or raise max_substeps)")


def simulate(scene, params, t_end: float, save_every: float, *, chunk_saves: int | None = None,
             out: str | None = None, resume: bool = False, progress: bool = True) -> Trajectory:
    """Run ``scene`` with ``params`` to ``t_end`` [s], saving every ``save_every`` [s].

    Args:
        chunk_saves: saves per compiled chunk (default: about 10 chunks per run); between
            chunks the run is checked for NaN/Inf and sub-step overflow, written and reported.
        out: HDF5 file to append every chunk to (flushed, so a killed run keeps them).
        resume: continue the run stored in ``out`` from its last save.
        progress: print progress with rate and ETA to stderr.
    Raises:
        InstabilityError: with the step, time and field, after writing every good save.
    """
    from . import io

    n_saves, steps, dt = plan(scene, t_end, save_every)
    kin, state = _setup(scene, params)
    check_stability(scene, state, params, kin, dt)
    speed_limit = _speed_limit(scene, params)
    chunk_saves = chunk_saves or max(1, math.ceil(n_saves / 10))
    writer = io.RunWriter(out, scene, params, resume=resume, step_plan=(steps, dt)) if out else None
    ts, evfs, concs = ([np.asarray(x)[None]] for x in (state.t, state.evf, state.conc))
    flows = [_flow_series(state.flow, lambda x: np.asarray(x)[None])]
    done = 0
    if writer is not None and writer.n_saved > 0:
        done = min(writer.n_saved - 1, n_saves)  # a longer stored run is read up to t_end
        saved = writer.read()
        ts, evfs, concs = [saved["t"][: done + 1]], [saved["evf"][: done + 1]], [saved["conc"][: done + 1]]
        flows = [{k: v[: done + 1] for k, v in saved["flow"].items()} if "flow" in saved else None]
        state = writer.state_at(done, state)
    elif writer is not None:
        writer.append(ts[0], evfs[0], concs[0], np.asarray([0]), flows[0])
    bar = Progress(n_saves, t_end, enabled=progress)
    bar.update(done)
    while done < n_saves:
        n = min(chunk_saves, n_saves - done)
        new, (t, evf, conc, ratio, flow) = _chunk(scene, state, params, kin, n, steps, dt)
        t, evf, conc, ratio = map(np.asarray, (t, evf, conc, ratio))
        flow = _flow_series(flow, np.asarray)
        good = _good_saves(evf, conc, ratio, flow, speed_limit)
        steps_done = (done + 1 + np.arange(n)) * steps
        flow_good = None if flow is None else {k: v[:good] for k, v in flow.items()}
        if writer is not None and good > 0:
            writer.append(t[:good], evf[:good], conc[:good], steps_done[:good], flow_good)
        ts.append(t[:good]), evfs.append(evf[:good]), concs.append(conc[:good]), flows.append(flow_good)
        if good < n:
            bar.close()
            field, detail = _diagnose(evf[good], conc[good], ratio[good], scene.scheme.max_substeps,
                                      None if flow is None else {k: v[good] for k, v in flow.items()},
                                      speed_limit)
            raise InstabilityError(int(steps_done[good]), float(t[good]), field, detail)
        state = new
        done += n
        bar.update(done)
    bar.close()
    if writer is not None:
        writer.close()
    saved_flow = None
    if flows[0] is not None:
        joined = {k: jnp.asarray(np.concatenate([f[k] for f in flows])) for k in flows[0]}
        saved_flow = dataclasses.replace(state.flow, **joined)
    return Trajectory(jnp.asarray(np.concatenate(ts)), jnp.asarray(np.concatenate(evfs)),
                      jnp.asarray(np.concatenate(concs)), state, scene, saved_flow)


def _flow_series(flow, convert):
    """The flow fields of a state or of stacked saves as a dict of arrays (None without flow)."""
    from .io import FLOW_FIELDS

    return None if flow is None else {k: convert(getattr(flow, k)) for k in FLOW_FIELDS}


EVF_TOL = 1e-6  # a save with evf > 1 + EVF_TOL is unstable


def _speed_limit(scene, params) -> float:
    """Largest credible nodal speed [m/s] of a flow run: half the elastic wave speed (a flow at
    the wave speed has blown up); infinite without the flow solver."""
    if "flow" not in scene.effects:
        return math.inf
    c = np.asarray(elastic_wave_speed(params.E, params.nu, params.rho), float)
    return 0.5 * float(np.min(c))


def _per_save(x, n):
    return np.asarray(x).reshape(n, -1)


def _good_saves(evf, conc, ratio, flow=None, speed_limit=math.inf) -> int:
    n = len(evf)
    ok = (np.isfinite(_per_save(evf, n)).all(1) & np.isfinite(_per_save(conc, n)).all(1)
          & (ratio <= 1.0) & (np.nan_to_num(_per_save(evf, n), nan=0.0).max(1) <= 1 + EVF_TOL))
    if flow is not None:
        for k in ("vel", "stress"):
            ok &= np.isfinite(_per_save(flow[k], n)).all(1)
        ok &= np.nan_to_num(np.abs(_per_save(flow["vel"], n)), nan=0.0).max(1) <= speed_limit
    return int(np.argmin(ok)) if not ok.all() else len(ok)


def _diagnose(evf, conc, ratio, cap, flow=None, speed_limit=math.inf):
    """(field, what and where) of the first failed check of one save."""
    for name, value in (("evf", evf), ("conc", conc)) + tuple((flow or {}).items()):
        bad = ~np.isfinite(value)
        if bad.any():
            where = np.argwhere(bad)[0].tolist()
            return name, f"non-finite in {np.count_nonzero(bad)} entries, first at index {where}"
    if evf.max() > 1 + EVF_TOL:
        where = list(np.unravel_index(np.argmax(evf), evf.shape))
        return "evf", f"evf = {evf.max():.8g} > 1 + {EVF_TOL:g} at cell {[int(i) for i in where]}"
    if flow is not None and np.abs(flow["vel"]).max() > speed_limit:
        speed = np.abs(flow["vel"])
        where = [int(i) for i in np.unravel_index(np.argmax(speed), speed.shape)]
        return "vel", (f"|v| = {speed.max():.4g} m/s above half the elastic wave speed "
                       f"({speed_limit:.4g} m/s) at node {where[:-1]}, component {where[-1]}: "
                       "the kinetic energy has blown up")
    return "substeps", (f"an operator needed {ratio * cap:.0f} sub-steps, cap {cap} "
                        "(or a flow step above its limit)")


class Progress:
    """One-line progress on stderr: fraction, simulated time, rate and ETA."""

    def __init__(self, total: int, t_end: float, enabled: bool = True):
        self.total, self.t_end, self.enabled = total, t_end, enabled
        self.start = time.perf_counter()
        self.marks = []  # (time, saves done) of the first two reports

    def update(self, done: int) -> None:
        """Report ``done`` saves. The rate is measured from the report after the first chunk, so
        compilation does not distort the ETA; until then, from the start."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if len(self.marks) < 2:
            self.marks.append((now, done))
        t0, d0 = self.marks[-1] if len(self.marks) == 2 and done > self.marks[1][1] else self.marks[0]
        rate = (done - d0) / (now - t0) if done > d0 and now > t0 else 0.0
        eta = f"{(self.total - done) / rate:.1f} s" if rate > 0 else "..."
        frac = done / self.total
        sys.stderr.write(f"\r[jaxgran] {100 * frac:5.1f}%  t = {frac * self.t_end:.4g}/{self.t_end:.4g} s"
                         f"  {rate:.3g} saves/s  ETA {eta}   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write(f"\n[jaxgran] done in {time.perf_counter() - self.start:.1f} s\n")

