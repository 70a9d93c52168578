"""Robustness: the hard-case stability matrix of the drum scenes and the shear cell.

Shows: whether every hard case runs one revolution without NaN, with the bulk and species mass
conserved to 1e-5, 0 <= c <= 1, evf <= 1 + 1e-6 and finite gradients, or is refused up front
with a message naming the field and the allowed range. Three bases, one factor varied at a
time, plus a few combinations:

* flow: the flow-solver drum (``jg.scenes.drum``, D = 0.07 m, dx = 5 mm, effects flow +
  convection + diffusion, E = 1e5 Pa stiffness scaling with dt = 0.9 of its elastic limit,
  phi = 20 deg, mu = 0.3, 15 rpm, fill 40 %, chi = 0.1, float64); varied: phi in {1, 45, 89}
  deg, mu in {0, 1e-4, 1}, Froude 3 (277 rpm, centrifuging), fill in {5, 95} %, chi in
  {0, 1}, the coarsest (D / 12) and finest (2 mm, the scene's default) dx, float32; and the
  mu(I) material (Jop et al.'s glass beads) alone, in float32, at Froude 3, at 95 % fill with
  mu = 1, without rate dependence (mu_2 = mu_s) and with I_0 = 1e-3 at 2 mm; the presets'
  numerics (remap every 4 steps, the step at safety 0.9) in float32, with drum40's mu(I) at 95 %
  fill, and at Froude 3 (refused: 4 steps at the wall's speed pass Scheme.cfl). The gradient is
  d(final surface angle)/d(phi, mu, fill, rpm, chi) over 300 flow steps (mu(I): mu_s, mu_2 and
  I_0 in place of phi).
* transport: the prescribed rolling drum (``jg.scenes.prescribed_drum``, dx = 2 mm, effects
  diffusion + percolation + convection, dt = 0.01 s at 15 rpm and 15 / rpm times that
  otherwise, chi = 0.1, l_seg = 1e-4 m, float64); varied: chi in {0, 1}, l_seg = 5 mm,
  fill in {5, 95} %, Froude 3, the coarsest (D / 12) and finest (1 mm, as in C1) dx,
  float32, and Cahn-Hilliard (effects diffusion + cahn_hilliard + convection, b_seg = 0.03)
  with zeta in {0, 8}. The gradient is d(final mixing index)/d(chi, l_seg, b_seg, zeta,
  fill, rpm) over 20 steps.
* shear: the planar Couette cell (``jg.scenes.shear_cell``, H = 20 mm, periodic over 20 mm,
  dx = 2 mm, the bottom plate at 0.66 m/s, 1 kPa, flow + convection + diffusion, E = 1e5 Pa,
  phi = 25 deg, chi = 0.1, float64), its "revolution" one pass of the plate; varied: phi in
  {1, 89} deg, float32, a fast plate (5 m/s, 0.42 of the scaled P-wave speed), no confining
  pressure, mu(I) (alone, in float32, with the fast plate). The gradient is d(final mixing
  index)/d(phi, chi) over 300 flow steps (mu(I): chi, mu_s, mu_2, I_0).
* mixer: the 3D bladed mixer (``jg.scenes.bladed_mixer``, a 100 mm vessel, 16 mm shaft, two
  blades 20 mm high and 10 mm thick, bed 20 mm, dx = 5 mm, flow + convection + diffusion,
  E = 1e5 Pa, rho 1500, phi = 15 deg, psi = 0.1 deg, mu = 0.3, 30 rpm, chi = 0.1, colours
  top / bottom, float64), its revolution one turn of the blades; varied: fast blades (300 rpm,
  B4's top speed), phi in {1, 89} deg, B4's three raked (45 deg) and bevelled (45 deg) blades,
  a deep bed (45 mm over 20 mm blades) in float32, the presets' numerics (remap every 4 steps,
  safety 0.9). The gradient is d(final mixing
  index)/d(phi, mu, rpm, chi) over 300 flow steps.
* refusal: inputs just outside the model (phi = 90 deg, fill = 100 %, dx > D / 12, a shear
  cell of fewer than 8 cells across, a plate above half the scaled P-wave speed), which must
  be refused with a ParameterError before anything runs.

Full mode runs one revolution per case (at the case's own speed), quick mode a tenth of one.
``tests/test_hard_cases.py`` runs the same cases (a reduced set by default, all with ``-m hard``).

Run:  python experiments/robustness_matrix.py [--quick] [--out DIR] [--resume]
          [--case NAME [--case NAME ...] [--field-limiter superbee] [--precision float64]]
Writes DIR/robustness/result.json (one record per case) and the table: docs/robustness.md in
full mode, DIR/robustness/robustness.md in quick mode; DIR/robustness/records.jsonl gets each
case as it finishes (records.revision the jaxgran/ commit they ran at), and --resume keeps those
and runs the rest (after a killed run; the table names both commits when they differ). With
--case only the named cases run and their rows are printed (docs/robustness.md is left as it
is); --field-limiter then swaps the flow cases' remap limiter of stress, velocity and
concentrations, --precision the cases' precision (diagnostics).
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import time
import traceback
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import jax
import numpy as np
from common import log, plain, start

import jaxgran as jg
from jaxgran.core.scheme import LIMITERS
from jaxgran.fit.targets import surface_angle
from jaxgran.mechanics.lagrangian import stable_dt
from jaxgran.run.driver import setup
from jaxgran.run.step import stable_substeps

DIAMETER = 0.07  # [m]
RADIUS = 0.5 * DIAMETER
G = 9.81  # [m/s^2]
E_SCALED = 1e5  # stiffness scaling of the flow drum [Pa]
COARSEST = DIAMETER / 12  # the drum scenes' coarsest allowed dx [m]
FLOW_DX, FLOW_FINE = 5e-3, 2e-3  # [m]
TRANSPORT_DX, TRANSPORT_FINE = 2e-3, 1e-3  # [m]
TRANSPORT_DT, CH_DT = 0.01, 0.005  # [s] at 15 rpm (Cahn-Hilliard: within its sub-step cap at zeta = 8)
FLOW_EFFECTS = ("mechanics", "convection", "diffusion")
MIX_EFFECTS = ("diffusion", "percolation", "convection")
CH_EFFECTS = ("diffusion", "cahn_hilliard", "convection")
CAP_SHARE = 0.8  # a transport case's step is at most this share of its sub-step cap x its limit
SAVES = 10  # saves per run (one compiled chunk)
FLOW_GRAD_STEPS, TRANSPORT_GRAD_STEPS = 300, 20

MASS_TOL = 1e-5  # relative change of the bulk and species mass
EVF_TOL = 1e-6  # evf <= 1 + EVF_TOL
C_TOL = {"float64": 1e-12, "float32": 1e-6}  # round-off allowance: -C_TOL <= c, evf and c <= 1 + C_TOL
C_ULPS = 10  # and c may pass [0, 1] by C_ULPS eps / evf more: c = species / material, each exact
# to about eps of a cell, so the round-off of the ratio grows as a cell drains

FLOW_BASE = jg.Params(E=E_SCALED, phi=20.0, mu=0.3, rpm=15.0, fill=0.4, chi=0.1, d_p=2e-3)
TRANSPORT_BASE = jg.Params(chi=0.1, l_seg=1e-4, b_seg=0.03, zeta=1.0, fill=0.4, rpm=15.0, repose=29.0,
                           layer_depth=9.5e-3, d_p=2e-3)
SHEAR_BASE = jg.Params(E=E_SCALED, rho=930.0, phi=25.0, chi=0.1, d_p=2e-3)
SHEAR_DX, SHEAR_LENGTH, SHEAR_SPEED, SHEAR_FAST = 2e-3, 0.02, 0.66, 5.0  # [m], [m], [m/s], [m/s]
FLOW_GRAD_FIELDS = ("phi", "mu", "fill", "rpm", "chi")
SHEAR_GRAD_FIELDS = ("phi", "chi")
MIXER_BASE = jg.Params(E=E_SCALED, rho=1500.0, phi=15.0, psi=0.1, mu=0.3, rpm=30.0, chi=0.1, d_p=2e-3)
MIXER_SCENE = {"diameter": 0.1, "shaft": 0.016, "blade_height": 0.02, "blade_thickness": 0.01,
               "fill_height": 0.02, "dx": 5e-3}
MIXER_GRAD_FIELDS = ("phi", "mu", "rpm", "chi")
MU_I_GRAD_FIELDS = ("mu_s", "mu_2", "I_0")  # in place of phi with material "mu_i"
# the flow material fitted to drum40 by b1c_calibrate_mu_i.py (the calibration pipeline's)
_FIT_FILE = Path(__file__).resolve().parent / "mu_i_drum40.json"
DRUM40_FIT = {k: v for k, v in json.loads(_FIT_FILE.read_text()).items() if k in ("mu_s", "I_0")}
NONLOCAL_GRAD_FIELDS = MU_I_GRAD_FIELDS + ("A_nl",)  # and with material "nonlocal"
TRANSPORT_GRAD_FIELDS = ("chi", "l_seg", "b_seg", "zeta", "fill", "rpm")


MIXTURE = (("phi", 35.0), ("phi_l", 15.0), ("l_seg", 5e-4))  # the mixture_friction cases' Params
MIXTURE_EFFECTS = FLOW_EFFECTS + ("percolation",)
MIXTURE_SCENE = (("mixture_friction", True), ("split", "random"))
DRUM3D = (("length", 0.02),)  # the 3D drum cases: four 5 mm cells between the end walls
PRESET_STEP = (("remap_every", 4), ("safety", 0.9))  # the presets' (jaxgran.setup.presets) numerics


def froude_rpm(froude: float, radius: float = RADIUS) -> float:
    """Drum speed [rpm] of Froude number omega^2 R / g."""
    return math.sqrt(froude * G / radius) * 60.0 / (2.0 * math.pi)


FR3 = froude_rpm(3.0)
DOC = Path(__file__).resolve().parents[1] / "docs" / "robustness.md"


@dataclass(frozen=True)
class Case:
    """One hard case: ``kind`` "mechanics", "transport" or "shear" (its base), the Params changes
    from that base, the scene's own arguments ``scene_kw`` (the shear cell's wall_speed and
    pressure; the drum's mixture_friction, split and length), the mesh, the precision, the
    effects (None: the base's) and, for the refusal cases, ``expect = "refused"``. ``default``
    cases run in the default test suite."""

    name: str
    kind: str
    changes: tuple = ()
    dx: float | None = None
    precision: str = "float64"
    effects: tuple | None = None
    expect: str = "ok"
    default: bool = False
    note: str = ""
    material: str = "mohr_coulomb"
    scene_kw: tuple = ()

    @property
    def base(self) -> jg.Params:
        bases = {"mechanics": FLOW_BASE, "shear": SHEAR_BASE, "mixer": MIXER_BASE}
        return bases.get(self.kind, TRANSPORT_BASE)

    @property
    def flow(self) -> bool:
        """Whether the case runs the flow solver (mechanics, shear and mixer cases)."""
        return self.kind in ("mechanics", "shear", "mixer")

    def period(self, params: jg.Params) -> float:
        """The case's 'revolution' [s]: one turn of the drum at its own speed; for the shear cell,
        the time its plate takes to pass the periodic length once."""
        if self.kind == "shear":
            return SHEAR_LENGTH / abs(dict(self.scene_kw).get("wall_speed", SHEAR_SPEED))
        return 60.0 / abs(float(params.rpm))

    @property
    def varied(self) -> str:
        parts = [f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                 for k, v in self.changes + self.scene_kw]
        if self.dx is not None:
            parts.append(f"dx = {1e3 * self.dx:.3g} mm")
        if self.precision != "float64":
            parts.append(self.precision)
        if self.effects is not None:
            parts.append("+".join(self.effects))
        if self.material != "mohr_coulomb":
            parts.append(self.material)
        return ", ".join(parts) or "(base)"


def _flow(name, *changes, **kw):
    return Case(name, "mechanics", tuple(changes), **kw)


def _transport(name, *changes, **kw):
    return Case(name, "transport", tuple(changes), **kw)


def _shear(name, *changes, **kw):
    return Case(name, "shear", tuple(changes), **kw)


def _mixer(name, *changes, **kw):
    return Case(name, "mixer", tuple(changes), **kw)


CASES = (
    _flow("mechanics/base"),
    _flow("mechanics/phi=1", ("phi", 1.0)),
    _flow("mechanics/phi=45", ("phi", 45.0)),
    _flow("mechanics/phi=89", ("phi", 89.0)),
    _flow("mechanics/mu=0", ("mu", 0.0)),
    _flow("mechanics/mu=1e-4", ("mu", 1e-4)),
    _flow("mechanics/mu=1", ("mu", 1.0)),
    _flow("mechanics/Fr=3", ("rpm", FR3), note="centrifuging regime (omega^2 R / g = 3)"),
    _flow("mechanics/fill=5%", ("fill", 0.05)),
    _flow("mechanics/fill=95%", ("fill", 0.95)),
    _flow("mechanics/chi=0", ("chi", 0.0)),
    _flow("mechanics/chi=1", ("chi", 1.0)),
    _flow("mechanics/dx=coarsest", dx=COARSEST),
    _flow("mechanics/dx=finest", dx=FLOW_FINE),
    _flow("mechanics/float32", precision="float32"),
    _flow("mechanics/Fr=3+phi=45", ("rpm", FR3), ("phi", 45.0)),
    _flow("mechanics/fill=95%+mu=1", ("fill", 0.95), ("mu", 1.0)),
    _flow("mechanics/Fr=3+fill=95%+mu=1", ("rpm", FR3), ("fill", 0.95), ("mu", 1.0)),
    _flow("mechanics/phi=89+float32", ("phi", 89.0), precision="float32"),
    _flow("mechanics/fill=5%+dx=coarsest", ("fill", 0.05), dx=COARSEST),
    _flow("mechanics/mu_i", material="mu_i", note="mu(I), the glass beads of Jop et al. (2006)"),
    _flow("mechanics/mu_i+float32", material="mu_i", precision="float32"),
    _flow("mechanics/mu_i+Fr=3", ("rpm", FR3), material="mu_i"),
    _flow("mechanics/mu_i+fill=95%+mu=1", ("fill", 0.95), ("mu", 1.0), material="mu_i"),
    _flow("mechanics/mu_i mu_2=mu_s", ("mu_2", 0.382), material="mu_i",
          note="no rate dependence (Drucker-Prager at mu_s)"),
    _flow("mechanics/mu_i I_0=1e-3+dx=finest", ("I_0", 1e-3), dx=FLOW_FINE, material="mu_i",
          note="friction near mu_2 at any flow"),
    _flow("mechanics/mu_i drum40 fit+dx=finest", *DRUM40_FIT.items(), dx=FLOW_FINE, material="mu_i",
          note="the material fitted to drum40 (mu_i_drum40.json)"),
    _flow("mechanics/mu_i drum40 fit+float32+fill=95%", *DRUM40_FIT.items(), ("fill", 0.95), material="mu_i",
          precision="float32"),
    _flow("mechanics/mixture phi 35/15", *MIXTURE, effects=MIXTURE_EFFECTS, scene_kw=MIXTURE_SCENE,
          note="bidisperse friction phi = c_s 35 + (1 - c_s) 15 deg, percolating (VALIDATION C6)"),
    _flow("mechanics/mixture phi 35/15+float32", *MIXTURE, effects=MIXTURE_EFFECTS, scene_kw=MIXTURE_SCENE,
          precision="float32"),
    _flow("mechanics/3D drum mu_end=0.6", ("mu_end", 0.6), scene_kw=DRUM3D,
          note="3D drum, length 20 mm between end walls of friction mu_end"),
    _flow("mechanics/3D drum+float32+fill=95%", ("mu_end", 0.6), ("fill", 0.95), scene_kw=DRUM3D,
          precision="float32"),
    _flow("mechanics/presets' step", scene_kw=PRESET_STEP, precision="float32",
          note="the presets' remap every 4 steps and step 0.81 dx / c_p (safety 0.9)"),
    _flow("mechanics/presets' step+mu_i drum40 fit+fill=95%", *DRUM40_FIT.items(), ("fill", 0.95),
          scene_kw=PRESET_STEP, material="mu_i", precision="float32"),
    _flow("mechanics/presets' step+Fr=3", ("rpm", FR3), scene_kw=PRESET_STEP, precision="float32",
          expect="refused", note="4 steps at the wall's 1 m/s pass Scheme.cfl of a cell"),
    _flow("mechanics/nonlocal", material="nonlocal", note="nonlocal fluidity, A = 0.48 (Henann & Kamrin)"),
    _flow("mechanics/nonlocal+float32", material="nonlocal", precision="float32"),
    _flow("mechanics/nonlocal+Fr=3+fill=95%", ("rpm", FR3), ("fill", 0.95), material="nonlocal"),
    _flow("mechanics/nonlocal A=5+dx=finest", ("A_nl", 5.0), dx=FLOW_FINE, material="nonlocal",
          note="cooperativity length 10 grains: fluidity spread over the bed"),
    _transport("transport/base"),
    _transport("transport/chi=0", ("chi", 0.0)),
    _transport("transport/chi=1", ("chi", 1.0)),
    _transport("transport/l_seg=5mm", ("l_seg", 5e-3)),
    _transport("transport/fill=5%", ("fill", 0.05)),
    _transport("transport/fill=95%", ("fill", 0.95)),
    _transport("transport/Fr=3", ("rpm", FR3),
               note="the prescribed rolling-layer kinematics at a centrifuging speed"),
    _transport("transport/dx=coarsest", dx=COARSEST),
    _transport("transport/dx=finest", dx=TRANSPORT_FINE),
    _transport("transport/float32", precision="float32"),
    _transport("transport/CH zeta=0", ("zeta", 0.0), effects=CH_EFFECTS),
    _transport("transport/CH zeta=8", ("zeta", 8.0), effects=CH_EFFECTS),
    _transport("transport/l_seg=5mm+chi=1+float32", ("l_seg", 5e-3), ("chi", 1.0), precision="float32"),
    _transport("transport/fill=95%+l_seg=5mm", ("fill", 0.95), ("l_seg", 5e-3)),
    _transport("transport/CH zeta=8+fill=95%", ("zeta", 8.0), ("fill", 0.95), effects=CH_EFFECTS),
    _transport("transport/fill=5%+dx=coarsest", ("fill", 0.05), dx=COARSEST, default=True),
    _transport("transport/chi=1+l_seg=5mm+dx=coarsest", ("chi", 1.0), ("l_seg", 5e-3), dx=COARSEST,
               default=True),
    _shear("shear/base"),
    _shear("shear/phi=1", ("phi", 1.0)),
    _shear("shear/phi=89", ("phi", 89.0)),
    _shear("shear/float32", precision="float32"),
    _shear("shear/fast plate", scene_kw=(("wall_speed", SHEAR_FAST),),
           note="the plate at 0.42 of the P-wave speed of the scaled stiffness"),
    _shear("shear/pressure=0", scene_kw=(("pressure", 0.0),), note="gravity alone holds the layer"),
    _shear("shear/phi=89+float32", ("phi", 89.0), precision="float32"),
    _shear("shear/mu_i", material="mu_i"),
    _shear("shear/mu_i+float32", material="mu_i", precision="float32"),
    _shear("shear/mu_i+fast plate", material="mu_i", scene_kw=(("wall_speed", SHEAR_FAST),)),
    _mixer("mixer/base", note="3D vessel, two blades (VALIDATION B3 at a third of its size)"),
    _mixer("mixer/fast blades", ("rpm", 300.0), note="300 rpm: tip speed 1.4 m/s (B4's top speed)"),
    _mixer("mixer/phi=1", ("phi", 1.0)),
    _mixer("mixer/phi=89", ("phi", 89.0)),
    _mixer("mixer/B4 blades", scene_kw=(("blades", 3), ("rake_deg", 45.0), ("bevel_deg", 45.0)),
           note="three raked, bevelled blades"),
    _mixer("mixer/remap every 4+safety 0.9", scene_kw=PRESET_STEP,
           note="the presets' remap interval and step on the mixer"),
    _mixer("mixer/deep bed+float32", scene_kw=(("fill_height", 0.045), ("height", 0.055)),
           precision="float32",
           note="the bed 2.25 blade heights deep, 82 % of the grid's height"),
    _flow("refusal/phi=90", ("phi", 90.0), expect="refused", default=True),
    _flow("refusal/fill=100%", ("fill", 1.0), expect="refused", default=True),
    _transport("refusal/dx>D/12", dx=DIAMETER / 11, expect="refused", default=True),
    _shear("refusal/shear dx>H/8", dx=0.02 / 7, expect="refused"),
    _shear("refusal/shear plate 10 m/s", scene_kw=(("wall_speed", 10.0),), expect="refused",
           note="above half the P-wave speed of the scaled stiffness (6.0 m/s)"),
)


def step_caps(scene, params) -> dict:
    """Per transport effect of ``scene``, the largest step [s] it allows at t = 0:
    ``CAP_SHARE`` x the scheme's sub-step cap x its sub-step limit (the prescribed shear rate
    is steady and c starts at 0 / 1, so the limits at t = 0 hold for the run)."""
    kin, state = setup(scene, params)
    n = scene.scheme.max_substeps
    return {e: CAP_SHARE * n * float(h) for e, h in stable_substeps(scene, state, params, kin).items()}


def scene_of(case: Case, params: jg.Params):
    """The case's scene (ParameterError for a refused mesh)."""
    if case.kind == "shear":
        dx = case.dx or SHEAR_DX
        dt = 0.9 * float(stable_dt(E_SCALED, 0.3, 930.0, dx, 0.5))
        return jg.scenes.shear_cell(length=SHEAR_LENGTH, dx=dx, effects=case.effects or FLOW_EFFECTS, dt=dt,
                                    precision=case.precision, material=case.material,
                                    **{"wall_speed": SHEAR_SPEED, **dict(case.scene_kw)})
    if case.kind == "mixer":
        kw = {**MIXER_SCENE, **dict(case.scene_kw)}
        dt = 0.9 * float(stable_dt(E_SCALED, 0.3, float(params.rho), kw["dx"], kw.get("safety", 0.5)))
        return jg.scenes.bladed_mixer(effects=case.effects or FLOW_EFFECTS, dt=dt, precision=case.precision,
                                      material=case.material, **kw)
    if case.kind == "mechanics":
        dx = case.dx or FLOW_DX
        dt = 0.9 * float(stable_dt(E_SCALED, 0.3, 930.0, dx, dict(case.scene_kw).get("safety", 0.5)))
        return jg.scenes.drum(diameter=DIAMETER, dx=dx, effects=case.effects or FLOW_EFFECTS, dt=dt,
                              precision=case.precision, material=case.material, **dict(case.scene_kw))
    effects = case.effects or MIX_EFFECTS
    dt = (CH_DT if "cahn_hilliard" in effects else TRANSPORT_DT) * min(1.0, 15.0 / max(abs(float(params.rpm)),
                                                                                         1e-12))
    scene = jg.scenes.prescribed_drum(diameter=DIAMETER, dx=case.dx or TRANSPORT_DX, effects=effects, dt=dt,
                                      precision=case.precision)
    # the step the driver would ask for: every operator within its sub-step cap
    limit = min(step_caps(scene, params).values())
    if dt > limit:
        scale = 10.0 ** math.floor(math.log10(limit))
        scene = dataclasses.replace(scene, dt=math.floor(limit / scale) * scale)
    return scene


