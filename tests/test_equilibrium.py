"""toolbox.model.equilibrium: the post-disturbance relative equilibrium and the metrics about it."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from studies.cli import main
from studies.suite import plant
from tests.small_cases import two_bus_case
from tests.test_governor import governors
from toolbox.control.controllers import StaticGain, SwitchingControl
from toolbox.model.case import load_case
from toolbox.model.dynamics import PowerSystemModel, build_model
from toolbox.model.equilibrium import (
    EquilibriumError,
    MeasurementReference,
    ReferencedSwitching,
    common_speed_restored,
    measurement_reference,
    post_disturbance_equilibrium,
    relative_equilibrium,
    speed_offset_equilibrium,
)
from toolbox.model.loadflow import solve_load_flow
from toolbox.simulation.closedloop import EvaluationConfig, evaluate_nonlinear
from toolbox.simulation.nonlinear import simulate_nonlinear
from toolbox.simulation.scenario import LineTrip, LoadStep, Scenario, load_scenario

CASES = Path(__file__).resolve().parents[1] / "toolbox" / "cases"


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


# -- a restored common speed: governors (droop) and damping ------------------------------------


@pytest.fixture(scope="module")
def gov_model() -> PowerSystemModel:
    """new-england-governors with the tuned PSS: the evaluator's plant of that case."""
    return plant("new-england-governors").model


def test_common_speed_restored(model: PowerSystemModel, gov_model: PowerSystemModel) -> None:
    assert not common_speed_restored(model)
    assert common_speed_restored(gov_model)
    assert common_speed_restored(build_model(load_case("two-area")))  # D = 6.5 pu, no governor
    base_loaded = load_case("new-england-governors")
    assert base_loaded.governor is not None
    gov = dataclasses.replace(base_loaded.governor, inv_droop_pu=np.zeros(10))
    assert not common_speed_restored(build_model(base_loaded.with_governor(gov)))  # 1/R = 0


def test_each_form_refuses_the_other_kind_of_model(
    model: PowerSystemModel, gov_model: PowerSystemModel
) -> None:
    with pytest.raises(ValueError, match="model: its governors .* restore the common speed"):
        relative_equilibrium(gov_model, gov_model.network)
    with pytest.raises(ValueError, match="model: nothing restores its common speed"):
        speed_offset_equilibrium(model, model.network)
    with pytest.raises(EquilibriumError, match="did not find the equilibrium at a common speed"):
        speed_offset_equilibrium(gov_model, gov_model.network, max_iterations=0,
                                 x_guess=gov_model.x0 + 0.1)  # fmt: skip


def test_no_event_with_governors_is_the_operating_point(gov_model: PowerSystemModel) -> None:
    x, w_c, res, it = speed_offset_equilibrium(gov_model, gov_model.network)
    assert np.allclose(x, gov_model.x0, atol=1e-9) and abs(w_c) < 1e-12 and it <= 1


@pytest.mark.parametrize(("inv_droop", "damping"), [(20.0, 0.0), (20.0, 2.0), (None, 2.0)])
def test_speed_offset_is_the_droop(inv_droop: float | None, damping: float) -> None:
    """One round-rotor machine (x_q = x_d = 1 pu, no saturation, constant E_fd: in steady
    state a voltage E_fd behind j x_d) feeds an isolated resistive load; after a load step dP the
    equilibrium is where droop and damping take up the new power, in closed form:
    w_c = -(P_e,new - P_m0) / (1/R + D)."""
    base = two_bus_case(p_load_pu=0.5, x_pu=0.1)
    mac = dataclasses.replace(base.machine, xd_pu=[1.0], xq_pu=[1.0], d0_pu=[damping])
    case = dataclasses.replace(base, machine=mac)
    if inv_droop is not None:
        case = case.with_governor(governors([1], inv_droop_pu=inv_droop))
    lf = solve_load_flow(case)
    m = build_model(case, load_flow=lf)
    dp = 0.1
    scenario = Scenario("load-step", (LoadStep(t_s=1.0, bus=2, dp_pu=dp),), 5.0)
    eq = post_disturbance_equilibrium(m, scenario, reference_gen=1)
    y_load = (0.5 + dp) / lf.v_pu[1] ** 2
    current = m.efd_fixed_pu[0] / abs(1j * (1.0 + 0.1) + 1.0 / y_load)
    p_e_new = current**2 / y_load
    gain = (inv_droop or 0.0) + damping
    w_want = -(p_e_new - m.p_mech_pu[0]) / gain
    assert -dp / gain < w_want < -0.2 * dp / gain  # the voltage sags: 44 % of dP is drawn
    assert eq.speed_offset_pu == pytest.approx(w_want, rel=1e-8)
    assert eq.acceleration_pu_s == 0.0 and eq.residual < 1e-9
    np.testing.assert_allclose(eq.y, [w_want], rtol=1e-8)  # one machine: its speed only


