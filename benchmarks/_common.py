"""Pieces every benchmark script uses: timing warm calls, writing results as JSON atomically."""

from __future__ import annotations

import gc
import json
import time
from collections.abc import Callable, Sequence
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


def time_interleaved(
    fns: Sequence[Callable[[], object]], *, runs: int, warmup: int
) -> list[list[float]]:
    """Wall-clock seconds of ``runs`` rounds in which every function of ``fns`` is called once
    (after ``warmup`` untimed rounds), the order rotating from round to round.

    Calls of the same round run within a fraction of a second of each other, under the same
    load: the ratio of two functions' times in one round (a paired ratio) does not drift with
    what other processes do, as the ratio of two series timed one after the other does.
    """
    for _ in range(warmup):
        for fn in fns:
            fn()
    gc.collect()
    times: list[list[float]] = [[] for _ in fns]
    for k in range(runs):
        for j in range(len(fns)):
            i = (j + k) % len(fns)
            start = time.perf_counter()
            fns[i]()
            times[i].append(time.perf_counter() - start)
    return times


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` as JSON to ``path`` atomically (temporary file, then ``os.replace``)."""
    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")