@partial(jax.jit, static_argnames=("scene", "t_end", "save_every", "names"))
def _flow_gradient(scene, params, t_end, save_every, names):
    def angle(x):
        traj = jg.simulate_pure(scene, params.replace(**x), t_end, save_every)
        return surface_angle(traj)[-1]

    return jax.grad(angle)({k: getattr(params, k) for k in names})


@partial(jax.jit, static_argnames=("scene", "t_end", "save_every", "names"))
def _mixing_gradient(scene, params, t_end, save_every, names):
    def mixing(x):
        traj = jg.simulate_pure(scene, params.replace(**x), t_end, save_every)
        return jg.metrics.mixing_index(traj)[-1]

    return jax.grad(mixing)({k: getattr(params, k) for k in names})


def gradient(case: Case, scene, params) -> dict:
    """Gradients of the case's observable over a short run, field -> float."""
    steps = FLOW_GRAD_STEPS if case.flow else TRANSPORT_GRAD_STEPS
    t_end = steps * scene.dt
    fn, names = {"mechanics": (_flow_gradient, FLOW_GRAD_FIELDS),
                 "shear": (_mixing_gradient, SHEAR_GRAD_FIELDS),
                 "mixer": (_mixing_gradient, MIXER_GRAD_FIELDS),
                 "transport": (_mixing_gradient, TRANSPORT_GRAD_FIELDS)}[case.kind]
    if case.material in ("mu_i", "nonlocal"):
        extra = MU_I_GRAD_FIELDS if case.material == "mu_i" else NONLOCAL_GRAD_FIELDS
        names = tuple(n for n in names if n != "phi") + extra
    if dict(case.scene_kw).get("mixture_friction"):
        names = names + ("phi_l",)
    if scene.grid.dim == 3 and case.kind == "mechanics":  # the surface angle is 2D: the 3D drum's M
        fn, names = _mixing_gradient, names + ("mu_end",)
    g = fn(scene, params, t_end, t_end / 2, names)
    return {k: float(v) for k, v in g.items()}


