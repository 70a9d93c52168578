"""Lagrangian phase of the Eulerian elastoplastic flow solver on the fixed grid.

One-point quadrature of the 4-node quad (2D, plane strain) / 8-node brick (3D) elements that the
grid's cells are: velocities at the nodes, stress at the cell centres. A step computes the
velocity gradient at every cell centre, updates the stress with a constitutive law, assembles
nodal internal forces ``f = -sum_cells evf V sigma . grad N`` (material fills a fraction evf of
its cell), adds a viscous hourglass force for the zero-energy modes of one-point quadrature
(Flanagan & Belytschko 1981) and gravity, and advances the nodal velocities explicitly. The
Eulerian remap of the fields and contact with rigid bodies come on top of this phase.

Stresses are stored per cell in the component form of :mod:`jaxgran.mechanics.material` (tension
positive, Pa): (xx, yy, zz, xy) in plane strain, where zz evolves with zero strain rate, or
(xx, yy, zz, xy, xz, yz) in 3D. The constitutive law is a static choice: ``"elastic"``,
``"mohr_coulomb"``, ``"drucker_prager"``, ``"mu_i"`` (rate-dependent friction) or ``"nonlocal"``
(mu(I) with the nonlocal granular fluidity, whose field g lives in the state and couples each cell to
its neighbours: :func:`fluidity_neighbours`).
"""

from __future__ import annotations

import dataclasses
import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..core import stencils
from ..core.grid import Grid
from ..core.smooth import smooth_relu
from . import material as mat
from .principal import to_tensor, trace

MATERIALS = ("elastic",) + mat.SURFACES + (mat.MU_I, mat.NONLOCAL)


class MechanicsState(eqx.Module):
    """Fields of the computed solid mechanics (``State.mechanics``); the saved ones are
    :data:`MECHANICS_FIELDS`.

    Attributes:
        vel: nodal velocity [m/s], ``(*node_shape, dim)``.
        stress: cell stress [Pa], ``(*shape, 4 or 6)``.
        eps_p: equivalent plastic strain [-], ``shape``.
        m: material mass per cell as a volume fraction at the density ``Params.rho`` [-],
            ``shape`` (None outside coupled runs). The remap conserves it exactly; the volume
            fraction is ``evf = min(m, 1)``, so elastic compression (``m > 1`` by about p / K)
            never overfills a cell.
        force: contact force on the bodies [N (per unit depth in 2D)] per node, last step.
        torque: per body, moment of its contact force about its centre [N m (per unit
            depth in 2D)], last step, ``(n_bodies,)``.
        gamma_dot: plastic shear rate per cell [1/s], last step (what transport sees).
        conc_flux: with the sub-cycled concentration transport, per axis the material flux
            through every face [-] (cell-volume fractions) summed over the remap steps since
            the concentrations last moved (None otherwise); the concentrations refer to the
            material amount ``m + sum_a div(conc_flux[a])`` until they move.
        conc_steps: remap steps since the concentrations last moved (int).
        conc_moves: how many times they have moved (int; its parity picks the sweep order).
        fluidity: granular fluidity g [1/s] per cell of the ``"nonlocal"`` material, last step
            (zero for the other materials; None in a bare :meth:`at_rest` state).
        remap: with a remap every k > 1 steps (``GranularMechanics.remap_every``), the motion
            not yet remapped (:class:`PendingRemap`); None otherwise.
    """

    vel: jnp.ndarray
    stress: jnp.ndarray
    eps_p: jnp.ndarray
    m: jnp.ndarray | None = None
    force: jnp.ndarray | None = None
    torque: jnp.ndarray | None = None
    gamma_dot: jnp.ndarray | None = None
    conc_flux: tuple | None = None
    conc_steps: jnp.ndarray | None = None
    conc_moves: jnp.ndarray | None = None
    fluidity: jnp.ndarray | None = None
    remap: PendingRemap | None = None

    @classmethod
    def at_rest(cls, grid: Grid, dtype) -> MechanicsState:
        return cls(
            jnp.zeros(grid.node_shape + (grid.dim,), dtype),
            jnp.zeros(grid.shape + (4 if grid.dim == 2 else 6,), dtype),
            jnp.zeros(grid.shape, dtype),
        )


