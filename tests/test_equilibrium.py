"""toolbox.equilibrium: the post-disturbance relative equilibrium and the metrics about it."""

from __future__ import annotations

import numpy as np
import pytest

from studies.suite import plant
from toolbox.closedloop import EvaluationConfig, evaluate_nonlinear
from toolbox.controllers import StaticGain, SwitchingControl
from toolbox.dynamics import PowerSystemModel
from toolbox.equilibrium import (
    EquilibriumError,
    MeasurementReference,
    ReferencedSwitching,
    measurement_reference,
    post_disturbance_equilibrium,
    relative_equilibrium,
)
from toolbox.nonlinear import simulate_nonlinear
from toolbox.scenario import LineTrip, Scenario, load_scenario


@pytest.fixture(scope="module")
def model() -> PowerSystemModel:
    return plant().model


def test_no_event_is_the_operating_point(model: PowerSystemModel) -> None:
    eq = post_disturbance_equilibrium(model, Scenario("none", (), 5.0))
    assert np.array_equal(eq.x, model.x0) and not eq.y.any() and eq.acceleration_pu_s == 0.0
    x, a, res, it = relative_equilibrium(model, model.network)
    assert np.allclose(x, model.x0, atol=1e-9) and abs(a) < 1e-12 and it <= 1


def test_paper_fault_equilibrium_is_where_the_plant_goes(model: PowerSystemModel) -> None:
    scenario = load_scenario("paper-fault")
    eq = post_disturbance_equilibrium(model, scenario)
    assert eq.residual < 1e-9 and eq.t_from_s == 0.1
    assert "line 3-4 out" in eq.network
    # the speeds are common (zero in y), the angles moved by up to 0.043 rad (generator 8)
    assert not eq.y[9:].any()
    assert np.abs(eq.y[:9]).max() == pytest.approx(0.0431, abs=1e-4)
    # the plant itself, left alone for 200 s, reaches the same relative point and drifts in
    # common at the computed acceleration (no governors, D = 0)
    tr = simulate_nonlinear(model, scenario, t_end_s=200.0, control_interval_s=0.1, step_s=0.01)
    assert np.abs(tr.y[-1, :9] - eq.y[:9]).max() < 1e-5
    accel = (tr.omega_pu[-1].mean() - tr.omega_pu[-2].mean()) / 0.1
    assert accel == pytest.approx(eq.acceleration_pu_s, rel=1e-4)
    assert eq.acceleration_pu_s == pytest.approx(1.764e-4, rel=1e-3)


def test_p_about_the_new_point_converges_and_settles(model: PowerSystemModel) -> None:
    """After a line trip P_bar about the post-fault point stops growing, and the settling time
    is finite and does not depend on the record; about the pre-fault point it keeps growing."""
    trip = Scenario("trip", (LineTrip(0.1, 16, 17),), 60.0)
    runs = {
        (ref, t_end): evaluate_nonlinear(
            model, trip, config=EvaluationConfig(reference=ref, t_end_s=t_end)
        ).metrics
        for ref in ("post-fault", "pre-fault")
        for t_end in (30.0, 60.0)
    }
    post30, post60 = runs["post-fault", 30.0], runs["post-fault", 60.0]
    assert post60.cumulative_p == pytest.approx(post30.cumulative_p, rel=1e-3)
    assert np.isfinite(post30.settling_time_s) and post30.settling_time_s == post60.settling_time_s
    assert 15.0 < post30.settling_time_s < 30.0
    pre30, pre60 = runs["pre-fault", 30.0], runs["pre-fault", 60.0]
    assert pre60.cumulative_p > 1.3 * pre30.cumulative_p > 1.3 * post30.cumulative_p


def test_pre_fault_reference_is_the_old_metric(model: PowerSystemModel) -> None:
    scenario = load_scenario("paper-fault")
    pre = evaluate_nonlinear(model, scenario, config=EvaluationConfig(reference="pre-fault"))
    post = evaluate_nonlinear(model, scenario)
    assert pre.metrics.cumulative_p == pytest.approx(1139.75, abs=0.01)
    assert pre.metrics.settling_time_s == float("inf")
    assert post.metrics.cumulative_p == pytest.approx(1137.65, abs=0.01)
    # the same run: only the metrics' reference differs
    assert np.array_equal(pre.omega_pu, post.omega_pu)
    assert post.p_index[0] == pre.p_index[0] == 0.0


def test_measurement_reference() -> None:
    ref = MeasurementReference(np.array([1.0, 2.0]), t_from_s=0.1)
    assert np.array_equal(ref.at([0.0, 0.1, 0.2]), [[0, 0], [1, 2], [1, 2]])
    assert np.array_equal(ref.deviation(0.2, np.array([1.0, 1.0])), [0.0, -1.0])


def test_referenced_switching(model: PowerSystemModel) -> None:
    eq = post_disturbance_equilibrium(model, load_scenario("paper-fault"))
    ref = measurement_reference(eq)
    gain = StaticGain(np.ones((4, 19)), name="g")
    scs = SwitchingControl(gain, threshold=1e-4)
    wrapped = ReferencedSwitching(scs, ref)
    assert wrapped.actuated == scs.actuated and wrapped.name == scs.name
    # at the post-fault point the plain SCS sees P > threshold (the offset), the wrapped one 0
    assert bool(scs(1.0, eq.y).wac_on) and not bool(wrapped(1.0, eq.y).wac_on)
    assert not wrapped(1.0, eq.y).u_pu.any()
    assert np.allclose(wrapped(0.0, eq.y).u_pu, scs(0.0, eq.y).u_pu)  # before the fault


def test_newton_failure_is_named(model: PowerSystemModel) -> None:
    with pytest.raises(EquilibriumError, match="did not find the relative equilibrium"):
        relative_equilibrium(model, model.network, max_iterations=0,
                             x_guess=model.x0 + 0.1)  # fmt: skip


def test_reference_option_checked() -> None:
    with pytest.raises(ValueError, match="reference: expected 'post-fault' or 'pre-fault'"):
        EvaluationConfig(reference="post")  # type: ignore[arg-type]


def test_scs_switches_on_p_about_the_new_point(model: PowerSystemModel) -> None:
    """A zero gain inside the SCS (the plant is PSS only): after a line trip its P about the
    pre-fault point stays above the threshold for good, about the post-fault point it falls."""
    trip = Scenario("trip", (LineTrip(0.1, 16, 17),), 40.0)
    scs = SwitchingControl(StaticGain(np.zeros((4, 19)), name="zero"), threshold=1e-3)
    on = {}
    for ref in ("post-fault", "pre-fault"):
        cfg = EvaluationConfig(reference=ref, t_end_s=40.0, delay_s=0.2)
        on[ref] = evaluate_nonlinear(model, trip, scs, config=cfg).wac_on
    assert on["pre-fault"][-50:].all()  # the offset of the new point keeps it on
    assert not on["post-fault"][-50:].any()
    assert on["post-fault"][:15].sum() == 0  # nothing seen before the trip arrives (0.3 s)
    assert on["post-fault"][15:100].any()  # the swing about the new point