@dataclass
class Record:
    """What one case gave (floats are None where the run gave nothing)."""

    name: str
    kind: str
    varied: str
    expect: str
    outcome: str = "?"
    message: str = ""
    dt: float | None = None
    t_end: float | None = None
    steps: int | None = None
    mass_error: float | None = None
    species_error: float | None = None
    c_min: float | None = None
    c_max: float | None = None
    evf_min: float | None = None
    evf_max: float | None = None
    nan: bool | None = None
    grad_finite: bool | None = None
    grad: dict = field(default_factory=dict)
    violations: list = field(default_factory=list)
    wall_s: float = 0.0
    grad_s: float = 0.0
    note: str = ""

    @property
    def passed(self) -> bool:
        return self.outcome == self.expect


def _first_violation(name, bad, t, value=None, evf=None):
    """Where a per-save mask ``bad`` (saves, *cells) first holds: the save time, the cell index,
    the value and evf there, and how many entries break it over the run."""
    k = int(np.argmax(bad.reshape(len(bad), -1).any(1)))
    where = tuple(np.argwhere(bad[k])[0].tolist())
    text = f"{name}: first at t = {float(t[k]):.4g} s, cell {list(where)}"
    if value is not None:
        text += f", value {value[k][where]:.12g}"
    if evf is not None:
        text += f", evf {evf[k][where]:.3g}"
    return text + f" ({int(bad.sum())} cell-saves in all)"


