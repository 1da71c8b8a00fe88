"""Speed of the modal analysis of the 94-state model and of one DMD estimate.

Targets (modal issue): full modal analysis of the 94-state model (eigenvalues, both
eigenvector sets, participation factors, classification) median <= 5 ms; one DMD estimate on a
20 x 100 window median <= 0.5 ms. Prints medians and minima over ``--runs`` warm runs, and the
ratio of each median to its target.

Run: ``python benchmarks/bench_modal.py [--runs 50]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from toolbox.analysis.dmd import estimate_modes
from toolbox.analysis.modal import modal_decomposition, mode_table
from toolbox.control.pss import tuned_pss
from toolbox.model.case import load_case
from toolbox.model.dynamics import build_model
from toolbox.model.linearize import linearize


def _time(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    fn()  # warm
    samples = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples) * 1e3, min(samples) * 1e3


def _dmd_window(rng: np.random.Generator) -> np.ndarray:
    """20 PMU-like channels x 100 snapshots at 0.02 s: three damped modes plus noise."""
    t = np.arange(100) * 0.02
    lam = np.array([-0.25 + 3.75j, -0.3 + 6.5j, -0.4 + 9.5j])
    basis = np.exp(np.outer(lam, t))
    mix = rng.normal(size=(20, 3)) + 1j * rng.normal(size=(20, 3))
    y = (mix @ basis).real
    return y + 0.01 * rng.normal(size=y.shape)


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=50)
    args = parser.parse_args()
    lin = linearize(build_model(load_case("new-england"), pss=tuned_pss("new-england")))
    n, runs = lin.n_states, args.runs
    rows = [
        ("eig, left/right, participation", n, _time(lambda: modal_decomposition(lin), runs), 5.0),
        ("mode table (+ classification)", n, _time(lambda: mode_table(lin), runs), 5.0),
    ]
    y = _dmd_window(np.random.default_rng(0))
    for method in ("exact", "tls", "fb"):
        timing = _time(lambda m=method: estimate_modes(y, 0.02, method=m, rank=6), args.runs * 4)
        rows.append((f"DMD {method}, 20 x 100, rank 6", 20, timing, 0.5))
    print(
        f"{'what':38s} {'size':>5s} {'median ms':>10s} {'min ms':>8s} {'target':>7s} {'ratio':>6s}"
    )
    for what, size, (med, low), target in rows:
        print(f"{what:38s} {size:5d} {med:10.3f} {low:8.3f} {target:7.2f} {med / target:6.2f}")
    print("ratio = median / target (<= 1 meets the target)")


if __name__ == "__main__":
    main()
