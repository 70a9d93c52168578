"""Fuzzing (hypothesis) of Params fields, scene factory arguments, TOML scene files and ``--set``
overrides: every input gives a result or a jaxgran error that names the field at fault, never
another exception. Nothing is compiled or run."""

import dataclasses
import inspect
import json
import math

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

import jaxgran as jg
from jaxgran import scenefile as sf
from jaxgran.core.errors import JaxgranError, ParameterError, UnknownKeyError
from jaxgran.core.scheme import EFFECTS, LIMITERS
from jaxgran.setup.initial import SPLITS

FIELDS = tuple(f.name for f in dataclasses.fields(jg.Params))

NUMBERS = st.one_of(
    st.floats(),  # NaN, infinities, subnormals, huge
    st.floats(-2.0, 100.0),
    st.integers(-(10**3), 10**3),
    st.integers(-(10**400), 10**400),  # beyond the float range
    st.sampled_from([0, 0.0, -0.0, 1e-300, 1e300, 2**63, -(2**63), 0.5, 89.999, 90,
                     np.float32(0.3), np.int64(7)]),
)
JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=6),
    st.binary(max_size=4),
    st.complex_numbers(max_magnitude=1e3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.just(object()),
)
VALUES = st.one_of(
    NUMBERS,
    JUNK,
    st.lists(NUMBERS, max_size=3),  # batched values
    st.lists(st.one_of(NUMBERS, JUNK), max_size=3),
    st.lists(st.lists(st.floats(0.0, 1.0), max_size=3), max_size=3),  # ragged
    st.lists(st.floats(0.1, 0.4), min_size=1, max_size=3).map(np.asarray),
)


@settings(max_examples=400, deadline=None)
@given(st.dictionaries(st.sampled_from(FIELDS), VALUES, min_size=1, max_size=3))
def test_params_construct_or_name_the_field(kw):
    try:
        p = jg.Params(**kw)
    except ParameterError as e:
        event("ParameterError")
        assert e.field in kw and f"{e.field} = " in str(e) and "[" in e.allowed  # the unit
    else:
        event("built")
        for name in kw:
            assert not np.isnan(np.asarray(getattr(p, name), float)).any()


COMMON = {"dt": st.floats(1e-3, 10.0), "precision": st.sampled_from(["float32", "float64", "float16"])}
PLAUSIBLE = {  # arguments near the working range (some still out of it); any value is tried too
    "pulse": {"dim": st.integers(0, 4), "dx": st.floats(1e-3, 1.0), "half_width": st.floats(0.01, 2.0),
              "t0": st.floats(0.1, 100.0)},
    "zalesak": {"n": st.integers(10, 200), "limiter": st.sampled_from(LIMITERS + ("best",))},
    "sheared_layer": {"height": st.floats(1e-3, 0.1), "dx": st.floats(1e-4, 1e-2)},
    "cahn_hilliard_box": {"n": st.integers(1, 128), "length": st.floats(1e-3, 1.0), "dim": st.integers(0, 3),
                          "amplitude": st.floats(-0.5, 0.5), "mode": st.integers(-2, 5),
                          "noise": st.floats(0.0, 0.5)},
    "prescribed_drum": {
        "diameter": st.floats(0.01, 0.2),
        "dx": st.floats(1e-4, 0.02),
        "effects": st.one_of(st.lists(st.sampled_from(EFFECTS + ("teleport",)), max_size=4),
                             st.lists(st.sampled_from(EFFECTS), max_size=4).map(tuple)),
        "split": st.sampled_from(SPLITS + ("diagonal",)),
        "length": st.one_of(st.none(), st.floats(1e-3, 0.05)),
    },
    "axial_drum": {"length": st.floats(1e-3, 2.0), "dx": st.floats(1e-4, 0.05),
                   "split_at": st.floats(-1.0, 1.0)},
    "shear_cell": {
        "height": st.floats(1e-3, 0.1),
        "length": st.floats(1e-3, 0.1),
        "dx": st.floats(1e-4, 0.01),
        "wall_speed": st.floats(-3.0, 3.0),
        "pressure": st.floats(-10.0, 1e4),
        "effects": st.lists(st.sampled_from(EFFECTS + ("teleport",)), max_size=4),
        "material": st.sampled_from(("mohr_coulomb", "mu_i", "elastic", "sand")),
    },
    "drum": {
        "diameter": st.floats(0.01, 0.5),
        "dx": st.floats(1e-4, 0.02),
        "effects": st.lists(st.sampled_from(EFFECTS + ("teleport",)), max_size=5),
        "split": st.sampled_from(SPLITS + ("diagonal",)),
        "material": st.sampled_from(("mohr_coulomb", "mu_i", "nonlocal", "elastic", "sand")),
        "shape": st.sampled_from(("circle", "ellipse", "square", "hexagon")),
        "aspect": st.floats(-0.5, 1.5),
        "seed": st.integers(-5, 2**40),
        "mixture_friction": st.booleans(),
        "length": st.one_of(st.none(), st.floats(1e-3, 0.5)),
        "safety": st.floats(-0.5, 2.0),
        "hourglass": st.floats(-0.1, 2.0),
        "preset": st.sampled_from(("fast", "balanced", "accurate", "fsat")),
    },
    "bladed_mixer": {
        "diameter": st.floats(0.01, 0.5),
        "shaft": st.floats(0.0, 0.1),
        "blades": st.integers(-1, 12),
        "blade_height": st.floats(0.0, 0.1),
        "blade_thickness": st.floats(0.0, 0.05),
        "rake_deg": st.floats(-100.0, 100.0),
        "bevel_deg": st.floats(-10.0, 180.0),
        "bottom_gap": st.floats(-0.01, 0.05),
        "tip_gap": st.floats(-0.01, 0.05),
        "fill_height": st.floats(0.0, 0.2),
        "height": st.one_of(st.none(), st.floats(0.0, 0.3)),
        "dx": st.floats(5e-4, 0.02),
        "effects": st.lists(st.sampled_from(EFFECTS + ("teleport",)), max_size=5),
        "split": st.sampled_from(SPLITS + ("diagonal",)),
        "seed": st.integers(-5, 2**40),
    },
    "column_collapse": {"width": st.floats(1e-3, 0.1), "height": st.floats(1e-3, 0.2),
                        "length": st.floats(1e-3, 0.5), "dx": st.floats(1e-4, 0.01),
                        "damping": st.floats(-1.0, 2.0)},
    "silo": {"width": st.floats(1e-3, 0.2), "height": st.floats(1e-3, 0.3),
             "fill_height": st.floats(-0.01, 0.4), "dx": st.floats(1e-4, 0.01),
             "damping": st.floats(-1.0, 2.0)},
    "two_blade_mixer": {"diameter": st.floats(0.01, 0.3), "shaft": st.floats(0.0, 0.1),
                        "blade_thickness": st.floats(0.0, 0.05), "gap": st.floats(-0.01, 0.05),
                        "dx": st.floats(1e-4, 0.01)},
}