def measure(rec: Record, traj, flow: bool, precision: str) -> None:
    """Fill ``rec`` from a trajectory and list the criteria it breaks."""
    t, evf, c = np.asarray(traj.t), np.asarray(traj.evf, float), np.asarray(traj.conc, float)
    amount = np.asarray(traj.mechanics.m, float) if flow else evf  # the conserved material amount
    mass = amount.reshape(len(amount), -1).sum(1)
    species = (amount.reshape(len(c), 1, -1) * c.reshape(len(c), c.shape[1], -1)).sum(-1)
    mass_err = np.abs(mass / mass[0] - 1)
    species_err = np.abs(species / species[0] - 1).max(1)
    rec.mass_error, rec.species_error = float(mass_err.max()), float(species_err.max())
    fields = {"evf": evf, "conc": c}
    if flow:
        fields.update(vel=np.asarray(traj.mechanics.vel), stress=np.asarray(traj.mechanics.stress), m=amount)
    rec.nan = not all(np.isfinite(f).all() for f in fields.values())
    rec.c_min, rec.c_max = float(np.nanmin(c)), float(np.nanmax(c))
    rec.evf_min, rec.evf_max = float(np.nanmin(evf)), float(np.nanmax(evf))
    tol = C_TOL[precision]
    v = rec.violations
    for label, f in fields.items():
        if not np.isfinite(f).all():
            v.append(_first_violation(f"non-finite {label}", ~np.isfinite(f), t))
    if not rec.mass_error <= MASS_TOL:
        v.append(f"mass error {rec.mass_error:.3g} > {MASS_TOL:g}: first at t = "
                 f"{t[int(np.argmax(mass_err > MASS_TOL))]:.4g} s")
    if not rec.species_error <= MASS_TOL:
        v.append(f"species mass error {rec.species_error:.3g} > {MASS_TOL:g}: first at t = "
                 f"{t[int(np.argmax(species_err > MASS_TOL))]:.4g} s")
    eps = float(np.finfo(precision).eps)
    allowed = tol + C_ULPS * eps / np.maximum(evf, eps)[:, None]  # per cell and save
    out = ((c < -allowed) | (c > 1 + allowed)).any(1)
    if out.any():
        v.append(_first_violation(f"c outside [0, 1] (min {rec.c_min:.3g}, max - 1 = {rec.c_max - 1:.2g})",
                                  out, t, c[:, 0], evf))
    if not (rec.evf_min >= -tol and rec.evf_max <= 1 + EVF_TOL):
        out = (evf < -tol) | (evf > 1 + EVF_TOL)
        v.append(_first_violation(f"evf outside [0, 1 + {EVF_TOL:g}]", out, t, evf))


