"""studies.modes: mode tables, Fig. 2, the participation ranking and the controllers per set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from studies import modes
from studies.common import (
    Executor,
    StudyContext,
    StudyError,
    StudyResult,
    finite_frame,
)
from studies.registry import run_study
from toolbox.analysis.participation import PAPER_GENERATORS


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("modes")


@pytest.fixture(scope="module")
def result(out: Path) -> StudyResult:
    ctx = StudyContext(out_dir=out, quick=True, executor=Executor("serial"))
    res = run_study(modes.NAME, ctx)  # run, write its files, as `iao study`
    return res


def test_files_exist(result: StudyResult, out: Path) -> None:
    folder = out / modes.NAME
    assert result.name == modes.NAME == "modes"
    for stem in ("modes", "participation_ranking", "selection", "controllers"):
        for suffix in (".csv", ".md", ".tex"):
            assert (folder / f"{stem}{suffix}").is_file()
    assert {p.name for p in result.figures} == {"mode_shape_no_pss.png", "mode_shape_tuned_pss.png"}
    for fig in result.figures:
        assert fig.is_file() and fig.stat().st_size > 10_000
    doc = json.loads((folder / "numbers.json").read_text())
    assert doc["study"] == "modes" and doc["verdict"] == result.verdict
    assert (folder / "summary.md").read_text().strip() == result.summary.strip()


def test_mode_tables_hold_one_interarea_mode_per_plant(result: StudyResult) -> None:
    table = result.tables["modes"]
    assert set(table["kind"]) == {"inter-area", "local"}
    for plant in ("no PSS", "tuned PSS"):
        rows = table[table["plant"] == plant]
        assert len(rows) == 9  # ten machines: nine electromechanical modes
        ia = rows[rows["kind"] == "inter-area"]
        assert len(ia) == 1
        assert 0.5 < float(ia["freq_hz"].iloc[0]) < 0.7
        assert 0.0 < float(ia["zeta"].iloc[0]) < 0.1
        assert np.allclose(rows["freq_hz"], rows["imag"] / (2 * np.pi))
        assert np.allclose(rows["zeta"], -rows["real"] / np.hypot(rows["real"], rows["imag"]))
    n = result.numbers
    # the tuned PSS adds damping to the inter-area mode
    assert n["interarea_zeta_tuned_pss"] > n["interarea_zeta_no_pss"]
    assert finite_frame(table, ["real", "imag", "freq_hz", "zeta"])


def test_participation_ranking_against_the_paper(result: StudyResult) -> None:
    ranking = result.tables["participation_ranking"]
    assert ranking["generator"].tolist() == list(range(1, 11))
    for col in [c for c in ranking.columns if c.startswith("participation_")]:
        assert ranking[col].max() == pytest.approx(1.0) and ranking[col].min() >= 0.0
    assert ranking["in_paper_set"].sum() == len(PAPER_GENERATORS)
    assert ranking["in_participation_set"].sum() == 4
    chosen = tuple(ranking.loc[ranking["in_participation_set"], "generator"])
    n = result.numbers
    assert tuple(n["participation_set"]) == chosen
    assert n["agrees_with_paper"] == (set(chosen) == set(PAPER_GENERATORS))
    # generator 10 has no exciter: never selected, however large its participation
    assert 10 not in chosen
    selection = result.tables["selection"]
    assert len(selection) == 8
    assert set(selection["states"]) == {"speed", "angle", "machine", "all"}


def test_controllers_on_both_sets(result: StudyResult) -> None:
    table = result.tables["controllers"]
    assert len(table) == 5
    assert table["controller"].tolist().count("PSS only") == 1
    for ctrl in ("H2 PMU feedback", "LQR (full state)"):
        assert table["controller"].tolist().count(ctrl) == 2
    cols = ["h2_cost", "interarea_zeta", "least_zeta", "mean_cumulative_p"]
    assert finite_frame(table, cols)
    assert (table["ringdowns"] == modes.ModesConfig.quick().ringdowns).all()
    none = table[table["controller"] == "PSS only"].iloc[0]
    wide = table[table["controller"] != "PSS only"]
    # every wide-area design beats PSS only on H2 cost, inter-area damping and cumulative P
    assert (wide["h2_cost"] < none["h2_cost"]).all()
    assert (wide["interarea_zeta"] > none["interarea_zeta"]).all()
    assert (wide["mean_cumulative_p"] < none["mean_cumulative_p"]).all()
    assert (table["max_real"] < 0).all()
    # on each set the centralized full-state LQR is the H2 ceiling of the PMU design
    for _, group in wide.groupby("set"):
        cost = dict(zip(group["controller"], group["h2_cost"], strict=True))
        assert cost["LQR (full state)"] <= cost["H2 PMU feedback"]


def test_summary_and_verdict_follow_the_numbers(result: StudyResult) -> None:
    n = result.numbers
    if n["agrees_with_paper"]:
        assert result.verdict == "holds"
    elif n["h2_cost_paper_vs_participation_pct"] <= modes.ModesConfig().similar_cost_pct:
        assert result.verdict == "partly"
    else:
        assert result.verdict == "does not hold"
    assert f"{n['h2_cost_paper']:.1f}" in result.summary
    assert result.verdict in result.summary
    assert result.wall_s > 0


def test_config_errors_name_the_argument() -> None:
    with pytest.raises(StudyError, match="ringdowns"):
        modes.ModesConfig(ringdowns=0)
    with pytest.raises(StudyError, match="t_end_s"):
        modes.ModesConfig(t_end_s=-1.0)
    with pytest.raises(StudyError, match="selection_states"):
        modes.ModesConfig(selection_states="flux")  # type: ignore[arg-type]
    with pytest.raises(StudyError, match="selection_count"):
        modes.ModesConfig(selection_count=0)
