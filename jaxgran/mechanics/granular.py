"""The granular bulk as a deforming continuum: the Motion that the solid mechanics computes.

:class:`GranularMechanics` sits in ``Scene.motion`` where a prescribed motion would, and carries
what the solver needs that is static: the rigid bodies (drum walls, blades), gravity, the
grid-boundary condition, the constitutive law and its numerical choices. Each step
(:meth:`GranularMechanics.advance`, the ``"mechanics"`` effect) it runs the Lagrangian phase
(:func:`jaxgran.mechanics.lagrangian.lagrangian_step`), then contact with every body
(:func:`jaxgran.mechanics.contact.apply_contact`), and hands the transport operators the
kinematics of that step: face velocities averaged from the nodes and the plastic shear rate.
:meth:`GranularMechanics.advect` (the ``"convection"`` effect) remaps the material, its stress
and plastic strain, the concentrations and the nodal momentum back to the grid.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from ..core import stencils
from ..core.errors import is_number, require
from ..core.grid import Grid, nodes_touching, solid_cells
from ..core.motion import Motion
from ..core.scheme import LIMITERS, Scheme
from ..core.smooth import vapour_weight, without_vapour_tangent
from ..core.state import Kinematics, State
from ..transport import advection
from . import contact
from .eulerian import face_velocities, remap_step
from .lagrangian import (
    MATERIALS,
    MechanicsState,
    PendingRemap,
    elastic_wave_speed,
    lagrangian_step,
    loose_relaxation,
    nodal_mass,
    stable_dt,
)

WALLS = ("slip", "stick")
CONC_TRANSPORTS = ("every_step", "subcycled")
BODY_CONTACTS = ("coulomb", "stick")


def _pending_source(flow: MechanicsState):
    """The material amount the concentrations refer to, ``m + sum_a div(conc_flux[a])``: the
    fluxes (face shape, one more entry along their axis) have not moved them yet."""
    assert flow.m is not None and flow.conc_flux is not None  # the sub-cycled transport's state
    out = flow.m
    for a, f in enumerate(flow.conc_flux):
        out = out + jnp.diff(f, axis=a)
    return out


def _velocity_width(width: float, dt):
    """A contact width [m/s^2] as the velocity width [m/s] of a step ``dt`` [s]; exactly 0.0
    (the sharp law, a static choice) for ``width = 0`` whatever dt is."""
    return 0.0 if width == 0 else width * dt


@dataclass(frozen=True)
class GranularMechanics(Motion):
    """Motion computed by the Eulerian elastoplastic solver.

    Args:
        bodies: rigid bodies (:class:`jaxgran.geometry.rigid.MovingBody`) in contact with the material
            with Coulomb friction ``Params.mu``.
        gravity: acceleration [m/s^2], one entry per grid axis.
        material: ``"mohr_coulomb"``, ``"drucker_prager"``, ``"mu_i"`` (rate-dependent friction),
            ``"nonlocal"`` (mu(I) with the nonlocal granular fluidity) or ``"elastic"``.
        walls: the grid's own boundary (non-periodic axes): ``"slip"`` holds the normal
            velocity at zero, ``"stick"`` every component.
        hourglass: viscous hourglass coefficient [-]; damping: fraction of the nodal velocity
            removed per step [-] (0 for dynamics).
        safety: the flow step must satisfy ``dt <= safety dx / c_p`` (elastic wave speed).
        geostatic: start from the at-rest stress of the bed (vertical stress ``-rho g depth``,
            horizontal ``K0`` times it with Jaky's ``K0 = 1 - sin(phi)``) instead of zero.
        confining_pressure: an isotropic compression [Pa] added to the initial stress of every
            filled cell (a layer between rigid walls that hold it, e.g. a shear cell's plates).
        field_limiter: remap limiter of the stress, plastic strain, concentrations and nodal
            velocity: ``"vanleer"`` (the default), a smooth-field limiter; None: the scheme's,
            which remaps the material fraction (superbee in the flow scenes). The compressive
            limiters (superbee, MC) terrace smooth profiles. Whatever the limiter, the
            remapped concentrations are clipped to [0, 1] in value
            (:func:`jaxgran.core.stencils.unit_interval`): in float32 their round-off
            random-walked past 1 (3.1e-5 after 0.8 s in the hard-case matrix's mu(I) 95 % fill
            drum, float64 2.2e-15).
        bulk_viscosity: linear bulk-viscosity coefficient b1 [-] (0.06, the common explicit-FE
            default), which damps the volumetric ringing of the elastic bed.
        loose_fill: critical fill [-]: a cell filled less than this is disconnected and its
            stress unloads at the rate ``(1 - m / loose_fill) c / dx`` [1/s]
            (:func:`jaxgran.mechanics.lagrangian.loose_relaxation`, a rate, so the same whatever dt). Material
            that the remap carries into an empty cell brings the stress of the cell it left;
            kept by a thin surface layer, that stress pushes the layer's outer nodes with
            ~2 p / (rho dx) however little material it holds, the free surface boils into a
            load-bearing halo and the drum bed turns as a blob instead of rolling. (It used to
            rescale the stored stress by ``m / loose_fill`` on every remap: a decay per step,
            so dependent on dt and E.) Cells filled at least ``loose_fill``, partly or not,
            keep their stress unchanged while they sit still.
        body_contact: ``"coulomb"`` (friction ``Params.mu``) or ``"stick"`` (no slip on the
            bodies, mu = inf; see :func:`jaxgran.contact.apply_contact`).
        staircase_contact: the corners of the cells a fixed-shape body blocks are in contact
            with it wherever they lie (else only nodes within half a cell of its surface).
            Off by default: on the 5 mm drum it left no full cell below y = -18 mm after 2
            revolutions (bed ratio undefined) while the angle barely moved (31.3 vs 31.1 deg).
        conc_transport: ``"every_step"`` remaps the concentrations with the stress in every
            mechanics step, at the elastic step's Courant number (~1e-3), where a limited
            scheme adds its numerical mixing thousands of times per cell crossed and the
            elastic ringing moves the interface back and forth. ``"subcycled"`` sums each
            face's material flux over the steps (:attr:`MechanicsState.conc_flux`) and moves
            the concentrations with the sum (:func:`jaxgran.transport.advection.flux_sweeps`)
            once its material Courant number reaches ``conc_courant`` (see :meth:`advect`).
        conc_courant: material Courant number [-] (0 < . <= 1/2) at which the sub-cycled
            concentration transport moves.
        conc_limiter: limiter of the sub-cycled concentration face values.
        approach_width: width [m/s^2] of body contact's approaching / separating switch, as an
            acceleration: the contact law rounds the switch over a normal relative velocity of
            ``approach_width * dt`` [m/s]; slip_width: the same [m/s^2] for its stick / slip
            switch (tangential relative speed). 0: the sharp switches. Widths proportional to
            dt because the velocities that meet at a switch (the approach and the friction
            budget of one step, ~ g dt) are, so the rounding's share, hence the flow, does not
            change with dt (or E); 5 m/s^2 gives 0.94 mm/s at the 5 mm drum's E = 1e5 step.
            Default 0 (sharp): the B1 tables were measured with the sharp law, and since the
            nodal velocity's jumps were removed its derivatives through 2000 steps follow
            central differences as closely as the smooth set's (20 m/s^2 with ``loose_width``
            0.02; both within 1.5e-4, G1), which costs the 5 mm drum wall grip (bed rotation
            0.98 -> 0.92; docs/theory.md 10.1, experiments/g1_gradient_check.py).
            See :func:`jaxgran.mechanics.contact.apply_contact` and docs/theory.md.
        loose_width: fill width [-] over which the loose-fill ramp turns on below
            ``loose_fill`` (0: the sharp corner; :func:`jaxgran.mechanics.lagrangian.loose_relaxation`).
        end_wall_axes: axes whose two grid boundary planes are bodies' surfaces (a 3D drum's
            end walls): the Lagrangian step leaves their nodes' normal velocity to the bodies'
            contact, so that its Coulomb friction sees the approach it removes, and it is held
            at zero after the contact.
        mixture_friction: a bidisperse bed whose friction follows its composition (VALIDATION
            C6): each cell's phi, mu_s and mu_2 are ``c_s x + (1 - c_s) x_l`` of the small
            species' values (``Params.phi, mu_s, mu_2``) and the large species'
            (``Params.phi_l, mu_s_l, mu_2_l``), ``c_s = conc[0]`` the small species' share, so
            segregation feeds back on the flow. Off: one material, ``conc`` a passive colour.
        vapour_fill: fill [-] below which the remap's "vapour" (the trace of material a TVD
            remap leaves above the free surface, fills 1e-9 to 1e-3 of a cell) carries no
            derivative: a cell's fill and stress and a node's velocity keep their values, and
            their derivatives (forward and reverse mode) are scaled by
            :func:`jaxgran.core.smooth.vapour_weight` of their fill. Why: the vapour's state
            is a ratio of fluxes that nearly cancel, so its linearisation amplifies
            perturbations, which grow through the surface cells into the bed: forward-mode
            tangents of the 2 mm drum grew with an e-folding time of 0.25 s while the flow
            was steady (experiments/g3_tangent_growth.py). The flow itself is unchanged (to
            the bit); the derivatives are those of a flow whose vapour does not respond, so
            they miss what moves through it (the fill's derivative is not conserved there):
            with 1e-4 the tangent of a revolution stays bounded and follows central
            differences (the G3 row, docs/theory.md section 10.1). Default 0, the exact
            derivatives: through a few thousand steps (G1, 5 mm) they agree with central
            differences to ~5e-4, and the cut at 1e-4 makes that 2e-3 to 2e-2. The growth was
            measured with the superbee-only free surface (``Scheme.thinc = 0``); with the flow
            scenes' THINC surface the exact tangent of a revolution at 2 mm stays bounded and
            follows central differences (G3), so the cut is for ``thinc = 0`` runs longer than
            about a second at 2 mm.
        remap_every: the Eulerian remap runs on every k-th step (k = 1: every step, the
            default), moving the material, its fields and momentum by the face displacements
            summed over the k steps (:class:`jaxgran.mechanics.lagrangian.PendingRemap`); in
            between the material stays in its cells (loosely filled cells still unload every
            step) and the motion deforms it in place. At the elastic step limit the material
            moves ~1e-3 to 1e-2 of a cell per step (drum40: 0.18 m/s x 75 us / 2 mm), so a remap
            of k = 4 steps moves it a few hundredths of a cell, while the remap costs about
            half of the flow step (``benchmarks/flow.py`` item 2): k trades a transport lag of
            k - 1 steps for the remap's cost (``benchmarks/accuracy_cost.py --cases b1``
            measures it). Static (the schedule does not depend on the flow, so derivatives see
            no switch and ``vmap`` keeps the saving); a run whose summed Courant number passes
            ``Scheme.cfl`` is stopped with its step, like any transport step past its limit.
    """

    bodies: tuple = ()
    gravity: tuple = (0.0, -9.81)
    material: str = "mohr_coulomb"
    walls: str = "slip"
    hourglass: float = 0.05
    damping: float = 0.0
    safety: float = 0.5
    geostatic: bool = True
    confining_pressure: float = 0.0
    field_limiter: str | None = "vanleer"
    bulk_viscosity: float = 0.06
    loose_fill: float = 0.5
    body_contact: str = "coulomb"
    staircase_contact: bool = False
    conc_transport: str = "every_step"
    conc_courant: float = 0.4
    conc_limiter: str = "mc"
    approach_width: float = 0.0
    slip_width: float = 0.0
    loose_width: float = 0.0
    vapour_fill: float = 0.0
    mixture_friction: bool = False
    end_wall_axes: tuple = ()
    remap_every: int = 1
    computed: ClassVar[bool] = True

    def __post_init__(self):
        object.__setattr__(self, "bodies", tuple(self.bodies))
        require(isinstance(self.gravity, (tuple, list)) and all(is_number(g) for g in self.gravity),
                "gravity", self.gravity, "finite components [m/s^2]")
        object.__setattr__(self, "gravity", tuple(float(g) for g in self.gravity))
        object.__setattr__(self, "end_wall_axes", tuple(self.end_wall_axes))
        require(all(a in range(len(self.gravity)) for a in self.end_wall_axes), "end_wall_axes",
                self.end_wall_axes, f"axes of the grid, 0 .. {len(self.gravity) - 1}")
        require(self.material in MATERIALS, "material", self.material, f"one of {MATERIALS}")
        require(self.walls in WALLS, "walls", self.walls, f"one of {WALLS}")
        require(self.body_contact in BODY_CONTACTS, "body_contact", self.body_contact,
                f"one of {BODY_CONTACTS}")
        require(self.field_limiter is None or self.field_limiter in LIMITERS, "field_limiter",
                self.field_limiter, f"None or one of {LIMITERS}")
        require(is_number(self.hourglass) and self.hourglass >= 0, "hourglass", self.hourglass,
                "hourglass >= 0 [-]")
        require(is_number(self.damping) and 0 <= self.damping < 1, "damping", self.damping,
                "0 <= damping < 1 [-]")
        require(is_number(self.safety) and 0 < self.safety <= 1, "safety", self.safety, "0 < safety <= 1 [-]")
        require(is_number(self.bulk_viscosity) and self.bulk_viscosity >= 0, "bulk_viscosity",
                self.bulk_viscosity, "bulk_viscosity >= 0 [-]")
        require(is_number(self.loose_fill) and 0 <= self.loose_fill <= 1, "loose_fill", self.loose_fill,
                "0 <= loose_fill <= 1 [-]")
        require(is_number(self.confining_pressure) and self.confining_pressure >= 0, "confining_pressure",
                self.confining_pressure, "confining_pressure >= 0 [Pa]")
        require(self.conc_transport in CONC_TRANSPORTS, "conc_transport", self.conc_transport,
                f"one of {CONC_TRANSPORTS}")
        require(is_number(self.conc_courant) and 0 < self.conc_courant <= 0.5, "conc_courant",
                self.conc_courant, "0 < conc_courant <= 0.5 [-]")
        require(self.conc_limiter in LIMITERS, "conc_limiter", self.conc_limiter, f"one of {LIMITERS}")
        for name in ("approach_width", "slip_width"):
            value = getattr(self, name)
            require(is_number(value) and 0 <= value <= 100, name, value, f"0 <= {name} <= 100 [m/s^2]")
        require(is_number(self.loose_width) and 0 <= self.loose_width <= 0.1, "loose_width",
                self.loose_width, "0 <= loose_width <= 0.1 [-]")
        require(is_number(self.vapour_fill) and 0 <= self.vapour_fill <= 0.01, "vapour_fill",
                self.vapour_fill, "0 <= vapour_fill <= 0.01 [-]")
        require(isinstance(self.remap_every, int) and not isinstance(self.remap_every, bool)
                and 1 <= self.remap_every <= 64, "remap_every", self.remap_every,
                "an integer 1 <= remap_every <= 64 [steps]")

    def check(self, grid: Grid) -> None:
        """Refuse a motion that does not fit ``grid``."""
        require(len(self.gravity) == grid.dim, "gravity", self.gravity, f"{grid.dim} components [m/s^2]")

    @jax.named_call
    def solid(self, grid: Grid):
        """Cells inside a body of fixed shape (walls); their faces carry no flux. Moving
        blades act through contact only."""
        out = jnp.zeros(grid.shape, bool)
        for body in self.bodies:
            if not body.moves_shape:
                out = out | solid_cells(grid, body.sdf)
        return out

    def kinematics(self, params, grid: Grid, dtype) -> Kinematics:
        """The kinematics before the first step: at rest."""
        zero = tuple(jnp.zeros(grid.face_shape(a), dtype) for a in range(grid.dim))
        return Kinematics(zero, jnp.zeros(grid.shape, dtype), self.solid(grid))

    def fixed(self, grid: Grid, before_contact: bool = False) -> np.ndarray:
        """Velocity components held at zero on the grid boundary, ``(*node_shape, dim)``;
        ``before_contact``: those of the Lagrangian step, without the ``end_wall_axes``."""
        out = np.zeros(grid.node_shape + (grid.dim,), bool)
        for a in range(grid.dim):
            if grid.periodic[a] or (before_contact and a in self.end_wall_axes):
                continue
            for end in (0, grid.shape[a]):
                idx: list[slice | int] = [slice(None)] * grid.dim
                idx[a] = end
                if self.walls == "stick":
                    out[tuple(idx)] = True
                else:
                    out[tuple(idx) + (a,)] = True
        return out

    def up_axis(self) -> int:
        return int(np.argmax(np.abs(self.gravity)))

    @property
    def subcycled(self) -> bool:
        return self.conc_transport == "subcycled"

    def material_fraction(self, state: State):
        """What transport weighs by: the conserved mass fraction ``m`` (``evf = min(m, 1)``)
        that the concentrations refer to; with the sub-cycled transport, ``m`` before the
        fluxes not yet applied to them."""
        flow = state.mechanics
        return _pending_source(flow) if self.subcycled else flow.m

    def check_params(self, params) -> None:
        """Refuse, by field name, params this motion cannot take: with ``mixture_friction``, a
        dilation angle above the large species' friction angle."""
        if self.mixture_friction and self.material != "elastic":
            psi, phi_l = np.asarray(params.psi), np.asarray(params.phi_l)
            require(bool(np.all(psi <= phi_l)), "psi", params.psi,
                    f"psi <= phi_l = {params.phi_l} [deg] (mixture_friction: both species dilate at psi)")

    def cell_params(self, params, conc):
        """``params`` with the friction of each cell's mixture (``mixture_friction``; else
        unchanged): phi, mu_s, mu_2 become cell fields ``c_s x + (1 - c_s) x_l``, ``c_s =
        conc[0]`` [-]."""
        if not self.mixture_friction:
            return params
        if not any(isinstance(v, jax.core.Tracer) for v in (params.psi, params.phi_l)):
            self.check_params(params)  # before the mixture's per-cell phi meets Params' own check
        c_s = jnp.clip(conc[0], 0.0, 1.0)

        def mix(small, large):
            return large + c_s * (small - large)

        return params.replace(phi=mix(params.phi, params.phi_l), mu_s=mix(params.mu_s, params.mu_s_l),
                              mu_2=mix(params.mu_2, params.mu_2_l))

    def initial(self, params, grid: Grid, state: State) -> State:
        """``state`` with its mechanics at rest, mass fraction ``m = evf``, and the geostatic
        stress if asked for."""
        return dataclasses.replace(state, mechanics=self._at_rest(self.cell_params(params, state.conc),
                                                                  grid, state.evf))

    def _at_rest(self, params, grid: Grid, evf) -> MechanicsState:
        flow = MechanicsState.at_rest(grid, evf.dtype)
        stress = flow.stress
        if self.geostatic:
            up = self.up_axis()
            g = abs(self.gravity[up])
            above = jnp.flip(jnp.cumsum(jnp.flip(evf, up), up), up) - 0.5 * evf
            sv = -params.rho * g * grid.dx * above * (evf > 0)
            k0 = 1.0 - jnp.sin(jnp.deg2rad(params.phi)) if self.material != "elastic" else (
                params.nu / (1.0 - params.nu))
            normal = [k0 * sv] * 3
            normal[up] = sv
            shear = [jnp.zeros_like(sv)] * (1 if grid.dim == 2 else 3)
            stress = jnp.stack(normal + shear, axis=-1).astype(evf.dtype)
        if self.confining_pressure > 0:
            iso = jnp.asarray([1.0, 1.0, 1.0] + [0.0] * (stress.shape[-1] - 3), evf.dtype)
            stress = stress - self.confining_pressure * (evf > 0)[..., None] * iso
        n = len(self.bodies)
        return dataclasses.replace(flow, stress=stress, m=evf, force=jnp.zeros_like(flow.vel),
                                   torque=jnp.zeros((n,), evf.dtype), gamma_dot=jnp.zeros_like(evf),
                                   fluidity=jnp.zeros_like(evf), remap=self.remap_start(grid, evf.dtype),
                                   **self.cycle_start(grid, evf.dtype))

    def remap_start(self, grid: Grid, dtype):
        """No motion pending (``remap_every`` > 1); None for a remap every step."""
        return None if self.remap_every == 1 else PendingRemap.start(grid, dtype)

    def cycle_start(self, grid: Grid, dtype) -> dict:
        """The MechanicsState fields of the concentration transport at the start of a cycle (no
        pending flux), as keyword arguments of ``dataclasses.replace``; all None with
        ``conc_transport="every_step"``. Also turns a state of one option into one of the other
        (the mechanics do not depend on the option), when its concentrations are up to date."""
        if not self.subcycled:
            return {"conc_flux": None, "conc_steps": None, "conc_moves": None}
        return {"conc_flux": tuple(jnp.zeros(grid.face_shape(a), dtype) for a in range(grid.dim)),
                "conc_steps": jnp.zeros((), jnp.int32), "conc_moves": jnp.zeros((), jnp.int32)}

    def dt_limit(self, params, grid: Grid):
        """Largest stable flow step [s]."""
        return stable_dt(params.E, params.nu, params.rho, grid.dx, self.safety)

    def advance(self, state: State, params, kin: Kinematics, grid: Grid, dt: float):
        """Lagrangian phase and body contact over ``dt`` [s] from ``state.t``, in the state's
        precision whatever the params' dtype.

        Returns (State, the step's Kinematics for transport).
        """
        params = jax.tree_util.tree_map(lambda v: jnp.asarray(v, state.evf.dtype), params)
        flow, evf, t = state.mechanics, state.evf, state.t
        fixed = jnp.asarray(self.fixed(grid))
        new, gamma_dot = lagrangian_step(
            flow, evf, grid, dt, self.cell_params(params, state.conc), self.gravity,
            jnp.asarray(self.fixed(grid, before_contact=True)),
            material=self.material,
            hourglass=self.hourglass, damping=self.damping, mass_fraction=flow.m,
            bulk_viscosity=self.bulk_viscosity,
        )
        mass = nodal_mass(flow.m, params.rho, grid)
        x = grid.nodes(evf.dtype)
        tb = t + 0.5 * dt  # bodies at mid-step, where the new velocity applies
        vel, force, torques = new.vel, jnp.zeros_like(new.vel), []
        for body in self.bodies:
            also = (nodes_touching(solid_cells(grid, body.sdf))
                    if self.staircase_contact and not body.moves_shape else None)
            mu = getattr(params, body.friction)
            vel, f, _ = contact.apply_contact(vel, mass, grid, lambda y, b=body: b.distance(y, tb, params),
                                              body.velocity(x, tb, params), mu, dt, also=also,
                                              stick=self.body_contact == "stick",
                                              approach_width=_velocity_width(self.approach_width, dt),
                                              slip_width=_velocity_width(self.slip_width, dt))
            force = force + f
            axis = body.motion.axis
            torques.append(contact.torque(f, grid, body.motion.center, axis))
        vel = jnp.where(fixed | (mass <= 0)[..., None], 0.0, vel)
        torque = jnp.stack(torques) if torques else jnp.zeros((0,), vel.dtype)
        new = dataclasses.replace(new, vel=vel, force=force, torque=torque.astype(vel.dtype),
                                  gamma_dot=gamma_dot)
        face_u = face_velocities(vel, grid)
        for body in self.bodies:
            if body.face_contact:  # held out of the body's cells on the faces too
                covered = body.distance(grid.cell_centers(vel.dtype), tb, params) < 0
                body_u = [body.velocity(grid.face_centers(a, vel.dtype), tb, params)[..., a]
                          for a in range(grid.dim)]
                face_u = contact.face_contact(face_u, grid, covered, body_u)
        kin = Kinematics(tuple(face_u), gamma_dot, self.solid(grid))
        return dataclasses.replace(state, mechanics=new), kin

    def advect(self, state: State, params, kin: Kinematics, grid: Grid, dt: float, scheme: Scheme):
        """The Eulerian phase over ``dt`` [s]: material, stress, plastic strain, the
        concentrations (every step, or sub-cycled: :meth:`_subcycle`) and momentum back to the
        grid (``scheme.limiter`` and ``scheme.thinc`` for the material fraction); with
        ``remap_every`` k > 1, the step's face displacements are summed and the remap moves by
        the sum on every k-th step (:attr:`MechanicsState.remap`). Loosely filled cells unload
        every step. Returns (State, the remap's Courant number, summed over the pending steps,
        as a ratio to ``scheme.cfl``)."""
        if self.remap_every == 1:
            state = self._remap(state, params, kin.face_vel, dt, grid, dt, scheme, state.step)
            return state, self._courant(tuple(u * dt for u in kin.face_vel), grid, scheme)
        pending = state.mechanics.remap
        assert pending is not None  # the state of a remap every k > 1 steps
        disp = tuple(d + u * dt for d, u in zip(pending.disp, kin.face_vel))
        held = PendingRemap(disp, pending.time + dt, pending.steps + 1)

        def hold(s):
            s, ratio = self._unload(s, params, grid, dt), self._courant(disp, grid, scheme)
            return dataclasses.replace(s, mechanics=dataclasses.replace(s.mechanics, remap=held)), ratio

        def move(s):
            face_u = tuple(d / held.time for d in disp)
            s = self._remap(s, params, face_u, held.time, grid, dt, scheme, self._parity(s))
            done = PendingRemap.start(grid, s.evf.dtype)
            s = dataclasses.replace(s, mechanics=dataclasses.replace(s.mechanics, remap=done))
            return s, self._courant(disp, grid, scheme)

        return jax.lax.cond(held.steps >= self.remap_every, move, hold, state)

    def _parity(self, state: State):
        """The sweep order of a remap every k steps: ``step // k``, which alternates from one
        remap to the next k steps later, and which a run resumed from a file (its step count
        saved, nothing pending) reproduces."""
        return state.step // self.remap_every

    @staticmethod
    def _courant(disp, grid: Grid, scheme: Scheme):
        """The largest face displacement ``disp`` in cells over ``scheme.cfl``."""
        return jnp.max(jnp.stack([jnp.max(jnp.abs(d)) for d in disp])) / (grid.dx * scheme.cfl)

    def _unload(self, state: State, params, grid: Grid, dt):
        """A loosely filled (disconnected) cell unloads its stress at the elastic rate c / dx
        over ``dt`` [s]: a rate integrated exactly, not a per-step multiplier
        (:func:`jaxgran.mechanics.lagrangian.loose_relaxation`)."""
        flow = state.mechanics
        c = elastic_wave_speed(params.E, params.nu, params.rho)
        keep = loose_relaxation(flow.m, dt, c, grid.dx, self.loose_fill, self.loose_width) * (flow.m > 0)
        flow = dataclasses.replace(flow, stress=keep[..., None] * flow.stress)
        return dataclasses.replace(state, mechanics=flow)

    def _remap(self, state: State, params, face_u, span, grid: Grid, dt, scheme: Scheme, parity):
        """Remap the motion of the face velocities ``face_u`` [m/s] over ``span`` [s] (sweep
        order by ``parity``), then unload over the step ``dt`` [s]."""
        flow = state.mechanics
        ns, nc = state.conc.shape[0], flow.stress.shape[-1]
        carried = [] if self.subcycled else [state.conc]
        fields = jnp.concatenate(carried + [jnp.moveaxis(flow.stress, -1, 0), flow.eps_p[None]])
        vel, m, fields, fluxes = remap_step(flow.vel, flow.m, fields, grid, span, params.rho, parity,
                                            limiter=scheme.limiter, field_limiter=self.field_limiter,
                                            vapour_fill=self.vapour_fill, thinc=scheme.thinc,
                                            face_u=face_u)
        vel = jnp.where(jnp.asarray(self.fixed(grid)), 0.0, vel)
        stress = jnp.moveaxis(fields[-1 - nc:-1], 0, -1)
        if self.vapour_fill > 0:
            w = vapour_weight(m, self.vapour_fill)
            stress = without_vapour_tangent(stress, w[..., None])
            m = without_vapour_tangent(m, w)
        flow = dataclasses.replace(flow, vel=vel, m=m, stress=stress, eps_p=fields[-1])
        conc = state.conc if self.subcycled else stencils.unit_interval(fields[:ns])
        state = dataclasses.replace(state, evf=jnp.minimum(m, 1.0), conc=conc, mechanics=flow)
        if self.subcycled:
            state = self._subcycle(state, fluxes, grid, parity)
        return self._unload(state, params, grid, dt)

    def _subcycle(self, state: State, step_flux, grid: Grid, parity):
        """Add one remap step's material fluxes ``step_flux`` (swept in the order of ``parity``)
        to the pending sum and move the concentrations with the sum once its material Courant
        number (:func:`jaxgran.transport.advection.outflow_ratio`) reaches ``conc_courant``.

        Why a ``lax.cond`` on the accumulated material Courant number rather than a static k
        from a speed bound: the bodies' wall speed omega R bounds nothing here (the flowing
        layer runs ~3 times faster than the wall), the elastic ringing makes the per-step
        fluxes partly cancel, and the bound that keeps ``c`` a convex combination is on the
        share of a cell's material that leaves it (partly filled cells at the free surface reach
        it long before full ones), which only the fluxes themselves tell. Where adding this
        step would take a cell past the bound (material passing through a nearly empty cell),
        the pending sum moves first and this step's fluxes alone after it, in the remap's own
        order, whose intermediate amounts are the remap's (so, to round-off, bounded too).
        """
        flow, lim = state.mechanics, self.conc_limiter
        acc = tuple(a + f for a, f in zip(flow.conc_flux, step_flux))
        source = _pending_source(dataclasses.replace(flow, conc_flux=acc))
        r = advection.outflow_ratio(source, acc, grid, flow.conc_moves)
        none = tuple(jnp.zeros_like(f) for f in acc)
        zero = jnp.zeros((), jnp.int32)

        def wait(_):
            return state.conc, acc, flow.conc_steps + 1, flow.conc_moves

        def together(_):
            _, conc = advection.flux_sweeps(source, state.conc, acc, grid, flow.conc_moves, lim)
            return conc, none, zero, flow.conc_moves + 1

        def apart(_):
            mid, conc = advection.flux_sweeps(source, state.conc, flow.conc_flux, grid, flow.conc_moves, lim)
            _, conc = advection.flux_sweeps(mid, conc, step_flux, grid, parity, lim)
            return conc, none, zero, flow.conc_moves + 2

        def move(_):
            return jax.lax.cond(r <= 1.0, together, apart, None)

        conc, acc, steps, moves = jax.lax.cond(r >= self.conc_courant, move, wait, None)
        flow = dataclasses.replace(flow, conc_flux=acc, conc_steps=steps, conc_moves=moves)
        return dataclasses.replace(state, conc=conc, mechanics=flow)

    def complete(self, state: State, params, grid: Grid, scheme: Scheme) -> State:
        """Remap the pending motion (``remap_every`` > 1), then move the concentrations by the
        pending fluxes (sub-cycled transport), so that the saved fields agree with each other
        and a resumed run starts from nothing pending. The concentrations' material Courant
        number is below ``conc_courant`` (else they would have moved), so their move is
        bounded."""
        if self.remap_every > 1:
            pending = state.mechanics.remap

            def flush(s):
                span = jnp.maximum(pending.time, jnp.finfo(s.evf.dtype).tiny)
                face_u = tuple(d / span for d in pending.disp)
                s = self._remap(s, params, face_u, span, grid, 0.0, scheme, self._parity(s))
                start = self.remap_start(grid, s.evf.dtype)
                return dataclasses.replace(s, mechanics=dataclasses.replace(s.mechanics, remap=start))

            state = jax.lax.cond(pending.steps > 0, flush, lambda s: s, state)
        if not self.subcycled:
            return state
        flow = state.mechanics

        def move(_):
            _, conc = advection.flux_sweeps(_pending_source(flow), state.conc, flow.conc_flux, grid,
                                            flow.conc_moves, self.conc_limiter)
            return conc, flow.conc_moves + 1

        conc, moves = jax.lax.cond(flow.conc_steps > 0, move, lambda _: (state.conc, flow.conc_moves), None)
        start = self.cycle_start(grid, state.evf.dtype)
        flow = dataclasses.replace(flow, **{**start, "conc_moves": moves})
        return dataclasses.replace(state, conc=conc, mechanics=flow)
