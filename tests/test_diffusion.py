"""A1: Gaussian pulse diffusion against the exact solution, 1D/2D/3D."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.setup.initial import gaussian_pulse

T0 = 10.0


def _params(D):
    return jg.Params(chi=1.0, d_p=float(np.sqrt(D)), shear_rate=1.0)  # D = chi gamma_dot d_p^2


def _run(dim, dx, D=1e-3, r=None, t_end=10.0, save_every=10.0, half_width=1.0):
    """Pulse run; ``r = D dt / dx^2`` fixes the diffusion number (None: the driver's default)."""
    dt = 0.5 if r is None else r * dx**2 / D
    scene = jg.scenes.pulse(dim=dim, dx=dx, half_width=half_width, t0=T0, dt=dt, precision="float64")
    traj = jax.jit(lambda p: jg.simulate_pure(scene, p, t_end, save_every))(_params(D))
    x = scene.grid.cell_centers()
    exact = jnp.stack([scene.initial.scale * gaussian_pulse(x, t, D, T0, (0.0,) * dim)
                       for t in np.asarray(traj.t)])
    return scene, traj, exact


@pytest.mark.parametrize("dim,dxs,half_width", [(1, (0.04, 0.02, 0.01), 1.0),
                                                (2, (0.04, 0.02, 0.01), 1.0),
                                                (3, (0.08, 0.04, 0.02), 0.8)])
def test_second_order_in_dx(dim, dxs, half_width):
    errs = []
    for dx in dxs:
        _, traj, exact = _run(dim, dx, r=0.1 / dim, half_width=half_width)
        errs.append(float(jnp.max(jnp.abs(traj.conc[-1, 0] - exact[-1]))))
    order = np.polyfit(np.log(dxs), np.log(errs), 1)[0]
    assert order >= 1.9, (errs, order)


@pytest.mark.parametrize("dx", [0.02, 0.04])
def test_reference_curve_D1e3(dx):
    """The peak decay c(0, t) and the whole profile follow the exact curve (D = 1e-3 m^2/s)."""
    _, traj, exact = _run(1, dx, t_end=20.0, save_every=2.0)
    i0 = traj.conc.shape[-1] // 2
    peak = 0.5 * (traj.conc[:, 0, i0 - 1] + traj.conc[:, 0, i0])
    peak_exact = 0.5 * (exact[:, i0 - 1] + exact[:, i0])
    tol = {0.02: 2e-3, 0.04: 8e-3}[dx]
    np.testing.assert_allclose(peak, peak_exact, rtol=tol)
    assert float(jnp.max(jnp.abs(traj.conc[:, 0] - exact))) < tol


def _rel_err(D, dx):
    _, traj, exact = _run(1, dx, D=D, t_end=20.0, save_every=2.0)
    return float(jnp.max(jnp.abs(traj.conc[:, 0] - exact))) / float(exact.max())


def test_coarse_grid_deviation_D1e4():
    """D = 1e-4 m^2/s: the pulse (sigma0 = sqrt(2 D t0) = 0.045 m) is under-resolved on the
    coarse grids and the known deviation from the exact curve appears; the same grids resolve
    the D = 1e-3 m^2/s pulse (sigma0 = 0.14 m), and a fine grid resolves both."""
    assert _rel_err(1e-4, 0.08) > 0.05 and _rel_err(1e-4, 0.04) > 0.01
    assert _rel_err(1e-3, 0.08) < 0.005 and _rel_err(1e-3, 0.04) < 0.002
    assert _rel_err(1e-4, 0.005) < 0.001


def test_dt_dependence_vanishes_below_limit():
    """The time-step part of the error is first order in dt and becomes negligible well below
    the stability limit (r = D dt / dx^2 <= 0.01), leaving the spatial error."""
    runs = {r: _run(1, 0.02, r=r) for r in (0.02, 0.01, 0.005)}
    c = {r: runs[r][1].conc[-1, 0] for r in runs}
    exact = runs[0.01][2][-1]
    d1 = float(jnp.max(jnp.abs(c[0.02] - c[0.01])))
    d2 = float(jnp.max(jnp.abs(c[0.01] - c[0.005])))
    assert 1.8 < d1 / d2 < 2.2, (d1, d2)
    assert d2 < 0.1 * float(jnp.max(jnp.abs(c[0.01] - exact)))


def test_conservation_and_zero_flux_walls():
    scene, traj, _ = _run(2, 0.04, t_end=200.0, save_every=50.0, half_width=0.3)
    total = jnp.sum(traj.conc[:, 0], axis=(1, 2))
    np.testing.assert_allclose(total, total[0], rtol=1e-13)
    final = traj.conc[-1, 0]
    assert float(final.max() - final.min()) < 0.05 * float(traj.conc[0, 0].max())
