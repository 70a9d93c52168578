"""Scene files (TOML): a built-in scene factory and its arguments, the Params, the run plan and
optional scheme settings, parsed and validated without compiling anything.

    [scene]                        # a factory of jaxgran.setup.scenes and its arguments
    factory = "prescribed_drum"
    dx = 1.5e-3                    # cell size [m]
    [params]                       # jaxgran.Params fields
    chi = 0.1                      # shear-diffusion coefficient [-]
    [run]                          # jaxgran.simulate arguments
    t_end = 12.0                   # simulated time [s]
    save_every = 0.1               # time between saves [s]
    [scheme]                       # optional: jaxgran.Scheme fields, over the factory's scheme
    limiter = "minmod"

Every key, its type and unit is listed in the tables below (``docs/guide.md`` shows them). An
unknown key is refused with the nearest valid name (:class:`~jaxgran.core.errors.UnknownKeyError`), a
value of the wrong type with the type and unit expected, a value out of range by the scene,
Params or Scheme validation, with the key named. The files shipped with the package live in
``jaxgran/setup/scene_files/`` (:func:`shipped`; the repository's ``scenes/`` links to them).
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import math
import os
import sys
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from ..core.errors import JaxgranError, ParameterError, UnknownKeyError, did_you_mean
from ..core.params import Params
from ..core.scheme import LIMITERS, SPLITTINGS
from ..core.timeplan import plan
from . import presets, scenes

TABLES = ("scene", "params", "run", "scheme")


@dataclass(frozen=True)
class Key:
    """A scene-file key: ``kind`` (``"float"``, ``"int"``, ``"bool"``, ``"str"`` or ``"strs"``, a
    list of strings), its unit and meaning."""

    kind: str
    unit: str
    doc: str


SCENE_COMMON = {
    "dt": Key("float", "s", "driver time step; every operator sub-steps inside it"),
    "precision": Key("str", "-", '"float32" or "float64" (the CLI then switches on jax_enable_x64)'),
}

MATERIAL_CHOICES = '"mohr_coulomb", "drucker_prager", "mu_i", "nonlocal" or "elastic"'

FACTORY_KEYS = {
    "pulse": {
        "dim": Key("int", "-", "space dimensions: 1, 2 or 3"),
        "dx": Key("float", "m", "cell size"),
        "half_width": Key("float", "m", "the box is [-half_width, half_width]^dim"),
        "t0": Key("float", "s", "age of the Gaussian pulse at t = 0"),
    },
    "zalesak": {
        "n": Key("int", "cells", "cells per side of the unit square"),
        "limiter": Key("str", "-", f"convection limiter, one of {', '.join(LIMITERS)}"),
    },
    "sheared_layer": {
        "height": Key("float", "m", "layer height between the zero-flux walls"),
        "dx": Key("float", "m", "cell size (height / dx >= 8)"),
    },
    "cahn_hilliard_box": {
        "n": Key("int", "cells", "cells per side of the periodic box"),
        "length": Key("float", "m", "box side"),
        "dim": Key("int", "-", "space dimensions: 1 or 2"),
        "amplitude": Key("float", "-", "amplitude of the initial cosine mode about c = 0.5"),
        "mode": Key("int", "-", "number of wavelengths of that mode in the box"),
        "noise": Key("float", "-", "half-width of uniform initial noise (seed 0)"),
    },
    "prescribed_drum": {
        "diameter": Key("float", "m", "drum inner diameter"),
        "dx": Key("float", "m", "cell size (diameter / dx >= 12)"),
        "effects": Key(
            "strs",
            "-",
            "operators in splitting order, from convection, diffusion, percolation, cahn_hilliard",
        ),
        "split": Key("str", "-", 'initial colouring: "left_right", "top_bottom" or "mixed"'),
        "length": Key("float", "m", "axial length of a 3D drum (periodic axis); omit for 2D"),
    },
    "drum": {
        "diameter": Key("float", "m", "drum inner diameter"),
        "dx": Key("float", "m", "cell size (diameter / dx >= 12)"),
        "effects": Key("strs", "-",
                       "mechanics first, then convection and any of diffusion, percolation, "
                       "cahn_hilliard"),
        "split": Key("str", "-", 'initial colouring: "left_right", "top_bottom", "mixed", "random", '
                     '"layered" or (with length) "axial"'),
        "material": Key("str", "-", MATERIAL_CHOICES),
        "safety": Key("float", "-", "mechanics step limit as a fraction of dx / c_p, (0, 1]"),
        "hourglass": Key("float", "-", "viscous hourglass coefficient"),
        "shape": Key("str", "-", 'cross-section: "circle", "ellipse" or "square"'),
        "aspect": Key("float", "-", "ellipse minor / major axis, or rectangle height / width, (0, 1]"),
        "seed": Key("int", "-", 'seed of the "random" colouring'),
        "mixture_friction": Key("bool", "-", "friction of each cell's bidisperse mixture, phi = c_s phi + "
                                "(1 - c_s) phi_l (and mu_s, mu_2)"),
        "length": Key("float", "m", "a 3D circular drum of this length between end walls of friction "
                      "mu_end (a whole number of dx); omit for quasi-2D"),
        "preset": Key("str", "-", '"fast", "balanced" or "accurate": sets dx (a multiple of params.d_p), '
                      "precision, remap_every and params.E (omit them beside it)"),
        "remap_every": Key("int", "steps", "the flow's remap runs every this many steps, 1 to 64 "
                           "(default 1: every step)"),
    },
    "column_collapse": {
        "width": Key("float", "m", "column width"),
        "height": Key("float", "m", "column height"),
        "length": Key("float", "m", "box length along the floor"),
        "dx": Key("float", "m", "cell size (min(width, height) / dx >= 4)"),
        "material": Key("str", "-", MATERIAL_CHOICES),
        "safety": Key("float", "-", "mechanics step limit as a fraction of dx / c_p, (0, 1]"),
        "damping": Key("float", "-", "fraction of the nodal velocity removed per step (dynamic relaxation)"),
    },
    "shear_cell": {
        "height": Key("float", "m", "layer height between the plates"),
        "length": Key("float", "m", "periodic length along the flow"),
        "dx": Key("float", "m", "cell size (min(height, length) / dx >= 8)"),
        "wall_speed": Key("float", "m/s", "speed of the bottom plate along +x (the top plate is fixed)"),
        "pressure": Key("float", "Pa", "isotropic confining pressure the plates hold, >= 0"),
        "effects": Key("strs", "-", "mechanics first, then convection and any of diffusion, percolation"),
        "material": Key("str", "-", MATERIAL_CHOICES),
        "safety": Key("float", "-", "mechanics step limit as a fraction of dx / c_p, (0, 1]"),
    },
    "axial_drum": {
        "length": Key("float", "m", "drum length along its axis (zero-flux end walls)"),
        "dx": Key("float", "m", "cell size along the axis (length / dx >= 8)"),
        "split_at": Key("float", "m", "axial position of the initial colour step (c = 1 below it)"),
    },
    "silo": {
        "width": Key("float", "m", "slot width between the walls"),
        "height": Key("float", "m", "wall height"),
        "fill_height": Key("float", "m", "height of the fill, 0 < fill_height <= height"),
        "dx": Key("float", "m", "cell size (min(width, height) / dx >= 8)"),
        "damping": Key("float", "-", "fraction of the nodal velocity removed per step (dynamic relaxation)"),
        "material": Key("str", "-", MATERIAL_CHOICES),
        "safety": Key("float", "-", "mechanics step limit as a fraction of dx / c_p, (0, 1]"),
    },
    "two_blade_mixer": {
        "diameter": Key("float", "m", "vessel inner diameter"),
        "shaft": Key("float", "m", "shaft diameter"),
        "blade_thickness": Key("float", "m", "blade thickness"),
        "gap": Key("float", "m", "gap between the blade tips and the vessel wall"),
        "dx": Key("float", "m", "cell size"),
        "material": Key("str", "-", MATERIAL_CHOICES),
        "safety": Key("float", "-", "mechanics step limit as a fraction of dx / c_p, (0, 1]"),
    },
    "bladed_mixer": {
        "diameter": Key("float", "m", "vessel inner diameter"),
        "shaft": Key("float", "m", "shaft diameter"),
        "blades": Key("int", "-", "number of blades, evenly spaced, 1 to 8"),
        "blade_height": Key("float", "m", "blade height"),
        "blade_thickness": Key("float", "m", "blade thickness"),
        "rake_deg": Key("float", "deg", "blade tilt about its radial axis, (-90, 90); positive: the bottom "
                        "edge leads"),
        "bevel_deg": Key("float", "deg", "angle of the bevel cutting the leading bottom edge (90: square)"),
        "bottom_gap": Key("float", "m", "height of the blades' lowest point above the floor"),
        "tip_gap": Key("float", "m", "gap between the blade tips and the vessel wall"),
        "fill_height": Key("float", "m", "bed height at rest"),
        "height": Key("float", "m", "grid height above the floor (open top)"),
        "dx": Key("float", "m", "cell size (2 cells across the thinnest part)"),
        "effects": Key("strs", "-", "mechanics first, then convection and any of diffusion, percolation"),
        "split": Key("str", "-", 'initial colouring: "top_bottom", "left_right", "mixed" or "random"'),
        "seed": Key("int", "-", 'seed of the "random" colouring'),
        "material": Key("str", "-", MATERIAL_CHOICES),
        "safety": Key("float", "-", "mechanics step limit as a fraction of dx / c_p, (0, 1]"),
        "hourglass": Key("float", "-", "viscous hourglass coefficient"),
        "remap_every": Key("int", "steps", "the flow's remap runs every this many steps, 1 to 64 (1)"),
    },
}

PARAM_KEYS = {
    "chi": Key("float", "-", "shear-diffusion coefficient in D = chi gamma_dot d_p^2"),
    "d_p": Key("float", "m", "particle diameter"),
    "l_seg": Key("float", "m", "percolation length in w_s = -l_seg gamma_dot (1 - c_s)"),
    "b_seg": Key("float", "-", "Cahn-Hilliard mobility coefficient, mobility b_seg gamma_dot d_p^2"),
    "zeta": Key("float", "-", "Cahn-Hilliard gradient energy in units of d_p^2"),
    "theta": Key("float", "-", "Cahn-Hilliard temperature-like parameter of psi(c)"),
    "E": Key("float", "Pa", "Young's modulus (mechanics)"),
    "nu": Key("float", "-", "Poisson's ratio, [0, 0.5) (mechanics)"),
    "rho": Key("float", "kg/m^3", "bulk density (mechanics)"),
    "phi": Key("float", "deg", "Mohr-Coulomb friction angle (mechanics)"),
    "psi": Key("float", "deg", "dilation angle, psi <= phi (mechanics)"),
    "cohesion": Key("float", "Pa", "Mohr-Coulomb cohesion (mechanics)"),
    "sigma_t": Key("float", "Pa", "tension cut-off, inf = the apex c cot(phi) (mechanics)"),
    "mu": Key("float", "-", "Coulomb wall friction coefficient (mechanics)"),
    "mu_s": Key("float", "-", "mu(I) static friction coefficient, 0 <= mu_s <= mu_2 (material mu_i)"),
    "mu_2": Key("float", "-", "mu(I) limiting friction coefficient at large I (material mu_i)"),
    "I_0": Key("float", "-", "mu(I) inertial-number scale, > 0 (material mu_i)"),
    "rho_s": Key("float", "kg/m^3", "grain density in I = gamma_dot d_p / sqrt(p / rho_s) (material mu_i)"),
    "A_nl": Key("float", "-", "nonlocal amplitude, xi = A_nl d_p / sqrt(|mu - mu_s|) (material nonlocal)"),
    "phi_l": Key("float", "deg", "large species' friction angle (mixture_friction)"),
    "mu_s_l": Key("float", "-", "large species' mu(I) static friction, <= mu_2_l (mixture_friction)"),
    "mu_2_l": Key("float", "-", "large species' mu(I) limiting friction (mixture_friction)"),
    "mu_end": Key("float", "-", "Coulomb friction of a 3D drum's end walls (drum with length)"),
    "rpm": Key("float", "rev/min", "drum or rotation speed"),
    "fill": Key("float", "-", "filled fraction of the drum cross-section"),
    "repose": Key("float", "deg", "dynamic angle of repose of the prescribed rolling drum"),
    "layer_depth": Key("float", "m", "flowing-layer depth at the chord centre, delta0"),
    "shear_rate": Key("float", "1/s", "imposed uniform shear rate (pulse, sheared layer, CH box)"),
}

RUN_KEYS = {
    "t_end": Key("float", "s", "simulated time (a whole number of save_every)"),
    "save_every": Key("float", "s", "time between saves"),
    "chunk_saves": Key("int", "saves", "saves per compiled chunk (default: about 10 chunks)"),
}

SCHEME_KEYS = {
    "limiter": Key("str", "-", f"convection limiter, one of {', '.join(LIMITERS)}"),
    "thinc": Key("float", "-", "steepness of the THINC interface reconstruction of the volume "
                 "fraction, 0 (off) or [0.5, 20]"),
    "cfl": Key("float", "-", "largest Courant number of one directional sweep, (0, 0.5]"),
    "dilatation": Key("bool", "-", "Weymouth & Yue (2010) dilatation term in each sweep"),
    "diffusion_safety": Key("float", "-", "fraction of the explicit diffusion/percolation limit"),
    "ch_safety": Key("float", "-", "fraction of the explicit Cahn-Hilliard limit"),
    "ch_mobility": Key("str", "-", "Cahn-Hilliard mobility factor: degenerate (4 c (1 - c)) or constant"),
    "splitting": Key("str", "-", f"operator splitting, one of {', '.join(SPLITTINGS)}"),
    "max_substeps": Key("int", "-", "cap on the sub-steps of any operator within one step"),
    "checkpoint": Key("str", "-", "what reverse mode keeps: save (each save interval) or nested "
                      "(also about sqrt(steps) blocks per interval: memory 2 sqrt(steps))"),
}


@dataclass(frozen=True)
class RunSpec:
    """The ``[run]`` table: the arguments of :func:`jaxgran.simulate`.

    Args:
        t_end: simulated time [s]; save_every: time between saves [s];
        chunk_saves: saves per compiled chunk (``None``: the driver's default).
    """

    t_end: float
    save_every: float
    chunk_saves: int | None = None


def shipped() -> dict[str, Path]:
    """The scene files shipped with the package: name (file stem) -> path."""
    folder = resources.files("jaxgran.setup") / "scene_files"
    files = sorted(p.name for p in folder.iterdir() if p.name.endswith(".toml"))
    return {name[: -len(".toml")]: Path(str(folder / name)) for name in files}


def resolve(name) -> Path:
    """A scene file by path, or by the name of a shipped one (``"prescribed_drum"``)."""
    if not isinstance(name, (str, os.PathLike)):
        raise ParameterError("scene file", name, "a path, or the name of a shipped scene file")
    path = Path(name)
    if path.is_file():
        return path
    files = shipped()
    stem = path.name[: -len(".toml")] if path.name.endswith(".toml") else path.name
    if path.parent == Path(".") and stem in files:
        return files[stem]
    hint = did_you_mean(stem, files) if path.parent == Path(".") else ""
    raise JaxgranError(f"no scene file {str(name)!r}: not a file, nor a shipped scene "
                       f"({', '.join(files)}){hint}")


def origin(path, overrides, key: str) -> str:
    """Where ``key`` (``"table.key"``) of a scene file gets its value: ``"--set"``, the file, or
    ``"the default"`` (the factory's, for scene keys)."""
    if any(k == key for k, _ in _overrides(overrides)):
        return "--set"
    path = resolve(path)
    table, _, name = key.partition(".")
    section = _read(path).get(table)
    return str(path) if isinstance(section, dict) and name in section else "the default"


def parse_override(text: str) -> tuple[str, object]:
    """``"params.chi=0.2"`` -> ``("params.chi", 0.2)``. The value is read as a TOML value
    (number, boolean, quoted string, array), or taken as a bare string when it is not one
    (``scheme.limiter=minmod``)."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or "." not in key:
        raise ParameterError("--set", text, "TABLE.KEY=VALUE, e.g. params.chi=0.2")
    try:
        return key, tomllib.loads(f"v = {raw}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return key, raw


def _unknown(table: str | None, key: str, value, valid, where: str):
    """The error for ``key`` in ``table``: a key of another table (``limiter`` under [scene]) is
    pointed to that table first, then the nearest key of its own table is suggested."""
    prefix = "" if table is None else f"{table}."
    elsewhere = [] if table is None else [k for k in _all_keys() if k.partition(".")[2] == key
                                          and not k.startswith(prefix)]
    near = elsewhere or [prefix + k for k in difflib.get_close_matches(key, list(valid), n=1, cutoff=0.6)]
    return UnknownKeyError(prefix + key, value, [prefix + k for k in valid], near[0] if near else None, where)


def _all_keys() -> list[str]:
    """Every scene-file key, the tables every file has first (so ``limiter`` is ``scheme.limiter``
    before it is zalesak's ``scene.limiter``)."""
    keys = [f"params.{k}" for k in PARAM_KEYS] + [f"run.{k}" for k in RUN_KEYS]
    keys += [f"scheme.{k}" for k in SCHEME_KEYS] + [f"scene.{k}" for k in ("factory", *SCENE_COMMON)]
    return keys + [f"scene.{k}" for spec in FACTORY_KEYS.values() for k in spec]


_KINDS = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "strs": "a list of strings",
}


def _typed(field: str, value, key: Key):
    """``value`` checked against ``key.kind`` (ints are numbers; booleans are not)."""
    kind = key.kind
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    unit = "" if key.unit == "-" else f" [{key.unit}]"
    if kind == "float" and number:
        try:
            return float(value)
        except OverflowError:  # an integer beyond the float range
            raise ParameterError(field, value, f"a number{unit} within the float range") from None
    if kind == "int" and number and isinstance(value, int):
        return value
    if (kind == "bool" and isinstance(value, bool)) or (kind == "str" and isinstance(value, str)):
        return value
    if kind == "strs":
        if isinstance(value, str):  # --set scene.effects=diffusion,convection
            value = [v.strip() for v in value.split(",") if v.strip()]
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            return tuple(value)
    raise ParameterError(field, value, f"{_KINDS[kind]}{unit} ({type(value).__name__} given)")


def _table(doc: dict, table: str, spec: Mapping, origins: dict, path: str) -> dict:
    """The keys of ``doc[table]`` checked against ``spec``: name -> typed value."""
    out = {}
    for key, value in doc.get(table, {}).items():
        where = origins.get((table, key), path)
        if key not in spec:
            raise _unknown(table, key, value, spec, where)
        out[key] = _typed(f"{table}.{key}", value, spec[key])
    return out


def _prefixed(table: str, keys, err: ParameterError) -> ParameterError:
    """A range error of a factory, Params or Scheme, with the field named as in the file."""
    if err.field in keys:
        return ParameterError(f"{table}.{err.field}", err.value, err.allowed)
    return err


def _read(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise JaxgranError(f"cannot read scene file {path}: {e}") from None
    except UnicodeDecodeError as e:
        raise JaxgranError(f"{path} is not a TOML text file (not UTF-8: {e})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise JaxgranError(f"{path} is not valid TOML: {e}") from None
    except RecursionError:
        raise JaxgranError(f"{path} is not valid TOML: arrays or tables nested too deeply") from None


def _overrides(overrides) -> list[tuple[str, object]]:
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        pairs = list(overrides.items())
    elif isinstance(overrides, Iterable) and not isinstance(overrides, str):
        pairs = [parse_override(o) if isinstance(o, str) else o for o in overrides]
    else:
        raise ParameterError("overrides", overrides, "a mapping or a list of 'TABLE.KEY=VALUE' strings")
    for pair in pairs:
        if not (isinstance(pair, (tuple, list)) and len(pair) == 2 and isinstance(pair[0], str)):
            raise ParameterError("overrides", pair, "'TABLE.KEY=VALUE' strings or (key, value) pairs")
    return [tuple(pair) for pair in pairs]


def load_scene_file(path, overrides: Mapping | Iterable[str] | None = None):
    """Parse and validate a scene file (nothing is compiled or run).

    Args:
        path: a TOML file, or the name of a shipped scene file (:func:`shipped`).
        overrides: ``{"params.chi": 0.2, ...}`` or ``["params.chi=0.2", ...]`` (as ``--set``),
            applied over the file.
    Returns:
        ``(scene, params, run)``: a :class:`jaxgran.setup.scenes.Scene`, a :class:`jaxgran.Params` and
        a :class:`RunSpec`.
    Raises:
        UnknownKeyError: a key the file's table does not have (with the nearest valid name).
        ParameterError: a value of the wrong type or out of range (the key named).
        JaxgranError: the file is missing or not TOML.
    """
    path = resolve(path)
    where = str(path)
    doc = _read(path)
    origins = {}
    for key, value in _overrides(overrides):
        table, _, name = key.partition(".")
        if table not in TABLES:
            raise _unknown(None, table, value, TABLES, "--set")
        section = doc.setdefault(table, {})
        if not isinstance(section, dict):
            raise ParameterError(table, section, f"a [{table}] table")
        section[name] = value
        origins[(table, name)] = "--set"
    for table, section in doc.items():
        if table not in TABLES:
            raise _unknown(None, table, section, TABLES, where)
        if not isinstance(section, dict):
            raise ParameterError(table, section, f"a [{table}] table")

    params_kw = _table(doc, "params", PARAM_KEYS, origins, where)
    try:
        params = Params(**params_kw)
    except ParameterError as e:
        raise _prefixed("params", params_kw, e) from None
    name = doc.get("scene", {}).get("preset")  # a preset's stiffness E, unless the file sets one
    if isinstance(name, str) and name in presets.PRESETS and "E" not in params_kw:
        params = presets.PRESETS[name].params(params)  # (a wrong name: the factory refuses it)
    scene = _scene(doc, origins, where, params)
    return scene, params, _run(doc, scene, origins, where)


def _scene(doc: dict, origins: dict, where: str, params: Params):
    """The Scene of ``doc``'s [scene] and [scheme] tables; a factory with a ``params`` argument
    (its default step follows the material) gets the file's Params."""
    section = dict(doc.get("scene", {}))
    if "factory" not in section:
        raise ParameterError("scene.factory", None, f"a [scene] factory, one of {', '.join(FACTORY_KEYS)}")
    factory = section["factory"]
    if not isinstance(factory, str) or factory not in FACTORY_KEYS:
        hint = did_you_mean(factory, FACTORY_KEYS) if isinstance(factory, str) else ""
        raise ParameterError("scene.factory", factory, f"one of {', '.join(FACTORY_KEYS)}{hint}")
    spec = {**FACTORY_KEYS[factory], **SCENE_COMMON}
    kwargs = _table(
        {"scene": {k: v for k, v in section.items() if k != "factory"}}, "scene", spec, origins, where
    )
    if "effects" in kwargs:
        kwargs["effects"] = _renamed_effects(kwargs["effects"], origins.get(("scene", "effects"), where))
    if "params" in inspect.signature(getattr(scenes, factory)).parameters:
        kwargs["params"] = params
    try:
        scene = getattr(scenes, factory)(**kwargs)
    except ParameterError as e:
        raise _prefixed("scene", spec, e) from None
    scheme_kw = _table(doc, "scheme", SCHEME_KEYS, origins, where)
    if scheme_kw:
        scene = dataclasses.replace(scene, scheme=dataclasses.replace(scene.scheme, **scheme_kw))
    return scene


def _renamed_effects(effects: tuple, where: str) -> tuple:
    """Effects with the pre-0.2 name ``"flow"`` read as ``"mechanics"``, with a warning."""
    if "flow" not in effects:
        return effects
    warnings.warn(f"{where}: scene.effects 'flow' is now called 'mechanics' (the computed solid "
                  "mechanics); 'flow' is read as 'mechanics' for now and will be refused in a "
                  "later version", FutureWarning, stacklevel=3)
    return tuple("mechanics" if e == "flow" else e for e in effects)


def _run(doc: dict, scene, origins: dict, where: str) -> RunSpec:

    kw = _table(doc, "run", RUN_KEYS, origins, where)
    for key in ("t_end", "save_every"):
        if key not in kw:
            raise ParameterError(f"run.{key}", None, f"a [run] {key} [s]")
        if not math.isfinite(kw[key]):
            raise ParameterError(f"run.{key}", kw[key], f"a finite {key} [s]")
    chunk = kw.get("chunk_saves")
    if chunk is not None and chunk < 1:
        raise ParameterError("run.chunk_saves", chunk, "chunk_saves >= 1")
    t_end, every = kw["t_end"], kw["save_every"]
    if 0 < every <= t_end and (t_end / every) * max(1.0, every / scene.dt) >= 2**31:
        raise ParameterError("run.t_end", t_end, f"under 2^31 steps of at most scene.dt = {scene.dt:g} s "
                             "(the step counter is int32)")
    try:
        plan(scene, kw["t_end"], kw["save_every"])
    except ParameterError as e:
        raise _prefixed("run", RUN_KEYS, e) from None
    return RunSpec(kw["t_end"], kw["save_every"], chunk)
