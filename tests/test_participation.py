"""Generator selection by participation factors (paper §IV-A)."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.analysis.participation import (
    PAPER_GENERATORS,
    participation_factors,
    select_generators,
)
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize


def test_participation_of_a_diagonal_matrix() -> None:
    lam, p = participation_factors(np.diag([-1.0, -2.0, -3.0]))
    assert np.allclose(p, np.eye(3))
    assert np.allclose(np.sort(lam.real), [-3, -2, -1])


def test_interarea_ranking(ne_linear: LinearModel) -> None:
    sel = select_generators(ne_linear)
    assert sel.freq_hz == pytest.approx(0.5965, abs=1e-4)
    assert sel.ranking[:5] == (10, 9, 5, 6, 7)
    assert sel.participation[9] == 1.0
    assert sel.participation[8] == pytest.approx(0.343, abs=1e-3)  # generator 9
    assert sel.participation[3] == pytest.approx(0.149, abs=1e-3)  # generator 4
    # generator 10 ranks first but has no exciter: the four actuable leaders are 5, 6, 7, 9
    assert sel.selected == (5, 6, 7, 9)
    assert sel.paper_set == PAPER_GENERATORS == (4, 5, 6, 7)
    assert not sel.agrees_with_paper
    doc = sel.to_json_dict()
    assert doc["generators"] == [5, 6, 7, 9] and doc["paper_set"] == [4, 5, 6, 7]
    assert len(doc["participation"]) == 10 and set(doc["mode"]) >= {"real", "imag", "freq_hz"}


@pytest.mark.parametrize("states", ["speed", "angle", "machine", "all"])
def test_rankings_agree_across_state_kinds(ne_linear: LinearModel, states: str) -> None:
    assert select_generators(ne_linear, states=states).selected == (5, 6, 7, 9)  # type: ignore[arg-type]


def test_count_threshold_and_actuable(ne_linear: LinearModel) -> None:
    assert select_generators(ne_linear, count=2).selected == (5, 9)
    assert select_generators(ne_linear, threshold=0.2).selected == (5, 9)
    assert select_generators(ne_linear, count=4, actuable=(1, 2, 3, 4, 5, 6, 7, 8)).selected == (
        4, 5, 6, 7,
    )  # fmt: skip


def test_relative_angles_give_the_same_ranking(ne_model: PowerSystemModel) -> None:
    rel = linearize(ne_model, relative_angles=True)
    assert select_generators(rel).ranking[:5] == (10, 9, 5, 6, 7)


def test_errors(ne_linear: LinearModel) -> None:
    with pytest.raises(ValueError, match="count, threshold: give one rule, not both"):
        select_generators(ne_linear, count=2, threshold=0.5)
    with pytest.raises(ValueError, match=r"count: expected 1..9 \(actuable machines\), got 10"):
        select_generators(ne_linear, count=10)
    with pytest.raises(ValueError, match=r"threshold: expected a value in \(0, 1\], got 1.5"):
        select_generators(ne_linear, threshold=1.5)
    with pytest.raises(ValueError, match="mode: expected an eigenvalue index in 0..66, got 67"):
        select_generators(ne_linear, mode=67)
    with pytest.raises(ValueError, match=r"actuable: machines \[11\] are not in the model"):
        select_generators(ne_linear, actuable=(5, 11))
    with pytest.raises(ValueError, match="states: expected speed, angle, machine or all"):
        select_generators(ne_linear, states="flux")  # type: ignore[arg-type]
