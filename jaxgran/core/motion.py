"""The interface of whatever moves the bulk: a prescribed (kinematic) flow or the computed
solid mechanics. The step composer and the driver call only these methods, so they read the
same for every motion (diffrax's ``AbstractTerm`` is the model).

A Motion is static configuration (a frozen, hashable dataclass that sits in a Scene); every
number a user may fit comes in through ``params``.
"""

from __future__ import annotations

import abc
import math
from typing import ClassVar

from jaxtyping import Array, Bool, Float

from .grid import Grid
from .scheme import Scheme
from .state import Kinematics, State


class Motion(abc.ABC):
    """What moves the bulk.

    ``computed`` is True for a motion that the ``"mechanics"`` effect advances each step (its
    state lives in ``State.mechanics``); a prescribed motion's kinematics are fixed in time.
    """

    computed: ClassVar[bool] = False

    @abc.abstractmethod
    def solid(self, grid: Grid) -> Bool[Array, ...]:
        """Cells inside bodies of fixed shape (walls): no transport flux crosses their faces."""

    @abc.abstractmethod
    def kinematics(self, params, grid: Grid, dtype) -> Kinematics:
        """The kinematics transport sees before the first step."""

    def check(self, grid: Grid) -> None:  # noqa: B027 (optional hook)
        """Refuse, by field name, a motion that does not fit ``grid`` (default: fits any)."""

    def check_params(self, params) -> None:  # noqa: B027 (optional hook)
        """Refuse, by field name, concrete params the motion cannot take (default: any that
        :class:`jaxgran.Params` accepts)."""

    def initial(self, params, grid: Grid, state: State) -> State:
        """The initial state with the motion's own fields attached (default: unchanged)."""
        return state

    def advance(self, state: State, params, kin: Kinematics, grid: Grid,
                dt: float) -> tuple[State, Kinematics]:
        """The motion over one step ``dt`` [s] from ``state.t``: the new state and the
        kinematics transport sees during the step (default: fixed kinematics)."""
        return state, kin

    @abc.abstractmethod
    def advect(self, state: State, params, kin: Kinematics, grid: Grid, dt: float,
               scheme: Scheme) -> tuple[State, Float[Array, ""]]:
        """The ``"convection"`` effect: carry the material and its concentrations with the
        motion over ``dt`` [s]. Returns (State, the step's ratio to its stability limit)."""

    def complete(self, state: State, params, grid: Grid, scheme: Scheme) -> State:
        """Finish any transport the motion defers over several steps, so that a saved state's
        fields agree with each other (the driver calls it before every save; default:
        nothing deferred)."""
        return state

    def material_fraction(self, state: State) -> Float[Array, ...]:
        """The material amount per cell that transport operators weigh by [-]."""
        return state.evf

    def dt_limit(self, params, grid: Grid):
        """Largest stable step [s] of the motion itself (default: no limit)."""
        return math.inf
