"""The saved states of a run (a pytree): what ``simulate`` returns and metrics read."""

from __future__ import annotations

from typing import Any

import equinox as eqx
from jaxtyping import Array, Float

from .state import State


class Trajectory(eqx.Module):
    """Saved states of a run.

    Attributes:
        t: save times [s], ``(n_saves,)``; evf: ``(n_saves, *grid.shape)``;
        conc: ``(n_saves, n_species, *grid.shape)``; final: the last State;
        scene: the Scene (static); mechanics: in scenes with the ``"mechanics"`` effect, the
        saved :class:`jaxgran.mechanics.lagrangian.MechanicsState` fields with a leading save
        axis, else None.
    """

    t: Float[Array, " n_saves"]
    evf: Float[Array, " n_saves *grid"]
    conc: Float[Array, " n_saves n_species *grid"]
    final: State
    scene: object = eqx.field(static=True)
    mechanics: Any = None  # a jaxgran.mechanics.lagrangian.MechanicsState (a higher layer)
