"""Parameter studies: every combination of a grid of Params values, run as vmapped batches
sharded over the available devices.

Cost under ``vmap``: each operator sub-steps under the static cap ``scene.scheme.max_substeps``
with ``lax.cond`` (:mod:`jaxgran.core.substeps`), and a batched ``cond`` becomes a select that runs
both branches, so every member of a batch pays the full cap of sub-steps of every operator in
every step, whatever its own stability limit asks for. Give a sweep's scene a cap just above
what its stiffest combination needs (the sweep refuses a combination that needs more).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from functools import lru_cache, partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..analysis import metrics
from ..core.errors import ParameterError, require
from ..core.params import Params
from ..run.driver import check_body_speed, plan, setup, simulate_pure
from ..run.step import stable_substeps

MEMORY_BUDGET = 2**30  # bytes of saved fields a default batch may hold (all devices together)


def mixing_index_curve(traj):
    """The default sweep output: M(t) at every save (:func:`jaxgran.analysis.metrics.mixing_index`)."""
    return metrics.mixing_index(traj)


@dataclass(frozen=True)
class SweepResult:
    """Outputs of a sweep on its grid.

    Attributes:
        names: the swept Params fields, in grid order.
        axes: name -> the values swept along that axis.
        t: save times [s], ``(n_saves + 1,)``.
        outputs: the pytree returned by ``outputs(traj)``, every leaf with leading axes
            ``(len(axes[names[0]]), len(axes[names[1]]), ...)``.
        n_devices: devices the batches were sharded over; batch_size: runs per compiled call;
        n_batches: compiled calls made; wall_s: wall-clock time [s] (compilation included).
    """

    names: tuple
    axes: dict
    t: np.ndarray
    outputs: object
    n_devices: int
    batch_size: int
    n_batches: int
    wall_s: float

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(self.axes[n]) for n in self.names)

    def __getitem__(self, key):
        """``result[key]`` is ``result.outputs[key]`` (outputs given as a dict)."""
        return self.outputs[key]


def _run(scene, params, names, t_end, save_every, outputs, values):
    traj = simulate_pure(scene, params.replace(**dict(zip(names, values))), t_end, save_every)
    return outputs(traj)


@partial(jax.jit, static_argnums=(0, 2, 3, 4, 5))
def _batch(scene, params, names, t_end, save_every, outputs, values):
    return jax.vmap(lambda v: _run(scene, params, names, t_end, save_every, outputs, v))(values)


_setup = jax.jit(setup, static_argnums=0)


@partial(jax.jit, static_argnums=(0, 2))
def _batch_stable_dt(scene, params, names, values):
    def one(v):
        p = params.replace(**dict(zip(names, v)))
        kin, state = setup(scene, p)
        return stable_substeps(scene, state, p, kin)

    return jax.vmap(one)(values)


def _check_substeps(scene, params, names, columns, dt) -> None:
    """Refuse a combination whose operators need more sub-steps than the scene's cap, or, in a
    flow scene, a step above the mechanics' elastic limit (it is not sub-stepped)."""
    cap = scene.scheme.max_substeps
    for effect, h in _batch_stable_dt(scene, params, names, columns).items():
        h = np.asarray(h, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(h > 0, np.ceil(dt / h), np.inf)
        ok = dt <= h * (1 + 1e-9) if effect == "mechanics" else need <= cap
        bad = np.flatnonzero(~ok)
        if bad.size:
            i = int(bad[0])
            combo = {n: float(c[i]) for n, c in zip(names, columns)}
            if effect == "mechanics":
                raise ParameterError("dt", dt, f"dt <= {h[i]:.4g} s at {combo}: the mechanics step's limit "
                                     f"{scene.motion.safety:g} dx / c_p for every combination (lower dt, "
                                     "or sweep E only up to the E the scene's step was sized for)")
            raise ParameterError(
                "dt",
                dt,
                f"at most {cap} sub-steps per step for every "
                f"combination; {effect} needs {need[i]:g} at {combo} "
                "(raise scheme.max_substeps or lower dt)",
            )


def _check_bodies(scene, params, names, columns, dt) -> None:
    """Each combination of a scene with moving bodies through the driver's refusals of its
    params and of its bodies' speed (:func:`jaxgran.run.driver.check_body_speed`), the
    refusal naming the combination."""
    if not getattr(scene.motion, "bodies", ()):
        return
    for i in range(columns[0].size):
        combo = {n: float(c[i]) for n, c in zip(names, columns)}
        p = params.replace(**combo)
        try:
            scene.motion.check_params(p)
            check_body_speed(scene, _setup(scene, p)[1], p, dt)
        except ParameterError as err:
            raise ParameterError(err.field, err.value, f"{err.allowed} (at {combo})") from None


@lru_cache(maxsize=64)
def _n_species(scene) -> int:
    """Species of the scene's initial state (shapes do not depend on the params; traced once
    per scene, not per sweep)."""
    return int(jax.eval_shape(lambda p: setup(scene, p)[1].conc, Params()).shape[0])


def _default_batch(scene, n_runs: int, n_saves: int, n_species: int) -> int:
    """All runs in one batch unless their saved fields exceed :data:`MEMORY_BUDGET`."""
    per_run = 3 * (n_saves + 1) * (1 + n_species) * scene.grid.n_cells * scene.dtype.itemsize
    return max(1, min(n_runs, MEMORY_BUDGET // max(per_run, 1)))


def sweep(
    scene,
    params: Params,
    grid: dict,
    t_end: float,
    save_every: float,
    outputs=None,
    batch_size: int | None = None,
    devices=None,
) -> SweepResult:
    """Run ``scene`` for every combination of the ``grid`` values of Params fields.

    Args:
        scene: the Scene (every combination shares its shapes, effects and ``dt``).
        params: the Params of the fields not swept.
        grid: field name -> values, e.g. ``{"chi": [0.05, 0.1], "fill": [0.3, 0.4]}``; the
            result's leading axes follow this order.
        t_end, save_every: the time plan [s] (as :func:`jaxgran.simulate`).
        outputs: ``traj -> pytree`` reducing each run to what is kept (default: the mixing
            index at every save, :func:`mixing_index_curve`); traced under ``vmap``.
        batch_size: runs per compiled call (default: all, unless their saved fields would
            exceed :data:`MEMORY_BUDGET`); rounded up to a multiple of the device count, and
            the last batch padded, so one compilation serves every batch.
        devices: devices to shard each batch over (default: ``jax.devices()``), along a 1D mesh.
    Returns:
        a :class:`SweepResult`.

    Every member of a batch pays the full sub-step cap ``scene.scheme.max_substeps`` of each
    operator (see the module docstring): keep the cap small for sweeps.
    """
    start = time.perf_counter()
    require(isinstance(grid, dict) and len(grid) >= 1, "grid", grid, "a dict field -> values")
    fields = {f.name for f in dataclasses.fields(Params)}
    names = tuple(grid)
    axes = {}
    for name in names:
        require(name in fields, "grid", name, f"Params fields from {sorted(fields)}")
        v = np.atleast_1d(np.asarray(grid[name], float))
        require(
            v.ndim == 1 and v.size >= 1 and bool(np.all(np.isfinite(v))),
            f"grid[{name!r}]",
            grid[name],
            "a non-empty list of finite numbers",
        )
        axes[name] = v
    n_saves, _, dt = plan(scene, t_end, save_every)
    mesh_values = np.meshgrid(*axes.values(), indexing="ij")
    columns = [m.ravel() for m in mesh_values]
    n_runs = columns[0].size
    params.replace(**{n: c for n, c in zip(names, columns)})  # validate every value at once
    dtype = scene.dtype
    _check_substeps(scene, params, names, tuple(jnp.asarray(c, dtype) for c in columns), dt)
    _check_bodies(scene, params, names, columns, dt)

    devices = list(devices) if devices is not None else jax.devices()
    n_dev = len(devices)
    n_species = _n_species(scene)
    batch = batch_size or _default_batch(scene, n_runs, n_saves, n_species)
    require(batch >= 1, "batch_size", batch_size, "batch_size >= 1")
    batch = n_dev * math.ceil(batch / n_dev)
    n_batches = math.ceil(n_runs / batch)
    pad = n_batches * batch - n_runs
    columns = [np.concatenate([c, np.full(pad, c[-1])]) for c in columns]
    sharding = NamedSharding(Mesh(np.asarray(devices), ("batch",)), PartitionSpec("batch"))
    outputs = outputs or mixing_index_curve

    pieces = []
    for b in range(n_batches):
        part = tuple(
            jax.device_put(jnp.asarray(c[b * batch : (b + 1) * batch], dtype), sharding) for c in columns
        )
        out = _batch(scene, params, names, t_end, save_every, outputs, part)
        pieces.append(jax.tree_util.tree_map(np.asarray, out))
    shape = tuple(v.size for v in axes.values())
    result = jax.tree_util.tree_map(
        lambda *xs: np.concatenate(xs)[:n_runs].reshape(shape + xs[0].shape[1:]), *pieces
    )
    return SweepResult(
        names=names,
        axes=axes,
        t=np.arange(n_saves + 1) * save_every,
        outputs=result,
        n_devices=n_dev,
        batch_size=batch,
        n_batches=n_batches,
        wall_s=time.perf_counter() - start,
    )