class PendingRemap(eqx.Module):
    """The motion of the steps since the last remap (``GranularMechanics.remap_every`` > 1).

    Attributes:
        disp: per axis, the normal displacement [m] of every face (face shape) summed over
            those steps: the remap moves the material by it at once.
        time: their duration [s]; steps: how many (int).
    """

    disp: tuple
    time: jnp.ndarray
    steps: jnp.ndarray

    @classmethod
    def start(cls, grid: Grid, dtype) -> PendingRemap:
        """Nothing pending."""
        return cls(tuple(jnp.zeros(grid.face_shape(a), dtype) for a in range(grid.dim)),
                   jnp.zeros((), dtype), jnp.zeros((), jnp.int32))


MECHANICS_FIELDS = ("vel", "stress", "eps_p", "m", "force", "torque", "gamma_dot", "fluidity")
"""The MechanicsState fields that runs save (``Trajectory.mechanics``, HDF5 group ``mechanics``)."""


def _corners(dim: int):
    return list(itertools.product((0, 1), repeat=dim))


def _corner_slice(grid: Grid, corner):
    """Nodes at ``corner`` (0/1 per axis) of every cell, as a slice of a nodal array."""
    return tuple(slice(c, c + n) for c, n in zip(corner, grid.shape))


def shape_gradients(grid: Grid) -> np.ndarray:
    """grad N of every corner node at the cell centre [1/m], ``(2^dim, dim)``:
    ``dN/dx_i = s_i / (2^(dim-1) dx)`` with ``s_i = +-1`` the corner's side along axis i."""
    signs = np.array([[2 * c - 1 for c in corner] for corner in _corners(grid.dim)], float)
    return signs / (2 ** (grid.dim - 1) * grid.dx)


def hourglass_modes(dim: int) -> np.ndarray:
    """The zero-energy modes of one-point quadrature on a square / cube cell, ``(modes, 2^dim)``:
    products of two or more corner signs (1 mode in 2D, 4 in 3D), orthogonal to every linear
    velocity field, normalised to unit length."""
    signs = np.array([[2 * c - 1 for c in corner] for corner in _corners(dim)], float)
    modes = np.array([np.prod(signs[:, list(axes)], axis=1)
                      for k in range(2, dim + 1) for axes in itertools.combinations(range(dim), k)])
    return modes / np.linalg.norm(modes, axis=1, keepdims=True)


def gather(nodal, grid: Grid):
    """Values of a nodal field at each cell's corners: ``(*shape, 2^dim, ...)``."""
    return jnp.stack([nodal[_corner_slice(grid, c)] for c in _corners(grid.dim)], axis=grid.dim)


def scatter(per_corner, grid: Grid):
    """Sum per-cell corner contributions ``(*shape, 2^dim, ...)`` onto the nodes. On a periodic
    axis the first and last node planes are one node: their sums are added and copied to both.

    Each corner's contributions are zero-padded to the node shape and the padded arrays added
    in corner order (one fusable elementwise pass, where an indexed ``.at[].add`` per corner is
    a scatter XLA runs as its own kernel; the same sums in the same order)."""
    d = grid.dim
    trailing = per_corner.shape[d + 1:]
    tail = [(0, 0)] * len(trailing)
    parts = [jnp.pad(per_corner[(slice(None),) * d + (k,)], [(ci, 1 - ci) for ci in c] + tail)
             for k, c in enumerate(_corners(d))]
    out = parts[0]
    for part in parts[1:]:
        out = out + part
    for a in range(d):
        if grid.periodic[a]:
            n = grid.shape[a]
            both = lax.slice_in_dim(out, 0, 1, axis=a) + lax.slice_in_dim(out, n, n + 1, axis=a)
            out = jnp.concatenate([both, lax.slice_in_dim(out, 1, n, axis=a), both], axis=a)
    return out


@jax.named_call
def nodal_mass(evf, rho, grid: Grid):
    """Lumped nodal mass [kg per unit depth in 2D]: each cell's ``rho evf V`` shared equally by
    its corners."""
    cell = rho * evf * grid.cell_volume / 2**grid.dim
    return scatter(jnp.repeat(cell[..., None], 2**grid.dim, axis=-1), grid)


