"""Atomic writes (toolbox.atomic): mode 0644, content, failure leaves the target, suffixes."""

from __future__ import annotations

import stat
from pathlib import Path

import numpy as np
import pytest

from toolbox.atomic import FILE_MODE, atomic_path, atomic_write_text


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_file_mode_is_world_readable() -> None:
    assert FILE_MODE == 0o644


def test_write_text_content_and_mode(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "deeper" / "notes.md"
    out = atomic_write_text(target, "# Title\nline two\n")
    assert out == target
    assert target.read_text(encoding="utf-8") == "# Title\nline two\n"
    assert _mode(target) == 0o644
    assert sorted(p.name for p in target.parent.iterdir()) == ["notes.md"]


def test_write_text_replaces_existing(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    target.write_text("old")
    target.chmod(0o600)
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert _mode(target) == 0o644


def test_atomic_path_names_the_temporary_file(tmp_path: Path) -> None:
    target = tmp_path / "table.csv"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".table.csv.")
        assert tmp.suffix == ".csv"
        assert tmp.is_file()
        assert not target.exists()
        tmp.write_text("x,y\n")
    assert target.read_text() == "x,y\n"
    assert not tmp.exists()


def test_failure_leaves_target_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "data.json"
    target.write_text('{"old": true}')
    seen: list[Path] = []
    with pytest.raises(RuntimeError, match="boom"), atomic_path(target) as tmp:
        seen.append(tmp)
        tmp.write_text('{"new": tru')
        raise RuntimeError("boom")
    assert target.read_text() == '{"old": true}'
    assert not seen[0].exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.json"]


def test_failure_without_previous_target(tmp_path: Path) -> None:
    target = tmp_path / "never.txt"
    with pytest.raises(KeyboardInterrupt), atomic_path(target):
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_npz_suffix(tmp_path: Path) -> None:
    # np.savez appends ".npz" to a name without it: the temporary file must end in .npz.
    target = tmp_path / "gain.bin"
    K = np.arange(6.0).reshape(2, 3)
    with atomic_path(target, suffix=".npz") as tmp:
        assert tmp.suffix == ".npz"
        np.savez(tmp, K=K)
    with np.load(target) as npz:
        np.testing.assert_array_equal(npz["K"], K)
    assert _mode(target) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gain.bin"]


def test_npz_default_suffix_from_target(tmp_path: Path) -> None:
    target = tmp_path / "model.npz"
    with atomic_path(target) as tmp:
        np.savez(tmp, a=np.ones(3))
    with np.load(target) as npz:
        np.testing.assert_array_equal(npz["a"], np.ones(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz"]


def test_png_suffix(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    target = tmp_path / "figure.png"
    try:
        with atomic_path(target, suffix=".png") as tmp:
            fig.savefig(tmp)
    finally:
        plt.close(fig)
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _mode(target) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png"]


def test_save_figure_writes_world_readable_png(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    from studies.figures import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1, 2], [0, 1, 4])
    out = save_figure(fig, tmp_path / "figs" / "curve.png", dpi=50)
    assert out == tmp_path / "figs" / "curve.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _mode(out) == 0o644
    assert sorted(p.name for p in out.parent.iterdir()) == ["curve.png"]
    assert not plt.fignum_exists(fig.number)
