"""build_model(pss_form=...): the legacy PST 3 pss.m divides the washout output by T_w."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.conftest import example_pss
from toolbox.model.case import Case
from toolbox.model.dynamics import build_model
from toolbox.model.linearize import linearize
from toolbox.model.loadflow import LoadFlowResult
from toolbox.simulation.nonlinear import simulate_nonlinear
from toolbox.simulation.scenario import load_scenario


def _table(gain: float, tw_s: float):  # type: ignore[no-untyped-def]
    pss = example_pss()
    n = pss.gen.size
    return dataclasses.replace(pss, gain=np.full(n, gain), tw_s=np.full(n, tw_s))


def test_legacy_k10_tw10_is_k1(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    legacy = build_model(ne_case, pss=_table(10.0, 10.0), load_flow=ne_load_flow,
                         pss_form="pst-legacy")  # fmt: skip
    modern = build_model(ne_case, pss=_table(1.0, 10.0), load_flow=ne_load_flow)
    plain = build_model(ne_case, pss=_table(10.0, 10.0), load_flow=ne_load_flow)
    assert np.array_equal(legacy.x0, modern.x0)
    rng = np.random.default_rng(0)
    x = legacy.x0 + 1e-3 * rng.standard_normal((4, legacy.n_states))
    assert np.allclose(legacy.f(x), modern.f(x), rtol=0, atol=1e-12)
    assert not np.allclose(plain.f(x), modern.f(x), atol=1e-6)
    # a speed step of 1e-3 pu drives the first lead-lag state with (1 - T_n/T_d) K_eff dw / T_d,
    # K_eff = K / T_w in the legacy form
    step = np.eye(legacy.n_states)[legacy.layout.index("omega_g1")] * 1e-3
    i = legacy.layout.index("pss_l1_g1")
    expected = (1 - 0.15 / 0.05) * 1.0 * 1e-3 / 0.05
    assert legacy.f(legacy.x0 + step)[i] == pytest.approx(expected, rel=1e-9)
    assert plain.f(plain.x0 + step)[i] == pytest.approx(10 * expected, rel=1e-9)
    lam_l = np.sort_complex(np.linalg.eigvals(linearize(legacy).A))
    lam_m = np.sort_complex(np.linalg.eigvals(linearize(modern).A))
    assert np.allclose(lam_l, lam_m, atol=1e-8)


def test_legacy_form_in_the_compiled_kernel(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    legacy = build_model(ne_case, pss=_table(10.0, 10.0), load_flow=ne_load_flow,
                         pss_form="pst-legacy")  # fmt: skip
    modern = build_model(ne_case, pss=_table(1.0, 10.0), load_flow=ne_load_flow)
    scenario = load_scenario("paper-fault")
    a = simulate_nonlinear(legacy, scenario, t_end_s=1.0)
    b = simulate_nonlinear(modern, scenario, t_end_s=1.0)
    assert np.array_equal(a.x, b.x)


def test_bad_pss_form(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    with pytest.raises(ValueError, match="pss_form: expected 'pst' or 'pst-legacy'"):
        build_model(ne_case, load_flow=ne_load_flow, pss_form="legacy")  # type: ignore[arg-type]