@jax.named_call
def velocity_gradient(vel, grid: Grid):
    """L_ij = dv_i/dx_j at the cell centres [1/s], ``(*shape, dim, dim)``."""
    return jnp.einsum("...ki,kj->...ij", gather(vel, grid), jnp.asarray(shape_gradients(grid), vel.dtype))


@jax.named_call
def internal_force(stress, evf, grid: Grid):
    """Nodal internal forces [N (per unit depth in 2D)], ``(*node_shape, dim)``:
    ``f_a = -sum_cells evf V sigma . grad N_a``."""
    d = grid.dim
    grad_n = jnp.asarray(shape_gradients(grid), stress.dtype)
    per_corner = -jnp.einsum("...ij,kj->...ki", to_tensor(stress)[..., :d, :d], grad_n)
    return scatter(per_corner * (evf * grid.cell_volume)[..., None, None], grid)


@jax.named_call
def hourglass_force(vel, evf, rho, wave_speed, grid: Grid, coefficient: float):
    """Viscous hourglass control: nodal forces ``-k Gamma (Gamma . v)`` per mode, with
    ``k = coefficient rho c evf dx^(dim-1) 4 / 2^dim`` [kg/s per unit depth in 2D]. The factor
    ``4 / 2^dim`` (1 in 2D, 1/2 in 3D) makes a 3D field that does not vary along one axis
    damped as the 2D one: its mode's unit vector spreads over twice the corners, and each node
    gathers twice the cells, so the bare coefficient damped it twice as fast."""
    modes = jnp.asarray(hourglass_modes(grid.dim), vel.dtype)
    v = gather(vel, grid)  # (*shape, corners, dim)
    amp = jnp.einsum("mk,...ki->...mi", modes, v)
    k = coefficient * rho * wave_speed * evf * grid.dx ** (grid.dim - 1) * (4.0 / 2**grid.dim)
    per_corner = -jnp.einsum("mk,...mi->...ki", modes, amp) * k[..., None, None]
    return scatter(per_corner, grid)


def bulk_viscous_stress(L, rho, wave_speed, dx: float, coefficient: float):
    """Linear bulk viscosity, the explicit-dynamics damping of volumetric ringing: an isotropic
    stress ``b1 rho c dx tr(D)`` [Pa] in stored form while the cell is compressed
    (``tr(D) < 0``), zero in expansion (the standard form, e.g. LS-DYNA / Wilkins: a viscous
    pressure in expansion would pull a dilating surface layer back together and hold a
    separating grain layer to the bed); added to the internal force only, never to the
    material's stress; zero for ``b1 = 0``."""
    d = L.shape[-1]
    tr = jnp.trace(L, axis1=-2, axis2=-1)
    p = coefficient * rho * wave_speed * dx * jnp.minimum(tr, 0.0)
    n = 4 if d == 2 else 6
    iso = jnp.asarray([1.0, 1.0, 1.0] + [0.0] * (n - 3), L.dtype)
    return p[..., None] * iso


def loose_relaxation(m, dt, wave_speed, dx: float, loose_fill: float, width: float = 0.0):
    """Factor [-] by which a cell's stress relaxes over ``dt`` [s]:
    ``exp(-dt (1 - m / loose_fill)+ c / dx)``, 1 in cells filled ``m >= loose_fill`` [-]. With
    ``width`` > 0 [-] the ramp's corner at ``m = loose_fill`` is rounded over that fill width,
    ``(loose_fill - m)+ -> r(loose_fill - m)`` (:func:`jaxgran.core.smooth.smooth_relu`), so the
    factor is smooth in ``m`` (a cell at ``m >= loose_fill + 40 width`` keeps its stress to
    round-off, exp(-40) of the rate).

    Why: the remap carries stress as an intensive field, so material that flows into an
    empty cell brings the stress of the cell it left, while the stress a layer of thickness
    ``m dx`` really carries vanishes with ``m``. A thin surface layer holding that stress
    accelerates its outer nodes with ~2 p / (rho dx) however little it holds (its nodal mass
    shrinks with it); the free surface boils into a load-bearing halo and the drum bed turns
    as a blob. Such a loosely filled cell is disconnected (Dunatunga & Kamrin 2015, on cell
    fill): its stress unloads at the elastic rate ``c / dx`` [1/s] (an unloaded layer sheds
    its stress within a wave transit time), scaled by how far the cell is below the critical
    fill. This is a rate, integrated exactly, so the result converges as dt shrinks and a
    cell at or above the critical fill keeps its stress however long it sits still. (The old
    rule multiplied the stored stress by ``m / loose_fill`` on every remap: a rate of
    ``-ln(m / loose_fill) / dt``, so the answer moved with dt, hence with E.)

    Tried and refused (drum, dx = 5 mm, E = 1e5): taking a thin cell's stress out of the
    internal force only (weight ``evf m / loose_fill``) leaves its stored stress without
    feedback: it grew to 1e7 Pa and the remap spread it into the bed (blow-up at 4 s); a hard
    switch (no stress below the critical fill) turns the bed into a gas that fills the drum
    at m = loose_fill.
    """
    if loose_fill <= 0:
        return jnp.ones_like(m)
    deficit = jnp.minimum(smooth_relu(loose_fill - m, width) / loose_fill, 1.0)
    return jnp.exp(-dt * deficit * wave_speed / dx)


