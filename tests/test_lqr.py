"""baselines.lqr: P(t) as a quadratic form, the swing model, the H2 cost, the centralized LQR."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.lqr import (
    DesignConfig,
    DesignPlant,
    as_static_gain,
    design_plant,
    h2_problem,
    lqr_design,
    p_index_matrix,
    simulate_state_feedback,
)
from toolbox.control.controllers import ControllerError
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize
from toolbox.simulation.closedloop import evaluate_linear, ringdown_states
from toolbox.simulation.metrics import PIndexWeights, p_index


@pytest.fixture(scope="module")
def lin(ne_model_tuned: PowerSystemModel) -> LinearModel:
    return linearize(ne_model_tuned, relative_angles=True)


@pytest.fixture(scope="module")
def plant(lin: LinearModel) -> DesignPlant:
    return design_plant(lin)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-0.5, 0.5), min_size=19, max_size=19),
    st.sampled_from([None, 0.3]),
)
def test_p_index_matrix_is_the_quadratic_form(y: list[float], kappa: float | None) -> None:
    weights = PIndexWeights(kappa1=kappa, kappa2=kappa, kappa3=None)
    q = p_index_matrix(10, weights=weights)
    yy = np.array(y) * np.r_[np.ones(9), np.full(10, 1e-2)]
    assert yy @ q @ yy == pytest.approx(
        float(p_index(yy, n_mac=10, weights=weights)), rel=1e-12, abs=1e-15
    )


def test_p_index_matrix_ignores_a_uniform_speed() -> None:
    q = p_index_matrix(10)
    uniform = np.r_[np.zeros(9), np.ones(10)]
    assert uniform @ q @ uniform == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(q, q.T) and np.linalg.eigvalsh(q).min() > -1e-9
    with pytest.raises(ValueError, match="n_mac"):
        p_index_matrix(1)
    with pytest.raises(ValueError, match="reference_index"):
        p_index_matrix(10, reference_index=10)


def test_swing_model_is_the_spectral_complement(lin: LinearModel, plant: DesignPlant) -> None:
    u, t = plant.basis, plant.coordinates
    assert plant.n_swing == lin.n_states - 1
    assert abs(plant.neutral_eigenvalues[0]) < 1e-9
    np.testing.assert_allclose(t @ u, np.eye(plant.n_swing), atol=1e-10)
    np.testing.assert_allclose(t @ plant.neutral_right, 0.0, atol=1e-10)
    scale = np.abs(lin.A).max()
    assert np.abs(lin.A @ u - u @ plant.a).max() < 1e-12 * scale
    assert np.abs(t @ lin.A - plant.a @ t).max() < 1e-12 * scale
    full = np.sort_complex(np.linalg.eigvals(lin.A))
    both = np.sort_complex(np.r_[np.linalg.eigvals(plant.a), plant.neutral_eigenvalues])
    np.testing.assert_allclose(full, both, atol=1e-7)
    # the neutral mode is a uniform speed change: the PMU sees equal speeds and no angles
    cv = lin.C @ plant.neutral_right[:, 0]
    assert np.abs(cv[:9]).max() < 1e-10 and np.ptp(cv[9:]) < 1e-10
    assert plant.open_loop_cost == pytest.approx(7196.362, rel=1e-6)


def test_lqr_equals_python_control(plant: DesignPlant) -> None:
    for acts, cost, ia_zeta in [("all", 4242.477, 0.2245), ((4, 5, 6, 7), 5246.377, 0.1807)]:
        d = lqr_design(plant, actuated=acts)
        p = len(d.problem.actuated)
        k_ref, s_ref, _ = control.lqr(plant.a, d.problem.b, plant.q, plant.config.rho * np.eye(p))
        np.testing.assert_allclose(d.K_swing, k_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d.K, k_ref @ plant.coordinates, rtol=1e-12, atol=1e-12)
        assert d.cost == pytest.approx(float(np.trace(plant.b2.T @ s_ref @ plant.b2)), rel=1e-12)
        assert d.problem.evaluate(d.K).cost == pytest.approx(d.cost, rel=1e-8)
        assert d.cost == pytest.approx(cost, rel=1e-6)
        assert d.spectrum.hurwitz and d.spectrum.zoh_spectral_radius < 1.0
        assert d.spectrum.interarea_zeta == pytest.approx(ia_zeta, abs=1e-4)
        # the full model: the neutral eigenvalue plus the swing spectrum
        cols = [plant.model.exciter_gens.index(g) for g in d.problem.actuated]
        lam = np.linalg.eigvals(plant.model.A - plant.model.B_vref[:, cols] @ d.K)
        assert np.sum(np.abs(lam) < 1e-8) == 1
        assert np.sort(lam.real)[-2] == pytest.approx(d.spectrum.max_real, abs=1e-9)
        np.testing.assert_allclose(d.K @ plant.neutral_right, 0.0, atol=1e-9)


def test_h2_gradient_matches_central_differences(plant: DesignPlant) -> None:
    rng = np.random.default_rng(1)
    for feedback, size in [("pmu", 2e-3), ("state", 2e-3)]:
        problem = h2_problem(plant, feedback=feedback)  # type: ignore[arg-type]
        k = problem.project(size * rng.normal(size=problem.shape))
        ev = problem.evaluate(k)
        assert ev.gradient is not None and np.isfinite(ev.cost)
        for _ in range(3):
            d = problem.project(rng.normal(size=problem.shape))
            h = 1e-5
            hi = problem.evaluate(k + h * d, gradient=False).cost
            lo = problem.evaluate(k - h * d, gradient=False).cost
            assert float(np.sum(ev.gradient * d)) == pytest.approx((hi - lo) / (2 * h), rel=2e-4)


def test_gradient_vanishes_at_the_lqr_optimum(plant: DesignPlant) -> None:
    d = lqr_design(plant, actuated=(4, 5, 6, 7))
    g = d.problem.evaluate(d.K).gradient
    at_zero = d.problem.evaluate(np.zeros(d.problem.shape)).gradient
    assert g is not None and at_zero is not None
    assert np.linalg.norm(g) < 1e-6 * np.linalg.norm(at_zero)


def test_unstable_gain_costs_infinity(plant: DesignPlant) -> None:
    problem = h2_problem(plant)
    k = problem.project(np.full(problem.shape, 50.0))
    ev = problem.evaluate(k)
    assert ev.cost == float("inf") and ev.gradient is None and ev.max_real > 0


def test_state_feedback_time_response(lin: LinearModel, plant: DesignPlant) -> None:
    x0 = ringdown_states(lin, count=1, seed=0)[0]
    zero = simulate_state_feedback(lin, np.zeros((4, lin.n_states)), x0, actuated=(4, 5, 6, 7))
    pss = evaluate_linear(lin, x0)
    np.testing.assert_allclose(zero.omega_pu, pss.omega_pu, atol=1e-10)
    assert zero.metrics.cumulative_p == pytest.approx(pss.metrics.cumulative_p, rel=1e-8)
    d = lqr_design(plant, actuated=(4, 5, 6, 7))
    res = simulate_state_feedback(lin, d.K, x0, actuated=(4, 5, 6, 7), name=d.name)
    assert res.metrics.cumulative_p < 0.5 * pss.metrics.cumulative_p
    assert res.metrics.links == 10 and not res.metrics.diverged
    assert res.u_wac.shape == (501, 4) and res.plant == "linear (full-state feedback)"


def test_pmu_gain_is_a_static_gain_for_the_evaluator(plant: DesignPlant) -> None:
    problem = h2_problem(plant)
    gain = as_static_gain(problem, np.zeros(problem.shape), name="zero")
    assert gain.actuated == (4, 5, 6, 7) and gain.K.shape == (4, 19)
    with pytest.raises(ControllerError, match="PMU-implementable"):
        as_static_gain(h2_problem(plant, feedback="state"), np.zeros((4, 93)), name="x")


def test_errors_name_the_argument(ne_model_tuned: PowerSystemModel, plant: DesignPlant) -> None:
    with pytest.raises(ValueError, match="relative_angles"):
        design_plant(linearize(ne_model_tuned))
    with pytest.raises(ValueError, match="rho"):
        DesignConfig(rho=0.0)
    with pytest.raises(ValueError, match="regularization"):
        DesignConfig(regularization=-1.0)
    with pytest.raises(ControllerError, match=r"actuated: generators \[10\] have no exciter"):
        h2_problem(plant, actuated=(4, 10))
    with pytest.raises(ControllerError, match="actuated: expected distinct"):
        h2_problem(plant, actuated=(4, 4))
    with pytest.raises(ValueError, match="feedback"):
        h2_problem(plant, feedback="modal")  # type: ignore[arg-type]
    problem = h2_problem(plant)
    with pytest.raises(ControllerError, match=r"K: expected shape \(4, 19\)"):
        problem.evaluate(np.zeros((4, 93)))
    with pytest.raises(ControllerError, match="K: expected finite"):
        problem.evaluate(np.full((4, 19), np.nan))
    with pytest.raises(ControllerError, match="blind to the neutral mode"):
        problem.evaluate(np.c_[np.zeros((4, 9)), np.ones((4, 10))])
    with pytest.raises(ControllerError, match="K: expected shape"):
        simulate_state_feedback(plant.model, np.zeros((4, 19)), np.zeros(93), actuated=(4, 5, 6, 7))
