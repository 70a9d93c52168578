"""Calibration targets: measured curves, and the simulated observables they are compared with.

A :class:`Target` names an observable (``kind``), the abscissae ``t`` at which it was measured
and the measured ``values``. The observable maps a :class:`jaxgran.Trajectory` to a curve
``(x, y)`` with static abscissae ``x`` (the save times for the time curves registered here); the
simulated curve is interpolated linearly at the target's abscissae, so a target keeps its own
sampling (a DEM curve every 0.05 s fits a run saved every 0.1 s) and the loss is differentiable
in the simulated values.

More observables are added with :func:`register_observable`; one that reads the flow solver's
fields (an angle of repose against time, a velocity profile against depth) returns its own
abscissae, and says so with ``abscissa="depth"`` (or any name but ``"t"``), which exempts its
targets from the check that their times lie within the run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..analysis import bed, metrics
from ..core.errors import require


def _time_curve(index):
    def observe(traj, save_times):
        return save_times, index(traj)

    observe.__doc__ = f"{index.__name__} against the save times [s]"
    return observe


def surface_angle(traj):
    """Free-surface angle [deg] per save (flow scenes, 2D): the least-squares line through the
    surface heights of the central half of the grid along x (for a drum: the chord centre)."""
    grid = traj.scene.grid
    lo, hi = grid.origin[0], grid.origin[0] + grid.lengths[0]
    quarter = 0.25 * (hi - lo)
    solid = traj.scene.motion.solid(grid)
    return bed.repose_angle(traj.evf, grid, (lo + quarter, hi - quarter), solid)


# kind -> observe(traj, save_times) -> (x, y): x static (NumPy), y traced, same length
OBSERVABLES: dict[str, Callable] = {
    "mixing_index": _time_curve(metrics.mixing_index),
    "segregation_index": _time_curve(metrics.segregation_index),
    "surface_angle": _time_curve(surface_angle),
}


ABSCISSAE: dict[str, str] = {}  # kind -> what its x is, for kinds whose x is not the time "t"


def register_observable(kind: str, observe: Callable, abscissa: str = "t") -> None:
    """Make ``kind`` usable in :class:`Target`; ``observe(traj, save_times) -> (x, y)`` with
    static ``x`` of the quantity named by ``abscissa`` (``"t"``: time [s])."""
    require(
        isinstance(kind, str) and kind not in OBSERVABLES,
        "kind",
        kind,
        f"a new name (taken: {sorted(OBSERVABLES)})",
    )
    OBSERVABLES[kind] = observe
    if abscissa != "t":
        ABSCISSAE[kind] = abscissa


def abscissa(kind) -> str:
    """What a kind's ``x`` is: ``"t"`` for time curves (callables are taken to be time curves)."""
    return ABSCISSAE.get(kind, "t") if isinstance(kind, str) else "t"


def kind_name(kind) -> str:
    """A stable name of a kind: the registered name, or ``module.qualname`` of a callable."""
    if isinstance(kind, str):
        return kind
    return f"{getattr(kind, '__module__', '?')}.{getattr(kind, '__qualname__', repr(kind))}"


@dataclass(frozen=True)
class Target:
    """A measured curve to fit.

    Args:
        kind: a registered observable (``"mixing_index"``, ``"segregation_index"``,
            ``"surface_angle"`` [deg] of flow scenes; see
            :data:`OBSERVABLES`), or a callable ``traj -> y`` giving one value per save (the
            save times are its abscissae) or ``traj -> (x, y)``.
        t: abscissae of the measurements: times [s] for time curves (within ``[0, t_end]``).
        values: the measured values, one per entry of ``t``.
        weight: factor of this target's mean squared error in the loss [-].
    """

    kind: str | Callable
    t: tuple[float, ...]
    values: tuple[float, ...]
    weight: float = 1.0

    def __post_init__(self):
        if isinstance(self.kind, str):
            require(self.kind in OBSERVABLES, "kind", self.kind, f"one of {sorted(OBSERVABLES)}")
        else:
            require(callable(self.kind), "kind", self.kind, "a registered name or a callable")
        t = np.atleast_1d(np.asarray(self.t, float))
        v = np.atleast_1d(np.asarray(self.values, float))
        require(
            t.ndim == 1 and t.shape == v.shape and t.size >= 1,
            "values",
            v.shape,
            f"one value per abscissa, t has shape {t.shape}",
        )
        require(
            bool(np.all(np.isfinite(t)) and np.all(np.isfinite(v))),
            "values",
            "non-finite",
            "finite t and values",
        )
        require(np.isfinite(self.weight) and self.weight >= 0, "weight", self.weight, "weight >= 0")
        object.__setattr__(self, "t", tuple(t.tolist()))
        object.__setattr__(self, "values", tuple(v.tolist()))
        object.__setattr__(self, "weight", float(self.weight))

    @property
    def name(self) -> str:
        return kind_name(self.kind)

    def observe(self, traj, save_times):
        """The simulated curve ``(x, y)`` of this target's observable."""
        return observe(self.kind, traj, save_times)

    def to_dict(self) -> dict:
        return {"kind": self.name, "t": list(self.t), "values": list(self.values), "weight": self.weight}


def observe(kind, traj, save_times):
    """The simulated curve ``(x, y)`` of observable ``kind`` (a registered name or a callable)."""
    if isinstance(kind, str):
        return OBSERVABLES[kind](traj, save_times)
    out = kind(traj)
    return out if isinstance(out, tuple) else (save_times, out)


def interpolate(t, x, y):
    """Linear interpolation of the simulated ``y(x)`` at ``t`` (``x`` static and increasing)."""
    return jnp.interp(jnp.asarray(t, y.dtype), jnp.asarray(np.asarray(x), y.dtype), y)


def squared_error(target_t, target_values, weight, x, y):
    """``weight * mean((y(t_i) - values_i)^2)`` with ``y(t_i)`` interpolated linearly."""
    return weight * jnp.mean((interpolate(target_t, x, y) - target_values) ** 2)
