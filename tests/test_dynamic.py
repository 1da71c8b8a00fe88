"""Dynamic controllers: LtiController, its static limit, ZOH, spectra and margins."""

from __future__ import annotations

import control
import numpy as np
import pytest

from toolbox.control.controllers import ControllerError, OutputLimit, StaticGain
from toolbox.control.dynamic import (
    DynamicController,
    LtiController,
    as_controller,
    controller_matrices,
    gain_margin,
    lti_delay_margin,
    lti_spectrum,
    reset_controller,
)
from toolbox.model.dynamics import PowerSystemModel
from toolbox.model.linearize import LinearModel, linearize
from toolbox.simulation.closedloop import evaluate_linear, evaluate_nonlinear, ringdown_states
from toolbox.simulation.delay import delay_margin
from toolbox.simulation.linear import LinearPlant, simulate_linear
from toolbox.simulation.scenario import load_scenario


@pytest.fixture(scope="module")
def rel(ne_model_tuned: PowerSystemModel) -> LinearModel:
    return linearize(ne_model_tuned, relative_angles=True)


def _speed_feedback(gain: float) -> StaticGain:
    """u_i = -gain (omega_i - omega_10) on generators 4-7."""
    k = np.zeros((4, 19))
    for row, gen in enumerate((4, 5, 6, 7)):
        k[row, 9 + gen - 1] = gain
        k[row, 9 + 9] = -gain
    return StaticGain(k, name=f"speed feedback {gain:g}")


def _washout_gain(gain: StaticGain, tw_s: float) -> LtiController:
    """``K`` behind a washout ``s Tw / (1 + s Tw)`` on each of the 19 measurements."""
    m = gain.K.shape[1]
    a = -np.eye(m) / tw_s
    return LtiController(a, np.eye(m) / tw_s, gain.K @ -np.eye(m), gain.K, name="washout + K")


def test_trivial_states_equal_the_static_limit(rel: LinearModel) -> None:
    gain = _speed_feedback(10.0)
    plant = LinearPlant.from_model(rel)
    x0 = ringdown_states(rel, count=3, seed=1)
    ref = simulate_linear(plant, x0, controller=gain, t_end_s=3.0)
    no_state = LtiController.from_static_gain(gain)
    rng = np.random.default_rng(0)
    nc = 3  # states that never reach the output (Cc = 0)
    unseen = LtiController(-np.diag([1.0, 2.0, 3.0]), rng.normal(size=(nc, 19)),
                           np.zeros((4, nc)), gain.K)  # fmt: skip
    for ctl in (no_state, unseen):
        tr = simulate_linear(plant, x0, controller=ctl, t_end_s=3.0)
        assert np.array_equal(tr.x, ref.x) and np.array_equal(tr.u_wac, ref.u_wac)
    assert unseen.state.shape == (3, nc) and np.abs(unseen.state).max() > 0


def test_trivial_states_equal_the_static_limit_nonlinear(
    ne_model_tuned: PowerSystemModel,
) -> None:
    from toolbox.simulation.closedloop import EvaluationConfig

    gain = _speed_feedback(10.0)
    cfg = EvaluationConfig(t_end_s=1.0)
    scen = load_scenario("paper-fault")
    ref = evaluate_nonlinear(ne_model_tuned, scen, gain, config=cfg)
    dyn = evaluate_nonlinear(ne_model_tuned, scen, LtiController.from_static_gain(gain),
                             config=cfg)  # fmt: skip
    assert np.array_equal(ref.omega_pu, dyn.omega_pu) and np.array_equal(ref.u_wac, dyn.u_wac)


def test_zoh_of_an_integrator_is_exact() -> None:
    # u = -(1/s) y: with y held, xc_k = dt sum_{j<k} y_j exactly
    ctl = LtiController([[0.0]], [[1.0]], [[1.0]], [[0.0]], actuated=(4,))
    ctl.reset((2,), dt_s=0.02)
    ys = np.array([[1.0, -2.0], [3.0, 0.5], [0.0, 0.0]])
    us = [ctl(0.02 * k, ys[k][:, None]).u_pu[:, 0] for k in range(3)]
    np.testing.assert_allclose(us[2], -0.02 * (ys[0] + ys[1]), rtol=1e-14)
    assert np.array_equal(us[0], [0.0, 0.0])


