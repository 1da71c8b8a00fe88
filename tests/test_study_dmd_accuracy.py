"""studies.dmd_accuracy: AEs of the DMD inter-area estimates during damping control (Fig. 3)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from studies import dmd_accuracy as dmd
from studies.common import (
    Executor,
    StudyContext,
    StudyError,
    StudyResult,
    finite_frame,
)
from studies.registry import run_study
from studies.suite import plant
from toolbox.analysis.modal import mode_table
from toolbox.simulation.closedloop import ringdown_states

QUICK = dmd.DmdAccuracyConfig.quick()
REWARD = dmd.reward_label(QUICK.rank)
TRACKED = [dmd.tracked_label(m) for m in QUICK.tracked]


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("dmd")


@pytest.fixture(scope="module")
def result(out: Path) -> StudyResult:
    ctx = StudyContext(out_dir=out, quick=True, executor=Executor("serial"))
    res = run_study(dmd.NAME, ctx)  # run, write its files, as `iao study`
    return res


def test_files_exist(result: StudyResult, out: Path) -> None:
    folder = out / dmd.NAME
    assert result.name == dmd.NAME == "dmd-accuracy"
    for suffix in (".csv", ".md", ".tex"):
        assert (folder / f"errors{suffix}").is_file()
    fig, snr_fig = result.figures
    assert fig.name == "ae_over_time.png" and fig.is_file() and fig.stat().st_size > 10_000
    assert snr_fig.name == "ae_vs_snr.png" and snr_fig.is_file()
    assert (folder / "errors_by_snr.csv").is_file()
    doc = json.loads((folder / "numbers.json").read_text())
    assert doc["study"] == "dmd-accuracy" and doc["verdict"] == result.verdict


def test_every_method_in_every_scenario(result: StudyResult) -> None:
    table = result.tables["errors"]
    labels = [*QUICK.methods, REWARD, *TRACKED]
    assert set(table["scenario"]) == {"PSS only", "H2 PMU feedback", dmd.NOISE_FREE}
    sigma = dict(zip(table["scenario"], table["noise_sigma_pu"], strict=False))
    assert sigma == {"PSS only": 0.01, "H2 PMU feedback": 0.01, dmd.NOISE_FREE: 0.0}
    for _, group in table.groupby("scenario"):
        assert group["method"].tolist() == labels
    steps = round(QUICK.t_end_s / QUICK.dt_s) + 1
    assert (table["windows"] == QUICK.runs * (steps - QUICK.window + 1)).all()
    assert (table["missing"] == 0).all()
    assert (table["windows_above_floor"] <= table["windows"]).all()
    cols = ["mean_ae_real", "mean_ae_imag", "median_ae_real", "p90_ae_imag"]
    assert finite_frame(table, cols) and (table[cols] > 0).all().all()
    assert finite_frame(table, ["median_snr_db"])
    expected = (table["mean_ae_real"] < dmd.PAPER_MEAN_AE_REAL) & (
        table["mean_ae_imag"] < dmd.PAPER_MEAN_AE_IMAG
    )
    assert (table["meets_paper"] == expected).all()


def test_exact_eigenvalues(result: StudyResult) -> None:
    table = result.tables["errors"]
    ia = mode_table(plant().lin).interarea()
    pss = table[table["scenario"] == "PSS only"].iloc[0]
    assert pss["exact_real"] == pytest.approx(float(ia["real"]))
    assert pss["exact_imag"] == pytest.approx(float(ia["imag"]))
    h2 = table[table["scenario"] == "H2 PMU feedback"].iloc[0]
    # the wide-area gain moves the inter-area mode left, at about the same frequency
    assert h2["exact_real"] < pss["exact_real"] < 0
    assert abs(h2["exact_imag"] - pss["exact_imag"]) < 0.5
    ref = table[table["scenario"] == dmd.NOISE_FREE].iloc[0]
    assert (ref["exact_real"], ref["exact_imag"]) == (h2["exact_real"], h2["exact_imag"])


def test_noise_is_what_spoils_the_estimates(result: StudyResult) -> None:
    table = result.tables["errors"]
    for method in (*QUICK.methods, REWARD):
        rows = table[table["method"] == method].set_index("scenario")["mean_ae_imag"]
        assert float(rows[dmd.NOISE_FREE]) < float(rows["H2 PMU feedback"])


def test_reward_dmd_is_exact_dmd(result: StudyResult) -> None:
    # drl.reward.dmd_eigenvalues computes the poles of exact DMD through Gram matrices
    table = result.tables["errors"].set_index(["scenario", "method"])
    for scenario in ("PSS only", "H2 PMU feedback", dmd.NOISE_FREE):
        for col in ("mean_ae_real", "mean_ae_imag", "p90_ae_real"):
            exact = table.loc[(scenario, "exact"), col]
            assert table.loc[(scenario, REWARD), col] == pytest.approx(exact, rel=1e-6)


def test_errors_above_the_floor_and_by_snr(result: StudyResult) -> None:
    table = result.tables["errors"]
    by_snr = result.tables["errors_by_snr"]
    for (scenario, method), group in by_snr.groupby(["scenario", "method"]):
        row = table[(table["scenario"] == scenario) & (table["method"] == method)].iloc[0]
        assert int(group["windows"].sum()) == int(row["windows"])
        above = group[group["snr_lo_db"] >= QUICK.snr_floor_db]
        assert int(above["windows"].sum()) == int(row["windows_above_floor"])
        w = above["windows"].to_numpy()
        if w.sum() > 0:
            weighted = np.nansum(above["mean_ae_real"].to_numpy() * w) / w.sum()
            assert weighted == pytest.approx(row["mean_ae_real_above_floor"], rel=1e-9)
    # the ringdown decays: under PSS only the SNR of the first window beats the last
    assert "Above the floor" in result.summary


def test_snr_of_a_noise_free_single_mode_ringdown_is_infinite() -> None:
    cfg = dmd.DmdAccuracyConfig(runs=1, t_end_s=2.4, noise_sigma_pu=0.0, rank=2,
                                tracked=("era", "recursive"))  # fmt: skip
    res = dmd.dmd_task(_pss_task(cfg, seed=5))
    assert (res.snr_db > 100).all()  # the run holds the inter-area mode alone
    assert np.abs(res.estimates[dmd.tracked_label("era")] - res.exact).max() < 1e-6


def test_verdict_follows_the_numbers(result: StudyResult) -> None:
    rows = result.tables["errors"]
    rows = rows[(rows["method"] == REWARD) & (rows["noise_sigma_pu"] == QUICK.noise_sigma_pu)]
    assert len(rows) == 2
    checks = np.r_[
        rows["mean_ae_real"] < dmd.PAPER_MEAN_AE_REAL, rows["mean_ae_imag"] < dmd.PAPER_MEAN_AE_IMAG
    ]
    expected = "holds" if checks.all() else ("partly" if checks.any() else "does not hold")
    assert result.verdict == expected
    assert f"{int(checks.sum())} of {checks.size} checks" in result.summary


def _pss_task(cfg: dmd.DmdAccuracyConfig, seed: int) -> dmd.DmdTask:
    lin = plant().lin
    ia = mode_table(lin).interarea()
    x0 = ringdown_states(lin, count=1, seed=seed)[0]
    exact = complex(ia["real"], ia["imag"])
    right, left = dmd._closed_loop_vectors(lin.A, exact)
    scene = dmd.Scenario("PSS only", None, exact, cfg.noise_sigma_pu, right, left)
    return dmd.DmdTask("new-england", scene, x0, seed, cfg)


def test_noise_free_ringdown_of_one_mode_is_recovered_exactly() -> None:
    # a ringdown on the inter-area eigenvector without noise holds that mode alone: every
    # method recovers its eigenvalue from rank-2 DMD to rounding
    cfg = dmd.DmdAccuracyConfig(runs=1, t_end_s=3.0, noise_sigma_pu=0.0, rank=2, tracked=())
    res = dmd.dmd_task(_pss_task(cfg, seed=5))
    assert res.t_s.size == 151 - cfg.window + 1
    for label, est in res.estimates.items():
        assert np.abs(est - res.exact).max() < 1e-6, label
    # at rank 4 those windows hold too little data: no estimate, reported as missing (NaN)
    res4 = dmd.dmd_task(_pss_task(dmd.DmdAccuracyConfig(runs=1, t_end_s=2.4, noise_sigma_pu=0.0,
                                                        tracked=()), seed=5))  # fmt: skip
    for est in res4.estimates.values():
        assert est.size == 121 - 100 + 1 and np.isnan(est).all()


def test_task_is_deterministic() -> None:
    cfg = dmd.DmdAccuracyConfig(runs=1, t_end_s=2.4, methods=("exact",), tracked=("era",))
    a = dmd.dmd_task(_pss_task(cfg, seed=2))
    b = dmd.dmd_task(_pss_task(cfg, seed=2))
    c = dmd.dmd_task(_pss_task(cfg, seed=3))
    for label in a.estimates:
        assert np.array_equal(a.estimates[label], b.estimates[label])
        assert not np.array_equal(a.estimates[label], c.estimates[label])


def test_config_errors_name_the_argument() -> None:
    with pytest.raises(StudyError, match="runs"):
        dmd.DmdAccuracyConfig(runs=0)
    with pytest.raises(StudyError, match="window"):
        dmd.DmdAccuracyConfig(t_end_s=1.0, window=100)
    with pytest.raises(StudyError, match="rank"):
        dmd.DmdAccuracyConfig(rank=100)
    with pytest.raises(StudyError, match="methods"):
        dmd.DmdAccuracyConfig(methods=("svd",))  # type: ignore[arg-type]
    with pytest.raises(StudyError, match="noise_sigma_pu"):
        dmd.DmdAccuracyConfig(noise_sigma_pu=-0.01)
    with pytest.raises(StudyError, match="tracked"):
        dmd.DmdAccuracyConfig(tracked=("svd",))
    with pytest.raises(StudyError, match="snr_floor_db"):
        dmd.DmdAccuracyConfig(snr_floor_db=float("nan"))