@pytest.mark.parametrize(("pss", "t_end_s", "tol"), [("none", 200.0, 1e-6), ("tuned", 300.0, 2e-5)])
def test_governed_paper_fault_equilibrium_is_where_the_plant_settles(
    pss: str, t_end_s: float, tol: float
) -> None:
    """new-england-governors: the post-fault point is a true equilibrium at a common speed
    offset, and a long run of the plant ends on it (states, relative angles and speeds). The
    runs are long because of the slow governor mode (0.095 Hz, zeta 0.115 without PSS, 0.065
    with the tuned PSS): a 60 s run is still 3.6 mrad (8 mrad) away."""
    case = load_case("new-england-governors")
    m = plant("new-england-governors").model if pss == "tuned" else build_model(case)
    scenario = load_scenario("paper-fault")
    eq = post_disturbance_equilibrium(m, scenario)
    assert eq.residual < 1e-9 and eq.acceleration_pu_s == 0.0 and eq.t_from_s == 0.1
    assert eq.speed_offset_pu == pytest.approx(3.681e-5, rel=1e-3)  # the same with or without PSS
    np.testing.assert_allclose(eq.y[9:], eq.speed_offset_pu, rtol=1e-9)
    tr = simulate_nonlinear(m, scenario, t_end_s=t_end_s, control_interval_s=0.1, step_s=0.01)
    assert not tr.diverged
    assert np.abs(tr.y[-1] - eq.y).max() < tol
    g = m.layout.groups
    rest = np.arange(g["eq_prime"].start, m.n_states)  # every state but the angles and speeds
    assert np.abs(tr.x[-1, rest] - eq.x[rest]).max() < 10 * tol  # the exciters last (E_fd 1.8)
    # the largest relative-angle shift (generator 8); the drifting relative equilibrium that
    # this point replaces lay 4.2 mrad (12.6 mrad with the tuned PSS) away from it
    assert np.abs(eq.y[:9]).max() == pytest.approx(0.0323, abs=1e-4)


def test_damped_two_area_equilibrium_is_where_the_plant_settles() -> None:
    """two-area (D = 6.5 pu, no governors): the damping restores the common speed too."""
    case = load_case("two-area")
    m = build_model(case)
    scenario = load_scenario(CASES / "two_area" / "sw_con.toml", case=case)
    eq = post_disturbance_equilibrium(m, scenario, reference_gen=1)
    assert eq.acceleration_pu_s == 0.0
    assert eq.speed_offset_pu == pytest.approx(2.1136e-3, rel=1e-4)
    tr = simulate_nonlinear(m, scenario, t_end_s=60.0, reference_gen=1)
    assert np.abs(tr.y[-1] - eq.y).max() < 2e-7


def test_governed_settling_time_is_finite_and_does_not_depend_on_the_record(
    gov_model: PowerSystemModel,
) -> None:
    """About the true post-fault point the inter-area angle of new-england-governors settles
    in 20.92 s, whatever the record beyond that (the drifting relative equilibrium gave
    26.54 s). A 10 s record is too short for either (the swing is still 17 % of its peak)."""
    scenario = load_scenario("paper-fault")
    settle = {
        t_end: evaluate_nonlinear(
            gov_model, scenario, config=EvaluationConfig(t_end_s=t_end)
        ).metrics.settling_time_s
        for t_end in (30.0, 60.0)
    }
    assert settle[30.0] == settle[60.0] == pytest.approx(20.92, abs=0.01)


def test_cli_settling_time_with_governors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--case", "new-england-governors", "--plant", "nonlinear", "--scenario",
            "paper-fault", "--t-end", "30"]  # fmt: skip
    assert main(["simulate", *argv, "--out", str(tmp_path / "run.npz")]) == 0
    metrics = json.loads((tmp_path / "run.metrics.json").read_text())
    assert metrics["settling_time_s"] == pytest.approx(20.92, abs=0.01)
    capsys.readouterr()
    assert main(["evaluate", *argv, "--format", "csv"]) == 0
    table = pd.read_csv(io.StringIO(capsys.readouterr().out))
    assert table["settling_time_s"].tolist() == [metrics["settling_time_s"]]
