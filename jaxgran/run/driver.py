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

import jax
import jax.numpy as jnp
import numpy as np

from ..core.errors import InstabilityError, ParameterError
from ..core.state import State
from ..core.timeplan import plan
from ..core.trajectory import Trajectory
from ..mechanics.lagrangian import MECHANICS_FIELDS, MechanicsState, elastic_wave_speed
from .step import compose, stable_substeps


def setup(scene, params):
    """Kinematics and initial state of a run (pure in the params)."""
    dtype = scene.dtype
    kin = scene.motion.kinematics(params, scene.grid, dtype)
    state = scene.initial.state(params, scene.grid, kin, dtype)
    return kin, scene.motion.initial(params, scene.grid, state)


def _advance(scene, state, params, kin, n_saves: int, steps: int, dt: float):
    """``n_saves`` save intervals of ``steps`` steps each, each closed by the motion's
    ``complete``; the body of one interval is checkpointed, so reverse-mode memory grows with
    saves, not steps, and with ``scene.scheme.checkpoint = "nested"`` the interval is a scan
    of about sqrt(steps) checkpointed blocks, so one interval's recomputation holds block
    carries and one block's residuals (2 sqrt(steps) states) instead of every step's."""
    step = compose(scene)

    def run(s, n: int):
        return jax.lax.scan(lambda s, _: (step(s, params, kin, dt), None), s, None, length=n)[0]

    per = max(1, math.isqrt(steps))
    blocks, rest = divmod(steps, per)
    nested = scene.scheme.checkpoint == "nested" and blocks > 1
    block = jax.checkpoint(lambda s: run(s, per))

    def steps_of_interval(s):
        if not nested:
            return run(s, steps)
        s = jax.lax.scan(lambda s, _: (block(s), None), s, None, length=blocks)[0]
        return run(s, rest) if rest else s

    @jax.checkpoint
    def interval(s, _):
        # saves (and resumes) see agreeing fields
        s = scene.motion.complete(steps_of_interval(s), params, scene.grid, scene.scheme)
        return s, (s.t, s.evf, s.conc, s.substep_ratio, s.mechanics)

    return jax.lax.scan(interval, state, None, length=n_saves)


def simulate_pure(scene, params, t_end: float, save_every: float, *,
                  initial_state: State | None = None) -> Trajectory:
    """The whole run as one pure function of ``params`` (jit / grad / jvp / vmap friendly);
    ``initial_state`` as in :func:`simulate`."""
    n_saves, steps, dt = plan(scene, t_end, save_every)
    kin, s0 = setup(scene, params)
    s0 = s0 if initial_state is None else _start_from(initial_state, s0)
    final, (t, evf, conc, _, mech) = _advance(scene, s0, params, kin, n_saves, steps, dt)
    cat = lambda a, b: jnp.concatenate([a[None], b])  # noqa: E731
    return Trajectory(cat(s0.t, t), cat(s0.evf, evf), cat(s0.conc, conc), final, scene,
                      jax.tree_util.tree_map(cat, s0.mechanics, mech))


def _start_from(given: State, fresh: State) -> State:
    """``given`` checked against the scene's own initial state ``fresh`` (same fields, shapes
    and dtypes), so a continuation cannot silently change the compiled step."""
    a, b = jax.tree_util.tree_structure(given), jax.tree_util.tree_structure(fresh)
    if str(a) != str(b):
        raise ParameterError("initial_state", type(given).__name__,
                             "a State of this scene (same fields, with mechanics exactly when the "
                             "scene has the 'mechanics' effect)")
    for x, y in zip(jax.tree_util.tree_leaves(given), jax.tree_util.tree_leaves(fresh)):
        if jnp.shape(x) != jnp.shape(y) or jnp.result_type(x) != jnp.result_type(y):
            raise ParameterError("initial_state", f"a leaf {jnp.shape(x)} {jnp.result_type(x)}",
                                 f"the scene's shape {jnp.shape(y)} and dtype {jnp.result_type(y)}")
    return given


@partial(jax.jit, static_argnames=("scene", "n_saves", "steps", "dt"))
def _chunk(scene, state, params, kin, n_saves, steps, dt):
    return _advance(scene, state, params, kin, n_saves, steps, dt)


_setup = jax.jit(setup, static_argnums=0)