def run_case(case: Case, fraction: float = 1.0, with_gradient: bool = True,
             field_limiter: str | None = None) -> Record:
    """Run ``case`` for ``fraction`` of a revolution (at its own speed) and check the criteria:
    outcome "ok" (all hold), "refused" (a ParameterError before the run: the model or the
    scene does not take these inputs) or "failed" (a criterion broken, an instability or any
    other exception). ``field_limiter``: for the flow cases, the remap limiter of stress,
    velocity and concentrations in place of the scene's (a diagnostic, not the matrix's)."""
    rec = Record(case.name, case.kind, case.varied, case.expect, note=case.note)
    t0 = time.perf_counter()
    try:
        params = case.base.replace(**dict(case.changes))
        scene = scene_of(case, params)
        if field_limiter is not None and case.kind != "transport":
            scene = dataclasses.replace(scene, motion=dataclasses.replace(scene.motion,
                                                                          field_limiter=field_limiter))
        rec.t_end, rec.dt = fraction * case.period(params), scene.dt
        n_steps = math.ceil(rec.t_end / SAVES / scene.dt - 1e-9) * SAVES
        rec.steps = n_steps
        traj = jg.simulate(scene, params, rec.t_end, rec.t_end / SAVES, chunk_saves=SAVES, progress=False)
    except jg.ParameterError as e:
        rec.outcome, rec.message = "refused", str(e)
        rec.wall_s = time.perf_counter() - t0
        return rec
    except jg.InstabilityError as e:
        rec.outcome, rec.message, rec.nan = "failed", f"InstabilityError: {e}", True
        rec.violations.append(f"instability at step {e.step} (t = {e.time:.4g} s), field '{e.field}'")
        rec.wall_s = time.perf_counter() - t0
        return rec
    except Exception as e:  # an unhelpful raw exception is a failure of its own
        rec.outcome, rec.message = "failed", f"raw {type(e).__name__}: {e}"
        rec.violations.append(traceback.format_exc(limit=3))
        rec.wall_s = time.perf_counter() - t0
        return rec
    measure(rec, traj, case.flow, case.precision)
    rec.wall_s = time.perf_counter() - t0
    if with_gradient:
        t1 = time.perf_counter()
        try:
            rec.grad = gradient(case, scene, params)
            bad = [k for k, g in rec.grad.items() if not math.isfinite(g)]
            rec.grad_finite = not bad
            if bad:
                rec.violations.append(f"non-finite gradient wrt {', '.join(bad)}")
        except Exception as e:
            rec.grad_finite = False
            rec.violations.append(f"gradient raised {type(e).__name__}: {e}")
        rec.grad_s = time.perf_counter() - t1
    rec.outcome = "failed" if rec.violations else "ok"
    rec.message = "; ".join(rec.violations)
    return rec


