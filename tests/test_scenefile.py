"""Scene files: every shipped file parses; keys, types and units are checked and documented."""

import dataclasses
import inspect
from pathlib import Path

import pytest

import jaxgran as jg
from jaxgran import scenefile as sf

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ("axial_drum", "bladed_mixer", "cahn_hilliard_box", "column_collapse", "drum", "prescribed_drum",
           "pulse", "shear_cell", "sheared_layer", "silo", "two_blade_mixer", "zalesak")


def test_every_builtin_scene_is_shipped_and_parses():
    assert tuple(sf.shipped()) == SHIPPED
    assert set(SHIPPED) == set(sf.FACTORY_KEYS)  # every factory can be named in a scene file
    for name, path in sf.shipped().items():
        scene, params, run = sf.load_scene_file(path)
        assert scene.name == {"cahn_hilliard_box": "cahn_hilliard"}.get(name, name)
        assert isinstance(params, jg.Params) and run.t_end > 0 and run.save_every > 0
        # the repository's scenes/ folder holds the same files
        assert (ROOT / "scenes" / f"{name}.toml").read_bytes() == path.read_bytes()


def test_the_former_effect_name_flow_is_read_as_mechanics(tmp_path):
    text = sf.shipped()["drum"].read_text()
    assert '"mechanics"' in text
    (tmp_path / "old.toml").write_text(text.replace('"mechanics"', '"flow"'))
    with pytest.warns(FutureWarning, match="'flow' is now called 'mechanics'"):
        scene, _, _ = sf.load_scene_file(tmp_path / "old.toml")
    assert scene.effects[0] == "mechanics"


def test_file_values_reach_the_scene():
    scene, params, run = sf.load_scene_file("prescribed_drum")
    assert scene.grid.dx == 1.5e-3 and scene.effects == ("diffusion", "convection")
    assert float(params.chi) == 0.1 and float(params.layer_depth) == 9.5e-3
    assert (run.t_end, run.save_every, run.chunk_saves) == (12.0, 0.1, 10)
    assert scene.scheme.limiter == "vanleer" and scene.scheme.splitting == "strang"


def test_overrides_as_strings_and_mapping():
    scene, params, run = sf.load_scene_file(
        "prescribed_drum", ["params.chi=0.2", "scene.dx=2e-3", "run.t_end=4",
                            "scheme.limiter=minmod", 'scene.effects=["convection"]'])
    assert float(params.chi) == 0.2 and scene.grid.dx == 2e-3 and run.t_end == 4.0
    assert scene.scheme.limiter == "minmod" and scene.effects == ("convection",)
    scene, _, _ = sf.load_scene_file("prescribed_drum", {"scene.effects": "percolation,convection",
                                                         "scene.length": 0.006})
    assert scene.effects == ("percolation", "convection") and scene.grid.dim == 3
    # [scheme] applies over the factory's own scheme (pulse: max_substeps 64)
    scene, _, _ = sf.load_scene_file("pulse", {"scheme.cfl": 0.4})
    assert scene.scheme.cfl == 0.4 and scene.scheme.max_substeps == 64


@pytest.mark.parametrize("override,field,near", [
    ("params.chj=0.2", "params.chj", "params.chi"),
    ("scene.dxx=1e-3", "scene.dxx", "scene.dx"),
    ("run.tend=3", "run.tend", "run.t_end"),
    ("scheme.limitr=minmod", "scheme.limitr", "scheme.limiter"),
    ("scene.chi=0.1", "scene.chi", "params.chi"),  # a key of another table
    ("scene.limiter=minmod", "scene.limiter", "scheme.limiter"),  # before the near miss scene.diameter
    ("params.limiter=minmod", "params.limiter", "scheme.limiter"),  # before zalesak's scene.limiter
    ("parms.chi=0.1", "parms", "params"),
])
def test_unknown_key_names_the_nearest(override, field, near):
    with pytest.raises(jg.ParameterError) as e:
        sf.load_scene_file("prescribed_drum", [override])
    assert e.value.field == field and e.value.suggestion == near
    assert f"'{field}'" in str(e.value) and f"did you mean '{near}'?" in str(e.value)


def test_unknown_key_in_a_file(tmp_path):
    text = sf.shipped()["zalesak"].read_text().replace("limiter =", "limitter =")
    (tmp_path / "z.toml").write_text(text)
    with pytest.raises(jg.UnknownKeyError, match=r"'scene.limitter' in .*z.toml: did you "
                                                        r"mean 'scene.limiter'\?"):
        sf.load_scene_file(tmp_path / "z.toml")
    (tmp_path / "t.toml").write_text(text + "\n[output]\nfolder = 'x'\n")
    with pytest.raises(jg.UnknownKeyError, match="unknown key 'output'"):
        sf.load_scene_file(tmp_path / "t.toml")


