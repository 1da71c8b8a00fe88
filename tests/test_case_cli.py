"""``iao case derive``: the derived case folder, its use as ``--case DIR``, and the error paths."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pandas as pd
import pytest

from studies.cli import main
from toolbox.control.pss import tuned_pss
from toolbox.model.case import load_case, load_pss_table
from toolbox.model.operating_point import OperatingPoint, derive_case


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def outage_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("derived") / "out16-17"
    assert (
        main(["case", "derive", "--from", "new-england", "--outage", "16-17", "--out", str(out)])
        == 0
    )
    return out


def test_derive_writes_a_case_folder_that_round_trips(outage_folder: Path) -> None:
    expected = derive_case(load_case("new-england"), OperatingPoint(outages=("16-17",)))
    assert load_case(outage_folder) == expected
    assert load_case(str(outage_folder)).name == "new-england@out16-17"
    assert load_pss_table(outage_folder / "pss_tuned.csv") == tuned_pss("new-england")
    assert tuned_pss(outage_folder) == tuned_pss("new-england")
    record = json.loads((outage_folder / "operating_point.json").read_text())
    assert record == {
        "parent": "new-england",
        "point": {"name": "out16-17", "load_scale": 1.0, "load_buses": None,
                  "outages": ["16-17"]},
        "tuned_pss_from_parent": True,
    }  # fmt: skip


def test_derived_folder_is_a_case_for_every_command(
    outage_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _run(capsys, "loadflow", "--case", str(outage_folder), "--format", "csv")
    assert code == 0 and len(pd.read_csv(io.StringIO(out))) == 39
    code, out, _ = _run(capsys, "modes", "--case", str(outage_folder), "--pss", "tuned",
                        "--kind", "inter-area", "--format", "csv")  # fmt: skip
    frame = pd.read_csv(io.StringIO(out))
    assert code == 0 and len(frame) == 1
    assert round(float(frame["freq_hz"].iloc[0]), 4) == 0.5154
    code, out, _ = _run(capsys, "evaluate", "--case", str(outage_folder), "--controllers", "none",
                        "--format", "csv")  # fmt: skip
    assert code == 0
    assert float(pd.read_csv(io.StringIO(out))["cumulative_p"].iloc[0]) > 0.0


def test_derive_load_scale_and_buses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "light"
    code, text, _ = _run(capsys, "case", "derive", "--load-scale", "0.9", "--load-buses", "3,4",
                         "--name", "light", "--no-tuned-pss", "--out", str(out))  # fmt: skip
    assert code == 0 and "PSS: no tuned PSS table" in text
    point = OperatingPoint(name="light", load_scale=0.9, load_buses=(3, 4))
    assert load_case(out) == derive_case(load_case("new-england"), point)
    assert not (out / "pss_tuned.csv").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--load-scale", "1.1"], r"operating point 'load1p1' .* the load flow failed: .* bus 6"),
        (["--outage", "2-30"], "outage 2-30: expected the network to stay connected, got bus 30"),
        (["--outage", "2-31"], "outage 2-31: expected a line of case 'new-england'"),
        (["--outage", "2x31"], "outage: expected a line as 'A-B'"),
        (["--load-buses", "3;4"], "--load-buses: expected comma-separated bus numbers"),
        (["--load-scale", "0"], "load_scale: expected a positive finite number, got 0.0"),
    ],
)
def test_derive_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    out = tmp_path / "never"
    code, _, err = _run(capsys, "case", "derive", *argv, "--out", str(out))
    assert code == 2
    assert re.search(message, err), err
    assert err.startswith("iao case: error:") and err.count("\n") == 1
    assert not out.exists()
