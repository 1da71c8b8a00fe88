"""Time every mode estimator on a 20 x 100 PMU window against the 0.5 ms target, side by side.

Usage: ``PYTHONPATH=. python benchmarks/bench_dmd.py [--runs 200] [--rank 6] [--repeats 5]``.

Rows: :func:`toolbox.analysis.dmd.estimate_modes` (exact, TLS, FB, Hankel),
:func:`toolbox.analysis.sysid.era`, :func:`toolbox.analysis.sysid.optimized_dmd` and
:func:`toolbox.analysis.sysid.bop_dmd` (10 trials), and the recursive sliding-window DMD
(:class:`toolbox.analysis.streaming_dmd.SlidingDmd`): its per-step update (target 0.1 ms) and the
update with the eigenvalues of the 20 x 20 operator. Each row is timed in ``--repeats`` blocks of
``--runs`` calls: the median of the block medians and the minimum over all calls are printed with
the ratio median / target (below 1 meets it).

The window holds 20 channels of three damped oscillatory modes (0.25, 0.8 and 1.6 Hz) sampled
every 0.02 s, plus white noise of standard deviation 0.01; each variant is timed ``--runs`` times
after a warm-up call, and the median and the minimum are printed in ms with the ratio of the
median to the target (below 1 meets it).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from toolbox.analysis.dmd import Method, estimate_modes
from toolbox.analysis.streaming_dmd import SlidingDmd
from toolbox.analysis.sysid import bop_dmd, era, optimized_dmd

TARGET_MS = 0.5
RECURSIVE_TARGET_MS = 0.1
CHANNELS, SNAPSHOTS, DT_S = 20, 100, 0.02
ROW = "{:<24}{:>9}{:>7}{:>11}{:>9}{:>15}"


@dataclass(frozen=True)
class Case:
    """One timed variant: method, delays, and how many of the 20 channels it sees."""

    label: str
    method: Method
    delays: int | None = None
    channels: int = CHANNELS


CASES = (
    Case("exact", "exact"),
    Case("tls", "tls"),
    Case("fb", "fb"),
    Case("hankel", "hankel"),  # default delays: 100 // 21 = 4
    Case("hankel, delays=2", "hankel", delays=2),
    # What "hankel" is for: few channels (2 x 100; default delays 100 // 3 = 33).
    Case("hankel, 2 channels", "hankel", channels=2),
    Case("hankel, 2 ch, delays=6", "hankel", delays=6, channels=2),
)


def window(seed: int = 0) -> np.ndarray:
    """A 20 x 100 window of a 6th-order damped oscillatory system observed with noise."""
    rng = np.random.default_rng(seed)
    f_hz = np.array([0.25, 0.8, 1.6])
    zeta = np.array([0.05, 0.15, 0.03])
    wn = 2 * np.pi * f_hz
    poles = -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)
    a = scipy.linalg.block_diag(*[np.array([[p.real, p.imag], [-p.imag, p.real]]) for p in poles])
    ad = scipy.linalg.expm(a * DT_S)
    x = np.empty((6, SNAPSHOTS))
    x[:, 0] = rng.standard_normal(6)
    for k in range(1, SNAPSHOTS):
        x[:, k] = ad @ x[:, k - 1]
    y = 0.1 * rng.standard_normal((CHANNELS, 6)) @ x
    return y + 0.01 * rng.standard_normal(y.shape)


def time_fn(fn: Callable[[], object], *, runs: int, repeats: int) -> tuple[float, float]:
    """Median of the block medians and minimum (ms) of ``repeats`` blocks of ``runs`` calls."""
    fn()
    medians, low = [], np.inf
    for _ in range(repeats):
        times = np.empty(runs)
        for i in range(runs):
            start = time.perf_counter()
            fn()
            times[i] = time.perf_counter() - start
        medians.append(np.median(times))
        low = min(low, float(times.min()))
    return float(np.median(medians) * 1e3), low * 1e3


def time_case(y: np.ndarray, case: Case, *, rank: int, runs: int, repeats: int
              ) -> tuple[float, float, int]:  # fmt: skip
    """Median and minimum wall time (ms) of one estimate, and the delays used."""
    y = y[: case.channels]
    result = estimate_modes(y, DT_S, method=case.method, rank=rank, delays=case.delays)
    median, low = time_fn(
        lambda: estimate_modes(y, DT_S, method=case.method, rank=rank, delays=case.delays),
        runs=runs, repeats=repeats,
    )  # fmt: skip
    return median, low, result.delays


def _sliding(y: np.ndarray) -> tuple[SlidingDmd, Callable[[], object], Callable[[], object]]:
    """A full sliding window over ``y`` and two timed steps: update only, update + poles."""
    dmd = SlidingDmd(channels=y.shape[0], window=y.shape[1], dt_s=DT_S, refresh=10**9)
    for col in y.T:
        dmd.step(col)
    stream = np.random.default_rng(1).standard_normal((4096, y.shape[0])) * 0.05
    k = [0]

    def step() -> None:
        dmd.step(stream[k[0] % 4096])
        k[0] += 1

    def step_and_poles() -> None:
        step()
        dmd.poles()

    return dmd, step, step_and_poles


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200, help="timed calls per variant")
    parser.add_argument("--rank", type=int, default=6, help="DMD rank (number of poles)")
    parser.add_argument("--repeats", type=int, default=5, help="blocks of --runs calls")
    args = parser.parse_args()
    y = window()
    runs, repeats = args.runs, args.repeats
    print(
        f"mode estimators on a {CHANNELS} x {SNAPSHOTS} window, rank {args.rank}, "
        f"{repeats} x {runs} runs; target {TARGET_MS} ms median ({RECURSIVE_TARGET_MS} ms for "
        "the recursive update)"
    )
    print(ROW.format("variant", "channels", "delays", "median ms", "min ms", "median/target"))
    for case in CASES:
        median, minimum, delays = time_case(y, case, rank=args.rank, runs=runs, repeats=repeats)
        cells = (f"{median:.3f}", f"{minimum:.3f}", f"{median / TARGET_MS:.2f}")
        print(ROW.format(case.label, case.channels, delays, *cells))
    r = args.rank
    few = max(1, runs // 10)
    others: list[tuple[str, Callable[[], object], int, float]] = [
        ("era", lambda: era(y, DT_S, rank=r), runs, TARGET_MS),
        ("era, SVHT rank", lambda: era(y, DT_S), runs, TARGET_MS),
        ("optdmd", lambda: optimized_dmd(y, DT_S, rank=r), few, TARGET_MS),
        ("bop-dmd, 10 trials", lambda: bop_dmd(y, DT_S, rank=r, trials=10), few, TARGET_MS),
    ]
    _, step, step_and_poles = _sliding(y)
    others += [
        ("recursive: update", step, runs * 5, RECURSIVE_TARGET_MS),
        ("recursive: update + eig", step_and_poles, runs, TARGET_MS),
    ]
    for label, fn, n, target in others:
        median, minimum = time_fn(fn, runs=n, repeats=repeats)
        cells = (f"{median:.3f}", f"{minimum:.3f}", f"{median / target:.2f}")
        print(ROW.format(label, CHANNELS, "-", *cells))


if __name__ == "__main__":
    main()
