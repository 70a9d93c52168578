"""Presets: named numerical settings of the flow solver's drum, each a point of the measured
error-against-cost front of B1 (``python benchmarks/accuracy_cost.py --cases b1``: drum40 with
the calibrated mu(I), dx 5 / 3.5 / 2.5 / 2 mm, E 1e5 / 1e6 Pa, float32 / float64, the remap every
1 / 2 / 4 / 8 steps, the step 0.45 or 0.81 dx / c_p; the front of the pipeline's answer, M(t)
against the DEM; the error and time of each preset are in docs/performance.md, section
"Presets").

A preset fixes the numerical knobs only: the cell size as a multiple of the grain diameter
``Params.d_p`` (the flowing layer is a few grains deep, so its resolution goes with d_p; the
calibration's mesh rule is dx = d_p), the precision, the scaled stiffness E, whose step
limit sets the flow's cost (E is a :class:`jaxgran.Params` field, so a run takes the preset's
through :meth:`Preset.params`), and the remap interval (``GranularMechanics.remap_every``: the
remap, half of a flow step's cost, moves the material every k steps) and the step's safety
(``GranularMechanics.safety``: the step is 0.9 safety dx / c_p; the explicit step is stable up
to dx / c_p, ``tests/test_step_limit.py``). All three keep the calibration's E = 1e5 Pa and
float32: on that front E = 1e6 Pa and float64 cost more and bought no accuracy in M(t); all
three remap every 4 steps at safety 0.9 (0.81 dx / c_p, 1.8 times the default step), which
moved each measure of B1 less than the next mesh refinement does. Material parameters are
never part of a preset.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.errors import ParameterError, did_you_mean
from ..core.params import Params


@dataclass(frozen=True)
class Preset:
    """One named setting.

    Args:
        name: ``"fast"``, ``"balanced"`` or ``"accurate"``.
        dx_per_d_p: cell size over the grain diameter ``Params.d_p`` [-].
        precision: ``"float32"`` or ``"float64"``.
        E: the scaled Young's modulus the preset was measured at [Pa].
        remap_every: the flow's remap runs every this many steps
            (``GranularMechanics.remap_every``).
        safety: the flow step's fraction of the elastic limit dx / c_p
            (``GranularMechanics.safety``; the scene's dt is 0.9 of it).
    """

    name: str
    dx_per_d_p: float
    precision: str
    E: float
    remap_every: int
    safety: float

    def dx(self, params: Params | None) -> float:
        """The cell size [m] for the grain diameter of ``params`` (default :class:`Params`)."""
        return self.dx_per_d_p * float((params or Params()).d_p)

    def params(self, params: Params | None = None) -> Params:
        """``params`` (default :class:`Params`) with the preset's stiffness E."""
        return (params or Params()).replace(E=self.E)

    def check(self, params: Params | None) -> None:
        """Refuse ``params`` whose E is not the preset's (the scene's step follows it)."""
        if params is not None and float(params.E) != self.E:
            raise ParameterError("params", f"Params(E={float(params.E):g})",
                                 f"Params with E = {self.E:g} Pa, the stiffness of preset "
                                 f"{self.name!r} (Preset.params(p) sets it), or no preset")


PRESETS = {
    "fast": Preset("fast", 2.5, "float32", 1e5, 4, 0.9),
    "balanced": Preset("balanced", 1.25, "float32", 1e5, 4, 0.9),
    "accurate": Preset("accurate", 1.0, "float32", 1e5, 4, 0.9),  # the calibration's mesh rule and E
}


def preset(name) -> Preset:
    """The preset called ``name`` (one of :data:`PRESETS`)."""
    if not isinstance(name, str) or name not in PRESETS:
        hint = did_you_mean(name, PRESETS) if isinstance(name, str) else ""
        raise ParameterError("preset", name, f"one of {', '.join(PRESETS)}{hint}")
    return PRESETS[name]
