"""Smooth reparametrisation of bounded parameters for unconstrained optimisation.

A fitted parameter ``x`` is optimised as an unconstrained ``u``:

- ``(lo, None)``: ``x = lo + exp(u)`` (``lo = 0``: the log of a positive parameter);
- ``(None, hi)``: ``x = hi - exp(u)``;
- ``(lo, hi)``: ``x = lo + (hi - lo) sigmoid(u)``;
- ``(None, None)``: ``x = u``.

So an optimiser step in ``u`` is a relative step for a positive parameter, and ``x`` never
leaves its range (it reaches a bound only as ``u`` runs off to infinity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from ..core.errors import require

# Default range per Params field; a field not listed has no bounds.
DEFAULT_BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "chi": (0.0, None),  # [-], log
    "d_p": (0.0, None),  # [m], log
    "l_seg": (0.0, None),  # [m], log
    "b_seg": (0.0, None),  # [-], log
    "zeta": (0.0, None),  # [-], log
    "theta": (0.0, None),  # [-], log
    "rpm": (0.0, None),  # [rev/min], log (fit a reversed drum with explicit bounds)
    "fill": (0.0, 1.0),  # [-], sigmoid
    "repose": (0.0, 90.0),  # [deg], sigmoid
    "layer_depth": (0.0, None),  # [m], log
    "shear_rate": (0.0, None),  # [1/s], log
    "phi": (0.0, 90.0),  # friction angle [deg], sigmoid
    "mu": (0.0, None),  # wall friction [-], log
    "mu_end": (0.0, None),  # a 3D drum's end-wall friction [-], log
    "mu_s": (0.0, None),  # mu(I) static friction [-], log
    "mu_2": (0.0, None),  # mu(I) limiting friction [-], log
    "I_0": (0.0, None),  # mu(I) inertial-number scale [-], log
    "A_nl": (0.0, None),  # nonlocal amplitude [-], log
    "phi_l": (0.0, 90.0),  # the large species' friction angle [deg], sigmoid
    "mu_s_l": (0.0, None),  # the large species' mu(I) static friction [-], log
    "mu_2_l": (0.0, None),  # the large species' mu(I) limiting friction [-], log
}


@dataclass(frozen=True)
class Bound:
    """The map between an unconstrained ``u`` and a parameter in ``(lo, hi)``."""

    lo: float | None = None
    hi: float | None = None

    def __post_init__(self):
        lo = None if self.lo is None else float(self.lo)
        hi = None if self.hi is None else float(self.hi)
        require(lo is None or hi is None or hi > lo, "bounds", (lo, hi), "hi > lo")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def contains(self, x: float) -> bool:
        return (self.lo is None or x > self.lo) and (self.hi is None or x < self.hi)

    def to_param(self, u):
        """x(u)."""
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            return lo + (hi - lo) * jax.nn.sigmoid(u)
        if lo is not None:
            return lo + jnp.exp(u)
        if hi is not None:
            return hi - jnp.exp(u)
        return u

    def to_unconstrained(self, x: float) -> float:
        """u(x), for a concrete ``x`` strictly inside the range."""
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            p = (x - lo) / (hi - lo)
            return math.log(p) - math.log1p(-p)
        if lo is not None:
            return math.log(x - lo)
        if hi is not None:
            return math.log(hi - x)
        return float(x)

    def describe(self) -> str:
        kind = {
            (True, True): "sigmoid",
            (True, False): "log",
            (False, True): "log",
            (False, False): "identity",
        }[(self.lo is not None, self.hi is not None)]
        return f"{kind} ({self.lo}, {self.hi})"


def bound_for(name: str, bounds: dict | None = None) -> Bound:
    """The Bound of parameter ``name``: ``bounds[name]`` if given, else the default."""
    spec = (bounds or {}).get(name, DEFAULT_BOUNDS.get(name, (None, None)))
    if isinstance(spec, Bound):
        return spec
    require(spec is None or len(spec) == 2, f"bounds[{name!r}]", spec, "a pair (lo, hi)")
    return Bound(*(spec or (None, None)))
