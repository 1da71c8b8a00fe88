"""iao scenarios list|write (studies.scenario_cli)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from studies.cli import _parser, main
from studies.scenario_cli import family_config
from toolbox.simulation.fault_family import fault_family
from toolbox.simulation.scenario import load_scenario


def test_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios", "list", "--format", "csv"]) == 0
    out, err = capsys.readouterr()
    rows = out.strip().splitlines()
    assert rows[0].startswith("name,kind,line,bus,clearing_ms,islanded,skipped")
    assert len(rows) == 1 + 74
    assert sum(r.split(",")[6] == "True" for r in rows[1:]) == 4
    assert "70 scenarios, 4 left out for islanding" in err


def test_write_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "scenarios",
        "write",
        "--out",
        str(tmp_path),
        "--lines",
        "3-4,16-17",
        "--line-trips",
        "--load-steps",
        "15",
        "--far-end-lag",
        "0.3",
        "--t-end",
        "5",
    ]
    assert main(argv) == 0
    assert "wrote 7 scenario files" in capsys.readouterr().out
    files = sorted(p.name for p in tmp_path.glob("*.toml"))
    assert files == sorted(["fault-b16-l16-17.toml", "fault-b17-l16-17.toml", "fault-b3-l3-4.toml",
                            "fault-b4-l3-4.toml", "load-b15.toml", "trip-l3-4.toml",
                            "trip-l16-17.toml"])  # fmt: skip
    args = _parser()[0].parse_args(argv)
    family = fault_family(family_config(args))
    assert len(family) == 7
    for scenario in family.scenarios:
        assert load_scenario(tmp_path / f"{scenario.name}.toml") == scenario


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--lines", "3-5"], "no line between bus 3 and bus 5"),
        (["--lines", "3/4"], "--lines: expected lines like"),
        (["--clearing", "0.1"], "--clearing: expected 2"),
        (["--clearing", "0.1,0.05"], "clearing_s"),
        (["--load-steps", "15.5"], "--load-steps: expected bus numbers"),
        (["--load-step", "1"], "--load-step: expected 2"),
    ],
)
def test_errors(extra: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios", "list", *extra]) == 2
    assert match in capsys.readouterr().err


def test_simulate_a_written_fault_about_either_point(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["scenarios", "write", "--out", str(tmp_path), "--lines", "26-27"]) == 0
    path = tmp_path / "fault-b26-l26-27.toml"
    p_bar = {}
    for ref in ("post-fault", "pre-fault"):
        out = tmp_path / f"{ref}.npz"
        argv = ["simulate", "--plant", "nonlinear", "--scenario", str(path), "--t-end", "3",
                "--reference", ref, "--out", str(out)]  # fmt: skip
        assert main(argv) == 0
        p_bar[ref] = json.loads(out.with_suffix(".metrics.json").read_text())["cumulative_p"]
    # the offset of the new operating point counts only about the pre-fault point
    assert p_bar["pre-fault"] > p_bar["post-fault"] > 0
