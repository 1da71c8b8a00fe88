"""Load flow: PST's New England solution, a closed-form two-bus case, var limits, taps, errors."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tests.conftest import DATA
from tests.small_cases import two_bus_case
from toolbox.model.case import Case
from toolbox.model.loadflow import LoadFlowError, LoadFlowOptions, LoadFlowResult, solve_load_flow


def test_reproduces_pst_solution(ne_load_flow: LoadFlowResult) -> None:
    ref = pd.read_csv(DATA / "pst_new_england_loadflow.csv")
    got = ne_load_flow.to_frame()
    assert list(got["bus"]) == list(ref["bus"])
    assert np.abs(got["v_pu"] - ref["v_pu"]).max() <= 1e-5
    assert np.abs(got["angle_deg"] - ref["angle_deg"]).max() <= 1e-3
    assert np.abs(got["p_gen_pu"] - ref["p_gen_pu"]).max() <= 1e-5
    assert np.abs(got["q_gen_pu"] - ref["q_gen_pu"]).max() <= 1e-5


def test_tap_changer_moves_31_6_to_090(ne_case: Case, ne_load_flow: LoadFlowResult) -> None:
    line = ne_case.line
    k = int(np.flatnonzero((line.from_bus == 31) & (line.to_bus == 6))[0])
    assert line.tap_ratio[k] == 1.0
    assert ne_load_flow.tap_ratio[k] == pytest.approx(0.90, abs=1e-12)
    assert ne_load_flow.tap_iterations == 3  # 1.00 -> 0.95 -> 0.90, then within the band
    others = np.arange(ne_case.n_line) != k
    assert np.array_equal(ne_load_flow.tap_ratio[others], line.tap_ratio[others])
    v6 = ne_load_flow.v_pu[ne_case.bus_position(6)]
    assert 0.98 < v6 < 1.17
    q31 = ne_load_flow.q_gen_pu[ne_case.bus_position(31)]
    assert q31 == pytest.approx(7.7131, abs=1e-4)
    assert ne_load_flow.max_mismatch_pu < 1e-10
    assert ne_load_flow.buses_at_var_limit == ()


def test_without_taps_bus6_stays_clamped(ne_case: Case) -> None:
    with pytest.raises(LoadFlowError, match=r"did not converge in \d+ Newton iterations .* at bus"):
        solve_load_flow(ne_case, LoadFlowOptions(adjust_taps=False))


def test_two_bus_closed_form() -> None:
    # lossless line x, load P + j0 at bus 2 fed from 1.0 pu: V^2 = (1 + sqrt(1 - 4 (P x)^2)) / 2
    p, x = 1.0, 0.1
    lf = solve_load_flow(two_bus_case(p, x))
    v2 = np.sqrt((1 + np.sqrt(1 - 4 * (p * x) ** 2)) / 2)
    assert lf.v_pu[1] == pytest.approx(v2, abs=1e-12)
    assert np.cos(lf.angle_rad[1]) == pytest.approx(v2, abs=1e-12)
    assert lf.p_gen_pu[0] == pytest.approx(p, abs=1e-12)


def test_two_bus_beyond_nose_does_not_converge() -> None:
    # P x > 1/2 has no solution
    with pytest.raises(LoadFlowError, match="did not converge"):
        solve_load_flow(two_bus_case(6.0, 0.1), LoadFlowOptions(tol_pu=1e-10))


def test_var_limit_turns_pv_into_pq() -> None:
    free = solve_load_flow(two_bus_case(1.0, pv_bus_q_max_pu=99.0))
    q3_free = free.q_gen_pu[2]
    assert q3_free > 1e-3  # bus 3 holds 1.0 pu against the sagging bus 2
    limit = q3_free / 2
    lf = solve_load_flow(two_bus_case(1.0, pv_bus_q_max_pu=limit))
    assert lf.buses_at_var_limit == (3,)
    assert lf.bus_type[2] == 3
    assert lf.q_gen_pu[2] == pytest.approx(limit, rel=1e-9)
    assert lf.v_pu[2] < 1.0 - 1e-6  # no longer held at its set-point


def test_frame_and_result_are_read_only(ne_load_flow: LoadFlowResult) -> None:
    frame = ne_load_flow.to_frame()
    assert list(frame.columns[:5]) == ["bus", "v_pu", "angle_deg", "p_gen_pu", "q_gen_pu"]
    assert len(frame) == 39
    with pytest.raises(ValueError):
        ne_load_flow.v_pu[0] = 2.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tol_pu": 0.0}, "tol_pu: expected a positive finite number"),
        ({"tol_pu": float("nan")}, "tol_pu: expected a positive finite number"),
        ({"iter_max": 0}, "iter_max: expected >= 1"),
        ({"tap_iter_max": 0}, "tap_iter_max: expected >= 1"),
    ],
)
def test_bad_options(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LoadFlowOptions(**kwargs)  # type: ignore[arg-type]


def test_tap_iterations_exhausted(ne_case: Case) -> None:
    with pytest.raises(LoadFlowError, match="tap changers did not settle in 1 outer iterations"):
        solve_load_flow(ne_case, LoadFlowOptions(tap_iter_max=1))
