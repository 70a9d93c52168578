"""The static time plan of a run: saves, steps per save and the step, from a scene's dt."""

from __future__ import annotations

import math

from .errors import is_number, require


def plan(scene, t_end: float, save_every: float):
    """Static time plan: (number of saves after t = 0, steps per save, step dt [s]).

    The step is ``scene.dt`` shortened so that a whole number of steps fits a save interval.
    """
    require(is_number(t_end) and t_end > 0, "t_end", t_end, "finite t_end > 0 [s]")
    require(is_number(save_every) and 0 < save_every <= t_end, "save_every", save_every,
            "0 < save_every <= t_end [s]")
    require(t_end / save_every < 2**31, "save_every", save_every, "fewer than 2^31 saves")
    n_saves = int(round(t_end / save_every))
    require(abs(n_saves * save_every - t_end) <= 1e-9 * t_end, "save_every", save_every,
            f"a divisor of t_end = {t_end:g} s")
    require(t_end / scene.dt < 2**31, "t_end", t_end, f"fewer than 2^31 steps of dt = {scene.dt:g} s")
    steps = max(1, math.ceil(save_every / scene.dt - 1e-9))
    return n_saves, steps, save_every / steps
