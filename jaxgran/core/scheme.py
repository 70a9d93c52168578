"""Static numerical choices of a scene (hashable): orders, limiters, splitting, safety factors."""

from __future__ import annotations

from dataclasses import dataclass

from .errors import is_number, require

LIMITERS = ("upwind", "minmod", "vanleer", "mc", "superbee")
SPLITTINGS = ("lie", "strang")
CH_MOBILITIES = ("degenerate", "constant")
CHECKPOINTS = ("save", "nested")
EFFECTS = ("mechanics", "convection", "diffusion", "percolation", "cahn_hilliard")
"""The operators a scene may list, in the order of splitting it chooses."""


@dataclass(frozen=True)
class Scheme:
    """Numerical scheme of a scene.

    Args:
        limiter: convection scheme: ``"upwind"`` (first order) or a MUSCL limiter
            (``"minmod"``, ``"vanleer"``, ``"mc"``, ``"superbee"``; second order away from extrema).
        thinc: steepness beta [-] of the THINC reconstruction of the volume fraction in the
            cells a material interface crosses (``jaxgran.transport.advection.interface_face_values``;
            Xiao et al. 2005 use 3.5); 0: the limiter everywhere. Other fields keep the limiter.
        cfl: largest Courant number of one directional convection sweep [-].
        dilatation: add the Weymouth & Yue (2010) dilatation term in each directional sweep, so
            that a discretely divergence-free flow keeps full cells exactly full.
        diffusion_safety: fraction of the explicit diffusion / percolation limit used [-].
        ch_safety: fraction of the explicit Cahn-Hilliard limit used [-].
        ch_mobility: the Cahn-Hilliard mobility's dependence on c: ``"degenerate"``
            (``4 c (1 - c)``, default) or ``"constant"`` (see ``jaxgran.transport.cahn_hilliard``).
        splitting: ``"lie"`` (effects in order) or ``"strang"`` (symmetric, second order).
        max_substeps: cap on the sub-steps any operator may take within one step.
        checkpoint: what reverse mode keeps (the primal run is the same either way):
            ``"save"`` recomputes each save interval from its start, holding one interval's
            per-step residuals at a time (memory grows with the steps per save); ``"nested"``
            also splits each interval into about sqrt(steps) checkpointed blocks (memory grows
            with 2 sqrt(steps per save), for about one more forward pass of time).
    """

    limiter: str = "vanleer"
    thinc: float = 0.0
    cfl: float = 0.25
    dilatation: bool = True
    diffusion_safety: float = 0.9
    ch_safety: float = 0.5
    ch_mobility: str = "degenerate"
    splitting: str = "strang"
    max_substeps: int = 16
    checkpoint: str = "save"

    def __post_init__(self):
        require(self.limiter in LIMITERS, "scheme.limiter", self.limiter, f"one of {LIMITERS}")
        require(is_number(self.thinc) and (self.thinc == 0 or 0.5 <= self.thinc <= 20),
                "scheme.thinc", self.thinc, "0 (off) or 0.5 <= thinc <= 20 [-]")
        require(0 < self.cfl <= 0.5, "scheme.cfl", self.cfl, "0 < cfl <= 0.5 [-]")
        require(0 < self.diffusion_safety <= 1, "scheme.diffusion_safety", self.diffusion_safety,
                "0 < diffusion_safety <= 1 [-]")
        require(0 < self.ch_safety <= 1, "scheme.ch_safety", self.ch_safety, "0 < ch_safety <= 1 [-]")
        require(self.ch_mobility in CH_MOBILITIES, "scheme.ch_mobility", self.ch_mobility,
                f"one of {CH_MOBILITIES}")
        require(self.splitting in SPLITTINGS, "scheme.splitting", self.splitting, f"one of {SPLITTINGS}")
        require(isinstance(self.max_substeps, int) and self.max_substeps >= 1, "scheme.max_substeps",
                self.max_substeps, "an integer >= 1")
        require(self.checkpoint in CHECKPOINTS, "scheme.checkpoint", self.checkpoint, f"one of {CHECKPOINTS}")
