"""PSS tuning: residue sensitivity, the shipped tuned table, determinism, configuration errors."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.analysis.modal import ZERO_EIGENVALUE, modal_decomposition, mode_table
from toolbox.control.pss import PssTuningConfig, tune_pss, tuned_pss
from toolbox.model.case import Case, PssData, load_case
from toolbox.model.dynamics import build_model
from toolbox.model.linearize import LinearModel, linearize
from toolbox.model.loadflow import LoadFlowResult

#: What the shipped table achieves (iao tune-pss; see the closing note of the modal issue).
SHIPPED_SCORE = 0.0386


def test_first_order_residue_prediction(
    ne_case: Case, ne_load_flow: LoadFlowResult, ne_linear: LinearModel
) -> None:
    """d lambda = R H(lambda) K for a small PSS gain: the sensitivity the design relies on."""
    md = modal_decomposition(ne_linear)
    lam0 = complex(-0.2384, 5.7947)  # the local mode of generator 9
    i = int(np.argmin(np.abs(md.eigenvalues - lam0)))
    lam = md.eigenvalues[i]
    res = md.right[ne_linear.speed_idx[8], i] * (md.left[i] @ ne_linear.B_vref[:, 8])
    tw, tn, td, k = 3.0, 0.2, 0.1, 0.05
    h = k * (tw * lam / (1 + tw * lam)) * ((1 + tn * lam) / (1 + td * lam)) ** 2
    pss = PssData(pss_type=[1], gen=[9], gain=[k], tw_s=[tw], tn1_s=[tn], td1_s=[td],
                  tn2_s=[tn], td2_s=[td], v_max_pu=[0.2], v_min_pu=[-0.2])  # fmt: skip
    ev = np.linalg.eigvals(linearize(build_model(ne_case, pss=pss, load_flow=ne_load_flow)).A)
    moved = ev[np.argmin(np.abs(ev - lam))]
    assert abs((moved - lam) - res * h) <= 0.02 * abs(res * h)


def test_shipped_tuned_table(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    pss = tuned_pss("new-england")
    assert pss.gen.tolist() == list(range(1, 10))
    assert np.all(np.abs(pss.gain) <= 50.0) and np.all(pss.tw_s == 3.0)
    lin = linearize(build_model(ne_case, pss=pss, load_flow=ne_load_flow))
    assert lin.n_states == 94
    lam = modal_decomposition(lin).eigenvalues
    assert np.all(lam.real[np.abs(lam) > ZERO_EIGENVALUE] < 0)  # stable
    table = mode_table(lin)
    band = table.frame[(table.frame["imag"] > 1e-6) & (table.frame["freq_hz"] <= 2.5)]
    no_ia = band[band["kind"] != "inter-area"]
    assert no_ia["zeta"].min() == pytest.approx(SHIPPED_SCORE, abs=5e-4)
    ia = table.interarea()
    assert ia["zeta"] > 0.0651  # the local PSS adds some inter-area damping too


def test_residue_design_is_deterministic(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    cfg = PssTuningConfig(refine=False)
    a = tune_pss(ne_case, config=cfg, load_flow=ne_load_flow)
    b = tune_pss(ne_case, config=cfg, load_flow=ne_load_flow)
    assert np.array_equal(a.pss.gain, b.pss.gain)
    assert len(a.comparison) == 9
    assert set(a.comparison["kind"]) == {"inter-area", "local"}
    assert all(abs(c) <= 120.0 + 1e-9 for c in a.compensation_deg.values())
    assert a.target_mode_hz[9] == pytest.approx(0.9222, abs=1e-4)
    assert not a.met_target and a.score < 0.10
    # the open-loop column of the comparison is the PST-matching open loop
    ia = a.comparison[a.comparison["kind"] == "inter-area"].iloc[0]
    assert ia["freq_hz_before"] == pytest.approx(0.5965, abs=5e-5)


def test_full_tuning_reproduces_the_shipped_table(ne_load_flow: LoadFlowResult) -> None:
    result = tune_pss(load_case("new-england"), load_flow=ne_load_flow)
    assert result.score == pytest.approx(SHIPPED_SCORE, abs=5e-4)
    assert np.allclose(result.pss.gain, tuned_pss("new-england").gain, rtol=1e-6, atol=1e-6)
    assert result.min_local_zeta >= result.score - 1e-12


@pytest.mark.parametrize(
    ("field", "value"),
    [("target_zeta", 0.0), ("target_zeta", 1.0), ("gain_cap", -1.0), ("tw_s", 0.0),
     ("v_limit_pu", 0.0), ("max_stage_deg", 90.0), ("max_multiplier", 0.0),
     ("refine_evaluations", 0), ("gain_cap", float("nan"))],
)  # fmt: skip
def test_bad_config(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"{field}: invalid value"):
        PssTuningConfig(**{field: value})  # type: ignore[arg-type]


def test_shipped_pss_rides_through_the_paper_fault(
    ne_case: Case, ne_load_flow: LoadFlowResult
) -> None:
    """Large-signal check: the PSS-only system survives the paper's fault (the refined,
    high-gain designs do not; see toolbox.control.pss)."""
    from toolbox.simulation.nonlinear import simulate_nonlinear
    from toolbox.simulation.scenario import load_scenario

    model = build_model(ne_case, pss=tuned_pss("new-england"), load_flow=ne_load_flow)
    tr = simulate_nonlinear(model, load_scenario("paper-fault"))
    assert not tr.diverged
    assert 0.01 < np.abs(tr.omega_pu).max() < 0.06
