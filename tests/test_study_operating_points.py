"""The operating-points study on its quick budget."""

from __future__ import annotations

import numpy as np
import pytest

from studies.common import Executor, StudyContext, StudyError
from studies.operating_points import OperatingPointsConfig
from studies.registry import run_study


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("op")
    ctx = StudyContext(out_dir=out, quick=True, executor=Executor("serial"))
    return run_study("operating-points", ctx), out


def test_tables_cover_every_controller_and_point(result) -> None:  # type: ignore[no-untyped-def]
    res, out = result
    runs = res.tables["operating_points_runs"]
    assert set(runs["point"]) == {"nominal", "out14-15"}
    controllers = set(runs["controller"])
    assert {"PSS only", "H2 PMU feedback", "H2 WADC channel"} <= controllers
    assert np.all(np.isfinite(runs["p_bar_mean"]))
    pss = runs[runs["controller"] == "PSS only"]
    np.testing.assert_allclose(pss["ratio_to_pss_only"], 1.0)
    # the nominal H2 gain damps the nominal point; the robust channel design both
    h2 = runs[runs["controller"] == "H2 PMU feedback"].set_index("point")["ratio_to_pss_only"]
    assert h2["nominal"] < 0.9
    wadc = runs[runs["controller"] == "H2 WADC channel"].set_index("point")
    assert wadc["stable"].all() and (wadc["ratio_to_pss_only"] < 1.0).all()
    summary = res.tables["operating_points_summary"]
    assert set(summary["controller"]) == controllers
    assert (out / "operating-points" / "operating_points_runs.csv").is_file()
    assert res.verdict == "n/a" and "out14-15" in res.summary


def test_config_errors() -> None:
    with pytest.raises(StudyError, match="n_states: expected an integer >= 1"):
        OperatingPointsConfig(n_states=0)
    with pytest.raises(StudyError, match="points: expected at least one"):
        OperatingPointsConfig(points=())
    with pytest.raises(StudyError, match="t_end_s: expected a duration > 0 s"):
        OperatingPointsConfig(t_end_s=-1.0)
