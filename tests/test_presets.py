"""Presets of the flow drum: what each sets, what it refuses, and that a preset scene runs."""

import numpy as np
import pytest

import jaxgran as jg
from jaxgran import scenefile as sf
from jaxgran.mechanics.lagrangian import stable_dt
from jaxgran.setup import presets


def _flow_dt(E, params, dx, safety):
    """The flow scenes' default step [s]: 0.9 of the elastic limit at ``safety``."""
    return 0.9 * float(stable_dt(E, params.nu, params.rho, dx, safety))


@pytest.mark.parametrize("name", list(presets.PRESETS))
def test_a_preset_sets_dx_precision_and_the_step_of_its_stiffness(name):
    chosen = presets.preset(name)
    params = jg.Params(d_p=1.5e-3)
    scene = jg.scenes.drum(diameter=0.1, preset=name, params=chosen.params(params))
    assert scene.grid.dx == pytest.approx(chosen.dx_per_d_p * 1.5e-3)
    assert scene.precision == chosen.precision
    assert scene.dt == pytest.approx(_flow_dt(chosen.E, params, scene.grid.dx, chosen.safety))
    assert scene.motion.remap_every == chosen.remap_every and scene.motion.safety == chosen.safety
    # without params: the default Params' d_p, at the preset's stiffness
    bare = jg.scenes.drum(diameter=0.1, preset=name)
    assert bare.grid.dx == pytest.approx(chosen.dx_per_d_p * jg.Params().d_p)
    assert bare.dt == pytest.approx(_flow_dt(chosen.E, jg.Params(), bare.grid.dx, chosen.safety))


def test_presets_are_ordered_by_cost():
    """fast is coarser or as coarse, at most as stiff, remaps at most as often and steps at least
    as long as balanced, balanced as accurate; no two presets are the same setting; every step
    stays below the elastic limit dx / c_p (tests/test_step_limit.py)."""
    fast, balanced, accurate = (presets.PRESETS[k] for k in ("fast", "balanced", "accurate"))
    assert fast.dx_per_d_p >= balanced.dx_per_d_p >= accurate.dx_per_d_p
    assert fast.E <= balanced.E <= accurate.E
    assert fast.remap_every >= balanced.remap_every >= accurate.remap_every
    assert 1.0 >= fast.safety >= balanced.safety >= accurate.safety > 0
    settings = {(p.dx_per_d_p, p.precision, p.E, p.remap_every, p.safety) for p in (fast, balanced, accurate)}
    assert len(settings) == 3


def test_a_preset_refuses_what_it_sets_and_names_the_field():
    with pytest.raises(jg.ParameterError, match="preset = 'fsat'.*did you mean 'fast'"):
        jg.scenes.drum(preset="fsat")
    for given in ({"dx": 3e-3}, {"precision": "float64"}, {"remap_every": 1}, {"safety": 0.5}):
        with pytest.raises(jg.ParameterError, match="preset = .fast.*precision, remap_every and safety left"):
            jg.scenes.drum(preset="fast", **given)
    with pytest.raises(jg.ParameterError, match=r"params = 'Params\(E=1e\+06\)'.*E = 100000 Pa"):
        jg.scenes.drum(preset="fast", params=jg.Params(E=1e6))
    # 12 cells of 2.5 d_p = 5 mm need a 60 mm drum
    with pytest.raises(jg.ParameterError, match="preset = 'fast'.*diameter >= 0.06 m"):
        jg.scenes.drum(diameter=0.05, preset="fast")


def test_a_preset_scene_runs_with_the_preset_params():
    chosen = presets.preset("fast")
    params = chosen.params(jg.Params(fill=0.4, rpm=15.0, phi=25.0, mu=0.3, rho=930.0))
    scene = jg.scenes.drum(preset="fast", params=params, effects=("mechanics", "convection"))
    traj = jg.simulate(scene, params, 0.05, 0.05, progress=False)
    m = np.asarray(traj.mechanics.m)
    assert np.isfinite(np.asarray(traj.mechanics.vel)).all()
    assert abs(m[-1].sum() / m[0].sum() - 1) < 1e-5  # float32
    # the default Params (E = 1 MPa) is refused by the driver: the scene's step is the preset's
    with pytest.raises(jg.ParameterError, match="dt"):
        jg.simulate(scene, jg.Params(fill=0.4), 0.05, 0.05, progress=False)


def _drum_file(tmp_path, *drop: str, add: str = 'preset = "balanced"'):
    """The shipped drum file without the keys ``drop``, with ``add`` under [scene]."""
    lines = [line for line in sf.shipped()["drum"].read_text().splitlines()
             if line.split("=")[0].strip() not in drop]
    text = "\n".join(lines).replace('factory = "drum"', f'factory = "drum"\n{add}')
    (tmp_path / "preset.toml").write_text(text + "\n")
    return tmp_path / "preset.toml"


def test_scene_file_preset_sets_params_E_unless_the_file_does(tmp_path):
    chosen = presets.preset("balanced")
    scene, params, _ = sf.load_scene_file(_drum_file(tmp_path, "dx", "precision", "dt", "E"))
    assert float(params.E) == chosen.E and scene.grid.dx == pytest.approx(chosen.dx(params))
    assert scene.dt == pytest.approx(_flow_dt(chosen.E, params, scene.grid.dx, chosen.safety))
    # the file's own E of another value is refused (the preset's step follows its E)
    with pytest.raises(jg.ParameterError, match="scene.params|params"):
        sf.load_scene_file(_drum_file(tmp_path, "dx", "precision", "dt"), ["params.E=3e5"])
    with pytest.raises(jg.ParameterError, match="scene.preset = 'balanced'.*remap_every and safety"):
        sf.load_scene_file(_drum_file(tmp_path, "precision", "dt", "E"))
    with pytest.raises(jg.UnknownKeyError, match="scene.preset"):
        sf.load_scene_file("silo", ["scene.preset=fast"])