def test_washout_controller_forgets_a_constant_input() -> None:
    tw, dt = 3.0, 0.02
    ctl = LtiController([[-1.0 / tw]], [[1.0 / tw]], [[-1.0]], [[1.0]], actuated=(4,))
    ctl.reset((), dt_s=dt)
    u = np.array([ctl(k * dt, np.array([0.7])).u_pu[0] for k in range(200)])
    np.testing.assert_allclose(u, -0.7 * np.exp(-np.arange(200) * dt / tw), rtol=1e-12)


def test_closed_loop_eigenvalues_match_python_control(rel: LinearModel) -> None:
    gain = _speed_feedback(10.0)
    ctl = _washout_gain(gain, 3.0)
    spec = lti_spectrum(rel, ctl)
    b = rel.B_vref[:, [rel.exciter_gens.index(g) for g in (4, 5, 6, 7)]]
    plant = control.ss(rel.A, b, rel.C, np.zeros((19, 4)))
    cl = control.feedback(plant, ctl.statespace())
    ref = np.sort_complex(control.poles(cl))
    assert spec.eigenvalues.size == ref.size == rel.n_states + 19
    np.testing.assert_allclose(np.sort_complex(spec.eigenvalues), ref, atol=1e-7)
    # a StateSpace is accepted directly, with the same spectrum and trajectories
    sys = ctl.statespace()
    assert np.allclose(np.sort_complex(lti_spectrum(rel, sys).eigenvalues), ref, atol=1e-7)
    x0 = ringdown_states(rel, count=1, seed=0)[0]
    a = evaluate_linear(rel, x0, ctl)
    b_run = evaluate_linear(rel, x0, sys)
    assert np.array_equal(a.u_wac, b_run.u_wac)
    assert a.metrics.interarea_zeta == pytest.approx(spec.interarea_zeta)


def test_static_gain_spectrum_is_the_static_case(rel: LinearModel) -> None:
    gain = _speed_feedback(10.0)
    lam = np.linalg.eigvals(rel.A - rel.B_vref[:, [3, 4, 5, 6]] @ gain.K @ rel.C)
    spec = lti_spectrum(rel, gain)
    np.testing.assert_allclose(np.sort_complex(spec.eigenvalues), np.sort_complex(lam),
                               atol=1e-9)  # fmt: skip
    assert spec.n_structural == 1 and spec.stable  # the common-mode angle, blind gain


def test_delayed_spectrum_exact_and_pade_agree(rel: LinearModel) -> None:
    ctl = _washout_gain(_speed_feedback(10.0), 3.0)
    exact = lti_spectrum(rel, ctl, delay_s=0.3)
    pade = lti_spectrum(rel, ctl, delay_s=0.3, method="pade")
    assert exact.method == "exact" and pade.method == "pade"
    assert exact.interarea_zeta == pytest.approx(pade.interarea_zeta, abs=1e-6)
    assert exact.max_real == pytest.approx(pade.max_real, abs=1e-6)


def test_gain_margin_scales_with_the_gain(rel: LinearModel) -> None:
    gm = gain_margin(rel, _speed_feedback(10.0))
    gm2 = gain_margin(rel, _speed_feedback(20.0))
    assert np.isfinite(gm.upper) and gm.lower == 0.0
    assert gm2.upper == pytest.approx(gm.upper / 2, rel=1e-3)
    below = lti_spectrum(rel, _speed_feedback(10.0), scale=gm.upper * 0.999)
    above = lti_spectrum(rel, _speed_feedback(10.0), scale=gm.upper * 1.001)
    assert below.stable and not above.stable


