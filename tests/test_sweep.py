"""Parameter sweeps: one vmapped call equals the individual runs; padding, chunking and
sharding over two forced CPU devices give the same result as one device."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import jaxgran as jg

T_END, SAVE = 0.2, 0.05
CHIS = np.linspace(0.02, 0.5, 16)
FILLS = (0.3, 0.35, 0.4, 0.45)


def _scene():
    # cap 2: what the stiffest run here needs (convection), and what every vmapped run pays
    return jg.scenes.prescribed_drum(
        dx=3.5e-3,
        effects=("diffusion", "convection"),
        dt=0.01,
        scheme=jg.Scheme(max_substeps=2),
        precision="float64",
    )


@pytest.mark.heavy
def test_sweep_of_16_chi_by_4_fill_equals_the_individual_runs():
    """One call (the default output: the mixing index at every save) against 64 runs."""
    scene, base = _scene(), jg.Params(chi=0.1, rpm=15.0)
    result = jg.sweep(scene, base, {"chi": CHIS, "fill": FILLS}, T_END, SAVE)
    assert result.n_batches == 1 and result.batch_size == 64 and result.shape == (16, 4)
    assert result.outputs.shape == (16, 4, 5) and result.names == ("chi", "fill")
    np.testing.assert_allclose(result.t, [0.0, 0.05, 0.1, 0.15, 0.2])
    np.testing.assert_array_equal(result.axes["chi"], CHIS)
    single = jax.jit(lambda p: jg.metrics.mixing_index(jg.simulate_pure(scene, p, T_END, SAVE)))
    for i, chi in enumerate(CHIS):
        for j, fill in enumerate(FILLS):
            one = single(base.replace(chi=float(chi), fill=fill))
            np.testing.assert_allclose(result.outputs[i, j], one, atol=1e-13)
    # the runs differ: chi and fill both change M
    M_end = result.outputs[..., -1]
    assert np.ptp(M_end[:, 0]) > 1e-3 and np.ptp(M_end[0, :]) > 1e-3


def test_a_combination_beyond_the_substep_cap_is_refused():
    with pytest.raises(jg.ParameterError, match=r"diffusion needs 3 at \{'chi': 10.0\}"):
        jg.sweep(_scene(), jg.Params(), {"chi": [0.1, 10.0]}, T_END, SAVE)
    with pytest.raises(jg.ParameterError, match="fill"):
        jg.sweep(_scene(), jg.Params(), {"fill": [0.4, 1.2]}, T_END, SAVE)
    with pytest.raises(jg.ParameterError, match="grid"):
        jg.sweep(_scene(), jg.Params(), {"chj": [0.1]}, T_END, SAVE)



def test_a_flow_sweep_gets_the_drivers_refusals_for_each_combination():
    """A mechanics scene is not sub-stepped: a combination whose E puts the scene's step above
    the elastic limit, or whose rpm moves the wall past scheme.cfl between remaps, is refused
    before compiling, naming the combination (as jg.simulate refuses the single run)."""
    params = jg.Params(E=1e5, phi=25.0, mu=0.3, rpm=15.0)
    scene = jg.scenes.drum(dx=5e-3, effects=("mechanics", "convection"), params=params, safety=0.9,
                           remap_every=4, precision="float64")
    refusal = r"dt <= 0.0002645 s at \{'E': 200000.0\}: the mechanics step's limit"
    with pytest.raises(jg.ParameterError, match=refusal):
        jg.sweep(scene, params, {"E": [1e5, 2e5]}, 0.01, 0.01)
    with pytest.raises(jg.ParameterError, match=r"remap_every <= \d.* \(at \{'rpm': 300.0\}\)"):
        jg.sweep(scene, params, {"rpm": [15.0, 300.0]}, 0.01, 0.01)
    with pytest.raises(jg.ParameterError, match="remap_every"):  # as the single run
        jg.simulate(scene, params.replace(rpm=300.0), 0.01, 0.01, progress=False)

SHARDED = textwrap.dedent("""
    import json
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import jaxgran as jg

    scene = jg.scenes.prescribed_drum(dx=3.5e-3, effects=("diffusion", "convection"), dt=0.01,
                                      scheme=jg.Scheme(max_substeps=2), precision="float64")
    grid = {"chi": [0.05, 0.2, 0.4], "fill": [0.35]}
    outputs = lambda traj: {"M": jg.metrics.mixing_index(traj), "c_end": traj.conc[-1, 0]}
    runs = {}
    for label, devices, batch in (("one", jax.devices()[:1], None), ("two", None, None),
                                  ("two_chunked", None, 1)):
        r = jg.sweep(scene, jg.Params(), grid, 0.2, 0.05, outputs=outputs, devices=devices,
                     batch_size=batch)
        runs[label] = (r, r.outputs)
    one = runs["one"][1]
    leaves = lambda o: np.concatenate([o["M"].ravel(), o["c_end"].ravel()])
    print(json.dumps({
        "devices": len(jax.devices()),
        "n_devices": {k: r.n_devices for k, (r, _) in runs.items()},
        "batches": {k: [r.batch_size, r.n_batches] for k, (r, _) in runs.items()},
        "diff": {k: float(np.max(np.abs(leaves(o) - leaves(one)))) for k, (_, o) in runs.items()},
        "shapes": [list(one["M"].shape), list(one["c_end"].shape)]}))
""")


@pytest.mark.heavy
def test_sweep_sharded_over_two_devices_equals_one_device():
    """In a fresh process: the device count is fixed when JAX starts."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run(
        [sys.executable, "-c", SHARDED], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["devices"] == 2 and res["shapes"] == [[3, 1, 5], [3, 1, 22, 22]]
    assert res["n_devices"] == {"one": 1, "two": 2, "two_chunked": 2}
    # 3 runs: one device, one batch of 3; two devices, one batch padded to 4; batches of 2
    assert res["batches"] == {"one": [3, 1], "two": [4, 1], "two_chunked": [2, 2]}
    assert max(res["diff"].values()) <= 1e-13, res["diff"]
