"""Writing run files: a run appended save by save in HDF5 single-writer/multiple-reader (SWMR)
mode, so :func:`jaxgran.io.load` and ``jaxgran plot`` read it while it runs, and resumable after
a kill (layout in :mod:`jaxgran.io.hdf5`).

A save goes to disk in two flushes: first the mechanics series, ``step``, ``evf`` and ``conc``,
then ``t``, which is created with NaN as its fill value. A reader, or a resume after a kill,
counts the saves every series holds whose time is written (:func:`jaxgran.io.hdf5.complete_saves`),
so it never takes a save whose fields are still on their way.

SWMR writing releases HDF5's own file lock, so the writer holds a shared advisory lock (``flock``)
on the file until it closes: a second writer (a resume, or a new run to the same path) is refused
while a run writes the file, and a file whose writer was killed (HDF5 then refuses to open it for
writing again) is recognised as free and rewritten before a resume.
"""

from __future__ import annotations

import dataclasses
import json
import os

import h5py
import jax
import jax.numpy as jnp
import numpy as np

from ..core.errors import JaxgranError
from ..core.state import State
from ..mechanics.lagrangian import MECHANICS_FIELDS
from .hdf5 import FORMAT, attr, complete_saves, params_json, scene_json

try:
    import fcntl
except ImportError:  # Windows: no flock; a killed run's file is then left for h5clear
    fcntl = None  # type: ignore[assignment]


def cell_velocity(face_vel) -> np.ndarray:
    """Cell-centre velocity ``(dim, *grid)`` [m/s]: the mean of the two face-normal velocities
    of each cell along each axis."""
    out = []
    for a, u in enumerate(face_vel):
        u = np.asarray(u)
        n = u.shape[a] - 1
        out.append(0.5 * (np.take(u, np.arange(n), axis=a) + np.take(u, np.arange(1, n + 1), axis=a)))
    return np.stack(out)


def _differences(name: str, stored: str, now: str, limit: int = 4) -> str:
    """``name.key: A in the file, B now`` for the first ``limit`` keys on which two JSON
    objects differ (nested keys joined by dots)."""
    def flat(obj, prefix):
        if isinstance(obj, dict):
            return {k: v for key, val in obj.items() for k, v in flat(val, f"{prefix}.{key}").items()}
        return {prefix: obj}

    try:
        a, b = flat(json.loads(stored), name), flat(json.loads(now), name)
    except (TypeError, ValueError):
        return "unreadable in the file"
    keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    parts = [f"{k}: {a.get(k, 'absent')} in the file, {b.get(k, 'absent')} now" for k in keys[:limit]]
    return "; ".join(parts) + (f"; and {len(keys) - limit} more" if len(keys) > limit else "")


