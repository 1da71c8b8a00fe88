"""H2 designs on the channel-augmented plant: the swing model is the full loop, errors."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.lqr import design_plant, h2_problem
from baselines.wadc_design import channel_h2_problem, design_channel_h2
from toolbox.control.channel import WadcChannel
from toolbox.control.dynamic import lti_spectrum
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize


@pytest.fixture(scope="module")
def rel(ne_model_tuned: PowerSystemModel) -> LinearModel:
    return linearize(ne_model_tuned, relative_angles=True)


def test_washout_design_is_the_full_loop(rel: LinearModel) -> None:
    channel = WadcChannel(measurement="speed-differences", washout_s=3.0)
    d = design_channel_h2(rel, channel)
    full = lti_spectrum(rel, d.controller)
    # the augmented swing model (washout states, neutral mode removed) is the full closed loop
    assert d.design.spectrum.max_real == pytest.approx(full.max_real, abs=1e-9)
    assert full.stable and full.n_structural == 1 and d.gain.K.shape == (4, 9)
    assert d.measurement_names[0] == "omega_g1-omega_g10"
    assert 0 < d.gain_margin.upper < np.inf and d.delay_margin_s > 0
    # the swing spectrum of the augmented problem, eigenvalue for eigenvalue
    lam_swing = np.sort_complex(d.design.spectrum.eigenvalues)
    lam_full = full.eigenvalues[np.abs(full.eigenvalues) > 1e-9]
    np.testing.assert_allclose(lam_swing, np.sort_complex(lam_full), atol=1e-7)


def test_channel_problem_without_washout_is_blind(rel: LinearModel) -> None:
    problem = h2_problem(design_plant(rel))
    speeds = channel_h2_problem(problem, WadcChannel(measurement="speeds"))
    assert speeds.shape == (4, 10) and speeds.blind.shape == (10, 1)
    angles = channel_h2_problem(problem, WadcChannel(measurement="angles"))
    assert angles.blind.shape == (9, 0)
    with pytest.raises(ValueError, match="expected n_mac 10"):
        channel_h2_problem(problem, WadcChannel(n_mac=3))
    with pytest.raises(ValueError, match="expected a PMU problem"):
        channel_h2_problem(h2_problem(design_plant(rel), feedback="state"), WadcChannel())


def test_delayed_problem(rel: LinearModel) -> None:
    from baselines.wadc_design import delayed_h2_problem

    problem = h2_problem(design_plant(rel))
    delayed = delayed_h2_problem(problem, 0.8, order=3)
    assert delayed.plant.a.shape[0] == problem.plant.a.shape[0] + 4 * 3
    assert delayed.shape == problem.shape
    # with K = 0 the Padé states are not excited: the same open-loop cost
    zero = np.zeros(problem.shape)
    assert delayed.evaluate(zero).cost == pytest.approx(problem.evaluate(zero).cost, rel=1e-9)
    with pytest.raises(ValueError, match="delay_s: expected a finite value > 0"):
        delayed_h2_problem(problem, 0.0)
