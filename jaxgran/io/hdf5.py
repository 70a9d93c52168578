"""HDF5 run files: one file per run, appended per chunk and flushed, resumable, read defensively.

Layout (``docs/hdf5.md``): root attributes ``format``, ``jaxgran_version``, ``jax_version``,
``scene`` (JSON), ``params`` (JSON); datasets ``t`` [s] and ``step`` of shape ``(n_saves,)``;
group ``fields`` with ``evf (n_saves, *grid)`` and ``conc (n_saves, n_species, *grid)``; group
``grid`` with attributes ``shape``, ``dx`` [m], ``origin`` [m], ``periodic`` and the dataset
``solid`` (walls and bodies, when the flow has them); group ``kinematics`` with the static
prescribed flow, ``velocity (dim, *grid)`` [m/s] at cell centres and ``gamma_dot (*grid)``
[1/s], when the flow has them; group ``mechanics`` (runs with the computed mechanics; ``flow`` in
files of format ``jaxgran-run-1``, which :func:`load` still reads) with the series of
:data:`MECHANICS_FIELDS`: nodal ``vel (n_saves, *nodes, dim)`` [m/s], cell ``stress (n_saves, *grid,
4 or 6)`` [Pa], ``eps_p`` [-] and mass fraction ``m`` [-] per cell, nodal contact ``force`` on the
bodies [N], ``torque (n_saves, n_bodies)`` [N m] (2D: per unit depth) and the plastic shear
rate ``gamma_dot`` [1/s] per cell.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field

import h5py
import jax
import jax.numpy as jnp
import numpy as np

from ..core.errors import JaxgranError
from ..core.grid import Grid
from ..core.state import State
from ..mechanics.lagrangian import MECHANICS_FIELDS

FORMAT = "jaxgran-run-2"
READABLE = {FORMAT: "mechanics", "jaxgran-run-1": "flow"}  # format -> mechanics group
SERIES = ("t", "step", "fields/evf", "fields/conc")


def scene_json(scene) -> str:
    return json.dumps(dataclasses.asdict(scene), default=str, sort_keys=True)


def params_json(params) -> str:
    return json.dumps(params.to_dict(), sort_keys=True)


def _version() -> str:
    from ..core.version import __version__

    return __version__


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


class RunWriter:
    """Appends saves of one run to ``path``; with ``resume``, reopens a run of the same scene
    and params and continues after its last complete save."""

    def __init__(self, path: str, scene, params, resume: bool = False, step_plan=None, kinematics=None):
        """``step_plan``: (steps per save, step dt [s]) of the driver; a resumed run must match.
        ``kinematics``: the run's initial Kinematics, stored when the motion is prescribed."""
        self.path = os.fspath(path)
        plan_attr = None if step_plan is None else json.dumps([int(step_plan[0]), float(step_plan[1])])
        if resume and os.path.exists(self.path):
            try:
                self.f = h5py.File(self.path, "a")
            except OSError as e:
                raise JaxgranError(f"cannot resume {self.path}: {e}") from None
            checks = (("format", FORMAT), ("scene", scene_json(scene)), ("params", params_json(params)))
            for key, value in checks:
                stored = _attr(self.f, key)
                if stored != value:
                    self.f.close()
                    verb = "differ" if key == "params" else "differs"
                    what = _differences(key, stored, value) if key != "format" else f"{stored!r} vs {value!r}"
                    raise JaxgranError(f"cannot resume {self.path}: its {key} {verb} from this run's "
                                       f"({what})")
            stored = _attr(self.f, "step_plan") if "step_plan" in self.f.attrs else None
            if plan_attr is not None and stored is not None and stored != plan_attr:
                self.f.close()
                raise JaxgranError(f"cannot resume {self.path}: it was saved every {stored} "
                                   f"(steps per save, dt), this run asks for {plan_attr}")
            self._cut_to_complete_saves()
            return
        try:
            self.f = h5py.File(self.path, "w")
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

    def _cut_to_complete_saves(self) -> None:
        """Cut every series to the saves all of them hold (a run killed inside an append)."""
        present = [name for name in SERIES if isinstance(self.f.get(name), h5py.Dataset)]
        n = min(self.f[name].shape[0] for name in present) if len(present) == len(SERIES) else 0
        mech = [name for name in (f"mechanics/{k}" for k in MECHANICS_FIELDS)
                if isinstance(self.f.get(name), h5py.Dataset)]
        if mech:
            n = min([n] + [self.f[name].shape[0] for name in mech])
        for name in present + mech:
            if self.f[name].shape[0] > n:
                self.f[name].resize(n, axis=0)

    @property
    def n_saved(self) -> int:
        return int(self.f["t"].shape[0]) if "t" in self.f else 0

    def _extend(self, name: str, data: np.ndarray) -> None:
        if name not in self.f:
            self.f.create_dataset(name, data=data, maxshape=(None,) + data.shape[1:],
                                  chunks=(1,) + data.shape[1:])
            return
        ds = self.f[name]
        n = ds.shape[0]
        ds.resize(n + len(data), axis=0)
        ds[n:] = data

    def append(self, t, evf, conc, step, mechanics=None) -> None:
        """Append saves (leading axis) and flush to disk; ``mechanics``: a dict of the
        :data:`MECHANICS_FIELDS` series, in runs with the computed mechanics. Those series go
        first, so a run killed inside an append has complete ``t`` only for complete saves."""
        for name, data in (mechanics or {}).items():
            self._extend(f"mechanics/{name}", np.asarray(data))
        self._extend("t", np.asarray(t))
        self._extend("step", np.asarray(step, np.int64))
        self._extend("fields/evf", np.asarray(evf))
        self._extend("fields/conc", np.asarray(conc))
        self.f.flush()

    def read(self) -> dict:
        out = {"t": self.f["t"][:], "evf": self.f["fields/evf"][:], "conc": self.f["fields/conc"][:]}
        if "mechanics" in self.f:
            out["mechanics"] = {k: self.f[f"mechanics/{k}"][:] for k in MECHANICS_FIELDS}
        return out

    def state_at(self, i: int, like: State) -> State:
        """The State at save ``i``, with the dtypes of ``like``."""
        mech = like.mechanics
        if mech is not None:
            saved = {k: np.asarray(self.f[f"mechanics/{k}"][i], getattr(mech, k).dtype)
                     for k in MECHANICS_FIELDS}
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
        self.f.close()


