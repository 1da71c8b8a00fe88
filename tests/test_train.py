"""Training: the quick preset, determinism, kill-and-resume, atomic checkpoints, the config."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

import drl.train
from drl.env import EnvConfig
from drl.train import (
    CHECKPOINT_NAME,
    CURVE_COLUMNS,
    CURVE_NAME,
    PRESETS,
    RoundReport,
    TrainConfig,
    TrainConfigError,
    load_checkpoint,
    preset,
    read_learning_curve,
    train,
)

#: A tiny run with one episode per round, a gain large enough to fail now and then, and
#: checkpoints every 2 episodes.
TINY = TrainConfig(
    env=EnvConfig(
        max_steps=40, dmd_window=20, dmd_patience=3, dmd_unstable_re_per_s=0.1, k_max=0.5
    ),  # fmt: skip
    episodes=6,
    num_envs=1,
    learning_starts=32,
    exploration_sigma=0.5,
    retry_every=3,
    checkpoint_every=2,
    hidden=16,
    seed=7,
)


class KilledError(RuntimeError):
    """Stands for the process being killed."""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes]:
    out = tmp_path_factory.mktemp("tiny")
    train(TINY, out)
    return out, (out / CURVE_NAME).read_bytes()


def test_quick_preset_runs(tmp_path: Path) -> None:
    cfg = preset("quick", seed=1)
    reports: list[RoundReport] = []
    result = train(cfg, tmp_path, on_round=reports.append)
    curve = read_learning_curve(tmp_path)
    assert list(curve.columns) == list(CURVE_COLUMNS)
    assert len(curve) == result.episodes_done == 20
    assert curve["episode"].tolist() == list(range(20))
    assert curve["steps"].between(1, 100).all()
    assert result.env_steps == curve["steps"].sum()
    assert result.updates > 0
    expected = curve["reward"].rolling(20, min_periods=1).mean()
    np.testing.assert_allclose(curve["reward_avg20"], expected, rtol=1e-12)
    assert curve["unstable_count"].tolist() == curve["unstable"].cumsum().tolist()
    # an episode's return: -1 per step (open loop) while the DMD window fills, -300 when unstable
    stable = curve[curve["unstable"] == 0]
    assert (stable["reward"] < 0).all()
    assert [r.episodes_done for r in reports] == [4, 8, 12, 16, 20]
    assert json.loads((tmp_path / "config.json").read_text())["seed"] == 1
    pd.testing.assert_frame_equal(result.curve, curve, check_dtype=False)


def test_same_seed_same_learning_curve(tiny_run: tuple[Path, bytes], tmp_path: Path) -> None:
    _, curve = tiny_run
    train(TINY, tmp_path / "again")
    assert (tmp_path / "again" / CURVE_NAME).read_bytes() == curve
    train(replace(TINY, seed=8), tmp_path / "other")
    assert (tmp_path / "other" / CURVE_NAME).read_bytes() != curve


def test_failed_initial_states_are_retried(tiny_run: tuple[Path, bytes]) -> None:
    curve = read_learning_curve(tiny_run[0])
    assert curve["unstable"].sum() >= 1
    retried = curve[curve["retry"] == 1]
    assert len(retried) >= 1
    # a retry replays the seed of an earlier unstable episode
    for _, row in retried.iterrows():
        earlier = curve[(curve["episode"] < row["episode"]) & (curve["unstable"] == 1)]
        assert row["seed"] in earlier["seed"].tolist()
        assert row["episode"] % TINY.retry_every == 0


def test_kill_and_resume_gives_the_same_curve(tiny_run: tuple[Path, bytes], tmp_path: Path) -> None:
    _, uninterrupted = tiny_run

    def kill_after_three(report: RoundReport) -> None:
        if report.episodes_done == 3:
            raise KilledError

    with pytest.raises(KilledError):
        train(TINY, tmp_path, on_round=kill_after_three)
    assert len(read_learning_curve(tmp_path)) == 3  # episode 3 is after the last checkpoint
    assert load_checkpoint(tmp_path)["episodes_done"] == 2
    result = train(TINY, tmp_path, resume=True)
    assert result.episodes_done == 6
    assert (tmp_path / CURVE_NAME).read_bytes() == uninterrupted


def test_stop_and_resume_gives_the_same_checkpoint(
    tiny_run: tuple[Path, bytes], tmp_path: Path
) -> None:
    out, uninterrupted = tiny_run
    first = train(TINY, tmp_path, stop_after=4)
    assert first.episodes_done == 4 and len(read_learning_curve(tmp_path)) == 4
    train(TINY, tmp_path, resume=True)
    assert (tmp_path / CURVE_NAME).read_bytes() == uninterrupted
    a, b = load_checkpoint(out), load_checkpoint(tmp_path)
    for name, tensor in a["networks"]["actor"].items():
        assert torch.equal(tensor, b["networks"]["actor"][name])
    assert torch.equal(a["replay"]["nodes"], b["replay"]["nodes"])
    assert a["rng_numpy"] == b["rng_numpy"] and a["retry"] == b["retry"]


def test_checkpoint_is_either_old_or_new(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    train(TINY, tmp_path, stop_after=2)
    old = (tmp_path / CHECKPOINT_NAME).read_bytes()
    real_save = torch.save

    def dying_save(obj: object, f: str) -> None:
        real_save(obj, f)
        Path(f).write_bytes(Path(f).read_bytes()[:100])  # half-written, then the crash
        raise KilledError

    monkeypatch.setattr(drl.train.torch, "save", dying_save)
    with pytest.raises(KilledError):
        train(TINY, tmp_path, resume=True)
    assert (tmp_path / CHECKPOINT_NAME).read_bytes() == old
    assert load_checkpoint(tmp_path)["episodes_done"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        CHECKPOINT_NAME, "config.json", CURVE_NAME,
    ]  # fmt: skip
    monkeypatch.setattr(drl.train.torch, "save", real_save)
    train(TINY, tmp_path, resume=True)
    assert load_checkpoint(tmp_path)["episodes_done"] == 6


def test_output_folder_guards(tiny_run: tuple[Path, bytes]) -> None:
    out, _ = tiny_run
    with pytest.raises(FileExistsError, match="already holds a training run"):
        train(TINY, out)
    with pytest.raises(TrainConfigError, match="different config"):
        train(replace(TINY, seed=1), out, resume=True)
    with pytest.raises(TrainConfigError, match="stop_after"):
        train(replace(TINY, num_envs=2, checkpoint_every=2), out / "x", stop_after=3)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_checkpoint(out / "missing")


def test_presets_and_config_round_trip() -> None:
    paper = preset("paper")
    assert (paper.batch_size, paper.buffer_size, paper.gamma) == (32, 1000, 0.95)
    assert (paper.actor_lr, paper.critic_lr) == (1e-4, 1e-4)
    assert (paper.episodes, paper.env.max_steps, paper.env.dt_s) == (5000, 500, 0.02)
    assert paper.env.noise_sigma == 0.01 and paper.env.unstable_penalty == 300.0
    assert TrainConfig.from_dict(json.loads(json.dumps(paper.to_dict()))) == paper
    assert TrainConfig.from_dict(json.loads(json.dumps(TINY.to_dict()))) == TINY
    with pytest.raises(TrainConfigError, match="preset"):
        preset("huge")
    with pytest.raises(TrainConfigError, match="unknown fields"):
        TrainConfig.from_dict({"episodez": 3})


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"episodes": 7, "num_envs": 2, "checkpoint_every": 2}, "episodes: expected a multiple"),
        ({"checkpoint_every": 3, "num_envs": 2, "episodes": 6}, "checkpoint_every"),
        ({"gamma": 1.5}, "gamma"),
        ({"batch_size": 0}, "batch_size"),
        ({"actor_lr": -1.0}, "actor_lr"),
        ({"seed": -1}, "seed"),
        ({"learning_starts": 2000, "buffer_size": 1000}, "learning_starts: expected at most"),
        ({"batch_size": 64, "buffer_size": 40, "learning_starts": 32}, "batch_size: expected"),
        ({"exploration": "ou"}, "exploration: expected 'step' or 'episode'"),
        ({"action_l2": -0.1}, "action_l2: expected a finite number >= 0"),
    ],
)
def test_config_errors_name_the_field(changes: dict[str, object], match: str) -> None:
    with pytest.raises(TrainConfigError, match=match):
        replace(TINY, **changes)  # type: ignore[arg-type]


def test_every_preset_learns(tmp_path: Path) -> None:
    """The first update comes once the buffer holds learning_starts transitions: every preset
    must reach it (a learning_starts above buffer_size once made a whole run without updates)."""
    for name in PRESETS:
        cfg = preset(name)
        assert cfg.learning_starts <= cfg.buffer_size, name
        assert cfg.learning_starts <= cfg.num_envs * cfg.env.max_steps * cfg.episodes, name


def test_episode_exploration_runs_and_is_deterministic(tmp_path: Path) -> None:
    cfg = replace(TINY, exploration="episode", episodes=4)
    a = train(cfg, tmp_path / "a")
    b = train(cfg, tmp_path / "b")
    assert a.updates > 0
    pd.testing.assert_frame_equal(a.curve, b.curve)
    step = train(replace(cfg, exploration="step"), tmp_path / "c")
    assert not a.curve["reward"].equals(step.curve["reward"])


def test_scheduler_preset_is_the_documented_design() -> None:
    from drl.env import build_system
    from drl.train import SCHEDULER_ZETA_FLOOR
    from toolbox.control.controllers import StaticGain
    from toolbox.simulation.closedloop import static_gain_spectrum

    cfg = preset("scheduler")
    env = cfg.env
    assert (env.action, env.schedule, env.safety, env.reward) == (
        "scheduled", "rows-split", "shield", "p_index")  # fmt: skip
    assert env.discount == cfg.gamma and env.hold_steps * 20 == env.max_steps
    system = build_system(env)
    base = StaticGain(system.actions.base, actuated=env.actuated)
    _, _, zeta = static_gain_spectrum(system.lin, base)
    # the floor lies below the base design's own inter-area damping: the base passes the shield
    assert SCHEDULER_ZETA_FLOOR <= zeta < SCHEDULER_ZETA_FLOOR + 1e-4
    with pytest.raises(TrainConfigError, match="env.discount: the 'remaining' penalty"):
        replace(cfg, gamma=0.95)
