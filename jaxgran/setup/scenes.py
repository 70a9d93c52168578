"""Scenes: static, hashable descriptions of a run (grid, kinematics, initial state, effects,
scheme, step), and the built-in scene factories.

Physical numbers a user may fit are not here but in :class:`jaxgran.Params`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp

from ..core.errors import ParameterError, did_you_mean, is_number, require
from ..core.grid import Grid
from ..core.motion import Motion
from ..core.params import Params
from ..core.scheme import EFFECTS, Scheme
from ..geometry.rigid import MovingBody, RigidMotion
from ..geometry.shapes import Blade, Box, Circle, Complement, Ellipse, Intersection, RoundedBox, Union
from ..mechanics.granular import GranularMechanics
from ..mechanics.lagrangian import stable_dt
from . import presets
from .initial import DrumBed, GaussianPulse, Region, ShapedBed, SlottedDisk, Split, Uniform
from .prescribed import RollingDrum, SimpleShear, SolidRotation, Still

PRECISIONS = ("float32", "float64")


@dataclass(frozen=True)
class Scene:
    """A run's static configuration.

    Args:
        name: scene name (for files and reports).
        grid: the Eulerian grid.
        motion: what moves the bulk (:class:`jaxgran.core.motion.Motion`): a prescribed motion
            of :mod:`jaxgran.setup.prescribed` or the computed
            :class:`jaxgran.mechanics.granular.GranularMechanics`.
        initial: the initial-state recipe (:mod:`jaxgran.setup.initial`).
        effects: which operators run, in splitting order (see :func:`jaxgran.run.step.compose`).
        dt: time step of the driver [s]; operators sub-step inside it as their limits require.
        scheme: numerical choices.
        up_axis: the axis pointing against gravity (percolation acts along it).
        precision: ``"float32"`` (default) or ``"float64"`` (needs ``jax_enable_x64``).
    """

    name: str
    grid: Grid
    motion: Motion
    initial: object
    effects: tuple[str, ...]
    dt: float
    scheme: Scheme = field(default_factory=Scheme)
    up_axis: int = 1
    precision: str = "float32"

    def __post_init__(self):
        object.__setattr__(self, "effects", tuple(self.effects))
        require(isinstance(self.motion, Motion), "motion", type(self.motion).__name__,
                "a Motion (a prescribed motion of jaxgran.setup.prescribed or GranularMechanics)")
        for e in self.effects:
            require(e in EFFECTS, "effects", self.effects,
                    f"effects from {EFFECTS}{did_you_mean(e, EFFECTS)}")
        require(("mechanics" in self.effects) == self.motion.computed, "effects", self.effects,
                "'mechanics' exactly when the scene's motion is computed (GranularMechanics)")
        if self.motion.computed:
            require(self.effects[0] == "mechanics", "effects", self.effects, "'mechanics' first")
        self.motion.check(self.grid)
        require(len(set(self.effects)) == len(self.effects), "effects", self.effects,
                "each effect at most once")
        require(len(self.effects) >= 1, "effects", self.effects, "at least one effect")
        require(is_number(self.dt) and self.dt > 0, "dt", self.dt, "finite dt > 0 [s]")
        require(0 <= self.up_axis < self.grid.dim, "up_axis", self.up_axis,
                f"0 <= up_axis < {self.grid.dim}")
        require(self.precision in PRECISIONS, "precision", self.precision, f"one of {PRECISIONS}")

    @property
    def dtype(self):
        if self.precision == "float64" and not jax.config.jax_enable_x64:
            raise ParameterError("precision", self.precision,
                                 "jax_enable_x64 switched on for float64 runs")
        return jnp.dtype(self.precision)


def _scheme(scheme, **kw):
    return scheme if scheme is not None else Scheme(**kw)


FLOW_THINC = 3.5
"""Steepness of the THINC free surface of the flow scenes (Xiao et al. 2005's value)."""


def _flow_scheme(scheme):
    """The flow scenes' default remap of the material fraction: superbee with a THINC free
    surface (steepness :data:`FLOW_THINC`); the fields it carries (stress, velocity,
    concentrations) use ``GranularMechanics.field_limiter``, van Leer (see :func:`drum`)."""
    return _scheme(scheme, limiter="superbee", thinc=FLOW_THINC)


def pulse(dim: int = 1, dx: float = 0.02, half_width: float = 1.0, t0: float = 10.0,
          dt: float = 0.5, scheme: Scheme | None = None, precision: str = "float32") -> Scene:
    """A1: Gaussian pulse diffusing in a box [-half_width, half_width]^dim [m] with zero-flux
    walls; D = chi * shear_rate * d_p^2 from the params; the pulse was released ``t0`` [s] ago."""
    require(is_number(dim, integer=True) and dim in (1, 2, 3), "dim", dim, "1, 2 or 3")
    require(is_number(half_width) and half_width > 0, "half_width", half_width, "half_width > 0 [m]")
    require(is_number(dx) and dx > 0 and 2 * half_width / dx < 2 ** (31 / dim), "dx", dx,
            f"dx > 0 [m], and under 2^31 cells: dx > {2 * half_width / 2 ** (31 / dim):.3g} m")
    require(is_number(t0) and 0 < t0 <= 1e100, "t0", t0, "0 < t0 <= 1e100 [s]")
    grid = Grid.box([-half_width] * dim, [half_width] * dim, dx)
    scale = (4 * 3.141592653589793 * 1e-3 * t0) ** (dim / 2)  # peak 1 at D = 1e-3 m^2/s
    initial = GaussianPulse(center=(0.0,) * dim, t0=t0, scale=scale)
    return Scene("pulse", grid, Still(), initial, ("diffusion",), dt,
                 _scheme(scheme, max_substeps=64), up_axis=dim - 1, precision=precision)


def zalesak(n: int = 100, limiter: str = "vanleer", dt: float = 0.01,
            precision: str = "float32") -> Scene:
    """A2: Zalesak's slotted disk in the unit square, turned rigidly about the centre at
    ``params.rpm`` (60 rpm: one turn per second)."""
    require(is_number(n, integer=True) and 20 <= n <= 46340, "n", n,
            "an integer 20 <= n <= 46340 cells per side (n^2 < 2^31 cells)")
    grid = Grid((n, n), 1.0 / n)
    flow = SolidRotation(center=(0.5, 0.5), radius=0.5)
    initial = SlottedDisk(center=(0.5, 0.75), radius=0.15, slot_width=0.05, slot_top=0.85)
    return Scene("zalesak", grid, flow, initial, ("convection",), dt,
                 Scheme(limiter=limiter, max_substeps=64), precision=precision)


def sheared_layer(height: float = 0.05, dx: float = 1e-3, dt: float = 0.05,
                  scheme: Scheme | None = None, precision: str = "float32") -> Scene:
    """A3: a layer of height ``height`` [m] in uniform simple shear at ``params.shear_rate``
    (periodic along x, zero-flux walls top and bottom), initially mixed at c = 0.5, with
    percolation and diffusion (convection along x would leave the x-uniform layer unchanged)."""
    require(is_number(height) and height > 0, "height", height, "height > 0 [m]")
    require(is_number(dx) and dx > 0 and 8 <= height / dx < 2**29, "dx", dx,
            f"dx <= height / 8 = {height / 8:g} m, and under 2^31 cells: dx > {height / 2**29:.3g} m")
    grid = Grid((4, int(round(height / dx))), dx, periodic=(True, False))
    return Scene("sheared_layer", grid, SimpleShear(0, 1), Uniform(c0=0.5),
                 ("percolation", "diffusion"), dt,
                 _scheme(scheme, max_substeps=64), up_axis=1, precision=precision)


def cahn_hilliard_box(n: int = 64, length: float = 0.064, dim: int = 1, amplitude: float = 1e-3,
                      mode: int = 1, noise: float = 0.0, dt: float = 0.01,
                      precision: str = "float32") -> Scene:
    """A4: periodic box of side ``length`` [m] at c = 0.5 plus a cosine mode (and noise), with
    the Cahn-Hilliard term only; the shear rate is ``params.shear_rate``."""
    require(is_number(dim, integer=True) and dim in (1, 2), "dim", dim, "1 or 2")
    require(is_number(n, integer=True) and 1 <= n and int(n) ** dim < 2**31, "n", n,
            "an integer n >= 1 cells per side, n^dim < 2^31 cells")
    require(is_number(length) and length > 0, "length", length, "length > 0 [m]")
    require(is_number(mode, integer=True) and mode >= 0, "mode", mode, "an integer mode >= 0 [-]")
    require(is_number(noise) and 0 <= noise < 0.5, "noise", noise, "0 <= noise < 0.5 [-]")
    require(is_number(amplitude) and abs(amplitude) + noise < 0.5, "amplitude", amplitude,
            f"|amplitude| < 0.5 - noise = {0.5 - noise:g} [-], so that 0 < c < 1")
    grid = Grid((n,) * dim, length / n, periodic=(True,) * dim)
    initial = Uniform(c0=0.5, amplitude=amplitude, mode=mode, noise=noise)
    return Scene("cahn_hilliard", grid, Still(), initial, ("cahn_hilliard",), dt,
                 Scheme(max_substeps=256), up_axis=0, precision=precision)


def prescribed_drum(diameter: float = 0.07, dx: float = 1.5e-3,
                    effects=("diffusion", "convection"), split: str = "left_right",
                    dt: float = 0.01, length: float | None = None, scheme: Scheme | None = None,
                    precision: str = "float32") -> Scene:
    """Rotating drum in the rolling regime with the prescribed flow of :class:`RollingDrum`
    (speed, fill, dynamic angle and layer depth from the params), quasi-2D, or 3D with an axial
    ``length`` [m] (periodic along the axis)."""
    require(is_number(diameter) and diameter > 0, "diameter", diameter, "diameter > 0 [m]")
    require(is_number(dx) and dx > 0 and 12 <= diameter / dx <= 46000, "dx", dx,
            f"diameter / 46000 <= dx <= diameter / 12 = {diameter / 12:g} m")
    require(isinstance(effects, (tuple, list)), "effects", effects, "a tuple of effect names")
    r = 0.5 * diameter + dx
    require(split != "axial" or length is not None, "split", split,
            "a 3D drum (length) for the axial colour step, or a cross-section split")
    if length is None:
        grid = Grid.box([-r, -r], [r, r], dx)
    else:
        require(is_number(length) and 2 * dx <= length and (diameter / dx + 2) ** 2 * length / dx < 2**31,
                "length", length, f"length >= 2 dx = {2 * dx:g} m, and under 2^31 cells")
        grid = Grid.box([-r, -r, 0.0], [r, r, length], dx, periodic=(False, False, True))
    flow = RollingDrum(diameter)
    return Scene("prescribed_drum", grid, flow, DrumBed(flow, split), tuple(effects), dt,
                 _scheme(scheme), up_axis=1, precision=precision)


def _sizes(dx, least_cells: int, **lengths) -> None:
    """Refuse non-numeric or non-positive lengths [m], and a ``dx`` [m] that leaves the smallest
    of them fewer than ``least_cells`` cells or the box 2^31 cells or more."""
    for name, value in lengths.items():
        require(is_number(value) and value > 0, name, value, f"{name} > 0 [m]")
    least = min(lengths.values())
    require(is_number(dx) and dx > 0 and least / dx >= least_cells, "dx", dx,
            f"0 < dx <= {least / least_cells:g} m ({least_cells} cells across the smallest feature)")
    cells = 1.0
    for value in lengths.values():
        cells *= value / dx + 4
    require(cells < 2**31, "dx", dx, "a grid under 2^31 cells")


def _flow_dt(dx: float, safety: float, params=None) -> float:
    """A flow step [s] 0.9 times the elastic limit of ``params`` (E, nu, rho; default
    :class:`jaxgran.Params()`, E = 1 MPa). The scene is static, so its dt cannot follow params
    given later: a stiffer material is refused before the run with the dt it needs, a softer
    one runs with a needlessly short step unless the scene is built with its params."""
    p = Params() if params is None else params
    return 0.9 * float(stable_dt(float(p.E), float(p.nu), float(p.rho), dx, safety))


def _preset_settings(name, dx, precision, remap_every, safety, params, diameter):
    """(dx [m], precision, remap_every, safety, params with the preset's E) of preset ``name``
    for a drum of ``diameter`` [m]; refuses dx, precision, remap_every or safety given beside
    it, params of another E, and a drum the preset's dx leaves under 12 cells across."""
    chosen = presets.preset(name)
    require(dx is None and precision is None and remap_every is None and safety is None, "preset", name,
            "dx, precision, remap_every and safety left unset beside a preset (it sets them), or no preset")
    chosen.check(params)
    params = chosen.params(params)
    dx = chosen.dx(params)
    require(not is_number(diameter) or diameter >= 12 * dx, "preset", name,
            f"a drum of at least 12 cells of the preset's dx = {chosen.dx_per_d_p:g} d_p = {dx:g} m "
            f"(diameter >= {12 * dx:g} m), or a finer preset or dx")
    return dx, chosen.precision, chosen.remap_every, chosen.safety, params


DRUM_SHAPES = ("circle", "ellipse", "square")


def drum_interior(shape: str, diameter: float, aspect: float = 1.0):
    """The SDF of a drum's interior at t = 0, centred on the origin, and its circumradius [m]:
    a circle of ``diameter`` [m]; an ellipse of axes ``diameter`` (along x) and ``aspect``
    times it (along y); a rectangle ``diameter`` wide and ``aspect`` times it high (a square
    for ``aspect = 1``)."""
    half = 0.5 * diameter
    if shape == "circle":
        return Circle((0.0, 0.0), half), half
    if shape == "ellipse":
        return Ellipse((0.0, 0.0), (half, aspect * half)), half
    return Box((-half, -aspect * half), (half, aspect * half)), half * (1.0 + aspect**2) ** 0.5


def drum(diameter: float = 0.07, dx: float | None = None, effects=("mechanics", "convection", "diffusion"),
         split: str = "left_right", dt: float | None = None, material: str = "mohr_coulomb",
         safety: float | None = None, hourglass: float = 0.05, scheme: Scheme | None = None,
         precision: str | None = None, params=None, shape: str = "circle", aspect: float = 1.0,
         seed: int = 0, mixture_friction: bool = False, length: float | None = None,
         preset: str | None = None, remap_every: int | None = None) -> Scene:
    """Rotating drum with the flow solver, quasi-2D (3D with ``length``): the bed (``params.fill``)
    starts at rest with a level surface and the wall turns counter-clockwise at ``params.rpm`` with Coulomb
    friction ``params.mu``. ``dt`` [s] defaults to 0.9 of the elastic limit ``safety dx / c_p``
    (``safety`` default 0.5) of ``params``
    (:class:`jaxgran.Params`, its E, nu and rho; without it the defaults, E = 1 MPa): pass
    the Params the run will use, so that dt follows a scaled stiffness (the scene is static;
    the driver refuses a dt above the limit of the params it is given).

    ``shape``: the cross-section (:func:`drum_interior`): ``"circle"`` of ``diameter``;
    ``"ellipse"`` with axes ``diameter`` and ``aspect * diameter``; ``"square"``, ``diameter``
    wide and ``aspect * diameter`` high (0 < aspect <= 1). A circular wall is a body of fixed
    shape (its cells are solid for the transport operators); an elliptic or square wall turns
    with the drum and holds the bed by contact alone, as a blade does (:class:`ShapedBed` fills
    it). Either way the flow's remap is held by contact only: at dx = 5 mm 5-10 % of the bed
    sits over half a cell inside the wall (``experiments/c2_drum_shapes.py``).
    ``length`` [m]: a 3D drum (circular only) of that length along z between two flat end
    walls, which turn with it and hold the bed with their own Coulomb friction
    ``params.mu_end`` (the cylinder's stays ``params.mu``; the bodies are the end walls, then
    the cylinder, also in ``MechanicsState.torque``); None: quasi-2D (no end walls).
    ``split``: the initial colours (:func:`jaxgran.setup.initial.colouring`; ``seed`` draws the
    ``"random"`` one; ``"axial"``, a 3D drum's colour step at mid-length, C3).
    ``mixture_friction``: the colours are a bidisperse bed's small (``conc[0]``) and large
    species with their own friction (``GranularMechanics.mixture_friction``, ``Params.phi_l``,
    ``mu_s_l``, ``mu_2_l``).

    The default remap carries the material fraction with superbee and a THINC surface
    (:func:`_flow_scheme`) and the fields with van Leer (``GranularMechanics.field_limiter``;
    superbee before 2026-12-24; the switch moved the calibrated drum's top speed -9 % before
    the refit).
    For the material fraction: at the flow step's Courant numbers (~1e-3) a less compressive
    limiter smears the free surface over several cells within a revolution, and the smeared,
    partly filled cells carry stress like a dense bed (a load-bearing halo that lifts the bed
    off the wall and stops it from rolling); superbee alone still holds the rolling drum's
    surface as a steady front three cells wide, whose partly filled cells drag the flowing
    layer (a mesh-dependent skin: the top speed rose 16 % from dx = 2 to 1.5 mm), where THINC
    holds it within one to two cells (docs/theory.md).

    ``dx`` [m] (default 2e-3) and ``precision`` (default ``"float32"``) are set by ``preset``
    instead when one is named (:mod:`jaxgran.setup.presets`: ``"fast"``, ``"balanced"``,
    ``"accurate"``, points of B1's measured error-against-cost front): dx = the preset's
    multiple of ``params.d_p``, its precision, its remap interval, its step safety and the step
    of its stiffness E; ``params``, if given, must have that E (``Preset.params(p)`` sets it),
    and the run must use it. ``remap_every`` (default 1 without a preset): the flow's remap runs every
    this many steps (``GranularMechanics.remap_every``)."""
    if preset is not None:
        dx, precision, remap_every, safety, params = _preset_settings(preset, dx, precision, remap_every,
                                                                      safety, params, diameter)
    dx = 2e-3 if dx is None else dx
    remap_every = 1 if remap_every is None else remap_every
    safety = 0.5 if safety is None else safety
    precision = "float32" if precision is None else precision
    require(shape in DRUM_SHAPES, "shape", shape, f"one of {DRUM_SHAPES}")
    require(isinstance(effects, (tuple, list)), "effects", effects, "a tuple of effect names")
    require(is_number(aspect) and 0 < aspect <= 1 and (shape != "circle" or aspect == 1), "aspect", aspect,
            "0 < aspect <= 1 [-] (1 for a circle)")
    _sizes(dx, 12, diameter=diameter)  # a number before it is multiplied
    _sizes(dx, 12, diameter=diameter, minor_axis=aspect * diameter)
    require(length is None or (shape == "circle" and is_number(length) and 4 * dx <= length
                               and (diameter / dx + 4) ** 2 * length / dx < 2**31), "length", length,
            f"None (quasi-2D) or a circular drum's length >= 4 dx = {4 * dx:g} m, and under 2^31 cells")
    require(split != "axial" or length is not None, "split", split,
            "a 3D drum (length) for the axial colour step, or a cross-section split")
    interior, circumradius = drum_interior(shape, diameter, aspect)
    r = circumradius + 2 * dx
    circle = shape == "circle"
    wall = MovingBody(Complement(interior), RigidMotion((0.0, 0.0)), moves_shape=not circle)
    bodies: tuple = (wall,)
    gravity: tuple = (0.0, -9.81)
    if length is None:
        grid = Grid.box([-r, -r], [r, r], dx)
    else:
        # the end walls are the grid's planes z = 0 and z = length, so no empty cells lie
        # beyond them (the remap's free-surface reconstruction would take those for a surface)
        require(abs(length / dx - round(length / dx)) < 1e-9, "length", length,
                f"a whole number of cells dx = {dx:g} m (the end walls lie on the grid's planes)")
        grid = Grid.box([-r, -r, 0.0], [r, r, length], dx)
        far = 10.0 * r  # the end walls' slab reaches past the grid on every side
        slab = Box((-far, -far, 0.0), (far, far, float(length)))
        axis = RigidMotion((0.0, 0.0, 0.0))
        wall = MovingBody(Complement(interior), axis, moves_shape=False)
        # the end walls first: a node on an end wall's rim loses its axial approach there, so
        # the cylinder's friction budget then acts on its cross-section velocity alone, as on
        # the nodes between the ends (the other order lets frictionless ends change the flow)
        bodies = (MovingBody(Complement(slab), axis, moves_shape=False, friction="mu_end"), wall)
        gravity = (0.0, -9.81, 0.0)
    flow = GranularMechanics(bodies=bodies, gravity=gravity, material=material, safety=safety,
                             hourglass=hourglass, mixture_friction=mixture_friction,
                             end_wall_axes=() if length is None else (2,), remap_every=remap_every)
    bed: DrumBed | ShapedBed
    if circle:
        bed = DrumBed(RollingDrum(diameter), split, level=True, seed=seed)
    else:
        bed = ShapedBed(interior, (0.0, 0.0), split, seed=seed)
    return Scene("drum", grid, flow, bed, tuple(effects), dt or _flow_dt(dx, safety, params),
                 _flow_scheme(scheme), up_axis=1, precision=precision)


def column_collapse(width: float = 0.02, height: float = 0.04, length: float = 0.12,
                    dx: float = 2e-3, dt: float | None = None, material: str = "mohr_coulomb",
                    safety: float = 0.5, damping: float = 0.0, scheme: Scheme | None = None,
                    precision: str = "float32") -> Scene:
    """Granular column collapse (2D): a column ``width`` x ``height`` [m] against the left wall
    (a symmetry plane, free slip) of a box ``length`` [m] long, released at rest with its
    at-rest stress onto a floor with Coulomb friction ``params.mu``; it spreads and comes to
    rest as a deposit (``jaxgran.analysis.bed.surface_height``, ``run_out``)."""
    _sizes(dx, 4, width=width, height=height, length=length)
    require(length > width, "length", length, f"length > width = {width:g} m")
    top = 1.25 * height
    grid = Grid.box([0.0, -2 * dx], [length, top], dx)
    floor = MovingBody(Box((-1.0, -1.0), (length + 1.0, 0.0)), RigidMotion((0.0, 0.0)),
                       spin_with_rpm=False, moves_shape=False)
    flow = GranularMechanics(bodies=(floor,), gravity=(0.0, -9.81), material=material, safety=safety,
                        damping=damping)
    initial = Region(Box((-1.0, 0.0), (width, height)), split_axis=1, split_at=0.5 * height)
    return Scene("column_collapse", grid, flow, initial, ("mechanics", "convection"),
                 dt or _flow_dt(dx, safety),
                 _flow_scheme(scheme), up_axis=1, precision=precision)


def shear_cell(height: float = 0.02, length: float = 0.02, dx: float = 1e-3, wall_speed: float = 0.66,
               pressure: float = 1e3, effects=("mechanics", "convection", "diffusion"),
               dt: float | None = None, material: str = "mohr_coulomb", safety: float = 0.5, params=None,
               scheme: Scheme | None = None, precision: str = "float32") -> Scene:
    """Planar Couette shear cell (2D, VALIDATION B5): a layer ``height`` [m] of material between a
    rough bottom plate moving at ``wall_speed`` [m/s] along +x and a rough fixed top plate
    (no slip on both: ``body_contact="stick"``), periodic along x over ``length`` [m], gravity
    along -y, starting at rest with its at-rest stress plus an isotropic ``pressure`` [Pa] that
    the rigid plates hold (the normal load of a shear cell; with gravity alone the pressure
    is least at the top plate, where a frictional layer then shears while the rest rides on
    the bottom plate as a plug); c = 1 in the lower half, so the mixing layer of the two
    colours grows across mid-height where the flow shears it (D = chi gamma_dot d_p^2 with
    ``"diffusion"``). ``params``: the Params the flow step is sized for (E, nu, rho; see
    :func:`drum`)."""
    _sizes(dx, 8, height=height, length=length)
    require(is_number(wall_speed) and wall_speed != 0, "wall_speed", wall_speed, "a finite speed != 0 [m/s]")
    require(isinstance(effects, (tuple, list)), "effects", effects, "a tuple of effect names")
    require(is_number(pressure) and pressure >= 0, "pressure", pressure, "pressure >= 0 [Pa]")
    grid = Grid.box([0.0, -2 * dx], [length, height + 2 * dx], dx, periodic=(True, False))
    wide = (-1.0, length + 1.0)
    sliding = RigidMotion((0.0, 0.0), velocity=(float(wall_speed), 0.0))
    bottom = MovingBody(Box((wide[0], -1.0), (wide[1], 0.0)), sliding, spin_with_rpm=False, moves_shape=False)
    top = MovingBody(Box((wide[0], height), (wide[1], height + 1.0)), RigidMotion((0.0, 0.0)),
                     spin_with_rpm=False, moves_shape=False)
    flow = GranularMechanics(bodies=(bottom, top), gravity=(0.0, -9.81), material=material, safety=safety,
                             body_contact="stick", confining_pressure=pressure)
    initial = Region(Box((wide[0], 0.0), (wide[1], height)), split_axis=1, split_at=0.5 * height)
    return Scene("shear_cell", grid, flow, initial, tuple(effects), dt or _flow_dt(dx, safety, params),
                 _flow_scheme(scheme), up_axis=1, precision=precision)


def axial_drum(length: float = 0.2, dx: float = 1e-3, split_at: float = 0.0, dt: float = 0.1,
               scheme: Scheme | None = None, precision: str = "float32") -> Scene:
    """C3, the axial problem of a long rotating drum the cheap way: the colour averaged over
    the cross-section, c(z, t) on the axis z in [-length / 2, length / 2] [m] (1D, zero-flux
    end walls), c = 1 for z < ``split_at`` [m] at t = 0, diffusing with D_ax = chi
    shear_rate d_p^2. ``params.shear_rate`` [1/s] is the cross-section flow's bed-mean shear rate
    (:func:`jaxgran.analysis.axial.axial_shear_rate`), so D_ax is the bed mean of the shear
    diffusivity: the flowing layer's D_F times its share V_F / V of the bed (the bed below it,
    turning as a solid, does not mix). Only diffusion is compiled."""
    _sizes(dx, 8, length=length)
    require(is_number(split_at) and abs(split_at) < 0.5 * length, "split_at", split_at,
            f"|split_at| < length / 2 = {0.5 * length:g} m")
    grid = Grid.box([-0.5 * length], [0.5 * length], dx)
    return Scene("axial_drum", grid, Still(), Split(at=float(split_at)), ("diffusion",), dt,
                 _scheme(scheme, max_substeps=64), up_axis=0, precision=precision)


def silo(width: float = 0.06, height: float = 0.12, fill_height: float = 0.1, dx: float = 2e-3,
         dt: float | None = None, damping: float = 2e-3, material: str = "mohr_coulomb",
         safety: float = 0.5, scheme: Scheme | None = None, precision: str = "float32") -> Scene:
    """A 2D silo (slot) ``width`` x ``height`` [m] between two rigid walls with Coulomb friction
    ``params.mu``, on a floor of the same friction, filled at once to ``fill_height`` [m] with
    stress-free material that settles under gravity; ``damping`` (dynamic relaxation) brings
    it to rest. The walls' contact forces (``Trajectory.mechanics.force``) give the wall normal and
    shear stresses to compare with Janssen's solution."""
    _sizes(dx, 8, width=width, height=height)
    require(is_number(fill_height) and 0 < fill_height <= height, "fill_height", fill_height,
            f"0 < fill_height <= height = {height:g} m")
    pad = 2 * dx
    grid = Grid.box([-pad, -pad], [width + pad, height], dx)
    still = RigidMotion((0.5 * width, 0.0))
    walls = tuple(MovingBody(Box(lo, hi), still, spin_with_rpm=False, moves_shape=False) for lo, hi in (
        ((-1.0, -1.0), (0.0, height + 1.0)),
        ((width, -1.0), (width + 1.0, height + 1.0)),
        ((-1.0, -1.0), (width + 1.0, 0.0)),
    ))
    flow = GranularMechanics(bodies=walls, gravity=(0.0, -9.81), material=material, safety=safety,
                        damping=damping, geostatic=False)
    initial = Region(Box((0.0, 0.0), (width, fill_height)), split_axis=1, split_at=0.5 * fill_height)
    return Scene("silo", grid, flow, initial, ("mechanics", "convection"), dt or _flow_dt(dx, safety),
                 _flow_scheme(scheme), up_axis=1, precision=precision)


def two_blade_mixer(diameter: float = 0.1, shaft: float = 0.016, blade_thickness: float = 0.01,
                    gap: float = 0.004, dx: float = 2e-3, dt: float | None = None,
                    material: str = "mohr_coulomb", safety: float = 0.5, scheme: Scheme | None = None,
                    precision: str = "float32") -> Scene:
    """Top view (2D, gravity along the shaft, out of the plane) of a cylindrical vessel of
    ``diameter`` [m], full of material, stirred by two flat opposed blades of thickness
    ``blade_thickness`` [m] on a shaft of diameter ``shaft`` [m], turning counter-clockwise
    at ``params.rpm``; ``gap`` [m] between the blade tips and the wall. Wall and blades have
    Coulomb friction ``params.mu``. The material starts stress-free; the blades compress it
    as they start."""
    _sizes(dx, 2, diameter=diameter, blade_thickness=blade_thickness)
    require(is_number(shaft) and 0 < shaft < diameter / 2, "shaft", shaft,
            f"0 < shaft < diameter / 2 = {diameter / 2:g} m")
    require(is_number(gap) and 0 <= gap < diameter / 2 - shaft / 2, "gap", gap,
            "0 <= gap < (diameter - shaft) / 2 [m]")
    R = 0.5 * diameter
    r = R + 2 * dx
    grid = Grid.box([-r, -r], [r, r], dx)
    centre = RigidMotion((0.0, 0.0))
    wall = MovingBody(Complement(Circle((0.0, 0.0), R)), centre, spin_with_rpm=False, moves_shape=False)
    half = (R - gap, 0.5 * blade_thickness)
    blades = RoundedBox((0.0, 0.0), half, 0.5 * blade_thickness)
    rotor_shape = Union((Circle((0.0, 0.0), 0.5 * shaft), blades))
    rotor = MovingBody(rotor_shape, centre)
    flow = GranularMechanics(bodies=(wall, rotor), gravity=(0.0, 0.0), material=material, safety=safety,
                        geostatic=False)
    region = Intersection((Circle((0.0, 0.0), R), Complement(rotor_shape)))
    initial = Region(region, split_axis=0, split_at=0.0)
    return Scene("two_blade_mixer", grid, flow, initial, ("mechanics", "convection"),
                 dt or _flow_dt(dx, safety),
                 _flow_scheme(scheme), up_axis=1, precision=precision)


MIXER_SPLITS = ("top_bottom", "left_right", "mixed", "random")


def bladed_mixer(diameter: float = 0.249, shaft: float = 0.032, blades: int = 2, blade_height: float = 0.04,
                 blade_thickness: float = 0.01, rake_deg: float = 0.0, bevel_deg: float = 90.0,
                 bottom_gap: float = 0.0, tip_gap: float = 0.005, fill_height: float = 0.04,
                 height: float | None = None, dx: float = 5e-3,
                 effects=("mechanics", "convection"), split: str = "top_bottom", dt: float | None = None,
                 material: str = "mohr_coulomb", safety: float = 0.5, hourglass: float = 0.05,
                 scheme: Scheme | None = None, precision: str = "float32", params=None,
                 seed: int = 0, remap_every: int = 1) -> Scene:
    """B3 / B4: a 3D cylindrical vessel (vertical axis z, gravity along -z) of inner ``diameter``
    [m] with a flat floor, filled to ``fill_height`` [m] at rest (at-rest stress), stirred by
    ``blades`` flat blades evenly spaced on a vertical shaft of diameter ``shaft`` [m]
    turning counter-clockwise about +z at ``params.rpm`` (1 rad/s = 9.549 rpm).

    Each blade (:class:`jaxgran.geometry.shapes.Blade`) is ``blade_height`` high and
    ``blade_thickness`` thick [m], reaches from the shaft to ``tip_gap`` [m] short of the wall
    and has its lowest point ``bottom_gap`` [m] above the floor; ``rake_deg`` tilts it about its
    radial axis (positive: the bottom edge leads and the leading face lifts material),
    ``bevel_deg`` < 90 cuts its leading bottom edge. The defaults are VALIDATION.md's B3 (249 mm
    vessel, 32 mm shaft, two blades 40 mm high and 10 mm thick, bed up to the blade top); B4's
    Mipro-like mixer is, e.g., ``diameter=0.15, blades=3, rake_deg=45, bevel_deg=45,
    fill_height=0.02`` (its blade height and bevel are not in VALIDATION.md). Floor, vessel
    wall and rotor hold the bed by contact with Coulomb friction ``params.mu``; the bodies are
    the floor, the wall and the rotor (shaft and blades), in that order, also in
    ``MechanicsState.torque`` (the rotor's is the shaft torque about +z). The floor is the
    grid's plane z = 0 (no empty cells below it: the remap's free-surface reconstruction would
    take them for a surface); ``height`` [m] (default twice the taller of the bed and the
    blades, plus 2 dx) is the grid's top, open. ``remap_every``: the flow's remap runs every
    this many steps (``GranularMechanics.remap_every``; the mixers' error against it is not
    measured, their default is every step).
    The remap's face velocities are held out of the rotor's cells (``MovingBody.face_contact``,
    :func:`jaxgran.mechanics.contact.face_contact`); a known defect remains at the blades'
    edges, where nodes take the SDF's bisector normal and keep a velocity into one face after
    node contact (~2 cm/s in a still bed, with plastic rates up to 5 1/s in the cells beside;
    ``tests/test_bladed_mixer.py``).
    ``split``: the colours, ``"top_bottom"`` (c = 1 in the lower half of the bed),
    ``"left_right"`` (c = 1 at x < 0), ``"mixed"`` (c = 1/2) or ``"random"`` (a well-mixed
    bidisperse bed, C7: c = 1/2 plus seeded noise, :class:`jaxgran.setup.initial.Region`; ``seed``
    draws it); with percolation ``conc[0]`` is the small species, which sinks."""
    _sizes(dx, 2, diameter=diameter, shaft=shaft, blade_height=blade_height,
           blade_thickness=blade_thickness, fill_height=fill_height)
    R = 0.5 * diameter
    require(isinstance(blades, int) and not isinstance(blades, bool) and 1 <= blades <= 8, "blades", blades,
            "an integer 1 to 8")
    require(shaft < diameter / 2, "shaft", shaft, f"0 < shaft < diameter / 2 = {R:g} m")
    require(is_number(tip_gap) and 0 <= tip_gap < R - shaft, "tip_gap", tip_gap,
            f"0 <= tip_gap < (diameter - 2 shaft) / 2 = {R - shaft:g} m (the blade outside the shaft)")
    require(is_number(bottom_gap) and bottom_gap >= 0, "bottom_gap", bottom_gap, "bottom_gap >= 0 [m]")
    require(is_number(rake_deg) and -90 < rake_deg < 90, "rake_deg", rake_deg, "-90 < rake_deg < 90 [deg]")
    require(split in MIXER_SPLITS, "split", split, f"one of {MIXER_SPLITS}")
    require(isinstance(effects, (tuple, list)), "effects", effects, "a tuple of effect names")
    root = 0.25 * shaft  # the blades start inside the shaft, so rotor is one solid
    half_length = 0.5 * (R - tip_gap - root)
    plate = Blade((0.0, 0.0, 0.0), half_length, 0.5 * blade_height, 0.5 * blade_thickness, 0.0,
                  rake_deg, bevel_deg, root)
    low = min(z for _, z in plate.section().vertices)
    top = bottom_gap - low + max(z for _, z in plate.section().vertices)
    if height is None:
        height = 2.0 * max(fill_height, top) + 2.0 * dx
    require(is_number(height) and height >= max(fill_height, top) + 2 * dx, "height", height,
            f"None or >= the top of the bed and blades + 2 dx = {max(fill_height, top) + 2 * dx:g} m")
    nz = math.ceil(height / dx - 1e-9)
    r = R + 2 * dx
    grid = Grid.box([-r, -r, 0.0], [r, r, nz * dx], dx)  # refuses 2^31 cells or more by dx
    axis = RigidMotion((0.0, 0.0, 0.0))
    far = 10.0 * (r + nz * dx)
    floor = MovingBody(Complement(Box((-far, -far, 0.0), (far, far, far))), axis, spin_with_rpm=False,
                       moves_shape=False)
    wall = MovingBody(Complement(Circle((0.0, 0.0), R)), axis, spin_with_rpm=False, moves_shape=False)
    centre = (0.0, 0.0, bottom_gap - low)
    arms = tuple(Blade(centre, half_length, 0.5 * blade_height, 0.5 * blade_thickness,
                       360.0 * k / blades, rake_deg, bevel_deg, root) for k in range(blades))
    rotor_shape = Union((Circle((0.0, 0.0), 0.5 * shaft),) + arms)
    rotor = MovingBody(rotor_shape, axis, face_contact=True)
    flow = GranularMechanics(bodies=(floor, wall, rotor), gravity=(0.0, 0.0, -9.81), material=material,
                             safety=safety, hourglass=hourglass, end_wall_axes=(2,), remap_every=remap_every)
    bed = Intersection((Circle((0.0, 0.0), R), Complement(rotor_shape),
                        Box((-far, -far, -far), (far, far, float(fill_height)))))
    initial = {"top_bottom": Region(bed, split_axis=2, split_at=0.5 * fill_height),
               "left_right": Region(bed, split_axis=0, split_at=0.0),
               "mixed": Region(bed, c0=0.5), "random": Region(bed, c0=0.5, seed=seed)}[split]
    return Scene("bladed_mixer", grid, flow, initial, tuple(effects), dt or _flow_dt(dx, safety, params),
                 _flow_scheme(scheme), up_axis=2, precision=precision)
