"""The driver: host loop = pure run, chunking, HDF5 output and resume, instability stops."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import io
from jaxgran.run import step


def _scene(dt=0.01):
    return jg.scenes.prescribed_drum(dx=3.5e-3, effects=("percolation", "diffusion", "convection"),
                                     dt=dt, precision="float64")


PARAMS = jg.Params(chi=0.2, l_seg=2e-4)


@pytest.mark.heavy
def test_host_loop_equals_pure_run():
    scene = _scene()
    pure = jax.jit(lambda p: jg.simulate_pure(scene, p, 1.0, 0.1))(PARAMS)
    for chunk in (1, 3, 10):
        host = jg.simulate(scene, PARAMS, 1.0, 0.1, chunk_saves=chunk, progress=False)
        np.testing.assert_allclose(host.t, pure.t, rtol=1e-15)
        np.testing.assert_allclose(host.conc, pure.conc, atol=1e-13)
        np.testing.assert_allclose(host.evf, pure.evf, atol=1e-13)
    assert int(host.final.step) == 100


@pytest.mark.heavy
def test_continuing_from_a_state_equals_one_run():
    """simulate(initial_state=...) picks up where a run stopped: times, step counts and fields
    of 0.5 s + 0.5 s equal those of one 1 s run (same compiled step); a foreign state is refused."""
    scene = _scene()
    whole = jg.simulate(scene, PARAMS, 1.0, 0.1, progress=False)
    first = jg.simulate(scene, PARAMS, 0.5, 0.1, progress=False)
    second = jg.simulate(scene, PARAMS, 0.5, 0.1, progress=False, initial_state=first.final)
    np.testing.assert_allclose(second.t, whole.t[5:], rtol=1e-14)
    np.testing.assert_allclose(second.conc, whole.conc[5:], atol=1e-13)
    assert int(second.final.step) == int(whole.final.step) == 100
    pure = jg.simulate_pure(scene, PARAMS, 0.5, 0.1, initial_state=first.final)
    np.testing.assert_allclose(pure.conc, second.conc, atol=1e-13)
    other = jg.scenes.prescribed_drum(dx=5e-3, effects=("diffusion", "convection"), precision="float64")
    foreign = jg.simulate(other, PARAMS, 0.1, 0.1, progress=False).final
    with pytest.raises(jg.ParameterError, match="initial_state"):
        jg.simulate(scene, PARAMS, 0.5, 0.1, progress=False, initial_state=foreign)
    with pytest.raises(jg.ParameterError, match="resume"):
        jg.simulate(scene, PARAMS, 0.5, 0.1, progress=False, initial_state=first.final, resume=True)


def test_plan_fits_whole_steps():
    from jaxgran.run.driver import plan

    n, steps, dt = plan(_scene(dt=0.03), 1.0, 0.1)
    assert (n, steps) == (10, 4) and abs(dt - 0.025) < 1e-15
    with pytest.raises(jg.ParameterError, match="save_every"):
        plan(_scene(), 1.0, 0.3)


def test_hdf5_written_and_resumed_bit_identical(tmp_path):
    scene = _scene()
    full = jg.simulate(scene, PARAMS, 1.0, 0.1, chunk_saves=2, progress=False,
                       out=str(tmp_path / "full.h5"))
    part = tmp_path / "part.h5"
    jg.simulate(scene, PARAMS, 0.4, 0.1, chunk_saves=2, progress=False, out=str(part))
    resumed = jg.simulate(scene, PARAMS, 1.0, 0.1, chunk_saves=2, progress=False, out=str(part),
                          resume=True)
    a, b = io.load(str(tmp_path / "full.h5")), io.load(str(part))
    for key in ("t", "step", "evf", "conc"):
        np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_array_equal(a["conc"], np.asarray(full.conc))
    np.testing.assert_array_equal(np.asarray(resumed.conc), np.asarray(full.conc))
    assert a["grid"]["shape"] == scene.grid.shape and a["params"]["chi"] == 0.2
    assert a["step"].tolist() == list(range(0, 101, 10))


def test_resume_refuses_other_params(tmp_path):
    out = str(tmp_path / "run.h5")
    jg.simulate(_scene(), PARAMS, 0.2, 0.1, progress=False, out=out)
    with pytest.raises(jg.JaxgranError, match="params"):
        jg.simulate(_scene(), PARAMS.replace(chi=0.3), 0.4, 0.1, progress=False, out=out, resume=True)


def test_load_rejects_foreign_files(tmp_path):
    import h5py

    bad = tmp_path / "other.h5"
    with h5py.File(bad, "w") as f:
        f["x"] = 1
    with pytest.raises(jg.JaxgranError, match="not a jaxgran run file"):
        io.load(str(bad))
    with pytest.raises(jg.JaxgranError, match="cannot open"):
        io.load(str(tmp_path / "missing.h5"))


def test_blow_up_stops_with_step_time_field(tmp_path, monkeypatch):
    """An operator that turns NaN at t > 0.3 s: the run stops at the first bad save, names the
    field, and the HDF5 file keeps every good save."""
    good = step._OPERATORS["diffusion"]

    def poisoned(scene, state, material, params, kin, dt):
        conc, ratio = good(scene, state, material, params, kin, dt)
        return jnp.where(state.t > 0.3, jnp.nan, conc), ratio

    monkeypatch.setitem(step._OPERATORS, "diffusion", poisoned)
    out = str(tmp_path / "bad.h5")
    with pytest.raises(jg.InstabilityError) as e:
        jg.simulate(_scene(dt=0.0099), PARAMS, 1.0, 0.1, chunk_saves=3, progress=False, out=out)
    assert e.value.field == "conc"
    assert e.value.step == 44  # 11 steps per save (dt shortened to fit), 4th save
    saved = io.load(out)
    assert np.all(np.isfinite(saved["conc"])) and len(saved["t"]) == 4  # t = 0 .. 0.3
    assert abs(e.value.time - 0.4) < 1e-9 and e.value.step == int(saved["step"][-1]) + 11


def test_initial_nan_refused():
    scene = _scene()

    class NaNBed:
        def state(self, params, grid, kin, dtype):
            s = scene.initial.state(params, grid, kin, dtype)
            return jg.State.create(s.evf, s.conc.at[0, 5, 5].set(jnp.nan))

    import dataclasses

    bad = dataclasses.replace(scene, initial=NaNBed())
    with pytest.raises(jg.InstabilityError, match="initial"):
        jg.simulate(bad, PARAMS, 0.1, 0.1, progress=False)


def test_progress_reports(capsys):
    jg.simulate(_scene(), PARAMS, 0.2, 0.1, chunk_saves=1, progress=True)
    err = capsys.readouterr().err
    assert "100.0%" in err and "ETA" in err and "done in" in err


def test_resume_refuses_other_save_interval(tmp_path):
    out = str(tmp_path / "run.h5")
    jg.simulate(_scene(), PARAMS, 0.2, 0.1, progress=False, out=out)
    with pytest.raises(jg.JaxgranError, match="saved every"):
        jg.simulate(_scene(), PARAMS, 0.4, 0.2, progress=False, out=out, resume=True)
    short = jg.simulate(_scene(), PARAMS, 0.1, 0.1, progress=False, out=out, resume=True)
    assert len(short.t) == 2  # a longer stored run is read up to the requested t_end


def test_refused_resume_names_what_differs(tmp_path):
    out = str(tmp_path / "run.h5")
    jg.simulate(_scene(), PARAMS, 0.2, 0.1, progress=False, out=out)
    with pytest.raises(jg.JaxgranError, match=r"params.chi: 0.2 in the file, 0.3 now"):
        jg.simulate(_scene(), PARAMS.replace(chi=0.3), 0.2, 0.1, progress=False, out=out, resume=True)
    with pytest.raises(jg.JaxgranError, match=r"scene.dt: 0.01 in the file, 0.02 now"):
        jg.simulate(_scene(dt=0.02), PARAMS, 0.2, 0.1, progress=False, out=out, resume=True)
