"""The hard-case stability matrix (docs/robustness.md, experiments/robustness_matrix.py).

Every case runs one revolution of its drum (at its own speed) and must have no NaN, the bulk
and species mass conserved to 1e-5, 0 <= c <= 1 and evf <= 1 + 1e-6 (with a round-off
allowance of 1e-12 in float64, 1e-6 in float32), and finite gradients over a short run; the
refusal cases must be refused up front with a ParameterError that names the field and the
allowed range. The cases and the checks are those of the experiment, which writes the table.

The default suite runs a reduced set (cheap transport cases on the coarsest mesh, which share
one compiled scene, and the refusals); ``python -m pytest -q -m hard`` runs the whole matrix
(about 20 minutes on two cores).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import robustness_matrix as rm  # noqa: E402

DEFAULT = [c for c in rm.CASES if c.default]


def check(case: rm.Case) -> None:
    rec = rm.run_case(case)
    if case.expect == "refused":
        assert rec.outcome == "refused", f"{case.name} not refused up front: {rec.outcome} {rec.message}"
        assert "is not allowed: need" in rec.message  # names the field and the allowed range
        return
    assert rec.outcome != "refused", f"{case.name} refused: {rec.message}"
    assert not rec.message.startswith("raw"), f"{case.name}: unhelpful exception {rec.message}"
    assert not rec.nan, f"{case.name}: {rec.message}"
    period = case.period(case.base.replace(**dict(case.changes)))
    assert rec.t_end == pytest.approx(period)  # one revolution (the shear cell: one plate pass)
    assert rec.mass_error <= rm.MASS_TOL, rec.message
    assert rec.species_error <= rm.MASS_TOL, rec.message
    tol = rm.C_TOL[case.precision]
    # 0 <= c <= 1 to C_TOL, plus the round-off of the ratio c = species / material in a
    # draining cell (rm.C_ULPS eps / evf): the matrix's criterion, checked cell by cell
    assert not any(v.startswith("c outside") for v in rec.violations), rec.message
    assert -tol <= rec.evf_min and rec.evf_max <= 1 + rm.EVF_TOL, rec.message
    assert rec.grad and all(math.isfinite(g) for g in rec.grad.values()), f"{case.name}: {rec.grad}"
    assert rec.outcome == "ok", rec.message


def test_default_set_is_small_and_has_both_outcomes():
    assert 3 <= len(DEFAULT) <= 5
    assert {c.expect for c in DEFAULT} == {"ok", "refused"}


@pytest.mark.parametrize("case", DEFAULT, ids=[c.name for c in DEFAULT])
def test_hard_case_reduced(case):
    check(case)


@pytest.mark.hard
@pytest.mark.parametrize("case", rm.CASES, ids=[c.name for c in rm.CASES])
def test_hard_case(case):
    check(case)