def check_stability(scene, state, params, kin, dt: float) -> None:
    """Refuse, before compiling, a non-finite initial state or kinematics, and a step ``dt`` [s]
    (``scene.dt`` shortened to divide the save interval) that an operator could not sub-step
    stably; the refusal names ``dt`` with the scene's value."""
    for name, value in (("evf", state.evf), ("conc", state.conc)):
        if not bool(np.isfinite(np.asarray(value)).all()):
            raise InstabilityError(0, float(state.t), name, "non-finite in the initial state")
    scene.motion.check_params(params)
    check_body_speed(scene, state, params, dt)
    cap = scene.scheme.max_substeps
    step = ("" if math.isclose(dt, scene.dt, rel_tol=1e-9)
            else f"; the step is {dt:.4g} s, dt shortened to divide save_every")
    for effect, h in stable_substeps(scene, state, params, kin).items():
        h = float(h)
        if np.isnan(h):
            raise ParameterError("kinematics", "NaN", f"finite velocities and shear rates ({effect})")
        if effect == "mechanics":
            if dt > h * (1 + 1e-9):
                raise ParameterError("dt", scene.dt, f"dt <= {h:.4g} s: the mechanics step's limit "
                                     f"{scene.motion.safety:g} dx / c_p (elastic wave speed; lower dt, "
                                     f"or E for a softer material{step})")
            continue
        need = float(np.ceil(dt / h)) if h > 0 else math.inf
        if need > cap:
            raise ParameterError(
                "dt", scene.dt, f"dt <= {cap * h:.4g} s: {effect} needs {need:.0f} sub-steps per "
                f"step, more than scheme.max_substeps = {cap} (lower dt or raise max_substeps{step})")


def check_body_speed(scene, state, params, dt: float) -> None:
    """Refuse a mechanics scene whose bodies' surfaces (nodes within a cell of them) move at
    t = 0 faster than :func:`_speed_limit`, half the elastic wave speed: the scaled stiffness
    cannot carry a wall that fast (the run would stop at its first save with |v| above it);
    and a remap interval ``remap_every`` = k whose k steps of ``dt`` [s] at that surface speed
    pass ``scheme.cfl`` of a cell (the material the bodies drag moves as fast: the run would
    stop at its first save; a wall the bed slips on makes this refusal conservative)."""
    limit = _speed_limit(scene, params)
    bodies = getattr(scene.motion, "bodies", ())
    if not bodies or not math.isfinite(limit):
        return
    x = scene.grid.nodes(state.evf.dtype)
    k, cfl = getattr(scene.motion, "remap_every", 1), scene.scheme.cfl
    for body in bodies:
        near = np.abs(np.asarray(body.distance(x, state.t, params))) <= scene.grid.dx  # either side
        speed = np.linalg.norm(np.asarray(body.velocity(x, state.t, params)), axis=-1)
        fastest = float(speed[near].max()) if near.any() else 0.0
        if fastest > limit:
            E = float(np.min(params.E))
            raise ParameterError("body speed", f"{fastest:.4g} m/s", f"a wall or blade surface speed <= "
                                 f"{limit:.4g} m/s, half the elastic wave speed at E = {E:.3g} Pa (slow "
                                 "the body: rpm, wall_speed; or raise E)")
        courant = k * dt * fastest / scene.grid.dx
        if k > 1 and courant > cfl:
            most = max(1, math.floor(cfl * scene.grid.dx / (dt * fastest)))
            raise ParameterError("remap_every", k, f"remap_every <= {most}: {k} steps of {dt:.4g} s at the "
                                 f"bodies' surface speed {fastest:.4g} m/s move {courant:.3g} of a cell "
                                 f"between remaps, past scheme.cfl = {cfl:g} (or a shorter dt)")