def elastic_wave_speed(E, nu, rho):
    """P-wave speed sqrt((K + 4G/3) / rho) [m/s]."""
    return jnp.sqrt(E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) / rho)


def stable_dt(E, nu, rho, dx: float, safety: float = 0.5):
    """Explicit step limit ``safety dx / c_p`` [s]."""
    return safety * dx / elastic_wave_speed(E, nu, rho)


def fluidity_neighbours(g, live, grid: Grid):
    """Sum of ``g`` over each cell's face neighbours that are ``live`` (bool, cell shape), and how
    many there are, both cell shape: the off-diagonal part of the fluidity equation's 5-point (2D) /
    7-point (3D) Laplacian with zero flux through every face to a cell that is not live, a
    non-periodic grid boundary included."""
    total = jnp.zeros(grid.shape, g.dtype)
    count = jnp.zeros(grid.shape, g.dtype)
    gl = jnp.where(live, g, 0.0)
    for a in range(grid.dim):
        n = grid.shape[a]
        g_lo, g_hi = stencils.face_neighbours(gl, grid, a)
        l_lo, l_hi = stencils.face_neighbours(live, grid, a)
        both = stencils.wall_mask(grid, a, g.dtype) * (l_lo & l_hi).astype(g.dtype)
        total = total + stencils.take(both * g_lo, grid, a, 0, n) + stencils.take(both * g_hi, grid, a, 1, n)
        count = count + stencils.take(both, grid, a, 0, n) + stencils.take(both, grid, a, 1, n)
    return total, count


@jax.named_call
def constitutive(stress, L, dt, params, material: str):
    """Stress update over ``dt`` [s] from the velocity gradient ``L`` with the Jaumann rate.

    Returns (stress [Pa], equivalent plastic strain increment [-], plastic shear rate
    gamma_dot = sqrt(2 e_p : e_p) [1/s]); the plastic parts are zero for ``"elastic"``.
    ``"mu_i"`` uses E, nu, mu_s, mu_2, I_0, d_p and rho_s (``jaxgran.material.mu_i_update``);
    its shear rate is the one that solves the return. (``"nonlocal"``, whose cells couple
    through the fluidity: :func:`nonlocal_constitutive`.)
    """
    D, W = mat.rate_and_spin(L)
    if material == "elastic":
        K, G = mat.elastic_moduli(params.E, params.nu)
        new = mat.elastic_trial(mat.jaumann_rotation(stress, W, dt), D * dt, K, G)
        zero = jnp.zeros(stress.shape[:-1], stress.dtype)
        return new, zero, zero
    if material == mat.MU_I:
        res = mat.mu_i_update(
            stress, D, W, dt, params.E, params.nu, params.mu_s, params.mu_2, params.I_0, params.d_p,
            params.rho_s,
        )
        return res.stress, res.deps_eq, res.gamma_dot_p
    sigma_t = params.sigma_t if material == "mohr_coulomb" else None  # Drucker-Prager: its apex
    plastic = mat.stress_update(
        stress, D, W, dt, params.E, params.nu, params.phi, params.psi, params.cohesion, sigma_t,
        yield_surface=material,
    )
    return plastic.stress, plastic.deps_eq, mat.shear_rate(plastic.deps_p, dt)