@pytest.mark.parametrize("factory", list(PLAUSIBLE))
@settings(max_examples=120, deadline=None)
@given(data=st.data())
def test_scene_factories_build_or_name_the_argument(factory, data):
    plausible = {**PLAUSIBLE[factory], **COMMON}
    anything = {k: st.one_of(v, NUMBERS, JUNK) for k, v in plausible.items()}
    kw = data.draw(st.one_of(st.fixed_dictionaries({}, optional=plausible),
                             st.fixed_dictionaries({}, optional=anything)))
    args = set(inspect.signature(getattr(jg.scenes, factory)).parameters)
    try:
        scene = getattr(jg.scenes, factory)(**kw)
    except ParameterError as e:
        event("ParameterError")
        assert e.field in args | {f"scheme.{a}" for a in args} and f"{e.field} = " in str(e)
    else:
        event("built")
        assert isinstance(scene, jg.scenes.Scene) and 1 <= scene.grid.n_cells < 2**31
        assert math.isfinite(scene.dt) and scene.dt > 0 and scene.grid.dx > 0


SHIPPED = {name: path.read_text() for name, path in sf.shipped().items()}
KEY_NAMES = sorted({"factory", *sf.SCENE_COMMON, *sf.PARAM_KEYS, *sf.RUN_KEYS, *sf.SCHEME_KEYS}
                   | {k for keys in sf.FACTORY_KEYS.values() for k in keys})
NAMES = st.one_of(st.sampled_from(KEY_NAMES), st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8),
                  st.text(max_size=5).map(json.dumps))  # quoted keys


def _float_literal(x: float) -> str:
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf") if math.isinf(x) else repr(x)


