"""Nonlinear dynamics: equilibrium, PST initialisation, a closed-form SMIB mode, limits, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.conftest import example_pss
from tests.small_cases import classical_smib_mode, smib_case
from toolbox.model.case import Case
from toolbox.model.dynamics import ModelError, PowerSystemModel, build_model
from toolbox.model.linearize import linearize
from toolbox.model.loadflow import LoadFlowResult, solve_load_flow


def test_equilibrium_residual(ne_model: PowerSystemModel, ne_model_pss: PowerSystemModel) -> None:
    assert ne_model.n_states == 67
    assert ne_model_pss.n_states == 94
    assert np.abs(ne_model.f(ne_model.x0)).max() <= 1e-9
    assert np.abs(ne_model_pss.f(ne_model_pss.x0)).max() <= 1e-9


def test_initial_point_reproduces_load_flow(
    ne_model: PowerSystemModel, ne_load_flow: LoadFlowResult
) -> None:
    case = ne_model.case
    pos = case.bus_position(case.machine.bus)
    q = ne_model.machine_quantities(ne_model.x0)
    assert np.allclose(q["v_term"], ne_load_flow.v_pu[pos], atol=1e-12)
    assert np.allclose(q["p_elec"], ne_load_flow.p_gen_pu[pos], atol=1e-10)
    assert np.allclose(q["q_elec"], ne_load_flow.q_gen_pu[pos], atol=1e-10)
    v_bus = ne_model.network.v_rec @ q["psi"]
    assert np.allclose(v_bus, ne_load_flow.voltage, atol=1e-10)


def test_state_groups(ne_model_pss: PowerSystemModel) -> None:
    lay = ne_model_pss.layout
    assert lay.names[0] == "delta_g1" and lay.names[10] == "omega_g1"
    assert [k for k, s in lay.groups.items() if s.stop > s.start] == [
        "delta", "omega", "eq_prime", "ed_prime", "v_r", "efd", "r_f", "pss_w", "pss_l1", "pss_l2"
    ]  # fmt: skip
    assert list(lay.members["efd"]) == list(range(1, 10))
    assert lay.index("pss_l2_g9") == 93
    with pytest.raises(KeyError, match="state name: 'efd_g10' is not a state"):
        lay.index("efd_g10")
    # exciter 6 has K_E = 1; every other initial V_R follows K_E E_fd + A exp(B E_fd)
    x0 = ne_model_pss.x0
    assert x0[lay.groups["omega"]] == pytest.approx(np.ones(10))
    assert np.allclose(x0[lay.groups["r_f"]], x0[lay.groups["efd"]])


def test_batched_and_complex_evaluation(ne_model_pss: PowerSystemModel) -> None:
    m = ne_model_pss
    rng = np.random.default_rng(7)
    xs = m.x0 + 1e-3 * rng.normal(size=(5, m.n_states))
    batch = m.f(xs)
    rows = np.stack([m.f(x) for x in xs])
    assert np.allclose(batch, rows, rtol=1e-12, atol=1e-12)
    assert np.iscomplexobj(m.f(xs.astype(complex)))
    assert np.allclose(m.f(xs.astype(complex)).real, batch, rtol=1e-12, atol=1e-12)


def test_inputs_enter_where_documented(ne_model: PowerSystemModel) -> None:
    m = ne_model
    lay = m.layout
    u = np.zeros(m.n_exc)
    u[3] = 0.01  # generator 4
    d = m.f(m.x0, u_vref=u) - m.f(m.x0)
    ex = m.case.exciter
    i_vr = lay.index("v_r_g4")
    assert d[i_vr] == pytest.approx(ex.ka[3] / ex.ta_s[3] * 0.01, rel=1e-12)
    assert np.count_nonzero(np.abs(d) > 1e-15) == 1
    p = np.zeros(m.n_mac)
    p[9] = 0.5
    d = m.f(m.x0, u_pm=p) - m.f(m.x0)
    assert d[lay.index("omega_g10")] == pytest.approx(0.5 / (2 * 50.0), rel=1e-12)


def test_exciter_limits_are_windup_free(ne_model: PowerSystemModel) -> None:
    m = ne_model
    lay = m.layout
    ex = m.case.exciter
    i_vr = lay.index("v_r_g1")
    x = np.array(m.x0)
    x[i_vr] = ex.vr_max_pu[0] + 0.5  # beyond the limit
    u_up = np.zeros(m.n_exc)
    u_up[0] = 2.0  # K_A (V_A0 + 2) > V_R: pushes further up, so frozen
    assert m.f(x, u_vref=u_up)[i_vr] == 0.0
    # E_fd sees V_R clipped to V_Rmax
    x_at = np.array(m.x0)
    x_at[i_vr] = ex.vr_max_pu[0]
    i_efd = lay.index("efd_g1")
    assert m.f(x, u_vref=u_up)[i_efd] == pytest.approx(m.f(x_at, u_vref=u_up)[i_efd], abs=1e-14)
    u_down = -u_up  # pulls back: moves
    assert m.f(x, u_vref=u_down)[i_vr] < 0.0


def test_pss_output_limit(ne_model_pss: PowerSystemModel) -> None:
    m = ne_model_pss
    lay = m.layout
    i_w, i_vr = lay.index("omega_g3"), lay.index("v_r_g3")
    big, bigger = np.array(m.x0), np.array(m.x0)
    big[i_w] += 0.05
    bigger[i_w] += 0.5
    # both saturate the PSS at +0.2: the exciter sees the same signal
    assert m.f(big)[i_vr] == pytest.approx(m.f(bigger)[i_vr], abs=1e-12)
    small = np.array(m.x0)
    small[i_w] += 1e-5
    assert m.f(small)[i_vr] != pytest.approx(m.f(big)[i_vr], abs=1e-6)


def test_smib_mode_matches_closed_form() -> None:
    case = smib_case(p_gen_pu=0.8, x_line_pu=0.4)
    lf = solve_load_flow(case)
    model = build_model(case, load_flow=lf)
    assert np.abs(model.f(model.x0)).max() <= 1e-9
    lin = linearize(model)
    ev = np.linalg.eigvals(lin.A)
    want = classical_smib_mode(case, lf.v_pu, lf.angle_rad)
    k = int(np.argmin(np.abs(ev - want)))
    assert want.imag > 5.0  # a genuine electromechanical mode, about 1-2 Hz
    assert abs(ev[k] - want) <= 1e-5 * abs(want)


def test_corrected_saturation_cannot_start(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    # A finding, not a bug: with PST's 2015 saturation form generator 2 needs V_R = 5.69 > 5.
    with pytest.raises(ModelError, match=r"initial V_R \[5\.68\d+\] of generators \[2\]"):
        build_model(ne_case, load_flow=ne_load_flow, exciter_saturation="corrected")


def test_unsupported_or_inconsistent_data(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    with pytest.raises(ModelError, match="the PSS on generator 10 needs an exciter"):
        build_model(ne_case, pss=example_pss((9, 10)), load_flow=ne_load_flow)
    m = ne_case.machine
    sub = dataclasses.replace(m, xd_dprime_pu=np.where(m.number == 3, 0.2, 0.0))
    with pytest.raises(ModelError, match=r"generators \[3\] have x''_d != 0"):
        build_model(dataclasses.replace(ne_case, machine=sub), load_flow=ne_load_flow)
    salient = dataclasses.replace(m, xq_prime_pu=np.where(m.number == 4, 0.5, m.xq_prime_pu))
    with pytest.raises(ModelError, match=r"generators \[4\] have x'_q != x'_d"):
        build_model(dataclasses.replace(ne_case, machine=salient), load_flow=ne_load_flow)
    ex = ne_case.exciter
    loop = dataclasses.replace(ex, te_s=np.where(ex.gen == 1, 0.0, ex.te_s), kf=np.full(9, 0.05))
    with pytest.raises(ModelError, match=r"generators \[1\] have T_E = 0 with K_F != 0"):
        build_model(dataclasses.replace(ne_case, exciter=loop), load_flow=ne_load_flow)
    with pytest.raises(ValueError, match="exciter_saturation: expected 'legacy' or 'corrected'"):
        build_model(ne_case, load_flow=ne_load_flow, exciter_saturation="pst")  # type: ignore[arg-type]


def test_bad_state_shape(ne_model: PowerSystemModel) -> None:
    with pytest.raises(ValueError, match=r"x: expected last axis of length 67"):
        ne_model.f(np.zeros(66))


def test_load_flow_of_another_case(ne_case: Case) -> None:
    other = solve_load_flow(smib_case())
    with pytest.raises(ValueError, match="load_flow: it was solved for another case"):
        build_model(ne_case, load_flow=other)
