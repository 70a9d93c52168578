"""Calibration: synthetic recovery, gradients against finite differences, gradient modes,
resume from the history file, bounds and refusals (float64)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.fit import history
from jaxgran.fit.bounds import DEFAULT_BOUNDS, Bound, bound_for
from jaxgran.fit.calibrate import (
    LevenbergMarquardt,
    Objective,
    difference_jacobian,
    residuals_and_jacobian,
    resolve_mode,
    time_plan,
    value_and_grad,
)

FITTABLE = ("chi", "l_seg", "b_seg", "zeta", "rpm", "fill", "repose", "layer_depth")
T_END, SAVE = 1.0, 0.1


def _drum(effects, split="left_right", **kw):
    return jg.scenes.prescribed_drum(
        dx=3.5e-3, effects=effects, split=split, dt=0.01, precision="float64", **kw
    )


MIXING = _drum(("diffusion", "convection"))
SEGREGATING = _drum(("percolation", "diffusion", "convection"), split="mixed")


def _synthetic(scene, params, kind, fit):
    """The curve of ``kind`` simulated with ``params``, as a Target; made by a calibration of
    zero steps, which compiles the very loss the fit then uses."""
    t = np.linspace(0.0, T_END, 11)
    run = jg.calibrate(scene, params, jg.Target(kind, t, np.zeros_like(t)), fit=fit, steps=0, save_every=SAVE)
    x, y = run.curves[0]
    np.testing.assert_allclose(x, t, atol=1e-12)
    return jg.Target(kind, x, y)


@pytest.fixture(scope="module")
def mixing_target():
    return _synthetic(MIXING, jg.Params(chi=0.2), "mixing_index", ("chi",))


def test_recovers_chi_from_a_mixing_curve(mixing_target):
    fit = jg.calibrate(MIXING, jg.Params(chi=0.05), mixing_target, fit=("chi",), steps=100)
    assert fit.mode == "forward" and fit.iterations == 100
    assert abs(fit.params.chi / 0.2 - 1) < 0.02, fit.history["chi"][-10:]
    assert fit.loss.shape == (101,) and fit.history["chi"].shape == (101,)
    assert fit.loss[-1] < 1e-3 * fit.loss[0]
    assert fit.loss.dtype == np.float64
    t, M = fit.curves[0]
    np.testing.assert_allclose(np.interp(mixing_target.t, t, M), mixing_target.values, atol=2e-3)


def test_levenberg_marquardt_recovers_two_parameters_in_a_few_iterations():
    """chi and rpm of a synthetic mixing curve from 2x and 0.8x their values: Gauss-Newton
    steps reach them to 1e-6 in 8 iterates, where 8 Adam steps are still percents away; the
    loss of the returned (best) iterate is the smallest of all iterates."""
    truth = jg.Params(chi=0.2, rpm=12.0)
    target = _synthetic(MIXING, truth, "mixing_index", ("chi", "rpm"))
    start = jg.Params(chi=0.1, rpm=9.6)
    lm = jg.calibrate(MIXING, start, target, fit=("chi", "rpm"), steps=8, optimizer=LevenbergMarquardt())
    assert lm.mode == "forward" and lm.iterations == 8 and lm.loss.shape == (9,)
    assert abs(lm.params.chi / 0.2 - 1) < 1e-6 and abs(lm.params.rpm / 12.0 - 1) < 1e-6, lm.history
    assert lm.loss[-1] == pytest.approx(min(lm.loss), rel=1e-9, abs=1e-30)
    assert lm.loss[-1] < 1e-12 * lm.loss[0]
    assert lm.history["chi"][-1] == lm.params.chi
    adam = jg.calibrate(MIXING, start, target, fit=("chi", "rpm"), steps=8)
    assert abs(adam.params.chi / 0.2 - 1) > 1e-2
    fd = jg.calibrate(MIXING, start, target, fit=("chi", "rpm"), steps=8,
                      optimizer=LevenbergMarquardt(difference_step=1e-4))
    assert abs(fd.params.chi / 0.2 - 1) < 1e-6 and abs(fd.params.rpm / 12.0 - 1) < 1e-6, fd.history


def test_levenberg_marquardt_residuals_square_to_the_loss_and_give_its_gradient(mixing_target):
    """sum r^2 is the loss and 2 J^T r its forward-mode gradient (to round-off); a step that
    does not lower the loss is dropped and raises the damping; bad settings are refused."""
    p0 = jg.Params(chi=0.1)
    obj, data = _objective(MIXING, ("chi",), (mixing_target,), T_END, SAVE)
    u = jnp.asarray(obj.unconstrained(p0))
    r, J, _ = residuals_and_jacobian(obj, u, p0, data)
    (value, _), grad = value_and_grad(obj, "forward", u, p0, data)
    assert r.shape == (len(mixing_target.t),) and J.shape == (len(mixing_target.t), 1)
    np.testing.assert_allclose(float(jnp.sum(r * r)), float(value), rtol=1e-13)
    np.testing.assert_allclose(2.0 * J.T @ r, grad, rtol=1e-12)
    np.testing.assert_allclose(difference_jacobian(obj, u, p0, data, None, 1e-5), J, rtol=1e-7)
    lm = LevenbergMarquardt(lam=0.1)
    nxt, state = lm.update(lm.init(u, r.shape[0]), u, r, J)
    assert float(state["loss"]) == pytest.approx(float(value))
    assert float(state["lam"]) == pytest.approx(0.1 / 3)
    worse, state2 = lm.update(state, nxt, 2.0 * r, J)
    np.testing.assert_array_equal(state2["u"], u)
    assert float(state2["lam"]) == pytest.approx(0.4 / 3)
    assert float(state2["cap"]) == 0.5 * lm.max_step  # the next step is at most half as long
    assert float(jnp.max(jnp.abs(worse - u))) <= 0.5 * lm.max_step + 1e-15
    with pytest.raises(jg.ParameterError, match="increase"):
        LevenbergMarquardt(increase=1.0)
    with pytest.raises(jg.ParameterError, match="difference_step"):
        LevenbergMarquardt(difference_step=-1e-3)
    with pytest.raises(jg.ParameterError, match="mode"):
        jg.calibrate(MIXING, p0, mixing_target, steps=1, optimizer=lm, mode="reverse")


@pytest.mark.heavy
def test_recovers_l_seg_from_a_segregation_curve():
    target = _synthetic(SEGREGATING, jg.Params(chi=0.1, l_seg=5e-4), "segregation_index", ("l_seg",))
    fit = jg.calibrate(SEGREGATING, jg.Params(chi=0.1, l_seg=2e-4), target, fit="l_seg", steps=100)
    assert abs(fit.params.l_seg / 5e-4 - 1) < 0.02, fit.history["l_seg"][-10:]
    assert fit.params.chi == 0.1


def _objective(scene, fit, targets, t_end, save_every):
    obj = Objective(
        scene, fit, tuple(bound_for(n) for n in fit), tuple(tg.kind for tg in targets), t_end, save_every
    )
    data = tuple((jnp.asarray(tg.t), jnp.asarray(tg.values), jnp.asarray(tg.weight)) for tg in targets)
    return obj, data


def _smooth_targets(t_end, n=11):
    """Made-up smooth curves: the gradient check needs a non-zero loss, not a true solution."""
    t = np.linspace(0.0, t_end, n)
    return (
        jg.Target("mixing_index", t, 0.4 * (1 - np.exp(-t / t_end))),
        jg.Target("segregation_index", t, 0.5 * t / t_end, weight=2.0),
    )


@pytest.mark.heavy
def test_gradient_matches_finite_differences_for_every_parameter():
    """Every fittable parameter matters in a drum with all four effects; central differences
    with a step of 1e-6 in the unconstrained variable (1e-6 relative for log parameters)."""
    scene = _drum(
        ("cahn_hilliard", "percolation", "diffusion", "convection"), scheme=jg.Scheme(splitting="lie")
    )
    p0 = jg.Params(
        chi=0.1, l_seg=3e-4, b_seg=0.03, zeta=1.0, rpm=15.0, fill=0.4, repose=29.0, layer_depth=9.5e-3
    )
    obj, data = _objective(scene, FITTABLE, _smooth_targets(0.5), 0.5, SAVE)
    u = jnp.asarray(obj.unconstrained(p0))
    (value, _), grad = value_and_grad(obj, "forward", u, p0, data)
    assert value.dtype == jnp.float64 and float(value) > 0
    loss = lambda v: float(value_and_grad(obj, "forward", v, p0, data)[0][0])  # noqa: E731
    h = 1e-6
    for i, name in enumerate(FITTABLE):
        e = jnp.zeros(len(FITTABLE)).at[i].set(h)
        fd = (loss(u + e) - loss(u - e)) / (2 * h)
        assert abs(float(grad[i])) > 1e-12, name
        np.testing.assert_allclose(float(grad[i]), fd, rtol=1e-4, err_msg=name)


@pytest.mark.heavy
def test_forward_and_reverse_modes_agree():
    scene = jg.scenes.sheared_layer(height=0.02, dx=1e-3, dt=0.05, precision="float64")
    p0 = jg.Params(chi=0.1, l_seg=4e-5, shear_rate=10.0)
    obj, data = _objective(scene, ("chi", "l_seg"), _smooth_targets(5.0), 5.0, 0.5)
    u = jnp.asarray(obj.unconstrained(p0))
    (v_f, _), g_f = value_and_grad(obj, "forward", u, p0, data)
    (v_r, _), g_r = value_and_grad(obj, "reverse", u, p0, data)
    np.testing.assert_allclose(v_f, v_r, rtol=1e-14)
    np.testing.assert_allclose(g_f, g_r, rtol=1e-10)
    assert resolve_mode("auto", 4) == "forward" and resolve_mode("auto", 5) == "reverse"


@pytest.mark.slow
def test_reverse_mode_through_the_drum_matches_forward():
    scene = _drum(("cahn_hilliard", "percolation", "diffusion", "convection"))
    p0 = jg.Params(chi=0.1, l_seg=3e-4, b_seg=0.03)
    obj, data = _objective(scene, FITTABLE, _smooth_targets(1.0), 1.0, SAVE)
    u = jnp.asarray(obj.unconstrained(p0))
    _, g_f = value_and_grad(obj, "forward", u, p0, data)
    _, g_r = value_and_grad(obj, "reverse", u, p0, data)
    np.testing.assert_allclose(g_r, g_f, rtol=1e-9)


@pytest.mark.parametrize("suffix", [".json", ".h5"])
def test_resumed_calibration_ends_where_an_uninterrupted_one_does(tmp_path, mixing_target, suffix):
    start = jg.Params(chi=0.05)
    full = jg.calibrate(MIXING, start, mixing_target, steps=8)
    path = str(tmp_path / f"fit{suffix}")
    part = jg.calibrate(MIXING, start, mixing_target, steps=3, history=path)
    assert part.iterations == 3 and len(history.load(path)["loss"]) == 3
    resumed = jg.calibrate(MIXING, start, mixing_target, steps=8, history=path)
    assert resumed.iterations == 8
    np.testing.assert_array_equal(resumed.loss, full.loss)
    np.testing.assert_array_equal(resumed.history["chi"], full.history["chi"])
    assert resumed.params.chi == full.params.chi
    with pytest.raises(jg.JaxgranError, match="another calibration"):
        jg.calibrate(MIXING, jg.Params(chi=0.06), mixing_target, steps=8, history=path)
    with pytest.raises(jg.JaxgranError, match="another calibration"):  # another optimiser's history
        jg.calibrate(MIXING, start, mixing_target, steps=8, history=path, optimizer=LevenbergMarquardt())


def test_resumed_levenberg_marquardt_ends_where_an_uninterrupted_one_does(tmp_path, mixing_target):
    start, lm = jg.Params(chi=0.05), LevenbergMarquardt()
    full = jg.calibrate(MIXING, start, mixing_target, steps=5, optimizer=lm)
    path = str(tmp_path / "lm.json")
    jg.calibrate(MIXING, start, mixing_target, steps=2, history=path, optimizer=lm)
    resumed = jg.calibrate(MIXING, start, mixing_target, steps=5, history=path, optimizer=lm)
    np.testing.assert_array_equal(resumed.loss, full.loss)
    assert resumed.params.chi == full.params.chi


def test_bounds_map_into_their_range_and_back():
    for b, x in (
        (Bound(0.0, None), 3e-4),
        (Bound(0.0, 1.0), 0.4),
        (Bound(0.0, 90.0), 29.0),
        (Bound(None, 2.0), 1.5),
        (Bound(None, None), -3.0),
    ):
        u = b.to_unconstrained(x)
        np.testing.assert_allclose(float(b.to_param(u)), x, rtol=1e-14)
        for step in (-30.0, 30.0):
            assert b.contains(float(b.to_param(u + step)))
    assert float(Bound(0.0, 1.0).to_param(-800.0)) == 0.0
    assert bound_for("fill") == Bound(0.0, 1.0) and bound_for("chi") == Bound(0.0, None)
    assert bound_for("chi", {"chi": (0.01, 0.5)}) == Bound(0.01, 0.5)
    assert set(FITTABLE) <= set(DEFAULT_BOUNDS)


def test_time_plan_defaults():
    tg = jg.Target("mixing_index", np.arange(0.0, 12.0001, 0.05), np.zeros(241))
    t_end, save_every = time_plan((tg,), None, None)
    assert t_end == pytest.approx(12.0) and save_every == pytest.approx(0.05)
    assert time_plan((tg,), None, 0.1) == (pytest.approx(12.0), 0.1)


def test_bad_inputs_are_refused(mixing_target):
    with pytest.raises(jg.ParameterError, match="fit"):
        jg.calibrate(MIXING, jg.Params(chi=0.05), mixing_target, fit=("chj",))
    with pytest.raises(jg.ParameterError, match="chi"):
        jg.calibrate(MIXING, jg.Params(chi=0.6), mixing_target, bounds={"chi": (0.0, 0.5)})
    with pytest.raises(jg.ParameterError, match="l_seg"):  # zero cannot start a log fit
        jg.calibrate(MIXING, jg.Params(chi=0.1), mixing_target, fit=("l_seg",))
    with pytest.raises(jg.ParameterError, match="t_end"):
        jg.calibrate(MIXING, jg.Params(chi=0.05), mixing_target, t_end=0.5)
    with pytest.raises(jg.ParameterError, match="kind"):
        jg.Target("angle_of_repose", [0.0], [29.0])
    with pytest.raises(jg.ParameterError, match="values"):
        jg.Target("mixing_index", [0.0, 1.0], [0.5])


def test_an_iterate_beyond_the_substep_cap_is_refused(mixing_target):
    """Diffusion at chi = 10 needs 3 sub-steps of the 10 ms step on this mesh; the cap is 2."""
    scene = _drum(("diffusion", "convection"), scheme=jg.Scheme(max_substeps=2))
    with pytest.raises(jg.ParameterError, match="diffusion needs 3 sub-steps.*iteration 0"):
        jg.calibrate(scene, jg.Params(chi=10.0), mixing_target, steps=1)


@pytest.mark.heavy
def test_calibration_continues_from_an_initial_state(tmp_path):
    """``initial_state``: every run starts from the given State (here a mixing run's state at
    t = 0.5 s) and the targets' times count from it: the loss of a zero-step calibration is
    the loss of ``simulate_pure(..., initial_state=)`` by hand, and a history file written
    from one start is refused for another."""
    params = jg.Params(chi=0.2)
    start = jg.simulate(MIXING, params, 0.5, 0.5, progress=False).final
    t = np.linspace(0.0, 0.5, 6)
    target = jg.Target("mixing_index", t, np.full_like(t, 0.3))
    fit = jg.calibrate(MIXING, params, target, fit="chi", steps=0, save_every=SAVE, initial_state=start,
                       history=str(tmp_path / "h.json"))
    traj = jg.simulate_pure(MIXING, params, 0.5, SAVE, initial_state=start)
    np.testing.assert_allclose(np.asarray(traj.t), 0.5 + t, atol=1e-12)
    by_hand = float(np.mean((np.asarray(jg.metrics.mixing_index(traj)) - 0.3) ** 2))
    np.testing.assert_allclose(fit.loss[0], by_hand, rtol=1e-12)
    fresh = jg.calibrate(MIXING, params, target, fit="chi", steps=0, save_every=SAVE)
    assert abs(fresh.loss[0] - by_hand) > 1e-6  # from t = 0 it is another loss
    jg.calibrate(MIXING, params, target, fit="chi", steps=1, save_every=SAVE, initial_state=start,
                 history=str(tmp_path / "h.json"))
    with pytest.raises(jg.JaxgranError, match="another calibration"):
        jg.calibrate(MIXING, params, target, fit="chi", steps=2, save_every=SAVE,
                     history=str(tmp_path / "h.json"))