def _in_use(path: str) -> bool:
    """Whether another process holds ``path`` (a writer's or a reader's lock)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # closing the descriptor releases the lock
    return False


def _rewrite(path: str) -> None:
    """Copy a file whose SWMR writer was killed into a fresh file in its place: HDF5 keeps such a
    file marked open for writing and opens it only for reading (SWMR), which sees every flushed
    save."""
    tmp = f"{path}.rewrite"
    with h5py.File(path, "r", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
        dst.attrs.update(src.attrs)
        for name in src:
            src.copy(src[name], dst, name=name)
    os.replace(tmp, path)


def _reopen(path: str) -> h5py.File:
    """``path`` opened for appending; a file left marked open by a killed writer is rewritten."""
    try:
        return h5py.File(path, "a", libver="latest")
    except OSError as e:
        message = str(e)
    if "already open for write" not in message and "unable to lock" not in message:
        raise JaxgranError(f"cannot resume {path}: {message}")
    if fcntl is None:  # no way to tell a running writer from a killed one
        raise JaxgranError(f"cannot resume {path}: a run is writing it, or its writer stopped without "
                           f"closing it (then clear it with `h5clear -s {path}` and resume again)")
    if _in_use(path):
        raise JaxgranError(f"cannot resume {path}: another process has it open (a run still writing it, "
                           "or a reader); resume once it has finished")
    try:
        _rewrite(path)
        return h5py.File(path, "a", libver="latest")
    except OSError as e:
        raise JaxgranError(f"cannot resume {path}: its writer stopped without closing it, and it "
                           f"cannot be rewritten ({e})") from None


class RunWriter:
    """Appends saves of one run to ``path``; with ``resume``, reopens a run of the same scene
    and params and continues after its last complete save. Readers may open the file from the
    end of the first append on."""

    def __init__(self, path: str, scene, params, resume: bool = False, step_plan=None, kinematics=None):
        """``step_plan``: (steps per save, step dt [s]) of the driver; a resumed run must match.
        ``kinematics``: the run's initial Kinematics, stored when the motion is prescribed."""
        self.path = os.fspath(path)
        self._lock: int | None = None
        self._swmr_tried = False
        plan_attr = None if step_plan is None else json.dumps([int(step_plan[0]), float(step_plan[1])])
        if resume and os.path.exists(self.path):
            self.f = _reopen(self.path)
            checks = (("format", FORMAT), ("scene", scene_json(scene)), ("params", params_json(params)))
            for key, value in checks:
                stored = attr(self.f, key)
                if stored != value:
                    self.f.close()
                    verb = "differ" if key == "params" else "differs"
                    what = _differences(key, stored, value) if key != "format" else f"{stored!r} vs {value!r}"
                    raise JaxgranError(f"cannot resume {self.path}: its {key} {verb} from this run's "
                                       f"({what})")
            stored = attr(self.f, "step_plan") if "step_plan" in self.f.attrs else None
            if plan_attr is not None and stored is not None and stored != plan_attr:
                self.f.close()
                raise JaxgranError(f"cannot resume {self.path}: it was saved every {stored} "
                                   f"(steps per save, dt), this run asks for {plan_attr}")
            self._cut_to_complete_saves()
            if self.n_saved:
                self._start_swmr()
            return
        # HDF5 empties the file before it tries the lock, so a file in use is refused here first
        if os.path.isfile(self.path) and fcntl is not None and _in_use(self.path):
            raise JaxgranError(f"cannot write run file {self.path}: another process has it open (a run "
                               "writing it, or a reader)")
        try:
            self.f = h5py.File(self.path, "w", libver="latest")
        except OSError as e:
            raise JaxgranError(f"cannot write run file {self.path}: {e}") from None
        a = self.f.attrs
        a["format"], a["jaxgran_version"], a["jax_version"] = FORMAT, _version(), jax.__version__
        a["scene"], a["params"] = scene_json(scene), params_json(params)
        if plan_attr is not None:
            a["step_plan"] = plan_attr
        g = scene.grid
        gg = self.f.create_group("grid")
        gg.attrs["shape"], gg.attrs["dx"] = np.asarray(g.shape), g.dx
        gg.attrs["origin"], gg.attrs["periodic"] = np.asarray(g.origin), np.asarray(g.periodic)
        self.f.create_group("fields")
        self._write_static(scene, kinematics)
        self.f.flush()

    def _write_static(self, scene, kin) -> None:
        """The fields that do not change in time: walls and bodies, and a prescribed motion's
        kinematics."""
        motion = scene.motion
        self.f["grid"].create_dataset("solid", data=np.asarray(motion.solid(scene.grid), np.uint8))
        if kin is not None and not motion.computed:
            k = self.f.create_group("kinematics")
            k.create_dataset("velocity", data=cell_velocity(kin.face_vel))
            k.create_dataset("gamma_dot", data=np.asarray(kin.gamma_dot))

    def _start_swmr(self) -> None:
        """Let readers in (SWMR); from here on no dataset or attribute can be added. A file written
        before SWMR (superblock version < 3) stays locked by HDF5 until the run ends."""
        self._swmr_tried = True
        try:
            self.f.swmr_mode = True
        except (RuntimeError, ValueError):
            return
        if fcntl is not None:
            self._lock = os.open(self.path, os.O_RDONLY)
            fcntl.flock(self._lock, fcntl.LOCK_SH)

    def _cut_to_complete_saves(self) -> None:
        """Cut every series to the complete saves (a run killed inside an append)."""
        n = complete_saves(self.f, "mechanics")
        for name in ("t", "step", "fields/evf", "fields/conc", *(f"mechanics/{k}" for k in MECHANICS_FIELDS)):
            ds = self.f.get(name)
            if isinstance(ds, h5py.Dataset) and ds.shape[0] > n:
                ds.resize(n, axis=0)

    @property
    def n_saved(self) -> int:
        return int(self.f["t"].shape[0]) if "t" in self.f else 0

    def _extend(self, name: str, data: np.ndarray, fill=None) -> None:
        if name not in self.f:
            self.f.create_dataset(name, data=data, maxshape=(None,) + data.shape[1:],
                                  chunks=(1,) + data.shape[1:], fillvalue=fill)
            return
        ds = self.f[name]
        n = ds.shape[0]
        ds.resize(n + len(data), axis=0)
        ds[n:] = data

    def append(self, t, evf, conc, step, mechanics=None) -> None:
        """Append saves (leading axis) and flush them; ``mechanics``: a dict of the
        :data:`MECHANICS_FIELDS` series, in runs with the computed mechanics. ``t`` goes last,
        after a flush of the others, so a save counts only once all of it is on disk."""
        for name, data in (mechanics or {}).items():
            self._extend(f"mechanics/{name}", np.asarray(data))
        self._extend("step", np.asarray(step, np.int64))
        self._extend("fields/evf", np.asarray(evf))
        self._extend("fields/conc", np.asarray(conc))
        self.f.flush()
        t = np.asarray(t)
        self._extend("t", t, fill=np.array(np.nan, t.dtype))
        self.f.flush()
        if not self._swmr_tried:
            self._start_swmr()

    def read(self) -> dict:
        out = {"t": self.f["t"][:], "evf": self.f["fields/evf"][:], "conc": self.f["fields/conc"][:]}
        if "mechanics" in self.f:
            out["mechanics"] = {k: self.f[f"mechanics/{k}"][:] for k in MECHANICS_FIELDS
                                if f"mechanics/{k}" in self.f}
        return out

    def state_at(self, i: int, like: State) -> State:
        """The State at save ``i``, with the dtypes of ``like``."""
        mech = like.mechanics
        if mech is not None:
            saved = {k: np.asarray(self.f[f"mechanics/{k}"][i], getattr(mech, k).dtype)
                     for k in MECHANICS_FIELDS if f"mechanics/{k}" in self.f}
            mech = dataclasses.replace(mech, **saved)
        return State(
            t=jnp.asarray(self.f["t"][i], like.t.dtype),
            step=jnp.asarray(self.f["step"][i], like.step.dtype),
            evf=jnp.asarray(self.f["fields/evf"][i], like.evf.dtype),
            conc=jnp.asarray(self.f["fields/conc"][i], like.conc.dtype),
            substep_ratio=jnp.zeros((), like.substep_ratio.dtype),
            mechanics=mech,
        )

    def close(self) -> None:
        """Close the file (which clears HDF5's open-for-writing mark), then release the lock."""
        self.f.close()
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None


def _version() -> str:
    from ..core.version import __version__

    return __version__