LITERALS = st.one_of(
    st.integers(-(10**30), 10**30).map(str),
    st.integers(0, 200).map(str),
    st.floats().map(_float_literal),
    st.floats(1e-5, 1.0).map(_float_literal),
    st.booleans().map(lambda b: str(b).lower()),
    st.text(max_size=8).map(json.dumps),
    st.sampled_from(['"float64"', '"minmod"', '"top_bottom"', '"lie"', '["diffusion", "convection"]',
                     '["percolation"]', "[1, 2]", "{a = 1}", "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z",
                     "[]", "{}", "0x1F", "1_000", "1" + "0" * 400, "-0.0", "+inf", "'literal'",
                     '"""two\nlines"""', "", "=", "[[1], ['a']]", "1.5e-3", "64", "0", "-1"]),
    st.integers(1, 1500).map(lambda d: "[" * d + "]" * d),  # nested arrays, past the recursion limit
    st.integers(1, 400).map(lambda d: "{a = " * d + "1" + "}" * d),
)
HEADERS = st.one_of(
    st.sampled_from(sf.TABLES).map(lambda t: f"[{t}]"),
    st.lists(NAMES, min_size=1, max_size=4).map(lambda ks: f"[{'.'.join(ks)}]"),  # deeply nested tables
    st.sampled_from(sf.TABLES + ("output",)).map(lambda t: f"[[{t}]]"),
    st.integers(1, 300).map(lambda d: "[" + ".".join(["a"] * d) + "]"),
)


def _assignment(line: str) -> bool:
    return "=" in line and not line.lstrip().startswith(("#", "["))


def _number(line: str) -> float | None:
    """The number assigned on a line of a shipped file, or None."""
    try:
        return float(line.partition("=")[2].partition("#")[0])
    except ValueError:
        return None


@st.composite
def scene_files(draw) -> bytes:
    """A shipped scene file with 1 to 4 mutations: numbers scaled, values and keys replaced,
    lines removed or added (keys, table headers), garbage bytes, truncation."""
    lines = SHIPPED[draw(st.sampled_from(sorted(SHIPPED)))].splitlines()
    tail = b""
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines)))
        op = draw(st.sampled_from(["scale", "scale", "value", "value", "key", "delete", "insert", "header",
                                   "garbage"]))
        assigned = [j for j, line in enumerate(lines) if _assignment(line)]
        numbers = [j for j in assigned if _number(lines[j]) is not None]
        if op == "scale" and numbers:
            j = draw(st.sampled_from(numbers))
            factor = draw(st.sampled_from([0.5, 2, 0.1, 10, 1e-3, 1e3, -1, 0, 1.5]))
            value = _number(lines[j]) * factor
            whole = math.isfinite(value) and value == int(value)
            lines[j] = f"{lines[j].partition('=')[0]}= {int(value) if whole else _float_literal(value)}"
        elif op in ("value", "key") and assigned:
            j = draw(st.sampled_from(assigned))
            key, _, value = lines[j].partition("=")
            lines[j] = f"{key}= {draw(LITERALS)}" if op == "value" else f"{draw(NAMES)} ={value}"
        elif op == "delete" and lines:
            del lines[min(i, len(lines) - 1)]
        elif op == "insert":
            lines.insert(i, f"{draw(NAMES)} = {draw(LITERALS)}")
        elif op == "header":
            lines.insert(i, draw(HEADERS))
        elif op == "garbage":
            tail = draw(st.binary(min_size=1, max_size=16))
    data = "\n".join(lines).encode() + tail
    if draw(st.integers(0, 9)) == 0:
        data = data[: draw(st.integers(0, len(data)))]
    return data


def _check_file_error(e: JaxgranError, *where: str) -> None:
    """A scene-file error names the key (``table.key`` or the table) or the file."""
    event(type(e).__name__)
    if isinstance(e, UnknownKeyError):
        assert f"'{e.field}'" in str(e) and any(w in str(e) for w in where)
    elif isinstance(e, ParameterError):
        assert e.field.split(".")[0] in sf.TABLES + ("--set",) and f"{e.field} = " in str(e), e.field
    else:
        assert any(w in str(e) for w in where)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@settings(max_examples=500, deadline=None)
@given(text=scene_files())
def test_mutated_scene_files_load_or_name_the_key(folder, text):
    path = folder / "scene.toml"
    path.write_bytes(text)
    try:
        scene, params, run = sf.load_scene_file(path)
    except JaxgranError as e:
        _check_file_error(e, str(path))
    else:
        event("loaded")
        assert isinstance(scene, jg.scenes.Scene) and isinstance(params, jg.Params)
        assert math.isfinite(run.t_end) and 0 < run.save_every <= run.t_end


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(sorted(SHIPPED)),
       sets=st.lists(st.one_of(
           st.builds(lambda t, k, v: f"{t}.{k}={v}", st.sampled_from(sf.TABLES), NAMES, LITERALS),
           st.text(max_size=12)), min_size=1, max_size=3))
def test_overrides_load_or_name_the_key(name, sets):
    try:
        sf.load_scene_file(name, sets)
    except JaxgranError as e:
        _check_file_error(e, "--set", str(sf.shipped()[name]))
