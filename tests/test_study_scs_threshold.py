"""studies.scs_threshold: normalized cumulative P̄ of the agent in the SCS against r (Fig. 4)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drl.policy import load_policy
from studies import scs_threshold as scs
from studies.common import (
    Executor,
    StudyContext,
    StudyError,
    StudyResult,
    finite_frame,
)
from studies.registry import run_study
from studies.suite import PAPER_SCS_THRESHOLD, plant
from toolbox.simulation.closedloop import ringdown_states


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("scs_threshold")


@pytest.fixture(scope="module")
def ctx(out: Path) -> StudyContext:
    return StudyContext(out_dir=out, quick=True, executor=Executor("serial"))


@pytest.fixture(scope="module")
def result(ctx: StudyContext) -> StudyResult:
    res = run_study(scs.NAME, ctx)  # run, write its files, as `iao study`
    return res


def test_files_exist(result: StudyResult, out: Path) -> None:
    folder = out / scs.NAME
    assert result.name == scs.NAME == "scs-threshold"
    for stem in ("scs_threshold", "scs_points", "scs_comparison"):
        for suffix in (".csv", ".md", ".tex"):
            assert (folder / f"{stem}{suffix}").is_file()
    assert [p.name for p in result.figures] == ["scs_threshold.png"]
    assert result.figures[0].stat().st_size > 10_000
    doc = json.loads((folder / "numbers.json").read_text())
    assert doc["study"] == scs.NAME and doc["verdict"] == result.verdict


def test_grid_comes_from_the_data(result: StudyResult, ctx: StudyContext) -> None:
    cfg = scs.ScsThresholdConfig.quick()
    table = result.tables["scs_threshold"]
    grid = table["threshold"].to_numpy()
    assert grid[0] == 0.0 and np.all(np.diff(grid) > 0)
    assert PAPER_SCS_THRESHOLD in grid
    lin = plant().lin
    p0 = np.array(result.tables["scs_points"].groupby("state")["initial_p"].first())
    states = ringdown_states(lin, count=cfg.n_states, seed=ctx.seed)
    assert len(p0) == len(states) == cfg.n_states
    # the grid spans low_fraction x median P(0) .. max P(0): this project's units of eq. (23)
    assert grid[1] == pytest.approx(cfg.low_fraction * np.median(p0))
    assert np.any(np.isclose(grid, p0.max()))
    assert result.numbers["initial_p_max"] == pytest.approx(p0.max())
    assert 1e-4 < float(np.median(p0)) < 0.1


def test_normalized_points_and_mean(result: StudyResult) -> None:
    points = result.tables["scs_points"]
    table = result.tables["scs_threshold"]
    assert finite_frame(points, ["cumulative_p", "normalized_p", "wac_on_fraction"])
    assert points["normalized_p"].between(0.0, 1.0).all()
    for _, rows in points.groupby("state"):
        p = rows["cumulative_p"].to_numpy()
        if p.max() > p.min():  # each state's curve is max-min normalized over r
            assert rows["normalized_p"].min() == 0.0 and rows["normalized_p"].max() == 1.0
    mean = points.groupby("threshold")["normalized_p"].mean().to_numpy()
    np.testing.assert_allclose(table["normalized_p_mean"], mean)
    best = int(np.argmin(mean))
    assert result.numbers["r_hat"] == table["threshold"].iloc[best]
    assert result.numbers["interior_minimum"] == (0 < best < len(table) - 1)
    # r -> 0 is the agent always on
    assert (points.loc[points["threshold"] == 0.0, "wac_on_fraction"] == 1.0).all()


def test_comparison_and_the_switch_off_limit(result: StudyResult) -> None:
    comp = result.tables["scs_comparison"].set_index("controller")
    pss = comp.loc["PSS only", "cumulative_p_mean"]
    assert comp.loc["PSS only", "cumulative_p_vs_pss"] == 1.0
    assert comp.loc["DDPG (always on)", "wac_on_fraction_mean"] == 1.0
    assert len(comp) == 4 and pss > 0
    points = result.tables["scs_points"]
    assert pss == pytest.approx(points.groupby("state")["pss_only_p"].first().mean())
    # a threshold the agent never crosses leaves the PSS-only run unchanged, to the bit
    off = points[points["wac_on_fraction"] == 0.0]
    assert len(off) > 0  # the paper's 0.06 lies above the quick states' P
    np.testing.assert_array_equal(off["cumulative_p"], off["pss_only_p"])
    assert result.numbers["paper_above_every_initial_p"] == (
        result.numbers["initial_p_max"] < PAPER_SCS_THRESHOLD)  # fmt: skip


def test_verdict_follows_the_numbers(result: StudyResult) -> None:
    num = result.numbers
    effective = num["wac_on_fraction_at_r_hat"] > 0 and (
        num["cumulative_p_at_r_hat"] < 0.99 * num["cumulative_p_pss_only"])  # fmt: skip
    assert num["scs_effective"] == effective
    if not (num["interior_minimum"] and effective):
        assert result.verdict == "does not hold"
    else:
        near = abs(np.log(num["r_hat"] / PAPER_SCS_THRESHOLD)) <= np.log(2.0)
        assert result.verdict == ("holds" if near else "partly")
    assert f"r_hat = {num['r_hat']:.4g}" in result.summary


def test_sweep_state_is_deterministic(ctx: StudyContext) -> None:
    lin = plant().lin
    x = ringdown_states(lin, count=1, seed=5)[0]
    policy = load_policy(ctx.agent_path())
    task = scs.ScsTask(0, tuple(float(v) for v in x), (1e-3, 1.0), policy, "new-england", 0.02,
                       1.0)  # fmt: skip
    a, b = scs.sweep_state(task), scs.sweep_state(task)
    assert a.cumulative_p.tolist() == b.cumulative_p.tolist()
    assert a.always_on_p == b.always_on_p and a.pss_only_p == b.pss_only_p
    # r = 1 is above any P of a ringdown: the agent stays off
    assert a.on_fraction[1] == 0.0 and a.cumulative_p[1] == a.pss_only_p


def test_helpers_and_bad_input() -> None:
    grid = scs.threshold_grid(np.array([0.01, 0.02, 0.04]), scs.ScsThresholdConfig(n_thresholds=3))
    np.testing.assert_allclose(grid, [0.001, np.sqrt(0.001 * 0.04), 0.04, 0.06])
    no_paper = scs.ScsThresholdConfig(n_thresholds=3, include_paper_threshold=False)
    assert len(scs.threshold_grid(np.array([0.01, 0.02, 0.04]), no_paper)) == 3
    norm = scs.normalize_curves(np.array([[2.0, 1.0, 3.0], [5.0, 5.0, 5.0]]))
    np.testing.assert_array_equal(norm, [[0.5, 0.0, 1.0], [0.0, 0.0, 0.0]])
    with pytest.raises(StudyError, match="initial_p: expected a nonempty vector"):
        scs.threshold_grid(np.array([0.01, -1.0]), scs.ScsThresholdConfig())
    with pytest.raises(StudyError, match="values: expected a 2-D array"):
        scs.normalize_curves(np.ones(3))
    with pytest.raises(StudyError, match="n_thresholds: expected an integer >= 2"):
        scs.ScsThresholdConfig(n_thresholds=1)
    with pytest.raises(StudyError, match="low_fraction"):
        scs.ScsThresholdConfig(low_fraction=1.5)


def test_an_scs_that_keeps_the_agent_off_does_not_hold() -> None:
    assert not scs._effective(0.0, 1.0, 1.0)
    assert not scs._effective(0.5, 0.995, 1.0)
    assert scs._effective(0.5, 0.5, 1.0)
    assert scs._verdict(True, 0.06, effective=False) == "does not hold"
    assert scs._verdict(True, 0.06, effective=True) == "holds"
    assert scs._verdict(True, 0.001, effective=True) == "partly"