def simulate(scene, params, t_end: float, save_every: float, *, chunk_saves: int | None = None,
             out: str | None = None, resume: bool = False, progress: bool = True,
             initial_state: State | None = None) -> Trajectory:
    """Run ``scene`` with ``params`` for ``t_end`` [s], saving every ``save_every`` [s].

    Args:
        initial_state: continue from this State (e.g. ``traj.final``, recoloured) instead of
            the scene's initial state; the run then covers ``t_end`` [s] from its time, and
            save times and step counts go on from it.
        chunk_saves: saves per compiled chunk (default: about 10 chunks per run); between
            chunks the run is checked for NaN/Inf and sub-step overflow, written and reported.
        out: HDF5 file to append every chunk to (flushed, so a killed run keeps them).
        resume: continue the run stored in ``out`` from its last save.
        progress: print progress with rate and ETA to stderr.
    Raises:
        InstabilityError: with the step, time and field, after writing every good save.
    """
    from ..io.writer import RunWriter

    n_saves, steps, dt = plan(scene, t_end, save_every)
    if initial_state is not None and resume:
        raise ParameterError("resume", resume, "False when an initial_state is given")
    kin, state = _setup(scene, params)
    if initial_state is not None:
        state = _start_from(initial_state, state)
    check_stability(scene, state, params, kin, dt)
    speed_limit = _speed_limit(scene, params)
    chunk_saves = chunk_saves or max(1, math.ceil(n_saves / 10))
    step0, t0 = int(state.step), float(state.t)
    writer = (RunWriter(out, scene, params, resume=resume, step_plan=(steps, dt), kinematics=kin)
              if out else None)
    ts, evfs, concs = ([np.asarray(x)[None]] for x in (state.t, state.evf, state.conc))
    mechs = [_mechanics_series(state.mechanics, lambda x: np.asarray(x)[None])]
    done = 0
    if writer is not None and writer.n_saved > 0:
        done = min(writer.n_saved - 1, n_saves)  # a longer stored run is read up to t_end
        saved = writer.read()
        ts, evfs, concs = [saved["t"][: done + 1]], [saved["evf"][: done + 1]], [saved["conc"][: done + 1]]
        mechs = [{k: v[: done + 1] for k, v in saved["mechanics"].items()} if "mechanics" in saved else None]
        state = writer.state_at(done, state)
    elif writer is not None:
        writer.append(ts[0], evfs[0], concs[0], np.asarray([step0]), mechs[0])
    try:  # a Ctrl-C or an instability leaves a closed file with every complete save
        bar = Progress(n_saves, t_end, enabled=progress, t0=t0)
        bar.update(done)
        while done < n_saves:
            n = min(chunk_saves, n_saves - done)
            new, (t, evf, conc, ratio, mech) = _chunk(scene, state, params, kin, n, steps, dt)
            t, evf, conc, ratio = map(np.asarray, (t, evf, conc, ratio))
            mech = _mechanics_series(mech, np.asarray)
            good = _good_saves(evf, conc, ratio, mech, speed_limit)
            steps_done = step0 + (done + 1 + np.arange(n)) * steps
            mech_good = None if mech is None else {k: v[:good] for k, v in mech.items()}
            if writer is not None and good > 0:
                writer.append(t[:good], evf[:good], conc[:good], steps_done[:good], mech_good)
            ts.append(t[:good])
            evfs.append(evf[:good])
            concs.append(conc[:good])
            mechs.append(mech_good)
            if good < n:
                bar.close()
                field, detail = _diagnose(evf[good], conc[good], ratio[good], scene.scheme.max_substeps,
                                          None if mech is None else {k: v[good] for k, v in mech.items()},
                                          speed_limit)
                raise InstabilityError(int(steps_done[good]), float(t[good]), field, detail)
            state = new
            done += n
            bar.update(done)
        bar.close()
    finally:
        if writer is not None:
            writer.close()
    saved_mech = None
    if mechs[0] is not None:  # the saved series only (no step-to-step state: pending fluxes, remap)
        joined = {k: jnp.asarray(np.concatenate([f[k] for f in mechs])) for k in mechs[0]}
        rest = {f.name: None for f in dataclasses.fields(MechanicsState) if f.name not in joined}
        saved_mech = dataclasses.replace(state.mechanics, **joined, **rest)
    return Trajectory(jnp.asarray(np.concatenate(ts)), jnp.asarray(np.concatenate(evfs)),
                      jnp.asarray(np.concatenate(concs)), state, scene, saved_mech)


def _mechanics_series(mech, convert):
    """The mechanics fields of a state or of stacked saves as a dict of arrays (None without)."""
    return None if mech is None else {k: convert(getattr(mech, k)) for k in MECHANICS_FIELDS}


EVF_TOL = 1e-6  # a save with evf > 1 + EVF_TOL is unstable