def _num(x, fmt):
    return "-" if x is None else "0" if x == 0 else format(x, fmt)


def _flag(x):
    return "-" if x is None else ("yes" if x else "no")


def table(records: list[Record]) -> str:
    """The results as a Markdown table."""
    head = ("| case | varied | outcome | mass err | species err | c min | c max - 1 | evf max - 1 | NaN | "
            "grad finite | wall [s] |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in records:
        outcome = r.outcome if r.passed else f"**{r.outcome}** (expected {r.expect})"
        c1 = None if r.c_max is None else r.c_max - 1
        e1 = None if r.evf_max is None else r.evf_max - 1
        lines.append(
            f"| {r.name} | {r.varied} | {outcome} | {_num(r.mass_error, '.1e')} | "
            f"{_num(r.species_error, '.1e')} | {_num(r.c_min, '.2g')} | {_num(c1, '.1e')} | "
            f"{_num(e1, '.1e')} | {_flag(r.nan)} | {_flag(r.grad_finite)} | {r.wall_s + r.grad_s:.1f} |")
    return "\n".join(lines)


# Diagnoses of the failure modes met so far, each printed where a failing case shows its symptom
# (made by hand with jax_debug_nans and per-step VJPs; see the experiment's report).
DIAGNOSES = (
    ("contact-sqrt", lambda r: r.kind == "mechanics" and _bad_grads(r) == ["rpm"],
     "d/d(rpm) is NaN: `contact.apply_contact` takes `vt = sqrt(sum(rel_t**2))` without a safe "
     "square root; at a node whose velocity relative to the wall is exactly zero (the node on the "
     "drum axis when it is empty: wall velocity omega r = 0, velocity 0) reverse mode gives "
     "0 * inf = NaN in the cotangent of the wall velocity, hence of rpm. The material velocity "
     "there is masked by the Lagrangian step's `where`, so d/d(phi, mu, fill) stay finite, and "
     "where the axis node holds material (fill 95 %) d/d(rpm) is finite too."),
    ("remap-mass", lambda r: r.kind == "mechanics" and {"phi", "mu"} <= set(_bad_grads(r)),
     "Every gradient is NaN: `eulerian.remap_step` divides `mom_ / jnp.where(mass_ > 0, mass_, 1.0)` "
     "between its directional sweeps; near the free surface the intermediate nodal mass is positive "
     "but exponentially small (down to 1e-155 at step 64 of the 2 mm float64 drum; in float32 "
     "already at step 2), so the reverse-mode term -mom / mass^2 overflows (mass^2 underflows to "
     "0) and the NaN reaches the cotangents of vel and m, hence every parameter (jax_debug_nans "
     "points at that line). The forward run is unaffected: the final velocity uses a 1e-12 "
     "relative threshold."),
    ("ch-bounds",
     lambda r: "cahn_hilliard" in r.varied and r.c_min is not None and (r.c_min < 0 or r.c_max > 1),
     "c leaves [0, 1] under Cahn-Hilliard: the fourth-order explicit update has no maximum "
     "principle, and psi' is evaluated at c clamped to [1e-3, 1 - 1e-3], which cuts off the "
     "logarithmic barrier that keeps c inside (0, 1); the gradient-energy term -kappa lap(c) "
     "(kappa = zeta d_p^2) overshoots at the sharp initial colour interface, and nothing brings "
     "c back."),
    ("float32-c",
     lambda r: "float32" in r.varied and "cahn_hilliard" not in r.varied
     and any(x.startswith("c outside") for x in r.violations),
     "c passes [0, 1] by more than the round-off of c = (species volume) / (material) in float32 "
     f"({C_ULPS} eps / evf): a transport sweep that is not bounded."),
    ("float32-mass",
     lambda r: "float32" in r.varied and r.species_error is not None and r.species_error > MASS_TOL,
     "Species mass drifts in float32 (the bulk mass m does not): the remap sweep "
     "(`transport.advection.sweep`) and the transport update (`transport.diffusion._update_conc`) "
     "recompute c = (species volume) / evf only where evf exceeds 1e3 sqrt(smallest normal) "
     "(1e-16 in float32) and keep the old c elsewhere, so a drift here means float32 round-off "
     "of the species volume in nearly drained cells (at the earlier threshold 1e3 eps = 1.2e-4 "
     "the float32 drum drifted by 3e-4 per revolution)."))


def _bad_grads(r: Record) -> list:
    return sorted(k for k, g in r.grad.items() if g is None or not math.isfinite(g))


def diagnosis(r: Record) -> list:
    """The ids of the diagnoses whose symptom a failing record shows."""
    return [key for key, hit, _ in DIAGNOSES if not r.passed and hit(r)]


def revision() -> str:
    """The last commit that changed jaxgran/ (with '+' when it has changes not committed)."""
    root = Path(__file__).resolve().parents[1]
    try:
        run = partial(subprocess.run, cwd=root, capture_output=True, text=True, timeout=10)
        head = run(["git", "log", "-1", "--format=%h", "--", "jaxgran"]).stdout.strip()
        dirty = run(["git", "status", "--porcelain", "--", "jaxgran"]).stdout.strip()
        return (head or "unknown") + ("+" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def document(records: list[Record], quick: bool, wall_s: float, rev: str) -> str:
    """docs/robustness.md: the cases, the criteria, the command, the table and the failures;
    ``rev``: the jaxgran/ revision the cases ran at (:func:`revision`)."""
    n_ok = sum(r.passed for r in records)
    ch_case = next(c for c in CASES if c.name == "transport/CH zeta=8")
    ch_params = ch_case.base.replace(**dict(ch_case.changes))
    ch_scene = scene_of(ch_case, ch_params)
    ch_cap, max_sub = step_caps(ch_scene, ch_params)["cahn_hilliard"], ch_scene.scheme.max_substeps
    mode = "quick mode, a tenth of a revolution per case" if quick else "full mode, one revolution per case"
    out = [
        "# Robustness: the hard-case matrix",
        "",
        f"Generated by `python experiments/robustness_matrix.py` ({mode}; {wall_s / 60:.0f} min on two "
        f"shared CPU cores, most of it compiling; jaxgran at commit {rev}); do not edit by hand. "
        "It also writes "
        "`out/robustness/result.json` (one record per case). The same cases are the tests of "
        "`tests/test_hard_cases.py`: a reduced set in the default suite, the whole matrix with "
        "`python -m pytest -q -m hard`.",
        "",
        "## Cases",
        "",
        "Four bases, one factor varied at a time, plus a few combinations:",
        "",
        f"* **flow**: the flow-solver drum `jg.scenes.drum` (D = 70 mm, dx = {1e3 * FLOW_DX:g} mm, "
        "effects flow + convection + diffusion), stiffness scaling E = 1e5 Pa with dt = 0.9 of its "
        "elastic limit, phi = 20 deg, mu = 0.3, 15 rpm, fill 40 %, chi = 0.1, float64. Froude 3 "
        f"(omega^2 R / g) is {FR3:.1f} rpm, the centrifuging regime: a valid case for the flow "
        "solver, which has no rolling-regime assumption. The coarsest dx is the scene's limit "
        f"D / 12 = {1e3 * COARSEST:.2f} mm, the finest {1e3 * FLOW_FINE:g} mm (the scene's default). "
        "The mu(I) cases use the material `mu_i` with the Params defaults (Jop et al. 2006, "
        "glass beads) and take the gradient in mu_s, mu_2 and I_0 in place of phi; the nonlocal "
        "cases (material `nonlocal`, A_nl = 0.48 unless said) also in A_nl.",
        f"* **transport**: the prescribed rolling drum `jg.scenes.prescribed_drum` (dx = "
        f"{1e3 * TRANSPORT_DX:g} mm, effects diffusion + percolation + convection, dt = "
        f"{TRANSPORT_DT:g} s at 15 rpm and 15 / rpm times that above, chi = 0.1, l_seg = 0.1 mm, "
        "float64); the CH cases use diffusion + cahn_hilliard + convection with b_seg = 0.03 and "
        f"dt = {CH_DT:g} s (zeta = 8 allows under {ch_cap:.2g} s: {CAP_SHARE:g} x {max_sub} sub-steps of its "
        "limit at t = 0; a case's step is cut to that where it is larger). The coarsest dx is "
        f"D / 12, the finest {1e3 * TRANSPORT_FINE:g} mm (the finest mesh of experiment C1). The "
        "prescribed kinematics are those of the rolling regime: at Froude 3 the case checks the "
        "numerics only (a real drum centrifuges there; `RollingDrum` does not refuse the speed).",
        f"* **shear**: the planar Couette cell `jg.scenes.shear_cell` (H = 20 mm, periodic over "
        f"{1e3 * SHEAR_LENGTH:g} mm, dx = {1e3 * SHEAR_DX:g} mm, rough plates, the bottom one at "
        f"{SHEAR_SPEED:g} m/s, 1 kPa confining pressure, effects flow + convection + diffusion, "
        "E = 1e5 Pa with dt = 0.9 of its elastic limit, phi = 25 deg, chi = 0.1, float64); its "
        "'revolution' is one pass of the plate over the periodic length; the fast plate moves at "
        f"{SHEAR_FAST:g} m/s, 0.42 of the scaled stiffness's P-wave speed (a plate above half of it "
        "is refused).",
        "* **mixer**: the 3D bladed mixer `jg.scenes.bladed_mixer` (a vessel of "
        f"{1e3 * MIXER_SCENE['diameter']:g} mm, shaft {1e3 * MIXER_SCENE['shaft']:g} mm, two flat blades "
        f"{1e3 * MIXER_SCENE['blade_height']:g} mm high and {1e3 * MIXER_SCENE['blade_thickness']:g} mm "
        f"thick, bed {1e3 * MIXER_SCENE['fill_height']:g} mm, dx = {1e3 * MIXER_SCENE['dx']:g} mm, effects "
        "flow + convection + diffusion, E = 1e5 Pa with dt = 0.9 of its elastic limit, rho = 1500 "
        "kg/m^3, phi = 15 deg, psi = 0.1 deg, mu = 0.3, 30 rpm, chi = 0.1, colours top / bottom, "
        "float64); its revolution is one turn of the blades; B4 blades: three, raked 45 deg, "
        "bevelled 45 deg.",
        "* **refusal**: inputs just outside what the model takes; they must be refused before "
        "anything runs.",
        "",
        "## Criteria",
        "",
        f"A case is **ok** when its run of one revolution at its own speed, saved {SAVES} times, has:",
        "",
        "* no NaN or Inf in evf and c (and, in flow scenes, the velocity, the stress and the mass "
        "fraction m), and no `jg.InstabilityError`;",
        "* the bulk mass (the sum of `mechanics.m` in mechanics scenes, of evf in transport scenes) and the "
        f"species mass (the sum of m c, or evf c) conserved to a relative {MASS_TOL:g};",
        f"* 0 <= c <= 1 and evf >= 0 in every cell and save, with a round-off allowance of "
        f"{C_TOL['float64']:g} in float64 and {C_TOL['float32']:g} in float32, and for c {C_ULPS} eps / evf "
        "more (c is the ratio of two amounts each exact to about eps of a cell, so its round-off "
        "grows as a cell drains: the float32 drum at phi = 89 deg passes 1 by 3.6e-6 in a cell "
        "holding 0.35 % material, within 10 eps / evf = 3.4e-4);",
        f"* evf <= 1 + {EVF_TOL:g};",
        "* finite gradients (reverse mode, `jax.grad` of `simulate_pure`) over a short run: flow, "
        f"d(final surface angle)/d({', '.join(FLOW_GRAD_FIELDS)}) over {FLOW_GRAD_STEPS} steps; "
        f"transport, d(final mixing index)/d({', '.join(TRANSPORT_GRAD_FIELDS)}) over "
        f"{TRANSPORT_GRAD_STEPS} steps; shear, d(final mixing index)/d({', '.join(SHEAR_GRAD_FIELDS)}) "
        f"over {FLOW_GRAD_STEPS} steps (mu(I): chi, mu_s, mu_2, I_0); mixer, d(final mixing "
        f"index)/d({', '.join(MIXER_GRAD_FIELDS)}) over {FLOW_GRAD_STEPS} steps; the 3D drum, "
        "d(final mixing index) in the flow fields and mu_end.",
        "",
        "**refused** means a `jg.ParameterError` before the run, whose message names the field and "
        "the allowed range; **failed** means a criterion broken, an instability or any other "
        "exception (listed below with the diagnosis). The wall time includes compilation (shared "
        "between the cases of one scene and step plan) and the gradient.",
        "",
        f"## Results: {n_ok} of {len(records)} cases as expected",
        "",
        table(records),
        "",
    ]
    failed = [r for r in records if not r.passed]
    if failed:
        out += ["## Failures", "", "Each with the first symptom (time, cell) and the diagnosis below.", ""]
        for r in failed:
            keys = diagnosis(r)
            out.append(f"* **{r.name}**: {r.message}" + (f" [{', '.join(keys)}]" if keys else ""))
        out.append("")
        used = [(key, text) for key, _, text in DIAGNOSES if any(key in diagnosis(r) for r in failed)]
        if used:
            out += ["### Diagnoses", ""]
            out += [f"* **{key}**: {text}" for key, text in used]
            out.append("")
    notes = [r for r in records if r.passed and (r.outcome == "refused" or r.note)]
    if notes:
        out += ["## Refusals and notes", ""]
        out += [f"* **{r.name}** ({r.outcome}): " + "; ".join(x for x in (r.message, r.note) if x)
                for r in notes]
        out.append("")
    return "\n".join(out)


def options(parser):
    parser.add_argument("--case", action="append", metavar="NAME",
                        help="run only this case (repeatable): prints its row, leaves docs/robustness.md")
    parser.add_argument("--field-limiter", choices=LIMITERS, default=None,
                        help="with --case: the flow cases' remap limiter of stress, velocity and "
                             "concentrations (default: the scene's, van Leer)")
    parser.add_argument("--precision", choices=("float32", "float64"), default=None,
                        help="with --case: run the cases in this precision instead of their own")
    parser.add_argument("--resume", action="store_true",
                        help="keep the cases already in OUT/robustness/records.jsonl (a killed run's) "
                             "and run the rest")


def run_only(exp, names, field_limiter, precision=None):
    """The rows of the named cases, printed (a diagnostic run; ``precision`` replaces theirs)."""
    known = {c.name: c for c in CASES}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"unknown case(s) {unknown}; the cases are: {sorted(known)}")
    cases = [known[n] for n in names]
    if precision is not None:
        cases = [dataclasses.replace(c, precision=precision) for c in cases]
    records = [run_case(c, 0.1 if exp.quick else 1.0, field_limiter=field_limiter) for c in cases]
    print(table(records))
    for r in records:
        c_over = None if r.c_max is None else r.c_max - 1
        species = "-" if r.species_error is None else f"{r.species_error:.2g}"
        print(f"{r.name}: {r.outcome}; max c - 1 = {c_over}; species error {species}; {r.message[:300]}")
    exp.finish({"field_limiter": field_limiter, "precision": precision,
                "records": [plain(vars(r)) for r in records]})


def main():
    exp = start(__file__, __doc__, options)
    if exp.args.case:
        run_only(exp, exp.args.case, exp.args.field_limiter, exp.args.precision)
        return
    fraction = 0.1 if exp.quick else 1.0
    journal = Path(exp.path("records.jsonl"))  # one line per finished case, so a killed run resumes
    code = journal.with_suffix(".revision")  # the jaxgran/ revision the journalled cases ran at
    done, rev = {}, revision()  # at the start: the code this process imported
    if exp.args.resume and journal.exists():
        for line in journal.read_text().splitlines():
            r = json.loads(line)
            done[r["name"]] = Record(**r)
        log(f"[robustness] resuming: {len(done)} cases kept from {journal}")
        then = code.read_text().strip() if code.exists() else "unknown"
        rev = then if then == rev else f"{then}, resumed at {rev}"
    else:
        journal.unlink(missing_ok=True)
        code.write_text(rev + "\n")
    records, wall = [], sum(r.wall_s + r.grad_s for r in done.values())
    started = time.perf_counter()
    for case in CASES:
        if case.name in done:
            records.append(done[case.name])
            continue
        # one process compiles every case: drop the previous cases' executables, or their
        # memory maps run out (LLVM "Cannot allocate memory": at the 53rd case, and with the
        # caches dropped only between bases, at the 75th, within the mechanics base)
        jax.clear_caches()
        rec = run_case(case, fraction)
        records.append(rec)
        with journal.open("a") as f:
            f.write(json.dumps(plain(vars(rec))) + "\n")
        log(f"[robustness] {case.name}: {rec.outcome} ({rec.wall_s:.1f} + {rec.grad_s:.1f} s) "
            f"{rec.message[:200]}")
    wall += time.perf_counter() - started  # a resumed run: the kept cases' own times plus this run's
    text = document(records, exp.quick, wall, rev)
    doc = Path(exp.path("robustness.md")) if exp.quick else DOC
    doc.write_text(text)
    print(table(records))
    exp.finish({"fraction": fraction, "criteria": {"mass": MASS_TOL, "evf": EVF_TOL, "c": C_TOL},
                "doc": str(doc), "as_expected": sum(r.passed for r in records), "cases": len(records),
                "records": [plain(vars(r)) for r in records]})


if __name__ == "__main__":
    main()
