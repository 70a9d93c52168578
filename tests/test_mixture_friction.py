"""Concentration-dependent friction of a bidisperse bed (GranularMechanics.mixture_friction,
VALIDATION C6): each cell's phi, mu_s, mu_2 are c_s x + (1 - c_s) x_l."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg

STEPS = 60


def _drum(split, mixture, material="mohr_coulomb"):
    return jg.scenes.drum(dx=5e-3, effects=("mechanics", "convection"), split=split, material=material,
                          precision="float64", params=jg.Params(E=1e5), mixture_friction=mixture)


def _final(scene, params):
    t_end = STEPS * scene.dt
    return jg.simulate_pure(scene, params, t_end, t_end).final


@pytest.mark.parametrize("material, small, large, single", [
    ("mohr_coulomb", {"phi": 30.0}, {"phi_l": 10.0}, {"phi": 20.0}),
    ("mu_i", {"mu_s": 0.3, "mu_2": 0.7}, {"mu_s_l": 0.5, "mu_2_l": 0.9}, {"mu_s": 0.4, "mu_2": 0.8}),
])
def test_an_even_mixture_flows_as_the_mean_material(material, small, large, single):
    """A bed of c_s = 1/2 everywhere with the two species' friction either side of a single
    material's flows as that material (the mean of the two, to round-off: 1e-8 of the largest
    value after 60 steps; 0.4 as the mean of mu_s 0.3 and 0.5 differs from the literal in its
    last bit)."""
    base = jg.Params(E=1e5, rpm=30.0)
    mixed = _final(_drum("mixed", True, material), base.replace(**small, **large)).mechanics
    one = _final(_drum("mixed", False, material), base.replace(**single)).mechanics
    scale = float(jnp.max(jnp.abs(one.vel)))
    assert scale > 1e-3
    np.testing.assert_allclose(mixed.vel, one.vel, rtol=0, atol=1e-8 * scale)
    big = float(jnp.max(jnp.abs(one.stress)))
    np.testing.assert_allclose(mixed.stress, one.stress, rtol=0, atol=1e-8 * big)


@pytest.mark.heavy
def test_the_species_friction_enters_with_its_share():
    """Chain rule through the mixture: at c_s = 1/2, d/d(phi) and d/d(phi_l) of the kinetic
    energy are each half of the single material's d/d(phi); with colour halves (c_s = 1 left)
    the two differ and both are finite."""
    base = jg.Params(E=1e5, rpm=30.0, phi=20.0, phi_l=20.0)

    def kinetic(scene):
        return jax.jit(jax.grad(lambda p: jnp.sum(_final(scene, p).mechanics.vel ** 2)))(base)

    g_one = kinetic(_drum("mixed", False))
    g_mix = kinetic(_drum("mixed", True))
    assert abs(float(g_one.phi)) > 0
    np.testing.assert_allclose([float(g_mix.phi), float(g_mix.phi_l)], [0.5 * float(g_one.phi)] * 2,
                               rtol=1e-7)
    g_halves = kinetic(_drum("left_right", True))
    assert np.isfinite([float(g_halves.phi), float(g_halves.phi_l)]).all()
    assert float(g_halves.phi) != pytest.approx(float(g_halves.phi_l), rel=1e-3)
    np.testing.assert_allclose(float(g_halves.phi) + float(g_halves.phi_l), float(g_one.phi), rtol=1e-6)


def test_mixture_inputs_refused_by_name():
    with pytest.raises(jg.ParameterError, match="phi_l"):
        jg.Params(phi_l=90.0)
    with pytest.raises(jg.ParameterError, match="mu_s_l"):
        jg.Params(mu_s_l=0.9)
    scene = _drum("mixed", True)
    with pytest.raises(jg.ParameterError, match="psi <= phi_l"):
        jg.simulate(scene, jg.Params(E=1e5, phi=30.0, psi=15.0, phi_l=10.0), scene.dt, scene.dt,
                    progress=False)