def _speed_limit(scene, params) -> float:
    """Largest credible nodal speed [m/s] of a run with mechanics: half the elastic wave speed
    (a flow at the wave speed has blown up); infinite without the mechanics."""
    if "mechanics" not in scene.effects:
        return math.inf
    c = np.asarray(elastic_wave_speed(params.E, params.nu, params.rho), float)
    return 0.5 * float(np.min(c))


def _per_save(x, n):
    return np.asarray(x).reshape(n, -1)


def _good_saves(evf, conc, ratio, mech=None, speed_limit=math.inf) -> int:
    n = len(evf)
    ok = (np.isfinite(_per_save(evf, n)).all(1) & np.isfinite(_per_save(conc, n)).all(1)
          & (ratio <= 1.0) & (np.nan_to_num(_per_save(evf, n), nan=0.0).max(1) <= 1 + EVF_TOL))
    if mech is not None:
        for k in ("vel", "stress"):
            ok &= np.isfinite(_per_save(mech[k], n)).all(1)
        ok &= np.nan_to_num(np.abs(_per_save(mech["vel"], n)), nan=0.0).max(1) <= speed_limit
    return int(np.argmin(ok)) if not ok.all() else len(ok)


def _diagnose(evf, conc, ratio, cap, mech=None, speed_limit=math.inf):
    """(field, what and where) of the first failed check of one save."""
    for name, value in (("evf", evf), ("conc", conc)) + tuple((mech or {}).items()):
        bad = ~np.isfinite(value)
        if bad.any():
            where = np.argwhere(bad)[0].tolist()
            return name, f"non-finite in {np.count_nonzero(bad)} entries, first at index {where}"
    if evf.max() > 1 + EVF_TOL:
        where = list(np.unravel_index(np.argmax(evf), evf.shape))
        return "evf", f"evf = {evf.max():.8g} > 1 + {EVF_TOL:g} at cell {[int(i) for i in where]}"
    if mech is not None and np.abs(mech["vel"]).max() > speed_limit:
        speed = np.abs(mech["vel"])
        where = [int(i) for i in np.unravel_index(np.argmax(speed), speed.shape)]
        return "vel", (f"|v| = {speed.max():.4g} m/s above half the elastic wave speed "
                       f"({speed_limit:.4g} m/s) at node {where[:-1]}, component {where[-1]}: "
                       "the kinetic energy has blown up")
    return "substeps", (f"an operator needed {ratio * cap:.0f} sub-steps, cap {cap} "
                        "(or a mech step above its limit, or a remap of GranularMechanics.remap_every "
                        "steps whose summed Courant number passed Scheme.cfl)")


class Progress:
    """One-line progress on stderr: fraction, simulated time, rate and ETA."""

    def __init__(self, total: int, t_end: float, enabled: bool = True, t0: float = 0.0):
        self.total, self.t_end, self.enabled, self.t0 = total, t_end, enabled, t0
        self.start = time.perf_counter()
        self.marks: list[tuple[float, int]] = []  # (time, saves done) of the first two reports

    def update(self, done: int) -> None:
        """Report ``done`` saves. The first report says the first chunk is compiling; the rate
        and ETA are measured from the report after the first chunk, so compilation does not
        distort them. On a terminal the line is rewritten in place, elsewhere (a log file)
        each report is a line of its own."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if len(self.marks) < 2:
            self.marks.append((now, done))
        frac = done / self.total
        now_t, end_t = self.t0 + frac * self.t_end, self.t0 + self.t_end
        head = f"[jaxgran] {100 * frac:5.1f}%  t = {now_t:.4g}/{end_t:.4g} s"
        if len(self.marks) == 1:
            tail = "  compiling the first chunk ..."
        elif done > self.marks[1][1]:
            t1, d1 = self.marks[1]
            rate = (done - d1) / (now - t1) if now > t1 else 0.0
            eta = f"{(self.total - done) / rate:.1f} s" if rate > 0 else "..."
            tail = f"  {rate:.3g} saves/s  ETA {eta}"
        else:
            tail = f"  first chunk in {now - self.marks[0][0]:.1f} s (with compilation)"
        if sys.stderr.isatty():
            sys.stderr.write(f"\r{head}{tail}   ")
        else:
            sys.stderr.write(f"{head}{tail}\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            end = "\n" if sys.stderr.isatty() else ""
            sys.stderr.write(f"{end}[jaxgran] done in {time.perf_counter() - self.start:.1f} s\n")

