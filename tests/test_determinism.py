"""Determinism on CPU: the same run twice gives bitwise-identical arrays, in memory, in its HDF5
file, and in fresh processes (compiled afresh, with other hash seeds)."""

import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import jaxgran as jg
from jaxgran import io

pytestmark = pytest.mark.skipif(jax.default_backend() != "cpu", reason="bitwise determinism is a CPU check")

DRUM_PARAMS = jg.Params(chi=0.2)
PULSE_PARAMS = jg.Params(chi=1.0, d_p=0.0316227766, shear_rate=1.0)  # D = 1e-3 m^2/s


def drum():
    """A small rolling drum (22 x 22 cells) with diffusion and convection."""
    return jg.scenes.prescribed_drum(dx=3.5e-3, effects=("diffusion", "convection"))


def pulse():
    """A small 2D diffusing pulse (20 x 20 cells)."""
    return jg.scenes.pulse(dim=2, dx=0.1, dt=0.5)


RUNS = {"drum": (drum, DRUM_PARAMS, 0.2, 0.1), "pulse": (pulse, PULSE_PARAMS, 2.0, 1.0)}


def _bytes(x) -> tuple:
    x = np.asarray(x)
    return x.dtype.str, x.shape, x.tobytes()


def assert_bitwise(a, b) -> None:
    """Every array of two Trajectories (saves and final State) identical, bit for bit."""
    leaves_a, leaves_b = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(leaves_a) == len(leaves_b) >= 4
    for x, y in zip(leaves_a, leaves_b):
        assert _bytes(x) == _bytes(y)


@pytest.mark.parametrize("name", list(RUNS))
def test_same_run_twice_is_bitwise_identical(name):
    make, params, t_end, every = RUNS[name]
    a = jg.simulate(make(), params, t_end, every, progress=False)
    b = jg.simulate(make(), params, t_end, every, progress=False)
    assert np.asarray(a.conc).std() > 0  # something happened
    assert_bitwise(a, b)


def _file_arrays(path) -> dict:
    d = io.load(path)
    out = {k: d[k] for k in ("t", "step", "evf", "conc", "solid")}
    out.update({f"kinematics/{k}": v for k, v in d["kinematics"].items()})
    return out


def test_simulate_with_hdf5_twice(tmp_path):
    make, params, t_end, every = RUNS["drum"]
    a = jg.simulate(make(), params, t_end, every, chunk_saves=1, out=str(tmp_path / "a.h5"), progress=False)
    b = jg.simulate(make(), params, t_end, every, chunk_saves=1, out=str(tmp_path / "b.h5"), progress=False)
    assert_bitwise(a, b)
    fa, fb = _file_arrays(tmp_path / "a.h5"), _file_arrays(tmp_path / "b.h5")
    assert fa.keys() == fb.keys() and "kinematics/velocity" in fa
    for key in fa:
        assert _bytes(fa[key]) == _bytes(fb[key]), key
    assert _bytes(fa["conc"]) == _bytes(a.conc)
    da, db = io.load(tmp_path / "a.h5"), io.load(tmp_path / "b.h5")
    assert da["scene"] == db["scene"] and da["params"] == db["params"]


SCRIPT = """
import sys
import jax
jax.config.update("jax_enable_x64", True)  # as tests/conftest.py
import jaxgran as jg
scene = jg.scenes.prescribed_drum(dx=3.5e-3, effects=("diffusion", "convection"))
jg.simulate(scene, jg.Params(chi=0.2), 0.2, 0.1, out=sys.argv[1], progress=False)
"""


@pytest.mark.heavy
def test_fresh_processes_agree(tmp_path):
    """Two processes with other hash seeds compile and run the drum to the same file as here."""
    paths = [tmp_path / f"p{seed}.h5" for seed in (1, 2)]
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, str(path)],
                              env={**os.environ, "PYTHONHASHSEED": str(seed), "JAX_PLATFORMS": "cpu"})
             for seed, path in zip((1, 2), paths)]
    make, params, t_end, every = RUNS["drum"]
    here = jg.simulate(make(), params, t_end, every, out=str(tmp_path / "here.h5"), progress=False)
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    ref = _file_arrays(tmp_path / "here.h5")
    assert _bytes(ref["conc"]) == _bytes(here.conc)
    for path in paths:
        other = _file_arrays(path)
        assert other.keys() == ref.keys()
        for key in ref:
            assert _bytes(other[key]) == _bytes(ref[key]), (path.name, key)
