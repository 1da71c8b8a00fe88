"""Residue-based lead-lag WADC: the first-order placement of the inter-area mode, errors."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.residue_wadc import residue_wadc
from toolbox.control.dynamic import lti_spectrum
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize


@pytest.fixture(scope="module")
def rel(ne_model_tuned: PowerSystemModel) -> LinearModel:
    return linearize(ne_model_tuned, relative_angles=True)


def _speed_difference(i: int) -> np.ndarray:
    c = np.zeros(19)
    c[9 + i - 1], c[18] = 1.0, -1.0
    return c


def test_residue_wadc_places_the_interarea_mode(rel: LinearModel) -> None:
    d = residue_wadc(rel, _speed_difference(9), target_zeta=0.15)
    spec = lti_spectrum(rel, d.controller)
    assert spec.stable and spec.interarea_zeta == pytest.approx(0.15, abs=0.01)
    assert abs(spec.interarea_eigenvalue - d.predicted_eigenvalue) < 0.06  # first order
    # the compensated residues point the shift along the negative real axis
    assert np.all(np.abs(d.compensation_deg) < 180) and np.all(d.gains > 0)
    assert d.controller.n_states == 4 * 3 and d.controller.D.shape == (4, 19)
    one = residue_wadc(rel, _speed_difference(9), actuated=(5,), target_zeta=0.1)
    assert lti_spectrum(rel, one.controller).interarea_zeta == pytest.approx(0.1, abs=0.01)


def test_residue_wadc_errors(rel: LinearModel) -> None:
    with pytest.raises(ValueError, match="signal: expected a nonzero row of 19"):
        residue_wadc(rel, np.zeros(19))
    with pytest.raises(ValueError, match="target_zeta: expected a value in"):
        residue_wadc(rel, _speed_difference(9), target_zeta=1.5)
    with pytest.raises(ValueError, match="already has zeta"):
        residue_wadc(rel, _speed_difference(9), target_zeta=0.01)
    with pytest.raises(ValueError, match="washout_s"):
        residue_wadc(rel, _speed_difference(9), washout_s=0.0)
    with pytest.raises(ValueError, match="stages"):
        residue_wadc(rel, _speed_difference(9), stages=0)
