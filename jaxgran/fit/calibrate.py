"""Differentiable calibration: fit Params to measured curves by gradient descent (optax).

The loss is ``sum_k weight_k mean_i (y_k(t_i) - values_ki)^2`` over the targets, with the
simulated curve ``y_k`` of :func:`jaxgran.simulate_pure` interpolated linearly at the
target's times (see :mod:`jaxgran.fit.targets`). Fitted parameters are optimised in an
unconstrained space (:mod:`jaxgran.fit.bounds`: log for positive parameters, a sigmoid onto
``(lo, hi)`` where bounds are given). Gradients come from forward mode (one tangent per fitted
parameter, batched with ``vmap``: cheapest for a handful of scalars, no memory growth) or
reverse mode (``jax.grad`` through the driver's per-save-interval checkpoints). The steps are
an optax optimiser's (Adam by default) or Levenberg-Marquardt's (:class:`LevenbergMarquardt`:
Gauss-Newton on the targets' residuals with their forward-mode or central-difference Jacobian,
damped where a step fails; a few iterations on least-squares problems of a handful of
parameters).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..core.errors import JaxgranError, ParameterError, is_number, require
from ..core.params import Params
from ..run.driver import check_stability, plan, setup, simulate_pure
from ..setup.scenes import Scene
from . import history as fit_history
from .bounds import Bound, bound_for
from .targets import Target, abscissa, interpolate, observe, squared_error

MODES = ("auto", "forward", "reverse")
FORWARD_MAX = 4  # mode="auto": forward mode up to this many fitted parameters
LEARNING_RATE = 0.05  # default Adam step in the unconstrained space (about 5 % of a log param)


@dataclass(frozen=True)
class Objective:
    """The calibration loss as a pure function of the unconstrained parameters (static,
    hashable: a new start, base Params or target data reuses the compiled loss).

    Args:
        scene: the Scene; fit: names of the fitted Params fields; bounds: their Bounds;
        kinds: the targets' observables; t_end, save_every: the run's time plan [s].
    """

    scene: Scene
    fit: tuple[str, ...]
    bounds: tuple[Bound, ...]
    kinds: tuple
    t_end: float
    save_every: float

    @property
    def save_times(self) -> np.ndarray:
        n_saves = plan(self.scene, self.t_end, self.save_every)[0]
        return np.arange(n_saves + 1) * self.save_every

    def params(self, u, base: Params) -> Params:
        """``base`` with the fitted fields set from the unconstrained ``u``."""
        dtype = self.scene.dtype  # a float32 scene stays float32 when u is float64
        return base.replace(
            **{n: b.to_param(u[i]).astype(dtype) for i, (n, b) in enumerate(zip(self.fit, self.bounds))}
        )

    def unconstrained(self, params: Params) -> np.ndarray:
        return np.array(
            [b.to_unconstrained(float(getattr(params, n))) for n, b in zip(self.fit, self.bounds)]
        )

    def curves(self, u, base: Params, start=None) -> tuple:
        """The simulated ``(x, y)`` curve of every target, from ``start`` (a State to continue
        from; None: the scene's initial state)."""
        traj = simulate_pure(self.scene, self.params(u, base), self.t_end, self.save_every,
                             initial_state=start)
        return tuple(observe(kind, traj, self.save_times) for kind in self.kinds)

    def loss_and_curves(self, u, base: Params, data, start=None):
        """The weighted sum of the targets' mean squared errors (in the dtype of ``u``) and
        the simulated curves ``(x, y)``. ``data``: per target ``(t, values, weight)`` arrays."""
        total = jnp.zeros((), u.dtype)
        curves = self.curves(u, base, start)
        for (x, y), (t, v, w) in zip(curves, data):
            total = total + squared_error(t, v, w, x, jnp.asarray(y, u.dtype))
        return total, curves

    def loss(self, u, base: Params, data, start=None) -> jax.Array:
        return self.loss_and_curves(u, base, data, start)[0]

    def residuals_and_curves(self, u, base: Params, data, start=None):
        """The residuals ``sqrt(weight / n) (y(t_i) - values_i)`` of every target, joined
        (their squares sum to the loss), and the simulated curves."""
        curves = self.curves(u, base, start)
        parts = [jnp.sqrt(w / t.shape[0]) * (interpolate(t, x, jnp.asarray(y, u.dtype)) - v)
                 for (x, y), (t, v, w) in zip(curves, data)]
        return jnp.concatenate(parts), curves


@partial(jax.jit, static_argnames=("objective", "mode"))
def value_and_grad(objective: Objective, mode: str, u, base, data, start=None):
    """``((loss, curves), gradient)`` in the unconstrained space, by ``mode`` ``"forward"``
    (one ``jvp`` tangent per fitted parameter, batched with ``vmap``) or ``"reverse"``
    (``jax.grad``), of runs from ``start`` (None: the scene's initial state). The curves come
    along at no extra cost, so the final evaluation of a calibration reuses the same compiled
    function."""
    f = lambda v: objective.loss_and_curves(v, base, data, start)  # noqa: E731
    if mode == "reverse":
        return jax.value_and_grad(f, has_aux=True)(u)
    basis = jnp.eye(u.shape[0], dtype=u.dtype)
    jvp = lambda e: jax.jvp(f, (u,), (e,))  # noqa: E731
    value, (dloss, _) = jax.vmap(jvp, out_axes=(None, 0))(basis)
    return value, dloss


@partial(jax.jit, static_argnames=("objective",))
def residuals_and_jacobian(objective: Objective, u, base, data, start=None):
    """``(residuals, jacobian, curves)`` in the unconstrained space: the Jacobian
    ``(n_residuals, n_fit)`` by forward mode, one ``jvp`` tangent per fitted parameter."""
    f = lambda v: objective.residuals_and_curves(v, base, data, start)  # noqa: E731
    basis = jnp.eye(u.shape[0], dtype=u.dtype)
    jvp = lambda e: jax.jvp(f, (u,), (e,))  # noqa: E731
    (r, curves), (dr, _) = jax.vmap(jvp, out_axes=(None, 0))(basis)
    return r, dr.T, curves


@partial(jax.jit, static_argnames=("objective",))
def residuals_and_curves(objective: Objective, u, base, data, start=None):
    """``(residuals, curves)`` of one run (no derivatives)."""
    return objective.residuals_and_curves(u, base, data, start)


def difference_jacobian(objective: Objective, u, base, data, start, step: float):
    """The residuals' Jacobian by central differences of ``step`` in each unconstrained
    parameter (``2 n_fit`` runs)."""
    cols = []
    for k in range(u.shape[0]):
        e = jnp.zeros_like(u).at[k].set(step)
        hi = residuals_and_curves(objective, u + e, base, data, start)[0]
        lo = residuals_and_curves(objective, u - e, base, data, start)[0]
        cols.append((hi - lo) / (2.0 * step))
    return jnp.stack(cols, -1)


@dataclass(frozen=True)
class LevenbergMarquardt:
    """Levenberg-Marquardt steps for :func:`calibrate`: from the best iterate so far, with
    residuals ``r`` and Jacobian ``J`` there, the step ``delta`` solves
    ``(J^T J + lam diag(J^T J)) delta = -J^T r`` (Marquardt's scaling), its largest component
    capped (unconstrained units: 0.5 is a factor e^0.5 = 1.65 of a log-parametrised value).
    An iterate that lowers the loss becomes the best, divides ``lam`` by ``decrease`` and
    doubles the cap (up to ``max_step``); one that does not is dropped, multiplies ``lam`` by
    ``increase`` and halves the cap, so that a failed step is followed by a shorter one even
    where the cap, not the damping, set its length.

    The Jacobian: forward mode (``difference_step=None``; every iterate one run with its
    tangents), or central differences of ``difference_step`` in the unconstrained space, taken
    only at an iterate that becomes the best (``2 n_fit`` more runs; a dropped iterate costs
    one run). Differences are for losses whose exact derivative does not describe their
    response to a finite change: long explicit flow runs, whose tangents grow exponentially
    even where the flow itself is steady (docs/theory.md, Calibration).

    Args:
        lam: the starting damping [-] (> 0); increase, decrease: its factors (> 1);
        max_step: the largest cap on a step's largest unconstrained component (> 0);
        difference_step: None, or the central-difference step (> 0, unconstrained units).
    """

    lam: float = 1e-2
    increase: float = 4.0
    decrease: float = 3.0
    max_step: float = 0.5
    difference_step: float | None = None

    def __post_init__(self):
        for name, lo in (("lam", 0.0), ("increase", 1.0), ("decrease", 1.0), ("max_step", 0.0)):
            value = getattr(self, name)
            require(is_number(value) and value > lo, name, value, f"{name} > {lo:g}")
        h = self.difference_step
        require(h is None or (is_number(h) and h > 0), "difference_step", h, "None or > 0")

    def init(self, u, n_residuals: int) -> dict:
        """The state before the first iterate: no best yet (its loss infinite)."""
        n = u.shape[0]
        return {"u": jnp.asarray(u), "r": jnp.zeros(n_residuals, u.dtype),
                "J": jnp.zeros((n_residuals, n), u.dtype), "loss": jnp.asarray(np.inf, u.dtype),
                "lam": jnp.asarray(self.lam, u.dtype), "cap": jnp.asarray(self.max_step, u.dtype)}

    def improves(self, state: dict, r) -> bool:
        """Whether residuals ``r`` lower the best loss of ``state``."""
        return float(jnp.sum(r * r)) < float(state["loss"])

    def update(self, state: dict, u, r, J) -> tuple:
        """``(next iterate, new state)`` after the iterate ``u`` with residuals ``r`` and
        Jacobian ``J`` (needed only where ``u`` improves on the best)."""
        loss = float(jnp.sum(r * r))
        if loss < float(state["loss"]):
            state = {"u": u, "r": r, "J": J, "loss": jnp.asarray(loss, u.dtype),
                     "lam": state["lam"] / self.decrease,
                     "cap": jnp.minimum(2.0 * state["cap"], self.max_step)}
        else:
            state = dict(state, lam=state["lam"] * self.increase, cap=0.5 * state["cap"])
        Jb, rb = np.asarray(state["J"], float), np.asarray(state["r"], float)
        H, g = Jb.T @ Jb, Jb.T @ rb
        scale = np.diag(H) + 1e-12 * max(float(np.max(np.diag(H), initial=0.0)), 1e-300)
        delta = -np.linalg.solve(H + float(state["lam"]) * np.diag(scale), g)
        big, cap = float(np.max(np.abs(delta), initial=0.0)), float(state["cap"])
        if big > cap:
            delta *= cap / big
        return jnp.asarray(np.asarray(state["u"], float) + delta, u.dtype), state


_setup = jax.jit(setup, static_argnums=0)


@dataclass(frozen=True)
class FitResult:
    """What :func:`calibrate` found.

    Attributes:
        params: the fitted Params (the last iterate; with :class:`LevenbergMarquardt` the best).
        loss: the loss at every iterate, ``(iterations + 1,)`` (the last at ``params``).
        history: fitted parameter -> its value at every iterate, ``(iterations + 1,)``.
        curves: per target, ``(x, y)`` of the simulated curve at ``params`` (x: save times [s]).
        targets: the targets fitted.
        iterations: optimiser steps taken in all (resumed ones included).
        wall_s: wall-clock time of this call [s] (compilation included).
        mode: the gradient mode used (``"forward"`` or ``"reverse"``).
    """

    params: Params
    loss: np.ndarray
    history: dict
    curves: tuple
    targets: tuple
    iterations: int
    wall_s: float
    mode: str


def default_optimizer() -> optax.GradientTransformation:
    """Adam with step :data:`LEARNING_RATE` in the unconstrained space."""
    return optax.adam(LEARNING_RATE)


def resolve_mode(mode: str, n_fit: int) -> str:
    """``"auto"``: forward mode for at most :data:`FORWARD_MAX` parameters, else reverse."""
    require(mode in MODES, "mode", mode, f"one of {MODES}")
    if mode == "auto":
        return "forward" if n_fit <= FORWARD_MAX else "reverse"
    return mode


def time_plan(targets, t_end: float | None, save_every: float | None):
    """(t_end, save_every) [s]: by default the last target time, saved at about the targets'
    median spacing (at most 1000 saves), a whole number of saves."""
    timed = [tg for tg in targets if abscissa(tg.kind) == "t"]
    require(bool(timed) or t_end is not None, "t_end", t_end, "a value when no target is a time curve")
    t_max = float(max((max(tg.t) for tg in timed), default=t_end or 0.0))
    if save_every is None:
        end = t_max if t_end is None else float(t_end)
        gaps = [np.median(np.diff(np.unique(tg.t))) for tg in timed if len(set(tg.t)) > 1]
        spacing = float(min(gaps)) if gaps else end
        n = int(min(max(math.ceil(end / spacing - 1e-9), 1), 1000)) if spacing > 0 else 1
        every = end / n
    else:
        every = float(save_every)
        end = every * max(1, math.ceil(t_max / every - 1e-9)) if t_end is None else float(t_end)
    require(end > 0, "t_end", end, "t_end > 0 [s] (targets beyond t = 0)")
    return end, every


def _targets(targets) -> tuple[Target, ...]:
    targets = (targets,) if isinstance(targets, Target) else tuple(targets)
    require(
        len(targets) >= 1 and all(isinstance(tg, Target) for tg in targets),
        "targets",
        targets,
        "one Target or a sequence of Targets",
    )
    return targets


def _fingerprint(objective: Objective, params0: Params, targets, start=None, steps_by=None) -> str:
    scene = json.dumps(dataclasses.asdict(objective.scene), default=str, sort_keys=True)
    digest = None
    if start is not None:
        h = hashlib.sha256()
        for leaf in jax.tree_util.tree_leaves(start):
            h.update(np.asarray(leaf).tobytes())
        digest = h.hexdigest()
    return json.dumps(
        {
            "initial_state": digest,
            "scene": scene,
            "params0": params0.to_dict(),
            "fit": objective.fit,
            "bounds": [b.describe() for b in objective.bounds],
            "targets": [tg.to_dict() for tg in targets],
            "t_end": objective.t_end,
            "save_every": objective.save_every,
            **({} if steps_by is None else {"optimizer": dataclasses.asdict(steps_by)}),
        },
        sort_keys=True,
    )


def _check_substeps(objective: Objective, params: Params, iteration: int) -> None:
    """Refuse an iterate whose operators would need more sub-steps than the scene's cap."""
    scene = objective.scene
    dt = plan(scene, objective.t_end, objective.save_every)[2]
    kin, state = _setup(scene, params)
    try:
        check_stability(scene, state, params, kin, dt)
    except ParameterError as e:
        fitted = {n: float(getattr(params, n)) for n in objective.fit}
        raise ParameterError(
            e.field,
            e.value,
            f"{e.allowed}; at calibration iteration {iteration}, {fitted} (narrow the bounds)",
        ) from e


def calibrate(
    scene,
    params0: Params,
    targets,
    fit=("chi",),
    optimizer=None,
    steps: int = 100,
    bounds: dict | None = None,
    mode: str = "auto",
    history: str | None = None,
    t_end: float | None = None,
    save_every: float | None = None,
    progress: bool = False,
    initial_state=None,
) -> FitResult:
    """Fit the ``fit`` fields of ``params0`` so that ``scene`` reproduces ``targets``.

    Args:
        scene: the Scene (its ``precision`` sets the loss dtype: float64 for tight fits).
        params0: the starting Params; fields not in ``fit`` stay fixed.
        targets: a :class:`Target` or a sequence of them.
        fit: names of the Params fields to fit.
        optimizer: an optax GradientTransformation on the unconstrained parameters (default:
            Adam, step 0.05, about 5 % of a log-parametrised value per step), or a
            :class:`LevenbergMarquardt` (``params`` is then the best iterate).
        steps: total number of optimiser steps (a resumed calibration counts its earlier ones).
        bounds: name -> ``(lo, hi)`` (either may be None) overriding
            :data:`jaxgran.fit.bounds.DEFAULT_BOUNDS` (log for positive parameters, sigmoid for
            fill (0, 1) and repose (0, 90) [deg]); the start must lie strictly inside.
        mode: ``"forward"``, ``"reverse"`` or ``"auto"`` (forward up to 4 fitted parameters).
        history: a ``.json`` (or ``.h5``) file written after every step; if it exists and
            belongs to the same problem, the calibration continues from its last step.
        t_end, save_every: the run's time plan [s] (default: :func:`time_plan`).
        progress: print one line per step to stderr.
        initial_state: a State to start every run from (e.g. ``simulate(...).final`` of a
            spin-up to steady rolling, as in ``jaxgran.simulate``); the runs then cover
            ``t_end`` from it and the targets' times count from its start. None: the scene's
            initial state.
    Returns:
        a :class:`FitResult`.
    Raises:
        ParameterError: a bad input, or an iterate that would need more operator sub-steps
            than ``scene.scheme.max_substeps``.
    """
    start_clock = time.perf_counter()
    targets = _targets(targets)
    fit = (fit,) if isinstance(fit, str) else tuple(fit)
    fields = {f.name for f in dataclasses.fields(Params)}
    for name in fit:
        require(name in fields, "fit", name, f"Params fields from {sorted(fields)}")
    require(len(set(fit)) == len(fit) >= 1, "fit", fit, "at least one field, each once")
    require(isinstance(steps, int) and steps >= 0, "steps", steps, "an integer >= 0")
    lm = isinstance(optimizer, LevenbergMarquardt)
    require(not lm or mode in ("auto", "forward"), "mode", mode,
            "'auto' or 'forward' with LevenbergMarquardt (its Jacobian: forward mode or differences)")
    mode = "forward" if lm else resolve_mode(mode, len(fit))
    t_end, save_every = time_plan(targets, t_end, save_every)
    plan(scene, t_end, save_every)
    objective = Objective(
        scene,
        fit,
        tuple(bound_for(n, bounds) for n in fit),
        tuple(tg.kind for tg in targets),
        t_end,
        save_every,
    )
    for name, b in zip(fit, objective.bounds):
        x = float(getattr(params0, name))
        require(b.contains(x), name, x, f"a start inside its bounds {b.describe()}")
    for tg in (tg for tg in targets if abscissa(tg.kind) == "t"):
        require(
            min(tg.t) >= -1e-12 and max(tg.t) <= t_end * (1 + 1e-12),
            "targets",
            tg.name,
            f"target times within [0, t_end = {t_end:g}] s",
        )

    dtype = jnp.result_type(float)
    data = tuple(
        (jnp.asarray(tg.t, dtype), jnp.asarray(tg.values, dtype), jnp.asarray(tg.weight, dtype))
        for tg in targets
    )
    optimizer = optimizer or default_optimizer()
    u = jnp.asarray(objective.unconstrained(params0), dtype)
    opt_state = optimizer.init(u, sum(len(tg.t) for tg in targets)) if lm else optimizer.init(u)

    def physical(row):
        return [float(b.to_param(v)) for b, v in zip(objective.bounds, row)]

    us, losses = [np.asarray(u).tolist()], []
    ps = [physical(us[0])]
    key = _fingerprint(objective, params0, targets, initial_state, optimizer if lm else None)
    if history is not None and (record := fit_history.load(history)) is not None:
        if record["fingerprint"] != key:
            raise JaxgranError(
                f"cannot resume {history}: it holds another calibration "
                "(scene, start, fit, bounds, targets or time plan differ)"
            )
        us, losses, ps = record["u"], record["loss"], record["params"]
        u = jnp.asarray(us[-1], dtype)
        opt_state = fit_history.decode_tree(record["opt_state"], opt_state)
    for i in range(len(losses), steps):
        _check_substeps(objective, objective.params(u, params0), i)
        if lm and optimizer.difference_step is None:
            r, J, _ = residuals_and_jacobian(objective, u, params0, data, initial_state)
            loss, grad = jnp.sum(r * r), 2.0 * J.T @ r
        elif lm:
            r = residuals_and_curves(objective, u, params0, data, initial_state)[0]
            J = (difference_jacobian(objective, u, params0, data, initial_state, optimizer.difference_step)
                 if optimizer.improves(opt_state, r) else None)
            loss, grad = jnp.sum(r * r), (2.0 * J.T @ r if J is not None else jnp.zeros_like(u))
        else:
            (loss, _), grad = value_and_grad(objective, mode, u, params0, data, initial_state)
        if not (np.isfinite(float(loss)) and np.all(np.isfinite(np.asarray(grad)))):
            raise JaxgranError(
                f"calibration iteration {i}: non-finite loss or gradient at {dict(zip(fit, ps[-1]))}"
            )
        if lm:
            u, opt_state = optimizer.update(opt_state, u, r, J)
        else:
            updates, opt_state = optimizer.update(grad, opt_state, u)
            u = optax.apply_updates(u, updates)
        losses.append(float(loss))
        us.append(np.asarray(u).tolist())
        ps.append(physical(us[-1]))
        if history is not None:
            fit_history.save(
                history,
                {
                    "fingerprint": key,
                    "fit": list(fit),
                    "mode": mode,
                    "loss": losses,
                    "u": us,
                    "params": ps,
                    "opt_state": fit_history.encode_tree(opt_state),
                },
            )
        if progress:
            sys.stderr.write(
                f"[calibrate] step {i + 1}/{steps} loss {float(loss):.6g} {dict(zip(fit, ps[-1]))}\n"
            )

    if lm and losses:  # the best iterate, not the last proposal
        u = jnp.asarray(opt_state["u"], dtype)
        ps = ps[:-1] + [physical(np.asarray(u).tolist())]
    _check_substeps(objective, objective.params(u, params0), len(losses))
    if lm:  # no derivatives needed
        r, curves = residuals_and_curves(objective, u, params0, data, initial_state)
        final_loss = jnp.sum(r * r)
    else:
        (final_loss, curves), _ = value_and_grad(objective, mode, u, params0, data, initial_state)
    rows = np.array(ps, float).reshape(len(ps), len(fit))
    fitted = params0.replace(**{n: float(v) for n, v in zip(fit, rows[-1])})
    return FitResult(
        params=fitted,
        loss=np.asarray(losses + [float(final_loss)]),
        history={n: rows[:, i] for i, n in enumerate(fit)},
        curves=tuple((np.asarray(x), np.asarray(y)) for x, y in curves),
        targets=targets,
        iterations=len(losses),
        wall_s=time.perf_counter() - start_clock,
        mode=mode,
    )


__all__ = [
    "FitResult",
    "LevenbergMarquardt",
    "Objective",
    "Target",
    "calibrate",
    "default_optimizer",
    "difference_jacobian",
    "residuals_and_curves",
    "residuals_and_jacobian",
    "resolve_mode",
    "time_plan",
    "value_and_grad",
]
