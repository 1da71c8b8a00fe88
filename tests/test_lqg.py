"""LQG: the separation principle on the full model, the blind observer, errors."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.lqg import lqg_design
from baselines.lqr import design_plant
from toolbox.control.dynamic import lti_spectrum
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize


@pytest.fixture(scope="module")
def rel(ne_model_tuned: PowerSystemModel) -> LinearModel:
    return linearize(ne_model_tuned, relative_angles=True)


def test_lqg_closed_loop_is_regulator_and_observer(rel: LinearModel) -> None:
    plant = design_plant(rel)
    d = lqg_design(plant)
    spec = lti_spectrum(rel, d.controller)
    # separation: eig(A_s - B K), eig(A_s - L P C_s), and the neutral zero of the full model
    sep = np.r_[d.regulator_eigenvalues, d.observer_eigenvalues, [0.0]]
    np.testing.assert_allclose(np.sort_complex(spec.eigenvalues), np.sort_complex(sep), atol=1e-6)
    assert spec.stable and spec.n_structural == 1
    assert d.controller.n_states == plant.n_swing and d.controller.D.shape == (4, 19)
    # blind: a uniform speed change does not reach the controller state
    common = np.r_[np.zeros(9), np.ones(10)]
    assert np.abs(d.controller.B @ common).max() < 1e-9 * np.abs(d.controller.B).max()


def test_lqg_errors(rel: LinearModel) -> None:
    with pytest.raises(ValueError, match="measurement_noise: expected a finite value > 0"):
        lqg_design(design_plant(rel), measurement_noise=0.0)
