"""Benchmark: model build + linearization + eigen-decomposition of the New England case.

Measures, warm, the median over ``--runs`` repetitions of

1. ``ours (model)``: ``build_model`` + ``linearize`` + ``scipy.linalg.eig(A, left=True,
   right=True)`` for the 94-state model (PSS on generators 1-9), the load flow solved once
   outside the loop (ANDES's EIG routine also starts from a solved power flow);
2. ``ours (full)``: the same with ``solve_load_flow`` inside the loop;
3. ``ours (linearization only)``: :func:`toolbox.model.linearize.complex_step_jacobians`, to show
the
   share of the Jacobians in (1);
4. ``andes (EIG)``, if ANDES is installed: its eigenvalue analysis of ``ieee39_full.xlsx``
   after one power flow and one excluded first EIG call.

With ANDES, (1) and (4) are timed *interleaved*: each round calls both once (the order
alternating), so that the two calls of a round see the same load. The ratio ANDES/ours is
printed three ways: of the medians, of the minima (each side's least-disturbed call), and the
median of the per-round (paired) ratios with its 10-90 % range, the figure that holds still when
other processes share the cores.

Run with ``python benchmarks/bench_linearize.py [--runs N] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import os
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy
import scipy.linalg
from _common import time_calls, time_interleaved, write_json  # benchmarks/ on sys.path

from toolbox.model.case import Case, PssData, load_case
from toolbox.model.dynamics import build_model
from toolbox.model.linearize import complex_step_jacobians, linearize
from toolbox.model.loadflow import LoadFlowResult, solve_load_flow

#: Untimed calls before each timed series (caches, lazy imports, BLAS thread start-up).
WARMUP_CALLS = 3
#: Fewest timed runs accepted, so that a median means something.
MIN_RUNS = 20
#: Default timed runs (rounds of the paired ours/ANDES timing).
DEFAULT_RUNS = 60
#: ANDES case of the IEEE-39 system with dynamic models.
ANDES_CASE = "ieee39/ieee39_full.xlsx"
#: Environment variables that change which BLAS kernels and how many threads run.
BLAS_ENV_VARS = (
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
)


@dataclass(frozen=True)
class Timing:
    """Timings of one measured call.

    Attributes
    ----------
    what : str
        What was timed.
    states : int
        Number of states of the state matrix whose eigenvalues the call computes.
    median_ms : float
        Median wall-clock time of one call, ms.
    min_ms : float
        Fastest call, ms.
    runs : int
        Number of timed calls.
    """

    what: str
    states: int
    median_ms: float
    min_ms: float
    runs: int


def representative_pss() -> PssData:
    """Speed-input PSS on generators 1-9 (PST ``pss_con`` semantics), until a tuned one exists."""
    n = 9
    return PssData(
        pss_type=[1] * n,
        gen=list(range(1, n + 1)),
        gain=[20.0] * n,
        tw_s=[10.0] * n,
        tn1_s=[0.15] * n,
        td1_s=[0.05] * n,
        tn2_s=[0.15] * n,
        td2_s=[0.05] * n,
        v_max_pu=[0.2] * n,
        v_min_pu=[-0.2] * n,
    )


def summarize(what: str, states: int, times_s: Sequence[float]) -> Timing:
    """Median and minimum of ``times_s`` (seconds) as a :class:`Timing` in ms."""
    return Timing(
        what=what,
        states=states,
        median_ms=1e3 * statistics.median(times_s),
        min_ms=1e3 * min(times_s),
        runs=len(times_s),
    )


def _model_and_eig(case: Case, pss: PssData, lf: LoadFlowResult) -> int:
    """Build, linearize and eigen-decompose; returns the number of states."""
    lin = linearize(build_model(case, pss=pss, load_flow=lf))
    scipy.linalg.eig(lin.A, left=True, right=True)
    return lin.n_states


@dataclass(frozen=True)
class Paired:
    """The interleaved timing of ``ours (model)`` and ``andes (EIG)``.

    Attributes
    ----------
    ours_s, andes_s : list of float
        Per-round times (s), round ``k`` of both taken back to back.
    """

    ours_s: list[float]
    andes_s: list[float]

    def ratios(self) -> dict[str, float]:
        """ANDES/ours: of the medians, of the minima, and the paired ratios' median, 10 % and
        90 % quantiles."""
        paired = np.asarray(self.andes_s) / np.asarray(self.ours_s)
        return {
            "medians": statistics.median(self.andes_s) / statistics.median(self.ours_s),
            "minima": min(self.andes_s) / min(self.ours_s),
            "paired_median": float(np.median(paired)),
            "paired_p10": float(np.quantile(paired, 0.1)),
            "paired_p90": float(np.quantile(paired, 0.9)),
        }


def _ours_model_call() -> tuple[Callable[[], int], int]:
    """The timed ``ours (model)`` call and its number of states."""
    case = load_case("new-england")
    pss = representative_pss()
    lf = solve_load_flow(case)
    return (lambda: _model_and_eig(case, pss, lf)), _model_and_eig(case, pss, lf)


def bench_ours(*, runs: int, model_times: Sequence[float] | None = None) -> list[Timing]:
    """Time this toolbox's pipeline on the 94-state New England model (``model_times``: the
    ``ours (model)`` times taken already, interleaved with ANDES)."""
    case = load_case("new-england")
    pss = representative_pss()
    lf = solve_load_flow(case)
    call, states = _ours_model_call()
    model = build_model(case, pss=pss, load_flow=lf)

    if model_times is None:
        model_times = time_calls(call, runs=runs, warmup=WARMUP_CALLS)
    full_times = time_calls(
        lambda: _model_and_eig(case, pss, solve_load_flow(case)), runs=runs, warmup=WARMUP_CALLS
    )
    jac_times = time_calls(lambda: complex_step_jacobians(model), runs=runs, warmup=WARMUP_CALLS)
    return [
        summarize("ours (model)", states, model_times),
        summarize("ours (full)", states, full_times),
        summarize("ours (linearization only)", states, jac_times),
    ]


def bench_andes(*, runs: int) -> tuple[Timing, dict[str, Any], Paired] | None:
    """Time ANDES's EIG routine on its IEEE-39 case, interleaved with ``ours (model)``;
    ``None`` if ANDES is not installed.

    The power flow is solved once and the first EIG call (which initializes the time-domain
    models and evaluates the Jacobians) is excluded; the timed calls then reduce the algebraic
    variables, compute the eigenvalues, the left eigenvectors and the participation factors.
    """
    if importlib.util.find_spec("andes") is None:
        return None
    import andes

    andes.config_logger(stream_level=logging.ERROR, file=False)
    start = time.perf_counter()
    system = andes.load(andes.get_case(ANDES_CASE), setup=True, no_output=True, default_config=True)
    load_s = time.perf_counter() - start
    if system is None:
        raise RuntimeError(f"andes.load could not load {ANDES_CASE!r}")
    system.PFlow.run()
    if not system.PFlow.converged:
        raise RuntimeError(f"ANDES power flow of {ANDES_CASE!r} did not converge")
    with warnings.catch_warnings():
        # ANDES inverts the right-eigenvector matrix, ill-conditioned with zero eigenvalues.
        warnings.simplefilter("ignore", category=scipy.linalg.LinAlgWarning)
        start = time.perf_counter()
        if not system.EIG.run():
            raise RuntimeError(f"ANDES EIG failed on {ANDES_CASE!r}")
        first_s = time.perf_counter() - start
        ours, _ = _ours_model_call()
        ours_times, times = time_interleaved([ours, system.EIG.run], runs=runs, warmup=WARMUP_CALLS)
    states = int(np.asarray(system.EIG.As).shape[0])
    extra = {
        "andes_version": andes.__version__,
        "case": ANDES_CASE,
        "load_s": load_s,
        "first_eig_ms": 1e3 * first_s,
        "dae_states": int(system.dae.n),
        "dynamic_models": {
            name: {"devices": int(model.n), "states_each": len(model.states)}
            for name, model in system.models.items()
            if model.n > 0 and len(model.states) > 0
        },
    }
    return summarize("andes (EIG)", states, times), extra, Paired(ours_times, times)


def environment_info() -> dict[str, Any]:
    """Versions, CPU count, BLAS libraries and their threads, BLAS-related environment."""
    info: dict[str, Any] = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "cpus": os.cpu_count(),
        "env": {name: os.environ.get(name) for name in BLAS_ENV_VARS},
    }
    if importlib.util.find_spec("threadpoolctl") is not None:
        from threadpoolctl import threadpool_info

        info["blas"] = [
            {
                "library": Path(lib["filepath"]).name,
                **{
                    key: lib.get(key)
                    for key in ("internal_api", "version", "architecture", "num_threads")
                },
            }
            for lib in threadpool_info()
        ]
    else:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        info["blas"] = [{"numpy build": f"{blas.get('name')} {blas.get('version')}"}]
        info["blas_note"] = "threadpoolctl not installed: thread counts unknown"
    return info


def print_header(info: dict[str, Any], *, runs: int) -> None:
    """Print the environment the numbers were measured in."""
    print(f"python {info['python']}, numpy {info['numpy']}, scipy {info['scipy']}, ", end="")
    print(f"{info['cpus']} CPUs, {runs} timed runs per row (after {WARMUP_CALLS} warm-up calls)")
    for lib in info["blas"]:
        print("  BLAS: " + ", ".join(f"{key}={value}" for key, value in lib.items()))
    if "blas_note" in info:
        print(f"  {info['blas_note']}")
    env = ", ".join(f"{name}={value}" for name, value in info["env"].items() if value is not None)
    print(f"  env: {env or 'none of ' + ', '.join(BLAS_ENV_VARS) + ' set'}")


def print_table(timings: Sequence[Timing]) -> None:
    """Print what, states, median ms and min ms, one row per timing."""
    width = max(len(t.what) for t in timings)
    print(f"{'what':<{width}}  {'states':>6}  {'median ms':>10}  {'min ms':>8}")
    for t in timings:
        print(f"{t.what:<{width}}  {t.states:>6d}  {t.median_ms:>10.2f}  {t.min_ms:>8.2f}")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--runs",
        type=int,
        default=DEFAULT_RUNS,
        help=f"timed runs per row (>= {MIN_RUNS}, default {DEFAULT_RUNS})",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args(argv)
    if args.runs < MIN_RUNS:
        parser.error(f"--runs: expected >= {MIN_RUNS}, got {args.runs}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, print the table and the ratios, optionally write JSON."""
    args = parse_args(argv)
    andes_result = bench_andes(runs=args.runs)
    paired = andes_result[2] if andes_result is not None else None
    timings = bench_ours(runs=args.runs, model_times=paired.ours_s if paired else None)
    info = environment_info()  # after the imports, so that every loaded BLAS is listed
    print_header(info, runs=args.runs)
    print()

    ratios: dict[str, float] = {}
    paired_ratios: dict[str, float] = {}
    andes_extra: dict[str, Any] | None = None
    if andes_result is not None and paired is not None:
        andes_timing, andes_extra, _ = andes_result
        timings.append(andes_timing)
        by_what = {t.what: t for t in timings}
        for key in ("model", "full"):
            ours = by_what[f"ours ({key})"]
            ratios[f"andes/ours ({key})"] = andes_timing.median_ms / ours.median_ms
            # the minima: each side's least-disturbed call, steadier than the medians when
            # other processes share the cores
            ratios[f"andes/ours ({key}, minima)"] = andes_timing.min_ms / ours.min_ms
        paired_ratios = paired.ratios()
    print_table(timings)
    print()
    model, jac = timings[0], timings[2]
    print(f"linearization share of ours (model): {jac.median_ms / model.median_ms:.0%} (medians)")
    if andes_extra is None:
        print("andes is not installed: ANDES comparison skipped (pip install -e '.[bench]')")
    else:
        models = ", ".join(
            f"{name} {m['devices']}x{m['states_each']}"
            for name, m in andes_extra["dynamic_models"].items()
        )
        for name, ratio in ratios.items():
            kind = "minima" if "minima" in name else "medians"
            print(f"{name.replace(', minima', '')}: {ratio:.2f} ({kind}; target >= 5)")
        pr = paired_ratios
        print(
            f"andes/ours (model), paired over {args.runs} interleaved rounds: median "
            f"{pr['paired_median']:.2f}, 10-90 % {pr['paired_p10']:.2f}-{pr['paired_p90']:.2f} "
            f"(target >= 5; median / target {pr['paired_median'] / 5:.2f})"
        )
        print(
            f"andes {andes_extra['andes_version']}, {andes_extra['case']}: "
            f"{andes_timing.states} states in the reduced state matrix "
            f"(of {andes_extra['dae_states']} DAE states), models {models}"
        )
        print(
            f"  andes.load {andes_extra['load_s']:.1f} s (generates code on first use, then cached "
            f"in ~/.andes/pycode), first EIG call "
            f"(excluded: TDS init + Jacobians) {andes_extra['first_eig_ms']:.1f} ms"
        )

    if args.json is not None:
        payload = {
            "environment": info,
            "runs": args.runs,
            "timings": [asdict(t) for t in timings],
            "ratios_median": ratios,
            "ratios_paired_model": paired_ratios,
            "andes": andes_extra,
        }
        write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
