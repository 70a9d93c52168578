"""Lagrangian phase of the flow solver: element kinematics, A6 (elastic column), A7 (infinite slope)
and the tension cut-off from Params."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgran as jg
from jaxgran.core.grid import Grid
from jaxgran.mechanics import lagrangian
from jaxgran.mechanics import material as mat
from jaxgran.mechanics.principal import principal_values

E, NU, RHO, G = 1e6, 0.3, 1500.0, 9.81
PARAMS = jg.Params(E=E, nu=NU, rho=RHO)


@pytest.mark.parametrize("dim", [2, 3])
def test_linear_velocity_gradient_exact_and_hourglass_free(dim):
    grid = Grid((3,) * dim, 0.1, origin=(-0.2,) * dim)
    A = np.arange(1.0, 1.0 + dim * dim).reshape(dim, dim)
    x = np.stack([np.asarray(c) for c in grid.nodes()], axis=-1)
    vel = jnp.asarray(x @ A.T)
    L = lagrangian.velocity_gradient(vel, grid)
    np.testing.assert_allclose(L, np.broadcast_to(A, grid.shape + (dim, dim)), rtol=1e-12)
    hg = lagrangian.hourglass_force(vel, jnp.ones(grid.shape), RHO, 30.0, grid, 0.1)
    assert float(jnp.abs(hg).max()) < 1e-9  # linear fields excite no hourglass mode
    modes = lagrangian.hourglass_modes(dim)
    assert modes.shape == ({2: 1, 3: 4}[dim], 2**dim)
    np.testing.assert_allclose(modes @ modes.T, np.eye(len(modes)), atol=1e-14)


def test_uniform_stress_gives_boundary_tractions_only():
    grid = Grid((4, 3), 0.5)
    stress = jnp.zeros(grid.shape + (4,)).at[..., 0].set(-2.0)  # uniform sigma_xx = -2 Pa
    f = lagrangian.internal_force(stress, jnp.ones(grid.shape), grid)
    np.testing.assert_allclose(f[1:-1, :, 0], 0.0, atol=1e-14)  # interior nodes in equilibrium
    np.testing.assert_allclose(f[0, :, 0].sum(), -2.0 * 1.5)  # traction x height on the left face
    np.testing.assert_allclose(f[-1, :, 0].sum(), 2.0 * 1.5)
    np.testing.assert_allclose(f[..., 1], 0.0, atol=1e-14)


def test_nodal_mass_conserves_cell_mass():
    grid = Grid((5, 4), 0.2)
    evf = jnp.linspace(0, 1, 20).reshape(5, 4)
    np.testing.assert_allclose(lagrangian.nodal_mass(evf, RHO, grid).sum(), RHO * evf.sum() * 0.04)


def _column(dim, ny=40, dx=2.5e-3, steps=20000):
    shape = (4,) * (dim - 1) + (ny,)
    grid = Grid(shape, dx)
    fixed = np.zeros(grid.node_shape + (dim,), bool)
    for a in range(dim - 1):  # rollers on the side walls
        idx = [slice(None)] * dim
        for end in (0, -1):
            idx[a] = end
            fixed[tuple(idx) + (a,)] = True
    fixed[(slice(None),) * (dim - 1) + (0,)] = True  # bottom fixed
    gravity = (0.0,) * (dim - 1) + (-G,)
    dt = float(lagrangian.stable_dt(E, NU, RHO, dx, 0.5))
    evf = jnp.ones(grid.shape)

    def body(s, _):
        return lagrangian.lagrangian_step(s, evf, grid, dt, PARAMS, gravity, jnp.asarray(fixed),
                                    damping=0.02)[0], None

    final = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps)[0])(
        lagrangian.MechanicsState.at_rest(grid, jnp.float64))
    return grid, final


@pytest.mark.parametrize("dim", [2, 3])
def test_elastic_column_under_gravity(dim):
    """A6: sigma_v = -rho g (H - z) within 1 % and sigma_h / sigma_v = nu / (1 - nu) within 2 %
    away from the ends, once dynamic relaxation has reached equilibrium."""
    ny, dx = 40, 2.5e-3
    grid, final = _column(dim, ny, dx, steps=20000 if dim == 2 else 12000)
    centre = (1,) * (dim - 1)
    z = grid.axis_coords(dim - 1)
    sv = np.asarray(final.stress[centre + (slice(None), dim - 1)])  # sigma_yy (2D) / sigma_zz (3D)
    sh = np.asarray(final.stress[centre + (slice(None), 0)])  # sigma_xx
    inner = slice(4, ny - 4)
    exact = -RHO * G * (ny * dx - z)
    np.testing.assert_allclose(sv[inner], exact[inner], rtol=0.01)
    np.testing.assert_allclose(sh[inner] / sv[inner], NU / (1 - NU), rtol=0.02)
    assert float(jnp.abs(final.vel).max()) < 1e-6


def test_pressure_pulse_speed():
    """A6: a velocity pulse in a laterally confined column travels at sqrt((K + 4G/3) / rho)
    within 2 %."""
    grid = Grid((2, 600), 1e-3)
    fixed = np.zeros(grid.node_shape + (2,), bool)
    fixed[0, :, 0] = fixed[-1, :, 0] = True
    c = float(lagrangian.elastic_wave_speed(E, NU, RHO))
    dt = float(lagrangian.stable_dt(E, NU, RHO, grid.dx, 0.5))
    z = grid.axis_coords(1, "node")
    vel = np.zeros(grid.node_shape + (2,))
    vel[..., 1] = 1e-3 * np.exp(-(((z - 0.3) / 0.01) ** 2))
    evf = jnp.ones(grid.shape)

    def body(s, _):
        return lagrangian.lagrangian_step(s, evf, grid, dt, PARAMS, (0.0, 0.0), jnp.asarray(fixed),
                                    hourglass=0.0)[0], None

    run = jax.jit(lambda s: jax.lax.scan(body, s, None, length=150)[0])

    def front(s):  # sub-cell position of the peak of the upward-running half of the pulse
        v = np.where(z > 0.3, np.asarray(s.vel[1, :, 1]), -np.inf)
        i = int(np.argmax(v))
        a, b, d = v[i - 1], v[i], v[i + 1]
        return z[i] + 0.5 * grid.dx * (a - d) / (a - 2 * b + d)

    s1 = run(lagrangian.MechanicsState(jnp.asarray(vel), jnp.zeros(grid.shape + (4,)), jnp.zeros(grid.shape)))
    s2 = run(s1)
    speed = (front(s2) - front(s1)) / (150 * dt)
    np.testing.assert_allclose(speed, c, rtol=0.02)


def test_periodic_axis_folds_nodes():
    """On a periodic axis a uniform layer has uniform nodal mass and no net internal force."""
    grid = Grid((6, 3), 0.1, periodic=(True, False))
    mass = lagrangian.nodal_mass(jnp.ones(grid.shape), RHO, grid)
    np.testing.assert_allclose(mass[:, 1], mass[0, 1])  # every column alike, wrap included
    np.testing.assert_allclose(mass.sum() - mass[-1].sum(), RHO * 18 * 0.01)  # node n == node 0
    stress = jnp.zeros(grid.shape + (4,)).at[..., 3].set(1.0)  # uniform sigma_xy
    f = lagrangian.internal_force(stress, jnp.ones(grid.shape), grid)
    np.testing.assert_allclose(f[:, 1, :], 0.0, atol=1e-14)  # interior rows balanced, wrap included


def _slope_speeds(phi, psi, theta, steps=12000):
    """Largest downslope speed [m/s] per step of a periodic cohesionless layer (20 cells deep,
    fixed base, free top) on a slope of ``theta`` [deg], starting at rest."""
    grid = Grid((4, 20), 2.5e-3, periodic=(True, False))
    params = jg.Params(E=E, nu=NU, rho=RHO, phi=phi, psi=psi, cohesion=0.0)
    th = np.deg2rad(theta)
    gravity = (G * np.sin(th), -G * np.cos(th))
    fixed = np.zeros(grid.node_shape + (2,), bool)
    fixed[:, 0, :] = True
    dt = float(lagrangian.stable_dt(E, NU, RHO, grid.dx, 0.5))
    evf = jnp.ones(grid.shape)

    def body(s, _):
        s, _ = lagrangian.lagrangian_step(s, evf, grid, dt, params, gravity, jnp.asarray(fixed),
                                    material="mohr_coulomb")
        return s, jnp.max(jnp.abs(s.vel[..., 0]))

    _, vmax = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))(
        lagrangian.MechanicsState.at_rest(grid, jnp.float64))
    return np.asarray(vmax)


@pytest.mark.parametrize("phi", [20.0, 30.0])
def test_infinite_slope_static_below_phi_flowing_above(phi):
    """A7 with associated flow (psi = phi): static at phi - 3 deg, flowing at phi + 3 deg."""
    static = _slope_speeds(phi, phi, phi - 3.0)
    moving = _slope_speeds(phi, phi, phi + 3.0)
    assert static[-1] < 1e-3 and static[-1] < static[len(static) // 4]
    assert moving[-1] > 0.1 and moving[-1] > 1.5 * moving[len(moving) // 2]


def test_infinite_slope_non_associated_limit_is_davis():
    """With psi = 0 the layer stands only up to atan(sin phi cos psi / (1 - sin phi sin psi)) =
    atan(sin phi) (Davis 1968): 26.6 deg for phi = 30 deg."""
    limit = np.degrees(np.arctan(np.sin(np.radians(30.0))))
    static = _slope_speeds(30.0, 0.0, limit - 1.5)
    moving = _slope_speeds(30.0, 0.0, limit + 1.5)
    assert static[-1] < 1e-3
    assert moving[-1] > 0.05 and moving[-1] > 1.5 * moving[len(moving) // 2]


@pytest.mark.heavy
def test_grad_wrt_phi_through_2000_plastic_steps():
    """d(mean downslope speed after 2000 Mohr-Coulomb steps)/d(phi) = central differences."""
    grid = Grid((4, 20), 2.5e-3, periodic=(True, False))
    th = np.deg2rad(23.0)
    gravity = (G * np.sin(th), -G * np.cos(th))
    fixed = np.zeros(grid.node_shape + (2,), bool)
    fixed[:, 0, :] = True
    dt = float(lagrangian.stable_dt(E, NU, RHO, grid.dx, 0.5))
    evf = jnp.ones(grid.shape)

    def speed(phi):
        params = jg.Params(E=E, nu=NU, rho=RHO, phi=phi, psi=phi)

        @jax.checkpoint
        def block(s, _):
            body = lambda s, _: (lagrangian.lagrangian_step(  # noqa: E731
                s, evf, grid, dt, params, gravity, jnp.asarray(fixed), material="mohr_coulomb")[0], None)
            return jax.lax.scan(body, s, None, length=100)[0], None

        final = jax.lax.scan(block, lagrangian.MechanicsState.at_rest(grid, jnp.float64), None, length=20)[0]
        return jnp.mean(final.vel[..., 0])

    grad = jax.jit(jax.grad(speed))(20.0)
    f = jax.jit(speed)
    fd = (f(20.0 + 1e-3) - f(20.0 - 1e-3)) / 2e-3
    assert np.isfinite(float(grad)) and float(grad) < 0
    np.testing.assert_allclose(grad, fd, rtol=1e-4)


@pytest.mark.parametrize("dim", [2, 3])
def test_tension_cutoff_from_params(dim):
    """Params.sigma_t reaches the Mohr-Coulomb return: a finite value caps the largest principal
    stress at sigma_t (Rankine); inf gives the apex c cot(phi), as the material's default."""
    n = 4 if dim == 2 else 6
    stress = jnp.zeros((3, n))  # tensile trials beyond a 500 Pa cut-off, and one far past the apex
    stress = stress.at[0, :4].set([2e3, 100.0, -50.0, 300.0]).at[1, :3].set([800.0, 700.0, -2e3])
    stress = stress.at[2, :3].set(5e3)
    L, dt = jnp.zeros((3, dim, dim)), 1e-4
    base = dict(E=E, nu=NU, rho=RHO, phi=30.0, psi=10.0, cohesion=1e3)
    capped = lagrangian.constitutive(stress, L, dt, jg.Params(**base, sigma_t=500.0), "mohr_coulomb")[0]
    np.testing.assert_allclose(principal_values(capped)[:, 0], 500.0, rtol=1e-12)
    apex = 1e3 / np.tan(np.deg2rad(30.0))
    default = lagrangian.constitutive(stress, L, dt, jg.Params(**base), "mohr_coulomb")[0]
    D, W = mat.rate_and_spin(L)
    old = mat.stress_update(stress, D, W, dt, E, NU, 30.0, 10.0, 1e3).stress  # sigma_t=None: the apex
    np.testing.assert_array_equal(default, old)
    assert float(principal_values(default)[:, 0].max()) <= apex * (1 + 1e-12)
    np.testing.assert_allclose(principal_values(default)[2], apex, rtol=1e-12)
    dp = [lagrangian.constitutive(stress, L, dt, jg.Params(**base, sigma_t=s), "drucker_prager")[0]
          for s in (500.0, np.inf)]
    np.testing.assert_array_equal(dp[0], dp[1])  # Drucker-Prager has no cut-off of its own


