"""HDF5 run files: their layout, and reading them defensively, also while a run writes them
(the writer: :mod:`jaxgran.io.writer`).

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
bodies [N], ``torque (n_saves, n_bodies)`` [N m] (2D: per unit depth), the plastic shear
rate ``gamma_dot`` [1/s] and the granular ``fluidity`` [1/s] (material ``"nonlocal"``; zero
otherwise, and read as zero from files that predate it) per cell.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field

import h5py
import numpy as np

from ..core.errors import JaxgranError
from ..core.grid import Grid
from ..mechanics.lagrangian import MECHANICS_FIELDS

FORMAT = "jaxgran-run-2"
READABLE = {FORMAT: "mechanics", "jaxgran-run-1": "flow"}  # format -> mechanics group
SERIES = ("t", "step", "fields/evf", "fields/conc")


def scene_json(scene) -> str:
    return json.dumps(dataclasses.asdict(scene), default=str, sort_keys=True)


def params_json(params) -> str:
    return json.dumps(params.to_dict(), sort_keys=True)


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


def attr(f, key: str):
    """A string attribute (h5py may hand back bytes), or ``None`` where it is missing, unreadable
    or not a string."""
    try:
        value = f.attrs.get(key)
    except _H5_ERRORS:
        return None
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    return value if isinstance(value, str) else None


def complete_saves(f, group: str = "mechanics") -> int:
    """The saves of an open run file that every series holds (:data:`SERIES` and the mechanics
    series in ``group``), less trailing ones whose time is not written yet: the writer extends
    ``t`` last, and its fill value is NaN. 0 when a series is missing.

    Raises:
        JaxgranError: ``t`` declares more saves than the file can hold (a damaged header).
    """
    if not all(isinstance(f.get(name), h5py.Dataset) and f[name].ndim >= 1 for name in SERIES):
        return 0
    names = [*SERIES, *(f"{group}/{k}" for k in MECHANICS_FIELDS)]
    n = min(f[name].shape[0] for name in names if isinstance(f.get(name), h5py.Dataset) and f[name].ndim)
    if n == 0:
        return 0
    if not _fits(f["t"], f.filename):
        raise JaxgranError(f"cannot read run file {f.filename}: dataset 't' larger than the file")
    return int(np.cumprod(np.isfinite(f["t"][:n])).sum())


def _in_words(error: str) -> str:
    """What an HDF5 open error means for a run file."""
    if "signature not found" in error:
        return "not an HDF5 file"
    if "unable to lock" in error:
        return ("another process is writing it and holds HDF5's lock (a run before its first save, or "
                "one continuing a file made before SWMR)")
    return f"truncated or damaged ({error})"


def _open(path: str, verb: str):
    """``path`` opened read-only, and whether a writer holds it open: a run still writing it, or
    one killed while it wrote. HDF5 refuses such a file a plain read; in SWMR mode a reader sees
    every save flushed so far. A plain read comes first because an SWMR read of a damaged file
    retries for a very long time."""
    if not os.path.isfile(path):
        raise JaxgranError(f"cannot {verb} run file {path}: no such file")
    try:
        return h5py.File(path, "r"), False
    except _H5_ERRORS as e:
        error = str(e)
    if "already open for write" in error:
        try:
            return h5py.File(path, "r", swmr=True), True
        except _H5_ERRORS as e:
            error = str(e)
    raise JaxgranError(f"cannot {verb} run file {path}: {_in_words(error)}")


def _bad(path: str, what: str) -> JaxgranError:
    return JaxgranError(f"{path}: {what} (truncated, or not written by jaxgran)")


def _dataset(f, name: str, path: str, kinds: str, ndim: int, tail=None, required: bool = True,
             saves: int | None = None):
    """Dataset ``name`` read whole (or its first ``saves`` entries), checked for its dtype kind,
    rank and trailing shape."""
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
        return ds[()] if saves is None else ds[:saves]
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
    text = attr(f, key)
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


def _read(f, path: str, live: bool) -> dict:
    """The run in ``f``; of a file a writer holds (``live``), its complete saves."""
    if "format" not in f.attrs:
        raise JaxgranError(f"{path} is an HDF5 file but not a jaxgran run file (no 'format' attribute)")
    fmt = attr(f, "format")
    if fmt not in READABLE:
        raise JaxgranError(f"{path} is not a jaxgran run file (format {fmt!r})")
    grid = _grid(f, path)
    shape = grid.shape
    n = complete_saves(f, READABLE[fmt]) if live else None
    if n == 0:
        raise JaxgranError(f"{path}: no complete save yet (a run is writing it, or was killed before its "
                           "first save)")
    t = _dataset(f, "t", path, "f", 1, saves=n)
    step = _dataset(f, "step", path, "iu", 1, saves=n)
    evf = _dataset(f, "fields/evf", path, "f", 1 + grid.dim, shape, saves=n)
    conc = _dataset(f, "fields/conc", path, "f", 2 + grid.dim, shape, saves=n)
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
    mech = _mechanics_group(f, READABLE[fmt], path, grid, len(t), n)
    return {
        "t": t,
        "step": step,
        "evf": evf,
        "conc": conc,
        "grid": {"shape": grid.shape, "dx": grid.dx, "origin": grid.origin, "periodic": grid.periodic},
        "scene": _json(f, "scene", path),
        "params": _json(f, "params", path),
        "attrs": {k: attr(f, k) for k in ("format", "jaxgran_version", "jax_version")},
        "solid": None if solid is None else solid.astype(bool),
        "kinematics": kin,
        "mechanics": mech,
    }


def _mechanics_group(f, group: str, path: str, grid: Grid, n: int, saves: int | None) -> dict | None:
    """The computed mechanics' series (:data:`MECHANICS_FIELDS`) in ``group``, each ``n``
    saves long (read up to ``saves``), or None."""
    if group not in f:
        return None
    d = grid.dim
    nodes = grid.node_shape
    tails = {"vel": nodes + (d,), "stress": grid.shape + (4 if d == 2 else 6,), "eps_p": grid.shape,
             "m": grid.shape, "force": nodes + (d,), "torque": None, "gamma_dot": grid.shape,
             "fluidity": grid.shape}
    out: dict[str, np.ndarray] = {}
    for name, tail in tails.items():
        ndim = 2 if tail is None else 1 + len(tail)
        # fluidity: files written before the nonlocal material have none (zero fluidity)
        data = _dataset(f, f"{group}/{name}", path, "f", ndim, tail, saves=saves, required=name != "fluidity")
        if data is None:
            out[name] = np.zeros((n,) + grid.shape, out["gamma_dot"].dtype)
            continue
        if len(data) != n:
            raise _bad(path, f"dataset '{group}/{name}' has {len(data)} saves, 't' has {n}")
        out[name] = data
    return out


def saved_times(path) -> np.ndarray:
    """Save times [s] of the complete saves of a run file (what a resume continues from)."""
    path = os.fspath(path)
    f, _ = _open(path, "read")
    try:
        with f:
            fmt = attr(f, "format")
            n = complete_saves(f, READABLE.get(fmt or "", "mechanics"))
            return np.asarray(f["t"][:n], float) if n else np.zeros(0)
    except _H5_ERRORS as e:
        raise JaxgranError(f"cannot read run file {path}: truncated or damaged ({e})") from None


def load(path, *, as_trajectory: bool = False):
    """Read a run file, checking its layout.

    A file a run is still writing (or a killed run's, before it is resumed) is read in SWMR mode
    and gives its complete saves.

    Returns a dict with ``t``, ``step``, ``evf``, ``conc`` (NumPy arrays), ``grid`` (dict of
    ``shape``, ``dx``, ``origin``, ``periodic``), ``scene`` and ``params`` (dicts from the JSON
    attributes), ``attrs``, ``solid`` (or ``None``), ``kinematics`` (dict) and ``mechanics`` (the
    computed mechanics' series, or ``None``); with
    ``as_trajectory=True``, a :class:`SavedRun` that :mod:`jaxgran.analysis.metrics` reads like a
    Trajectory.

    Raises:
        JaxgranError: the file is missing, not HDF5, truncated or damaged, locked by a writer
            before its first save, not a jaxgran run file, misses a dataset, holds one of the
            wrong type or shape, or stopped in the middle of a save.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise JaxgranError(f"a run file is a path, not {type(path).__name__}")
    path = os.fspath(path)
    f, live = _open(path, "open")
    with f:
        try:
            data = _read(f, path, live)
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
