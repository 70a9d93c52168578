"""Traced physical parameters (a pytree): everything a user may fit, differentiate or vmap.

Shapes and scheme choices never live here (they are in the static Scene), so a new value of any
field reuses the compiled step.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import numpy as np

from .errors import require

_UNBOUNDED = ("sigma_t",)  # fields that may be +inf (range checks still refuse NaN and -inf)


class Params(eqx.Module):
    """Physical parameters, all traced leaves.

    Mixing (Liu, Yang & Yu 2013; Khakhar et al. 1997):
        chi: shear-diffusion coefficient in D = chi * gamma_dot * d_p^2 [-]
        d_p: particle diameter [m]
        l_seg: percolation length in w_s = -l_seg * gamma_dot * (1 - c_s) [m]
        b_seg: Cahn-Hilliard mobility coefficient, mobility b_seg * gamma_dot * d_p^2 [-]
        zeta: Cahn-Hilliard gradient energy in units of d_p^2 [-]
        theta: Cahn-Hilliard temperature-like parameter of psi(c) [-]
    Material and walls (for the flow solver; Mohr-Coulomb):
        E: Young's modulus [Pa]; nu: Poisson's ratio [-]; rho: bulk density [kg/m^3]
        phi: friction angle [deg]; psi: dilation angle [deg] (psi <= phi)
        cohesion: cohesion [Pa]; mu: Coulomb wall friction coefficient [-]
        mu_end: Coulomb friction of a 3D drum's end walls [-] (``drum(length=...)``)
        sigma_t: tension cut-off [Pa]; inf = the Mohr-Coulomb apex c cot(phi)
    Operation and prescribed kinematics:
        rpm: drum or rotation speed [rev/min]
        fill: filled fraction of the drum cross-section [-]
        repose: dynamic angle of repose of the prescribed rolling drum [deg]
        layer_depth: prescribed flowing-layer depth at the chord centre, delta0 [m]
        shear_rate: imposed uniform shear rate for shear-cell scenes [1/s]
    Rate-dependent friction, material ``"mu_i"`` (Jop, Forterre & Pouliquen 2006; see
    ``jaxgran.material``): mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I), I = gamma_dot d_p /
    sqrt(p / rho_s); defaults: the glass beads of Jop et al. (tan 20.9 deg, tan 32.76 deg, 0.279):
        mu_s: static friction coefficient [-], 0 <= mu_s <= mu_2 (mu_2 = mu_s: rate-independent)
        mu_2: limiting friction coefficient at large I [-]
        I_0: inertial-number scale [-] > 0
        rho_s: grain (solid) density [kg/m^3], what I needs; ``rho`` is the bulk density
            (solid fraction times rho_s) that the flow's mass uses. Default 1500 = the DEM
            reference grains (shared/dem/drum40), so rho / rho_s = 0.62 (glass: about 2500).
        d_p (above) is the grain diameter in I too.
    Bidisperse friction (``GranularMechanics.mixture_friction``, VALIDATION C6): phi, mu_s and
    mu_2 above are then the small species' (``conc[0]``, the one that percolates), these the
    large species', and each cell's friction is the mixture's ``c_s x + (1 - c_s) x_l``:
        phi_l: friction angle of the large species [deg]
        mu_s_l, mu_2_l: its mu(I) friction coefficients [-] (0 <= mu_s_l <= mu_2_l)
    Nonlocal granular fluidity, material ``"nonlocal"`` (mu(I) above plus; Henann & Kamrin 2013):
        A_nl: nonlocal amplitude A [-] >= 0 of the cooperativity length xi = A d_p /
            sqrt(|mu - mu_s|); 0 gives the local mu(I). Default 0.48: Henann & Kamrin's glass
            beads (with the mu(I) defaults above).
    """

    chi: float = 0.0
    d_p: float = 2e-3
    l_seg: float = 0.0
    b_seg: float = 0.0
    zeta: float = 1.0
    theta: float = 1.5
    E: float = 1e6
    nu: float = 0.3
    rho: float = 930.0
    phi: float = 20.0
    psi: float = 0.0
    cohesion: float = 0.0
    sigma_t: float = float("inf")
    mu: float = 0.3
    rpm: float = 15.0
    fill: float = 0.4
    repose: float = 29.0
    layer_depth: float = 9.5e-3
    shear_rate: float = 1.0
    # appended, so positional construction and the order of to_dict() stay as before
    mu_s: float = 0.382
    mu_2: float = 0.643
    I_0: float = 0.279
    rho_s: float = 1500.0
    A_nl: float = 0.48
    phi_l: float = 20.0
    mu_s_l: float = 0.382
    mu_2_l: float = 0.643
    mu_end: float = 0.3

    def __check_init__(self):
        checks = {
            "chi": (lambda v: v >= 0, "chi >= 0 [-]"),
            "d_p": (lambda v: v > 0, "d_p > 0 [m]"),
            "l_seg": (lambda v: v >= 0, "l_seg >= 0 [m]"),
            "b_seg": (lambda v: v >= 0, "b_seg >= 0 [-]"),
            "zeta": (lambda v: v >= 0, "zeta >= 0 [-]"),
            "theta": (lambda v: v > 0, "theta > 0 [-]"),
            "E": (lambda v: v > 0, "E > 0 [Pa]"),
            "nu": (lambda v: (v >= 0) & (v < 0.5), "0 <= nu < 0.5 [-]"),
            "rho": (lambda v: v > 0, "rho > 0 [kg/m^3]"),
            "phi": (lambda v: (v >= 0) & (v < 90), "0 <= phi < 90 [deg]"),
            "psi": (lambda v: v >= 0, "0 <= psi <= phi [deg]"),
            "cohesion": (lambda v: v >= 0, "cohesion >= 0 [Pa]"),
            "sigma_t": (lambda v: v >= 0, "sigma_t >= 0 [Pa] (inf allowed)"),
            "mu": (lambda v: v >= 0, "mu >= 0 [-]"),
            "rpm": (lambda v: np.isfinite(v), "finite rpm [rev/min]"),
            "fill": (lambda v: (v > 0) & (v < 1), "0 < fill < 1 [-]"),
            "repose": (lambda v: (v >= 0) & (v < 90), "0 <= repose < 90 [deg]"),
            "layer_depth": (lambda v: v > 0, "layer_depth > 0 [m]"),
            "shear_rate": (lambda v: v >= 0, "shear_rate >= 0 [1/s]"),
            "mu_s": (lambda v: v >= 0, "0 <= mu_s <= mu_2 [-]"),
            "mu_2": (lambda v: v >= 0, "0 <= mu_s <= mu_2 [-]"),
            "I_0": (lambda v: v > 0, "I_0 > 0 [-]"),
            "rho_s": (lambda v: v > 0, "rho_s > 0 [kg/m^3]"),
            "A_nl": (lambda v: v >= 0, "A_nl >= 0 [-]"),
            "phi_l": (lambda v: (v >= 0) & (v < 90), "0 <= phi_l < 90 [deg]"),
            "mu_s_l": (lambda v: v >= 0, "0 <= mu_s_l <= mu_2_l [-]"),
            "mu_2_l": (lambda v: v >= 0, "0 <= mu_s_l <= mu_2_l [-]"),
            "mu_end": (lambda v: v >= 0, "mu_end >= 0 [-]"),
        }
        for name, (ok, allowed) in checks.items():
            value = getattr(self, name)
            if _is_concrete(value):
                arr = _reals(value)
                require(arr is not None, name, value, f"real numbers: {allowed}")
                defined = ~np.isnan(arr) if name in _UNBOUNDED else np.isfinite(arr)
                require(bool(np.all(defined) and np.all(ok(arr))), name, value, allowed)
        if _is_concrete(self.psi) and _is_concrete(self.phi):
            try:
                below = bool(np.all(np.asarray(self.psi) <= np.asarray(self.phi)))
            except ValueError:  # shapes that do not broadcast
                below = False
            require(below, "psi", self.psi, f"psi <= phi = {self.phi} [deg], of shapes that broadcast")
        for lo, hi in (("mu_s", "mu_2"), ("mu_s_l", "mu_2_l")):
            if not (_is_concrete(getattr(self, lo)) and _is_concrete(getattr(self, hi))):
                continue
            try:
                ordered = bool(np.all(np.asarray(getattr(self, lo)) <= np.asarray(getattr(self, hi))))
            except ValueError:  # shapes that do not broadcast
                ordered = False
            # blame the one moved from its default (the field the user set); the upper if both moved
            name = lo if _is_default(getattr(self, hi), hi) else hi
            other = hi if name == lo else lo
            require(
                ordered,
                name,
                getattr(self, name),
                f"{lo} <= {hi} (here {other} = {getattr(self, other)}) [-], of shapes that broadcast",
            )

    def replace(self, **changes) -> Params:
        """A copy with some fields changed (validated like a new Params)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise TypeError(f"unknown Params field(s): {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    @property
    def omega(self):
        """Angular speed [rad/s] from rpm."""
        return self.rpm * (2.0 * np.pi / 60.0)

    def to_dict(self) -> dict:
        """Plain floats (or lists) for files and reports."""
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in dataclasses.fields(self)}


def _reals(value):
    """``value`` as a float array, or ``None`` where it is not real numbers (strings, booleans,
    complex, ragged lists, ints too large for a float)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return None
    return arr.astype(float) if arr.dtype.kind in "iuf" else None


def _is_default(value, name: str) -> bool:
    default: object = next(f.default for f in dataclasses.fields(Params) if f.name == name)
    try:
        return bool(np.array_equal(np.asarray(value, float), np.asarray(default, float)))
    except (TypeError, ValueError):
        return False


def _is_concrete(value) -> bool:
    return not isinstance(value, jax.core.Tracer)