def test_grad_wrt_phi_finite_with_default_cutoff():
    """d(returned stress)/d(phi) through Params is finite with sigma_t = inf (and finite) at plastic
    shear, apex and cut-off states."""
    stress = jnp.array([[-1e3, -2.5e4, -6e4, 0.0], [5e3, 5e3, 5e3, 0.0], [2e3, 100.0, -50.0, 300.0]])
    L = jnp.zeros((3, 2, 2))
    for cut in (np.inf, 500.0):
        def total(phi, cut=cut):
            params = jg.Params(E=E, nu=NU, rho=RHO, phi=phi, psi=5.0, cohesion=1e3, sigma_t=cut)
            return lagrangian.constitutive(stress, L, 1e-4, params, "mohr_coulomb")[0]

        jac = jax.jacrev(total)(30.0)
        assert bool(jnp.all(jnp.isfinite(jac))) and float(jnp.abs(jac[0]).max()) > 0


def test_an_all_but_empty_node_ramps_its_velocity_in_with_its_mass():
    """Two cells side by side, one full and one holding x of material, under gravity from rest:
    the outer nodes of the thin cell hold x / (1 + x) of the fullest node's mass. Below 1e-9 of
    it they stay still, above 2e-9 they fall freely (dt g after one step), and in between their
    velocity ramps up with the mass: no jump as the mass crosses the threshold."""
    grid = Grid((2, 1), 0.01)
    fixed = jnp.zeros(grid.node_shape + (2,), bool)
    dt = 1e-4

    def fall(x):
        evf = jnp.asarray([[1.0], [x]])
        s, _ = lagrangian.lagrangian_step(lagrangian.MechanicsState.at_rest(grid, jnp.float64), evf, grid, dt,
                                          PARAMS, (0.0, -G), fixed)
        return float(-s.vel[2, 0, 1]) / (G * dt)

    ratio = np.array([0.5, 1.0 - 1e-7, 1.0 + 1e-7, 1.5, 2.0 - 1e-7, 2.0 + 1e-7, 3.0]) * 1e-9
    speeds = np.array([fall(r / (1.0 - r)) for r in ratio])
    np.testing.assert_allclose(speeds, np.clip(ratio / 1e-9 - 1.0, 0.0, 1.0), atol=1e-6)
