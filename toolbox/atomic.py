"""Atomic file writes: a temporary file in the target's folder, then ``os.replace``.

Every file the project writes (tables, gains, trajectories, figures, checkpoints) goes through
:func:`atomic_path`: the caller writes to a temporary file beside the target, which is moved
onto the target only once the write has finished. A reader sees the old file or the new one,
never a half-written one, and an exception leaves the target as it was. The file gets the
ordinary permissions :data:`FILE_MODE` (``tempfile.mkstemp`` would leave it 0600).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["FILE_MODE", "atomic_path", "atomic_write_text"]

#: Permissions of every file written through :func:`atomic_path` (readable by all).
FILE_MODE = 0o644


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it onto ``path`` when the block succeeds.

    Parameters
    ----------
    path : str or path-like
        Target file. Its parent folder is created if missing.
    suffix : str, optional
        Suffix of the temporary file; the target's suffix by default. Writers that pick the
        format from, or append, an extension need theirs here (``".npz"`` for ``np.savez``,
        ``".png"`` for matplotlib) whatever the target is called.

    Yields
    ------
    Path
        An empty temporary file in the target's folder, named ``.<name>.<random><suffix>``,
        for the caller to write (or overwrite) by path.

    Notes
    -----
    On leaving the block normally the temporary file is given mode :data:`FILE_MODE` and
    ``os.replace``-d onto ``path``. On any exception it is removed and the exception re-raised;
    the target is untouched.

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> folder = Path(tempfile.mkdtemp())
    >>> with atomic_path(folder / "gains" / "k.npz") as tmp:
    ...     np.savez(tmp, K=np.eye(2))
    >>> sorted(p.name for p in (folder / "gains").iterdir())
    ['k.npz']
    >>> oct((folder / "gains" / "k.npz").stat().st_mode & 0o777)
    '0o644'
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(
        dir=target.parent,
        prefix=f".{target.name}.",
        suffix=target.suffix if suffix is None else suffix,
    )
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, through :func:`atomic_path`.

    Parameters
    ----------
    path : str or path-like
        Target file; its parent folder is created if missing.
    text : str
        The file's whole content, written as is (no newline translation).

    Returns
    -------
    Path
        ``path`` as a :class:`~pathlib.Path`.

    Examples
    --------
    >>> import tempfile
    >>> target = Path(tempfile.mkdtemp()) / "notes.md"
    >>> atomic_write_text(target, "# Notes\\n").read_text()
    '# Notes\\n'
    """
    target = Path(path)
    with atomic_path(target) as tmp, tmp.open("w", encoding="utf-8", newline="") as fh:
        fh.write(text)
    return target