def nonlocal_constitutive(stress, L, dt, params, fluidity, live, grid: Grid):
    """The ``"nonlocal"`` stress update (``jaxgran.material.nonlocal_update``: the mu(I) fields
    and A_nl): as :func:`constitutive`, with the fluidity [1/s] of the step before and the cells
    that hold material (``live``, bool) for its neighbour coupling; returns (stress, plastic
    strain increment, plastic shear rate, new fluidity)."""
    D, W = mat.rate_and_spin(L)
    g_sum, n_nb = fluidity_neighbours(fluidity, live, grid)
    res = mat.nonlocal_update(
        stress, D, W, dt, params.E, params.nu, params.mu_s, params.mu_2, params.I_0, params.d_p,
        params.rho_s, params.A_nl, grid.dx, g_sum, n_nb,
    )
    return res.stress, res.deps_eq, res.gamma_dot_p, res.fluidity


@jax.named_call
def lagrangian_step(
    state: MechanicsState,
    evf,
    grid: Grid,
    dt,
    params,
    gravity,
    fixed,
    *,
    material: str = "elastic",
    hourglass: float = 0.05,
    damping: float = 0.0,
    mass_fraction=None,
    bulk_viscosity: float = 0.0,
):
    """One explicit Lagrangian step on the fixed grid.

    Args:
        evf: material volume fraction per cell [-]; params: :class:`jaxgran.Params` (E, nu,
            rho and, for plastic materials, phi, psi, cohesion; for ``"mu_i"`` mu_s, mu_2, I_0,
            d_p, rho_s).
        gravity: acceleration vector [m/s^2], length dim.
        fixed: boolean ``(*node_shape, dim)``: velocity components held at zero (walls).
        material: ``"elastic"``, ``"mohr_coulomb"``, ``"drucker_prager"``, ``"mu_i"`` or
            ``"nonlocal"`` (static; ``"nonlocal"`` updates ``state.fluidity``).
        hourglass: viscous hourglass coefficient [-]; damping: fraction of the nodal velocity
            removed per step (dynamic relaxation towards equilibrium; 0 for dynamics).
        mass_fraction: the cells' mass as a volume fraction at density rho (default ``evf``).
        bulk_viscosity: linear bulk-viscosity coefficient b1 [-] (see :func:`bulk_viscous_stress`).
    Returns (MechanicsState, plastic shear rate per cell [1/s]); the stress is updated from the
    velocities at the start of the step (leapfrog).
    """
    L = velocity_gradient(state.vel, grid)
    fluidity = None
    if material == mat.NONLOCAL:
        g_old = jnp.zeros_like(evf) if state.fluidity is None else state.fluidity
        live = (evf > 0) & (trace(state.stress) < 0)  # cells that hold material under pressure
        stress, deps_eq, gamma_dot, fluidity = nonlocal_constitutive(state.stress, L, dt, params, g_old,
                                                                     live, grid)
    else:
        stress, deps_eq, gamma_dot = constitutive(state.stress, L, dt, params, material)
    rho = params.rho
    mass = nodal_mass(evf if mass_fraction is None else mass_fraction, rho, grid)
    c = elastic_wave_speed(params.E, params.nu, rho)
    force = internal_force(stress + bulk_viscous_stress(L, rho, c, grid.dx, bulk_viscosity), evf, grid)
    force = force + hourglass_force(state.vel, evf, rho, c, grid, hourglass)
    force = force + mass[..., None] * jnp.asarray(gravity, force.dtype)
    # nodes holding less than 1e-9 of the fullest node's mass are all but empty and stay still;
    # between 1 and 2 times that their velocity ramps up with the mass, so a node crossing the
    # threshold does not switch its velocity on from 0 (a jump that derivatives cannot see, G1)
    floor = 1e-9 * jnp.max(mass)
    share = jnp.clip(mass / floor - 1.0, 0.0, 1.0)[..., None]
    acc = force / jnp.maximum(mass, floor)[..., None]
    vel = jnp.where(fixed, 0.0, share * ((1.0 - damping) * (state.vel + dt * acc)))
    eps_p = state.eps_p + deps_eq.astype(state.eps_p.dtype)
    stress = stress.astype(state.stress.dtype)
    if fluidity is not None:
        state = dataclasses.replace(state, fluidity=fluidity.astype(state.stress.dtype))
    return dataclasses.replace(state, vel=vel, stress=stress, eps_p=eps_p), gamma_dot
