"""AD against finite differences, vmap against loops, no recompiles, only listed effects traced."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxpr_names import name_stacks

import jaxgran as jg
from jaxgran.run import driver as sim


def _drum(effects=("percolation", "diffusion", "convection"), dx=3.5e-3):
    return jg.scenes.prescribed_drum(dx=dx, effects=effects, dt=0.01, precision="float64")


@pytest.mark.heavy
def test_grad_of_mixing_index_matches_finite_differences():
    """d M(t_end) / d(chi, l_seg) through 500 steps of a segregating drum (float64)."""
    scene = _drum()
    base = jg.Params(chi=0.2, l_seg=2e-4)

    def final_M(x):
        traj = jg.simulate_pure(scene, base.replace(chi=x[0], l_seg=x[1]), 5.0, 0.5)
        return jg.metrics.mixing_index(traj)[-1]

    assert int(jg.simulate_pure(scene, base, 5.0, 0.5).final.step) == 500
    x = jnp.array([0.2, 2e-4])
    grad = jax.jit(jax.grad(final_M))(x)
    f = jax.jit(final_M)
    assert bool(jnp.all(jnp.isfinite(grad)))
    for i, h in ((0, 1e-5), (1, 1e-9)):
        e = jnp.zeros(2).at[i].set(h)
        fd = (f(x + e) - f(x - e)) / (2 * h)
        np.testing.assert_allclose(grad[i], fd, rtol=1e-4)
    # forward mode gives the same derivative
    _, jvp = jax.jit(lambda x, t: jax.jvp(final_M, (x,), (t,)))(x, jnp.array([1.0, 0.0]))
    np.testing.assert_allclose(jvp, grad[0], rtol=1e-10)


@pytest.mark.heavy
def test_nested_checkpoint_changes_memory_not_results():
    """scheme.checkpoint = "nested" (sqrt(steps) checkpointed blocks per save interval, here 50
    steps = 7 blocks of 7 and 1 left over): the same run and the same reverse-mode gradient as
    "save", to round-off."""
    import dataclasses

    scene = _drum(effects=("diffusion", "convection"), dx=5.8e-3)
    nested = dataclasses.replace(scene, scheme=dataclasses.replace(scene.scheme, checkpoint="nested"))

    def final_M(chi, sc):
        return jg.metrics.mixing_index(jg.simulate_pure(sc, jg.Params(chi=chi), 1.0, 0.5))[-1]

    for sc in (scene, nested):
        assert int(jg.simulate_pure(sc, jg.Params(chi=0.2), 1.0, 0.5).final.step) == 100
    v, g = jax.jit(jax.value_and_grad(final_M), static_argnums=1)(0.2, scene)
    vn, gn = jax.jit(jax.value_and_grad(final_M), static_argnums=1)(0.2, nested)
    assert float(g) != 0.0
    np.testing.assert_allclose(vn, v, rtol=1e-13)
    np.testing.assert_allclose(gn, g, rtol=1e-12)
    with pytest.raises(jg.ParameterError, match="scheme.checkpoint"):
        jg.Scheme(checkpoint="binomial")


def test_vmap_over_chi_equals_separate_runs():
    scene = _drum(effects=("diffusion", "convection"))
    chis = jnp.linspace(0.0, 0.7, 8)
    run = lambda chi: jg.simulate_pure(scene, jg.Params(chi=chi), 1.0, 0.25).conc  # noqa: E731
    batched = jax.jit(jax.vmap(run))(chis)
    single = jax.jit(run)
    for i, chi in enumerate(chis):
        np.testing.assert_allclose(batched[i], single(chi), atol=1e-13)


def test_new_parameter_values_do_not_recompile():
    scene = _drum(effects=("diffusion", "convection"))
    traces = []

    def run(p):
        traces.append(1)
        return jg.metrics.mixing_index(jg.simulate_pure(scene, p, 0.2, 0.1))

    f = jax.jit(run)
    for chi, l_seg, rpm in ((0.1, 0.0, 15.0), (0.5, 1e-4, 15.0), (0.05, 3e-4, 30.0)):
        f(jg.Params(chi=chi, l_seg=l_seg, rpm=rpm, fill=0.35))
    assert len(traces) == 1
    # the host-loop driver reuses its compiled chunk for new values too
    jg.simulate(scene, jg.Params(chi=0.1), 0.2, 0.1, progress=False)
    size = sim._chunk._cache_size()
    jg.simulate(scene, jg.Params(chi=0.4, rpm=20.0, fill=0.3), 0.2, 0.1, progress=False)
    assert sim._chunk._cache_size() == size


def _traced_operators(scene):
    jaxpr = jax.make_jaxpr(lambda p: jg.simulate_pure(scene, p, 0.02, 0.01))(jg.Params(chi=0.1))
    names = " ".join(name_stacks(jaxpr.jaxpr))
    return {op for op in ("convection", "diffusion", "percolation", "cahn_hilliard") if op in names}


def test_only_listed_effects_are_traced():
    assert _traced_operators(_drum(effects=("diffusion",))) == {"diffusion"}
    assert _traced_operators(_drum()) == {"diffusion", "percolation", "convection"}
    assert _traced_operators(_drum(effects=("cahn_hilliard", "convection"))) == {
        "cahn_hilliard", "convection"}


def test_strang_splitting_beats_lie():
    """Lie splitting of percolation and diffusion converges at first order in dt; Strang
    splitting is far more accurate at every dt (its measured order sits between 1 and 2
    because each operator's own forward-Euler sub-steps add a first-order part)."""
    params = jg.Params(chi=0.1, d_p=2e-3, l_seg=4e-5, shear_rate=10.0)

    def final(dt, splitting):
        scheme = jg.Scheme(splitting=splitting, diffusion_safety=0.01, max_substeps=128)
        scene = jg.scenes.sheared_layer(height=0.02, dx=1e-3, dt=dt, scheme=scheme,
                                        precision="float64")
        return jg.simulate_pure(scene, params, 20.0, 20.0).conc[-1, 0, 0]

    ref = final(0.0025, "strang")
    dts = (0.08, 0.04, 0.02)
    errs = {s: np.array([float(jnp.max(jnp.abs(final(dt, s) - ref))) for dt in dts])
            for s in ("lie", "strang")}
    lie_order = np.polyfit(np.log(dts), np.log(errs["lie"]), 1)[0]
    assert abs(lie_order - 1.0) < 0.25, errs
    assert np.all(np.diff(errs["strang"]) < 0) and np.all(errs["strang"] < 0.2 * errs["lie"]), errs
