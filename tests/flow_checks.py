"""Checks that several flow tests make of a trajectory: conservation of the material and of
each species at round-off, and bounded fractions."""

import numpy as np


def assert_conserved_and_bounded(traj, tol: float = 1e-12, c_tol: float = 1e-12) -> None:
    """The sum of the material fraction m and of m c per species equal their first save's to
    ``tol`` relative at every save; 0 <= evf <= 1 + 1e-6 and 0 <= c <= 1 (to ``c_tol``); and the
    bed moves at the end (some nodal speed above 0.01 m/s)."""
    m, c, evf = np.asarray(traj.mechanics.m), np.asarray(traj.conc), np.asarray(traj.evf)
    space = tuple(range(1, m.ndim))
    mass = m.sum(space)
    species = (m[:, None] * c).sum(tuple(range(2, c.ndim)))
    assert np.max(np.abs(mass / mass[0] - 1)) <= tol
    assert np.max(np.abs(species / species[0] - 1)) <= tol
    assert evf.min() >= 0 and evf.max() <= 1 + 1e-6
    assert c.min() >= -c_tol and c.max() <= 1 + c_tol
    assert np.abs(np.asarray(traj.mechanics.vel[-1])).max() > 0.01