def test_delay_margin_matches_the_scan(rel: LinearModel) -> None:
    from toolbox.control.dynamic import _deflate, _loop_matrices

    gain = _speed_feedback(20.0)
    tau = lti_delay_margin(rel, gain, tau_max_s=1.0)
    a0, b_d = _loop_matrices(rel, gain)
    ar, br, _ = _deflate(a0, b_d)
    ref = delay_margin(ar, br, tau_max_s=1.0, scan_step_s=0.05, tol_s=1e-3)
    assert 0.9 < tau < 0.97 and tau == pytest.approx(ref, abs=2e-3)
    assert lti_delay_margin(rel, _speed_feedback(10.0), tau_max_s=1.0) == 1.0


def test_reset_reaches_inside_wrappers_and_errors() -> None:
    ctl = LtiController([[-1.0]], [[1.0]], [[1.0]], [[0.0]], actuated=(4,), name="lag")
    assert isinstance(ctl, DynamicController)
    with pytest.raises(ControllerError, match="call reset"):
        ctl(0.0, np.array([1.0]))
    limited = OutputLimit(ctl, 0.1)
    reset_controller(limited, (5,), dt_s=0.02)
    assert ctl.state.shape == (5, 1)
    reset_controller(_speed_feedback(1.0), (), dt_s=0.02)  # a pure controller: nothing to do
    with pytest.raises(ControllerError, match="expected shape"):
        ctl(0.0, np.ones((4, 1)))
    discrete = LtiController([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt_s=0.05, actuated=(4,))
    with pytest.raises(ControllerError, match="runs every 0.05 s"):
        discrete.reset((), dt_s=0.02)
    with pytest.raises(ControllerError, match="dt=True"):
        LtiController.from_statespace(control.ss([[0.5]], [[1]], [[1]], [[0]], dt=True))
    with pytest.raises(ControllerError, match="D: expected a matrix of shape"):
        LtiController([[0.0]], [[1.0]], [[1.0]], [[0.0], [1.0]], actuated=(4,))
    with pytest.raises(ControllerError, match="dt_s: expected None"):
        LtiController([[0.0]], [[1.0]], [[1.0]], [[0.0]], dt_s=-1.0, actuated=(4,))
    with pytest.raises(ControllerError, match="call reset"):
        _ = LtiController([[0.0]], [[1.0]], [[1.0]], [[0.0]], actuated=(4,)).state


def test_discrete_controller_and_its_continuous_equivalent() -> None:
    cont = LtiController([[-2.0]], [[1.0]], [[3.0]], [[0.5]], actuated=(4,))
    phi, gamma, c, d = cont.discretized(0.1)
    disc = LtiController(phi, gamma, c, d, dt_s=0.1, actuated=(4,))
    back = disc.continuous()
    np.testing.assert_allclose(back[0], [[-2.0]], rtol=1e-10)
    np.testing.assert_allclose(back[1], [[1.0]], rtol=1e-10)
    assert controller_matrices(OutputLimit(disc, 0.1)) is not None
    assert controller_matrices(lambda t, y: y) is None
    assert as_controller(None) is None
    unstable_log = LtiController([[-0.5]], [[1.0]], [[1.0]], [[0.0]], dt_s=0.1, actuated=(4,))
    with pytest.raises(ControllerError, match="negative real axis"):
        unstable_log.continuous()


def test_spectrum_errors(rel: LinearModel) -> None:
    with pytest.raises(ControllerError, match="expected an LTI controller"):
        lti_spectrum(rel, lambda t, y: y)
    with pytest.raises(ControllerError, match="expected 19 inputs"):
        lti_spectrum(rel, StaticGain(np.zeros((4, 3))))
    with pytest.raises(ControllerError, match="method"):
        lti_spectrum(rel, _speed_feedback(1.0), delay_s=0.1, method="bogus")  # type: ignore[arg-type]
    with pytest.raises(ControllerError, match="delay_s"):
        lti_spectrum(rel, _speed_feedback(1.0), delay_s=-1.0)
