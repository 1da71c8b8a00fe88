"""Pieces every benchmark script uses: timing warm calls, writing results as JSON atomically."""

from __future__ import annotations

import gc
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from toolbox.atomic import atomic_write_text


def time_calls(fn: Callable[[], object], *, runs: int, warmup: int) -> list[float]:
    """Wall-clock seconds of ``runs`` calls of ``fn`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    gc.collect()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` as JSON to ``path`` atomically (temporary file, then ``os.replace``)."""
    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")