@dataclass(frozen=True)
class SavedScene:
    """What a run file keeps of its Scene: ``name``, ``grid`` (a :class:`jaxgran.Grid`),
    ``effects``, ``dt`` [s], ``up_axis``, ``precision`` and the whole scene JSON as ``info``.
    The motion and initial-state objects are not rebuilt."""

    name: str
    grid: Grid
    effects: tuple
    dt: float
    up_axis: int
    precision: str
    info: dict = field(default_factory=dict, hash=False, compare=False, repr=False)


@dataclass(frozen=True, eq=False)
class SavedRun:
    """A run file read back, usable where a :class:`jaxgran.Trajectory` is read (``t``,
    ``evf``, ``conc``, ``scene.grid``): :mod:`jaxgran.analysis.metrics`, :mod:`jaxgran.io.plot`,
    :mod:`jaxgran.io.export`.

    Attributes:
        t: save times [s] ``(n_saves,)``; step: step counters ``(n_saves,)``;
        evf: ``(n_saves, *grid)`` [-]; conc: ``(n_saves, n_species, *grid)`` [-];
        scene: a :class:`SavedScene`; params: the Params as a dict;
        solid: walls and bodies (boolean, grid shape) or ``None``;
        kinematics: static prescribed-flow fields (``velocity (dim, *grid)`` [m/s],
        ``gamma_dot`` [1/s]), empty when the file has none;
        attrs: format and versions; path: the file read;
        mechanics: the computed mechanics' series (``vel``, ``stress``, ``eps_p``, ``m``, ``gamma_dot``,
        ``force``, ``torque``; see :data:`MECHANICS_FIELDS`) as a dict, or ``None``.
    """

    path: str
    t: np.ndarray
    step: np.ndarray
    evf: np.ndarray
    conc: np.ndarray
    scene: SavedScene
    params: dict
    solid: np.ndarray | None
    kinematics: dict
    attrs: dict
    mechanics: dict | None = None

    @property
    def n_saves(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_species(self) -> int:
        return int(self.conc.shape[1])


_H5_ERRORS = (OSError, RuntimeError, KeyError, TypeError, ValueError)  # what h5py raises on a damaged file


def _attr(f, key: str):
    """A string attribute (h5py may hand back bytes), or ``None`` where it is missing, unreadable
    or not a string."""
    try:
        value = f.attrs.get(key)
    except _H5_ERRORS:
        return None
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    return value if isinstance(value, str) else None


def _bad(path: str, what: str) -> JaxgranError:
    return JaxgranError(f"{path}: {what} (truncated, or not written by jaxgran)")


def _dataset(f, name: str, path: str, kinds: str, ndim: int, tail=None, required: bool = True):
    """Dataset ``name`` read whole, checked for its dtype kind, rank and trailing shape."""
    ds = f.get(name)
    if ds is None:
        if required:
            raise _bad(path, f"missing dataset '{name}'")
        return None
    if not isinstance(ds, h5py.Dataset):
        raise _bad(path, f"'{name}' is a {type(ds).__name__}, not a dataset")
    if ds.dtype.kind not in kinds:
        raise _bad(path, f"dataset '{name}' has dtype {ds.dtype}, expected kind {kinds!r}")
    if ds.ndim != ndim or (tail is not None and tuple(ds.shape[ndim - len(tail) :]) != tuple(tail)):
        want = f"{ndim} axes" + ("" if tail is None else f" ending in {tuple(tail)}")
        raise _bad(path, f"dataset '{name}' has shape {ds.shape}, expected {want}")
    if not _fits(ds, path):
        raise _bad(path, f"dataset '{name}' of shape {ds.shape} declares {ds.nbytes} bytes, more than the "
                   f"file holds")
    try:
        return ds[()]
    except (OSError, ValueError, RuntimeError) as e:
        raise _bad(path, f"cannot read '{name}': {e}") from None


def _fits(ds, path: str) -> bool:
    """Whether an unfiltered dataset's declared size [bytes] fits in the file, give or take the one
    unwritten save a run killed inside an append leaves (a damaged header may declare terabytes)."""
    if ds.id.get_create_plist().get_nfilters():
        return True
    per_save = ds.nbytes // ds.shape[0] if ds.ndim and ds.shape[0] else 0
    return ds.nbytes <= os.path.getsize(path) + per_save


def _grid(f, path: str) -> Grid:
    g = f.get("grid")
    if not isinstance(g, h5py.Group):
        raise _bad(path, "missing group 'grid'")
    missing = [k for k in ("shape", "dx", "origin", "periodic") if k not in g.attrs]
    if missing:
        raise _bad(path, f"grid attribute '{missing[0]}' missing")
    try:
        return Grid(
            tuple(int(v) for v in np.atleast_1d(g.attrs["shape"])),
            float(g.attrs["dx"]),
            tuple(float(v) for v in np.atleast_1d(g.attrs["origin"])),
            tuple(bool(v) for v in np.atleast_1d(g.attrs["periodic"])),
        )
    except (OSError, OverflowError, TypeError, ValueError, JaxgranError) as e:
        raise _bad(path, f"grid attributes unreadable: {e}") from None


def _json(f, key: str, path: str) -> dict:
    text = _attr(f, key)
    if not isinstance(text, str):
        raise _bad(path, f"missing root attribute '{key}'")
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise _bad(path, f"attribute '{key}' is not JSON: {e}") from None
    except RecursionError:
        raise _bad(path, f"attribute '{key}' is JSON nested too deeply") from None
    if not isinstance(value, dict):
        raise _bad(path, f"attribute '{key}' is not a JSON object")
    return value


def _read(f, path: str) -> dict:
    fmt = _attr(f, "format")
    if fmt not in READABLE:
        raise JaxgranError(f"{path} is not a jaxgran run file (format {fmt!r})")
    grid = _grid(f, path)
    shape = grid.shape
    t = _dataset(f, "t", path, "f", 1)
    step = _dataset(f, "step", path, "iu", 1)
    evf = _dataset(f, "fields/evf", path, "f", 1 + grid.dim, shape)
    conc = _dataset(f, "fields/conc", path, "f", 2 + grid.dim, shape)
    lengths = {"t": len(t), "step": len(step), "fields/evf": len(evf), "fields/conc": len(conc)}
    if len(set(lengths.values())) != 1:
        raise JaxgranError(
            f"{path}: incomplete last save ({', '.join(f'{k} {v}' for k, v in lengths.items())} "
            "saves): the run stopped while writing; resuming it (jaxgran run ... --resume) cuts "
            "the file to its complete saves"
        )
    if len(t) == 0:
        raise _bad(path, "no saves")
    solid = _dataset(f, "grid/solid", path, "biu", grid.dim, shape, required=False)
    kin = {}
    velocity = _dataset(f, "kinematics/velocity", path, "f", 1 + grid.dim, (grid.dim, *shape), required=False)
    if velocity is not None:
        kin["velocity"] = velocity
    gamma_dot = _dataset(f, "kinematics/gamma_dot", path, "f", grid.dim, shape, required=False)
    if gamma_dot is not None:
        kin["gamma_dot"] = gamma_dot
    mech = _mechanics_group(f, READABLE[fmt], path, grid, len(t))
    return {
        "t": t,
        "step": step,
        "evf": evf,
        "conc": conc,
        "grid": {"shape": grid.shape, "dx": grid.dx, "origin": grid.origin, "periodic": grid.periodic},
        "scene": _json(f, "scene", path),
        "params": _json(f, "params", path),
        "attrs": {k: _attr(f, k) for k in ("format", "jaxgran_version", "jax_version")},
        "solid": None if solid is None else solid.astype(bool),
        "kinematics": kin,
        "mechanics": mech,
    }


def _mechanics_group(f, group: str, path: str, grid: Grid, n: int) -> dict | None:
    """The computed mechanics' series (:data:`MECHANICS_FIELDS`) in ``group``, each ``n``
    saves long, or None."""
    if group not in f:
        return None
    d = grid.dim
    nodes = grid.node_shape
    tails = {"vel": nodes + (d,), "stress": grid.shape + (4 if d == 2 else 6,), "eps_p": grid.shape,
             "m": grid.shape, "force": nodes + (d,), "torque": None, "gamma_dot": grid.shape}
    out = {}
    for name, tail in tails.items():
        ndim = 2 if tail is None else 1 + len(tail)
        data = _dataset(f, f"{group}/{name}", path, "f", ndim, tail)
        if len(data) != n:
            raise _bad(path, f"dataset '{group}/{name}' has {len(data)} saves, 't' has {n}")
        out[name] = data
    return out


def saved_times(path) -> np.ndarray:
    """Save times [s] of the complete saves of a run file (what a resume continues from)."""
    try:
        with h5py.File(os.fspath(path), "r") as f:
            present = [f[name].shape[0] for name in SERIES
                       if isinstance(f.get(name), h5py.Dataset) and f[name].ndim >= 1]
            n = min(present) if len(present) == len(SERIES) else 0
            if n and not _fits(f["t"], os.fspath(path)):
                raise JaxgranError(f"cannot read run file {path}: dataset 't' larger than the file")
            return np.asarray(f["t"][:n], float) if n else np.zeros(0)
    except _H5_ERRORS as e:
        raise JaxgranError(f"cannot read run file {path}: {e}") from None


def load(path, *, as_trajectory: bool = False):
    """Read a run file, checking its layout.

    Returns a dict with ``t``, ``step``, ``evf``, ``conc`` (NumPy arrays), ``grid`` (dict of
    ``shape``, ``dx``, ``origin``, ``periodic``), ``scene`` and ``params`` (dicts from the JSON
    attributes), ``attrs``, ``solid`` (or ``None``), ``kinematics`` (dict) and ``mechanics`` (the
    computed mechanics' series, or ``None``); with
    ``as_trajectory=True``, a :class:`SavedRun` that :mod:`jaxgran.analysis.metrics` reads like a
    Trajectory.

    Raises:
        JaxgranError: the file cannot be opened, is not a jaxgran run file, misses a dataset,
            holds one of the wrong type or shape, or stopped in the middle of a save.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise JaxgranError(f"a run file is a path, not {type(path).__name__}")
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise JaxgranError(f"cannot open run file {path}: no such file")
    try:
        f = h5py.File(path, "r")
    except _H5_ERRORS as e:
        raise JaxgranError(f"cannot open run file {path}: {e}") from None
    with f:
        try:
            data = _read(f, path)
        except JaxgranError:
            raise
        except _H5_ERRORS as e:  # HDF5 metadata damaged past the checks above
            raise _bad(path, f"unreadable ({type(e).__name__}: {e})") from None
    if not as_trajectory:
        return data
    info = data["scene"]
    try:
        scene = SavedScene(
            str(info.get("name", "run")),
            Grid(**data["grid"]),
            tuple(info.get("effects", ())),
            float(info.get("dt", np.nan)),
            int(info.get("up_axis", len(data["grid"]["shape"]) - 1)),
            str(info.get("precision", data["evf"].dtype.name)),
            info,
        )
    except (OverflowError, TypeError, ValueError) as e:
        raise _bad(path, f"scene attribute unreadable: {e}") from None
    names = ("t", "step", "evf", "conc", "params", "solid", "kinematics", "attrs", "mechanics")
    keep = {k: data[k] for k in names}
    return SavedRun(path=path, scene=scene, **keep)
