"""``iao train``: the handler called through a parser built here."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import pytest

from drl.train import CHECKPOINT_NAME, read_learning_curve
from studies.train_cli import add_train_parser

Handler = Callable[[argparse.Namespace], int]


def _parser() -> tuple[argparse.ArgumentParser, dict[str, Handler]]:
    parser = argparse.ArgumentParser(prog="iao")
    sub = parser.add_subparsers(dest="command", required=True)
    handlers: dict[str, Handler] = {}
    add_train_parser(sub, handlers)
    return parser, handlers


def _run(*argv: str) -> int:
    parser, handlers = _parser()
    args = parser.parse_args(list(argv))
    return handlers[args.command](args)


def test_train_quick_then_resume(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert _run("train", "--preset", "quick", "--seed", "2", "--out", str(out)) == 0
    captured = capsys.readouterr()
    assert "20 episodes" in captured.out and "learning_curve.csv" in captured.out
    assert "episode" in captured.err  # the tqdm bar
    curve = read_learning_curve(out)
    assert len(curve) == 20 and (out / CHECKPOINT_NAME).is_file()
    # a finished run resumes to the same curve; a second fresh run is refused
    before = (out / "learning_curve.csv").read_bytes()
    assert _run("train", "--preset", "quick", "--seed", "2", "--out", str(out), "--resume",
                "--quiet") == 0  # fmt: skip
    assert (out / "learning_curve.csv").read_bytes() == before
    capsys.readouterr()
    assert _run("train", "--preset", "quick", "--seed", "2", "--out", str(out), "--quiet") == 2
    err = capsys.readouterr().err
    assert err.startswith("iao train: out_dir:") and len(err.strip().splitlines()) == 1


def test_train_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run("train", "--seed", "-1", "--out", str(tmp_path), "--quiet") == 2
    assert capsys.readouterr().err.strip() == ("iao train: seed: expected an integer >= 0, got -1")
    with pytest.raises(SystemExit):
        _parser()[0].parse_args(["train", "--preset", "huge", "--out", str(tmp_path)])


def test_finetune_two_faults_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from drl.finetune import NONLINEAR_CURVE_NAME
    from drl.policy import SHIPPED_AGENT, SHIPPED_SCHEDULER

    out = tmp_path / "stage2"
    argv = ("finetune", "--from", str(SHIPPED_SCHEDULER), "--out", str(out), "--episodes", "2",
            "--quiet")  # fmt: skip
    assert _run(*argv) == 0
    captured = capsys.readouterr()
    assert "2 faults" in captured.out and "held out" in captured.out
    assert (out / NONLINEAR_CURVE_NAME).is_file() and (out / CHECKPOINT_NAME).is_file()
    assert _run(*argv) == 2  # the folder holds a run
    assert "already holds a run" in capsys.readouterr().err
    bad = ("finetune", "--from", str(SHIPPED_AGENT), "--out", str(tmp_path / "x"), "--quiet")
    assert _run(*bad) == 2
    assert "stage1: expected a gain scheduler" in capsys.readouterr().err
    assert _run("finetune", "--from", str(SHIPPED_SCHEDULER), "--out", str(tmp_path / "y"),
                "--u-max", "0", "--quiet") == 2  # fmt: skip
    assert "u_max_pu" in capsys.readouterr().err