@pytest.mark.parametrize("override,field,message", [
    ("params.chi=abc", "params.chi", "need a number"),
    ("params.chi=true", "params.chi", "need a number"),
    ("scene.n=1.5", "scene.n", "need an integer"),
    ("run.chunk_saves=2.0", "run.chunk_saves", "need an integer [saves]"),
    ("scene.dx='1e-3'", "scene.dx", "need a number [m] (str given)"),
    ("scheme.dilatation=1", "scheme.dilatation", "need true or false"),
    ("scene.effects=[1, 2]", "scene.effects", "need a list of strings"),
])
def test_wrong_types_are_refused(override, field, message):
    with pytest.raises(jg.ParameterError) as e:
        sf.load_scene_file("zalesak" if field == "scene.n" else "prescribed_drum", [override])
    assert e.value.field == field and message in str(e.value)


@pytest.mark.parametrize("override,field", [
    ("params.chi=-1", "params.chi"), ("scene.dx=0.1", "scene.dx"),
    ("scheme.limiter=best", "scheme.limiter"), ("run.save_every=0.7", "run.save_every"),
    ("run.t_end=0", "run.t_end"), ("run.chunk_saves=0", "run.chunk_saves"),
    ("scene.factory=blender", "scene.factory"),
])
def test_out_of_range_values_name_the_key(override, field):
    with pytest.raises(jg.ParameterError) as e:
        sf.load_scene_file("prescribed_drum", [override])
    assert e.value.field == field


def test_bad_files(tmp_path):
    (tmp_path / "bad.toml").write_text("[scene\nfactory = 1")
    with pytest.raises(jg.JaxgranError, match="not valid TOML"):
        sf.load_scene_file(tmp_path / "bad.toml")
    with pytest.raises(jg.JaxgranError, match="no scene file"):
        sf.load_scene_file(tmp_path / "missing.toml")
    (tmp_path / "nofactory.toml").write_text("[run]\nt_end = 1.0\nsave_every = 0.5\n")
    with pytest.raises(jg.ParameterError, match="scene.factory"):
        sf.load_scene_file(tmp_path / "nofactory.toml")
    with pytest.raises(jg.ParameterError, match="TABLE.KEY=VALUE"):
        sf.parse_override("chi=0.2")


def test_key_tables_match_the_code():
    """The key tables are the factories' arguments (but ``scheme`` and ``params``, which the
    [scheme] and [params] tables give), the Params and Scheme fields."""
    for name, keys in sf.FACTORY_KEYS.items():
        args = set(inspect.signature(getattr(jg.scenes, name)).parameters) - {"scheme", "params"}
        assert args == set(keys) | set(sf.SCENE_COMMON), name
    assert set(sf.PARAM_KEYS) == {f.name for f in dataclasses.fields(jg.Params)}
    assert set(sf.SCHEME_KEYS) == {f.name for f in dataclasses.fields(jg.Scheme)}
    assert set(sf.RUN_KEYS) == {f.name for f in dataclasses.fields(sf.RunSpec)}


def test_every_key_commented_in_the_files_and_documented():
    guide = (ROOT / "docs" / "guide.md").read_text()
    for table, keys in (("params", sf.PARAM_KEYS), ("run", sf.RUN_KEYS), ("scheme", sf.SCHEME_KEYS)):
        for key, spec in keys.items():
            assert f"| `{table}.{key}` |" in guide and spec.unit in guide, (table, key)
    for factory, keys in sf.FACTORY_KEYS.items():
        for key in (*keys, *sf.SCENE_COMMON):
            assert f"| `scene.{key}` |" in guide, key
    for path in sf.shipped().values():
        for line in path.read_text().splitlines():
            if "=" in line and not line.lstrip().startswith("#"):
                assert "#" in line.split("=", 1)[1], f"{path.name}: no comment on {line!r}"


def test_a_key_in_the_wrong_table_and_near_misses_of_names(tmp_path):
    text = sf.shipped()["drum"].read_text().replace("[params]", 'limiter = "minmod"\n\n[params]')
    (tmp_path / "d.toml").write_text(text)  # limiter in [scene], where drum has diameter
    with pytest.raises(jg.UnknownKeyError, match=r"'scene.limiter' in .*d.toml: did you mean "
                                                 r"'scheme.limiter'\?"):
        sf.load_scene_file(tmp_path / "d.toml")
    with pytest.raises(jg.JaxgranError, match=r"no scene file 'prescribd_drum'.*did you mean "
                                              r"'prescribed_drum'\?"):
        sf.resolve("prescribd_drum")
    with pytest.raises(jg.ParameterError, match=r"scene.effects.*did you mean 'diffusion'\?"):
        sf.load_scene_file("prescribed_drum", ["scene.effects=difusion,convection"])
    with pytest.raises(jg.ParameterError, match=r"scene.factory.*did you mean 'silo'\?"):
        sf.load_scene_file("drum", ["scene.factory=sil"])
