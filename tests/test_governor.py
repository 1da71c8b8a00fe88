"""PST's turbine-governor ``tg``: the case table, the model, its linearization, the kernel, the
droop steady state of a single machine, and the paper fault with and without governors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tests.small_cases import two_bus_case
from toolbox.model.case import (
    Case,
    CaseDataError,
    GovernorData,
    load_case,
    validate_case,
    write_case,
)
from toolbox.model.dynamics import ModelError, PowerSystemModel, build_model
from toolbox.model.linearize import complex_step_jacobians, linearize
from toolbox.model.loadflow import solve_load_flow
from toolbox.simulation.nonlinear import rhs_numba, simulate_nonlinear
from toolbox.simulation.scenario import LoadStep, Scenario, load_scenario

GOVERNOR_GROUPS = ("tg_servo", "tg_lead", "tg_reheat")


def governors(
    gens: list[int],
    *,
    inv_droop_pu: float = 20.0,
    t_max_pu: float = 1.2,
    ts_s: float = 0.1,
    tc_s: float = 0.5,
    t3_s: float = 0.0,
    t4_s: float = 1.25,
    t5_s: float = 5.0,
    wf_pu: float = 1.0,
) -> GovernorData:
    """The same governor row on every machine of ``gens``."""
    n = len(gens)
    return GovernorData(
        tg_type=np.ones(n, dtype=np.int64),
        gen=np.array(gens, dtype=np.int64),
        wf_pu=np.full(n, wf_pu),
        inv_droop_pu=np.full(n, inv_droop_pu),
        t_max_pu=np.full(n, t_max_pu),
        ts_s=np.full(n, ts_s),
        tc_s=np.full(n, tc_s),
        t3_s=np.full(n, t3_s),
        t4_s=np.full(n, t4_s),
        t5_s=np.full(n, t5_s),
    )


@pytest.fixture(scope="module")
def gov_case() -> Case:
    return load_case("new-england-governors")


@pytest.fixture(scope="module")
def gov_model(gov_case: Case) -> PowerSystemModel:
    return build_model(gov_case)


# -- case data ---------------------------------------------------------------------------------


def test_packaged_case_is_new_england_plus_governors(gov_case: Case, ne_case: Case) -> None:
    for table in ("bus", "line", "machine", "exciter"):
        assert getattr(gov_case, table) == getattr(ne_case, table), table
    assert ne_case.governor is None and ne_case.n_gov == 0
    assert gov_case.n_gov == 10
    assert gov_case.governor == governors(list(range(1, 11)))
    assert (gov_case.base_mva, gov_case.base_freq_hz) == (ne_case.base_mva, ne_case.base_freq_hz)
    assert "d2asbeg.m" in gov_case.source and "datane_hiskens.m" in gov_case.source


def test_governor_table_round_trip(ne_case: Case, tmp_path: Path) -> None:
    case = ne_case.with_governor(governors([2, 5, 7], t3_s=0.3, t4_s=-1.0, wf_pu=1.01))
    assert load_case(write_case(case, tmp_path / "c")) == case
    # a case without governors removes the file left by the one before
    assert load_case(write_case(ne_case, tmp_path / "c")).governor is None
    assert not (tmp_path / "c" / "governor.csv").exists()
    assert ne_case.governor is None  # with_governor returned a copy


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("tg_type", 2, r"field 'tg_type': expected 1 \(PST's simple turbine-governor tg"),
        ("gen", 11, r"field 'gen': expected a machine number, got 11"),
        ("wf_pu", 0.0, r"field 'wf_pu': expected > 0"),
        ("inv_droop_pu", -1.0, r"field 'inv_droop_pu': expected >= 0 \(1/R\)"),
        ("t_max_pu", 0.0, r"field 't_max_pu': expected > 0"),
        ("ts_s", 0.0, r"field 'ts_s': expected > 0"),
        ("tc_s", 0.0, r"field 'tc_s': expected > 0"),
        ("t5_s", 0.0, r"field 't5_s': expected > 0"),
        ("t3_s", -0.1, r"field 't3_s': expected >= 0"),
        ("t4_s", np.inf, r"field 't4_s': expected a finite number"),
    ],
)
def test_governor_table_errors(ne_case: Case, field: str, value: float, match: str) -> None:
    gov = governors([1, 2])
    column = getattr(gov, field).copy()
    column[0] = value
    bad = dataclasses.replace(gov, **{field: column})
    where = rf"governor table, row 1 \(governor on gen {bad.gen[0]}\), "
    with pytest.raises(CaseDataError, match=where + match):
        ne_case.with_governor(bad)
    with pytest.raises(CaseDataError, match=where + match):
        validate_case(dataclasses.replace(ne_case, governor=bad))


def test_two_governors_on_one_machine(ne_case: Case) -> None:
    match = r"row 2 \(governor on gen 3\), field 'gen': expected a machine without another governor"
    with pytest.raises(CaseDataError, match=match):
        ne_case.with_governor(governors([3, 3]))


def test_governor_file_columns(ne_case: Case, tmp_path: Path) -> None:
    folder = write_case(ne_case.with_governor(governors([1])), tmp_path / "c")
    path = folder / "governor.csv"
    text = path.read_text().replace("inv_droop_pu", "droop")
    path.write_text(text)
    with pytest.raises(CaseDataError, match=r"governor table .*missing: inv_droop_pu"):
        load_case(folder)


# -- the model ---------------------------------------------------------------------------------


def test_model_without_governors_has_no_governor_states(ne_model: PowerSystemModel) -> None:
    assert ne_model.governor_gens == () and ne_model.n_gov == 0
    assert ne_model.n_states == 67
    for group in GOVERNOR_GROUPS:
        assert ne_model.layout.groups[group].stop == ne_model.layout.groups[group].start


def test_governor_states_and_equilibrium(
    gov_model: PowerSystemModel, ne_model: PowerSystemModel
) -> None:
    m = gov_model
    assert m.governor_gens == tuple(range(1, 11)) and m.n_states == 67 + 30
    # the governors come after every other state, which keep their place and value
    assert m.layout.names[:67] == ne_model.layout.names
    np.testing.assert_array_equal(m.x0[:67], ne_model.x0)
    assert np.abs(m.f(m.x0)).max() < 1e-9
    g = m.layout.groups
    pm = ne_model.p_mech_pu
    # T_3 = 0: lead state = servo = p_m0; reheat state (1 - T_4/T_5) p_m0
    np.testing.assert_allclose(m.x0[g["tg_servo"]], pm, rtol=1e-15)
    np.testing.assert_allclose(m.x0[g["tg_lead"]], pm, rtol=1e-15)
    np.testing.assert_allclose(m.x0[g["tg_reheat"]], 0.75 * pm, rtol=1e-15)
    assert m.layout.index("tg_reheat_g10") == m.n_states - 1


def test_speed_set_point_keeps_the_equilibrium(ne_case: Case) -> None:
    m = build_model(ne_case.with_governor(governors([4, 9], wf_pu=1.02, t3_s=2.0, t4_s=0.3)))
    assert np.abs(m.f(m.x0)).max() < 1e-9


def test_operating_point_beyond_t_max(ne_case: Case) -> None:
    # generator 10 runs at 1.006 pu of its base: PST's T_max = 1.0 cannot hold it
    match = r"governor: the mechanical power \[1\.0063\] pu .* generators \[10\]"
    with pytest.raises(ModelError, match=match):
        build_model(ne_case.with_governor(governors([9, 10], t_max_pu=1.0)))


def test_power_order_limits(gov_model: PowerSystemModel) -> None:
    m = gov_model
    i_w, i_s = m.layout.index("omega_g3"), m.layout.index("tg_servo_g3")
    servo0, t_s = m.x0[i_s], 0.1
    x = np.array(m.x0)
    x[i_w] = 1.0 + 1e-3  # inside the limits: order = p_m0 - 20 * 1e-3
    assert m.f(x)[i_s] == pytest.approx(-20e-3 / t_s, rel=1e-12)
    for dw, order in ((0.2, 0.0), (0.5, 0.0), (-0.2, 1.2)):  # clipped to [0, T_max]
        x[i_w] = 1.0 + dw
        assert m.f(x)[i_s] == pytest.approx((order - servo0) / t_s, rel=1e-12)


def test_governor_drives_the_swing_equation(gov_model: PowerSystemModel) -> None:
    m = gov_model
    lay = m.layout
    x = np.array(m.x0)
    x[lay.index("tg_reheat_g5")] += 0.01  # p_m = tg_reheat + (T_4/T_5) y_gov: +0.01 pu
    x[lay.index("tg_lead_g6")] += 0.01  # +0.25 * 0.01 pu (T_4/T_5 = 0.25)
    dw = m.f(x)[lay.groups["omega"]]
    two_h = 2.0 * m.case.machine.h_s
    want = np.eye(10)[4] * 0.01 + np.eye(10)[5] * 0.0025
    np.testing.assert_allclose(dw * two_h, want, atol=1e-12)
    # u_pm is added to the turbine's output
    u = np.zeros(10)
    u[2] = 0.02
    np.testing.assert_allclose(m.f(m.x0, u_pm=u)[lay.groups["omega"]] * two_h, u, atol=1e-12)


def test_batched_and_complex_evaluation(gov_model: PowerSystemModel) -> None:
    m = gov_model
    rng = np.random.default_rng(3)
    xs = m.x0 + 1e-2 * rng.normal(size=(4, m.n_states))
    np.testing.assert_allclose(m.f(xs), np.stack([m.f(x) for x in xs]), rtol=1e-12, atol=1e-12)
    h = 1e-20
    g = m.layout.groups["tg_servo"]
    xc = xs[0].astype(complex)
    xc[g.start] += 1j * h
    np.testing.assert_allclose(m.f(xc).real, m.f(xs[0]), rtol=1e-12, atol=1e-13)


# -- linearization -----------------------------------------------------------------------------


def test_linearization_matches_finite_differences(gov_model: PowerSystemModel) -> None:
    """Complex-step A, B_vref, B_pm against central differences of f, on the governor rows and
    columns and the speed rows (the governors' inputs and outputs)."""
    m = gov_model
    a, b_vref, b_pm = complex_step_jacobians(m)
    lay = m.layout
    rows = np.r_[
        np.arange(lay.groups["omega"].start, lay.groups["omega"].stop),
        np.arange(lay.groups["tg_servo"].start, lay.groups["tg_reheat"].stop),
    ]
    h = 1e-6
    n = m.n_states
    steps = np.eye(n) * h
    fd_a = (m.f(m.x0 + steps) - m.f(m.x0 - steps)).T / (2 * h)
    np.testing.assert_allclose(a[rows], fd_a[rows], rtol=1e-6, atol=1e-7)
    eye_u = np.eye(m.n_mac) * h
    base = np.tile(m.x0, (m.n_mac, 1))
    fd_pm = (m.f(base, u_pm=eye_u) - m.f(base, u_pm=-eye_u)).T / (2 * h)
    np.testing.assert_allclose(b_pm[rows], fd_pm[rows], rtol=1e-6, atol=1e-7)
    eye_v = np.eye(m.n_exc) * h
    base = np.tile(m.x0, (m.n_exc, 1))
    fd_v = (m.f(base, u_vref=eye_v) - m.f(base, u_vref=-eye_v)).T / (2 * h)
    np.testing.assert_allclose(b_vref[rows], fd_v[rows], rtol=1e-6, atol=1e-7)
    # the governor states feed nothing but their own block and their machine's speed
    gov_cols = np.arange(lay.groups["tg_servo"].start, lay.groups["tg_reheat"].stop)
    others = np.setdiff1d(np.arange(n), rows)
    assert np.abs(a[np.ix_(others, gov_cols)]).max() == 0.0


@pytest.mark.parametrize("gen", [1, 7])
def test_governor_transfer_function(gov_model: PowerSystemModel, gen: int) -> None:
    """From the linear model: p_m(s) / omega(s) = -(1/R) / (1 + s T_s) * (1 + s T_3)/(1 + s T_c)
    * (1 + s T_4)/(1 + s T_5), the block of PST's tg."""
    m = gov_model
    a = linearize(m).A
    lay = m.layout
    gov_idx = [lay.index(f"{g}_g{gen}") for g in GOVERNOR_GROUPS]
    w = lay.index(f"omega_g{gen}")
    two_h = 2.0 * m.case.machine.h_s[gen - 1]
    a_gg, a_gw = a[np.ix_(gov_idx, gov_idx)], a[gov_idx, w]
    c_g = two_h * a[w, gov_idx]  # d(omega)/dt = p_m / 2H + ...
    for s in (0.05j, 1.0j, 3.9j, 0.3 + 2.0j, 20.0j):
        got = c_g @ np.linalg.solve(s * np.eye(3) - a_gg, a_gw)
        want = -20.0 / (1 + 0.1 * s) * 1.0 / (1 + 0.5 * s) * (1 + 1.25 * s) / (1 + 5.0 * s)
        assert got == pytest.approx(want, rel=1e-10)


def test_governors_remove_the_speed_zero_eigenvalue(
    gov_model: PowerSystemModel, ne_model: PowerSystemModel
) -> None:
    without = np.sort(np.abs(np.linalg.eigvals(linearize(ne_model).A)))
    with_gov = np.sort(np.abs(np.linalg.eigvals(linearize(gov_model).A)))
    assert without[1] < 1e-6  # angle reference and common speed
    assert with_gov[0] < 1e-6 and with_gov[1] > 1e-2  # the angle reference only
    rel = np.linalg.eigvals(linearize(gov_model, relative_angles=True).A)
    assert rel.real.max() < 0.0  # the relative-angle model with governors is stable


def test_pst_order_puts_each_governor_after_its_machine(gov_model: PowerSystemModel) -> None:
    names = linearize(gov_model, state_order="pst").state_names
    i = names.index("tg_servo_g1")
    assert names[i : i + 4] == ("tg_servo_g1", "tg_lead_g1", "tg_reheat_g1", "delta_g2")
    assert names[-3:] == ("tg_servo_g10", "tg_lead_g10", "tg_reheat_g10")


# -- the compiled kernel -----------------------------------------------------------------------


def test_kernel_matches_f(gov_model: PowerSystemModel) -> None:
    m = gov_model
    rng = np.random.default_rng(11)
    x = m.x0 + 1e-2 * rng.normal(size=m.n_states)
    x[m.layout.index("omega_g2")] = 1.3  # order clipped at 0
    x[m.layout.index("omega_g8")] = 0.7  # order clipped at T_max
    u_vref, u_pm = rng.normal(size=m.n_exc) * 0.01, rng.normal(size=m.n_mac) * 0.01
    want = m.f(x, u_vref=u_vref, u_pm=u_pm)
    np.testing.assert_allclose(rhs_numba(m, x, u_vref, u_pm), want, rtol=1e-12, atol=1e-12)


def test_numba_and_numpy_backends_agree(gov_model: PowerSystemModel) -> None:
    scenario = load_scenario("paper-fault")
    fast = simulate_nonlinear(gov_model, scenario, t_end_s=1.0)
    slow = simulate_nonlinear(gov_model, scenario, t_end_s=1.0, backend="numpy")
    np.testing.assert_allclose(fast.x, slow.x, rtol=0, atol=1e-10)


# -- steady state: the droop -------------------------------------------------------------------


def test_single_machine_droop_steady_state() -> None:
    """One machine with frozen flux (constant E' behind x'_d) feeds an isolated resistive load;
    a load step dP settles, with D = 0 and the network independent of frequency, where the
    governor's order meets the new electrical power: omega - 1 = -R (P_e,new - P_m0), and
    p_m - p_m0 = -(omega - 1) / R."""
    base = two_bus_case(p_load_pu=0.5, x_pu=0.1)
    frozen = dataclasses.replace(base.machine, td0_prime_s=[1e9], tq0_prime_s=[1e9])
    r = 0.05
    case = dataclasses.replace(base, machine=frozen).with_governor(
        governors([1], inv_droop_pu=1.0 / r)
    )
    lf = solve_load_flow(case)
    model = build_model(case, load_flow=lf)
    dp = 0.1
    scenario = Scenario("load-step", (LoadStep(t_s=1.0, bus=2, dp_pu=dp),), 120.0)
    tr = simulate_nonlinear(model, scenario, reference_gen=1)
    assert not tr.diverged
    # closed form: E' behind j x'_d, the line j x, the load admittance after the step
    e_prime = abs(model.machine_quantities(model.x0)["psi"][0])
    v2 = lf.v_pu[1]
    y_load = (0.5 + dp) / v2**2
    z = 1j * (0.3 + 0.1) + 1.0 / y_load
    p_e_new = abs(e_prime / z) ** 2 / y_load
    p_m0 = model.p_mech_pu[0]
    assert p_m0 == pytest.approx(0.5, abs=1e-9)
    dw_want = -r * (p_e_new - p_m0)
    assert dw_want == pytest.approx(-r * 0.09, rel=0.2)  # about -4.5e-3 pu (0.27 Hz)
    assert tr.omega_pu[-1, 0] == pytest.approx(dw_want, rel=1e-6)
    g = model.layout.groups
    x_end = tr.x[-1]
    servo, lead, reheat = (x_end[g[k]][0] for k in GOVERNOR_GROUPS)
    p_m_end = reheat + 0.25 * (lead + 0.0 * servo)
    assert p_m_end - p_m0 == pytest.approx(-tr.omega_pu[-1, 0] / r, rel=1e-7)
    assert servo == pytest.approx(p_m_end, rel=1e-7)
    # without a governor the same step makes the speed fall for ever
    plain = build_model(base)
    drift = simulate_nonlinear(plain, scenario, reference_gen=1, t_end_s=20.0)
    assert drift.omega_pu[-1, 0] < 10 * dw_want


# -- the paper fault with and without governors ------------------------------------------------


def _mean_speed(model: PowerSystemModel, t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Inertia-weighted mean speed deviation (pu) through the paper fault."""
    tr = simulate_nonlinear(model, load_scenario("paper-fault"), t_end_s=t_end_s)
    assert not tr.diverged
    m = model.case.machine
    weight = m.h_s * m.mva_base
    return tr.t_s, tr.omega_pu @ weight / weight.sum()


def test_paper_fault_frequency_drift_is_gone_with_governors(
    gov_model: PowerSystemModel, ne_model: PowerSystemModel
) -> None:
    t, drift = _mean_speed(ne_model, 20.0)
    _, held = _mean_speed(gov_model, 20.0)
    late = t >= 12.0
    at = {s: int(np.argmin(np.abs(t - s))) for s in (2.0, 10.0, 20.0)}
    slope = np.polyfit(t[late], drift[late], 1)[0]
    # without governors: the common speed runs away and still climbs at 20 s
    assert drift[at[20.0]] > 0.015
    assert drift[at[20.0]] - drift[at[10.0]] > 5e-4
    assert slope > 5e-5  # pu/s
    # with governors: the same early excursion, then back towards 1 pu (droop offset only)
    assert held[at[2.0]] > 0.003
    assert np.abs(held[late]).max() < 1e-3
    assert abs(held[at[20.0]]) < 0.05 * drift[at[20.0]]
    assert np.abs(held[late]).mean() < 0.03 * np.abs(drift[late]).mean()
