"""``iao report --quick`` end to end: every study runs, writes its files, index.md shows them."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from studies.cli import main
from studies.registry import STUDIES


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "--quick", "--out", str(out), "--executor", "serial", "--quiet"]) == 0
    return out


def test_every_study_is_in_the_index(report: Path) -> None:
    index = (report / "index.md").read_text()
    assert "quick (test-size) report" in index and "FAILED" not in index
    for i, name in enumerate(STUDIES, start=1):
        assert f'<a id="{i}-{name}"></a>' in index
        folder = report / name
        numbers = json.loads((folder / "numbers.json").read_text())
        assert numbers["study"] == name
        assert numbers["verdict"] in ("holds", "partly", "does not hold", "n/a")
        assert (folder / "summary.md").read_text().strip()
        tables = sorted(folder.glob("*.csv"))
        assert tables, name
        for csv in tables:
            assert not pd.read_csv(csv).empty, csv
            assert csv.with_suffix(".md").is_file() and csv.with_suffix(".tex").is_file()
        for png in folder.glob("*.png"):
            assert f"{name}/{png.name}" in index


def test_study_command_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["study", "modes", "--quick", "--out", str(tmp_path), "--executor", "serial"]) == 0
    assert "verdict" in capsys.readouterr().out
    assert (tmp_path / "modes" / "modes.csv").is_file()
    assert main(["report", "--quick", "--out", str(tmp_path), "--only", "nope"]) == 2
    assert "names: unknown studies" in capsys.readouterr().err
