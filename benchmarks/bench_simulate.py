"""Benchmark: 10 s nonlinear simulation of the paper's fault, ours (numba) against ANDES's TDS.

Measures, warm, the median wall time over ``--runs`` calls (after one excluded call) of

1. ``ours rk4``: :func:`toolbox.simulation.nonlinear.simulate_nonlinear` on ``paper-fault``
(three-phase
   fault at bus 3 on line 3-4, 0.1 / 0.2 / 0.5 s, 10 s) with the tuned PSS table
   (``tuned_pss("new-england")``, 94 states), RK4 at 5 ms, numba kernel;
2. ``ours pst``: the same with PST's predictor-corrector at 10 ms;
3. the same two for the 67-state model without PSS;
4. ``andes TDS``, if ANDES is installed: ``TDS.run()`` of ``ieee39/ieee39_full.xlsx`` (GENROU,
   TGOV1N, IEEEX1, IEEEST) for 10 s with a ``Fault`` at bus 3 from 0.1 s to 0.2 s (ANDES's bus
   fault clears by itself; it has no near/far-end line switching), its default fixed step
   1/30 s. A TDS runs once per system, so each timed call gets a freshly loaded system whose
   power flow is solved outside the timing.

The timed runs disable the divergence stop (``DivergenceLimits(angle_rad=inf)``) so that every
run integrates the full 10 s whatever the PSS table (with the shipped one the system rides
through the fault; the script prints what the default stop says).

Accuracy: each run's max ``|d omega|`` (pu) against a fine reference of the same model (ours:
RK4 at 0.02/128 s; ANDES: its own TDS at 2 ms) over the 10 s, and over the first 0.9 s.

Run with ``python benchmarks/bench_simulate.py [--runs N] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import logging
import os
import platform
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from _common import time_calls, write_json  # benchmarks/ is on sys.path when run

from toolbox.control.pss import tuned_pss
from toolbox.model.case import load_case
from toolbox.model.dynamics import PowerSystemModel, build_model
from toolbox.simulation.nonlinear import DivergenceLimits, NonlinearTrajectory, simulate_nonlinear
from toolbox.simulation.scenario import load_scenario

#: Fewest timed runs accepted.
MIN_RUNS = 5
#: ANDES case of the IEEE-39 system with dynamic models.
ANDES_CASE = "ieee39/ieee39_full.xlsx"
#: Simulated time (s).
T_END_S = 10.0
#: Step of ANDES's fine reference (s).
ANDES_FINE_STEP_S = 0.002
#: Step of our fine reference: 1/128 of the 20 ms control interval (s).
OURS_FINE_STEP_S = 0.02 / 128
#: Early window of the accuracy check (s): the first swing.
STABLE_WINDOW_S = 0.9
NO_STOP = DivergenceLimits(angle_rad=np.inf)


@dataclass(frozen=True)
class Row:
    """One measured simulator.

    Attributes
    ----------
    what : str
        What was timed.
    states : int
        Number of differential states.
    step_ms : float
        Integration step (ms).
    median_ms, min_ms : float
        Median and fastest wall time of one 10 s simulation (ms).
    runs : int
        Timed runs.
    max_domega_pu : float
        Max ``|d omega|`` against the fine reference over the 10 s.
    max_domega_window_pu : float or None
        The same over the first 0.9 s (tuned-PSS rows).
    """

    what: str
    states: int
    step_ms: float
    median_ms: float
    min_ms: float
    runs: int
    max_domega_pu: float
    max_domega_window_pu: float | None = None


def _error(tr: NonlinearTrajectory, ref: NonlinearTrajectory, t_max: float) -> float:
    keep = tr.t_s <= t_max + 1e-9
    return float(np.abs(tr.omega_pu[keep] - ref.omega_pu[keep]).max())


def bench_ours(*, runs: int) -> tuple[list[Row], dict[str, Any]]:
    """Time our simulator (rk4 and pst) on the tuned-PSS and the no-PSS models."""
    case = load_case("new-england")
    scenario = load_scenario("paper-fault")
    start = time.perf_counter()
    tuned = build_model(case, pss=tuned_pss("new-england"))
    simulate_nonlinear(tuned, scenario, t_end_s=0.1)  # compile (or load the cached kernel)
    first_s = time.perf_counter() - start
    models: list[tuple[str, PowerSystemModel, bool]] = [
        ("tuned PSS", tuned, True),
        ("no PSS", build_model(case), False),
    ]
    rows = []
    default_stop = simulate_nonlinear(tuned, scenario)
    for label, model, windowed in models:
        ref = simulate_nonlinear(model, scenario, step_s=OURS_FINE_STEP_S, divergence=NO_STOP)
        for method, step in (("rk4", 0.005), ("pst", 0.01)):

            def run(
                model: PowerSystemModel = model, method: str = method, step: float = step
            ) -> NonlinearTrajectory:
                return simulate_nonlinear(
                    model,
                    scenario,
                    method=method,  # type: ignore[arg-type]
                    step_s=step,
                    divergence=NO_STOP,
                )

            times = time_calls(run, runs=runs, warmup=1)
            tr = run()
            rows.append(
                Row(
                    what=f"ours {method} ({label})",
                    states=model.n_states,
                    step_ms=1e3 * step,
                    median_ms=1e3 * statistics.median(times),
                    min_ms=1e3 * min(times),
                    runs=runs,
                    max_domega_pu=_error(tr, ref, T_END_S),
                    max_domega_window_pu=_error(tr, ref, STABLE_WINDOW_S) if windowed else None,
                )
            )
    extra = {
        "first_call_s": first_s,
        "tuned_default_stop": {
            "diverged_at_s": default_stop.diverged_at_s,
            "cause": default_stop.cause,
        },
    }
    return rows, extra


def _andes_system(andes: Any, tstep: float) -> Any:
    system = andes.load(
        andes.get_case(ANDES_CASE), setup=False, no_output=True, default_config=True
    )
    if system is None:
        raise RuntimeError(f"andes.load could not load {ANDES_CASE!r}")
    system.add("Fault", {"bus": 3, "tf": 0.1, "tc": 0.2})
    system.setup()
    system.PFlow.run()
    if not system.PFlow.converged:
        raise RuntimeError(f"ANDES power flow of {ANDES_CASE!r} did not converge")
    system.TDS.config.tf = T_END_S
    system.TDS.config.tstep = tstep
    system.TDS.config.no_tqdm = 1
    return system


def _andes_omega(system: Any) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(system.dae.ts.t)
    omega = np.asarray(system.dae.ts.x)[:, system.GENROU.omega.a]
    return t, omega - 1.0


def bench_andes(*, runs: int) -> tuple[Row, dict[str, Any]] | None:
    """Time ANDES's TDS of its IEEE-39 case with a bus fault; ``None`` without ANDES."""
    if importlib.util.find_spec("andes") is None:
        return None
    import andes

    andes.config_logger(stream_level=logging.ERROR, file=False)
    default_step = 1.0 / 30.0
    start = time.perf_counter()
    first = _andes_system(andes, default_step)
    load_s = time.perf_counter() - start
    first.TDS.run()  # excluded: the first TDS of the session
    times = []
    for _ in range(runs):
        system = _andes_system(andes, default_step)
        gc.collect()
        start = time.perf_counter()
        system.TDS.run()
        times.append(time.perf_counter() - start)
    t, omega = _andes_omega(system)
    fine = _andes_system(andes, ANDES_FINE_STEP_S)
    fine.TDS.run()
    t_ref, omega_ref = _andes_omega(fine)
    ref_at_t = np.column_stack(
        [np.interp(t, t_ref, omega_ref[:, k]) for k in range(omega_ref.shape[1])]
    )
    row = Row(
        what="andes TDS",
        states=int(system.dae.n),
        step_ms=1e3 * default_step,
        median_ms=1e3 * statistics.median(times),
        min_ms=1e3 * min(times),
        runs=runs,
        max_domega_pu=float(np.abs(omega - ref_at_t).max()),
    )
    extra = {
        "andes_version": andes.__version__,
        "case": ANDES_CASE,
        "load_setup_pflow_s": load_s,
        "steps": int(t.size),
        "fine_step_s": ANDES_FINE_STEP_S,
        "peak_domega_pu": float(np.abs(omega).max()),
    }
    return row, extra


def environment_info() -> dict[str, Any]:
    """Versions and CPU count."""
    import numba

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "cpus": os.cpu_count(),
        "machine": platform.machine(),
    }


def print_table(rows: Sequence[Row]) -> None:
    """One line per row: timing and accuracy."""
    width = max(len(r.what) for r in rows)
    print(
        f"{'what':<{width}}  {'states':>6}  {'step ms':>7}  {'median ms':>9}  {'min ms':>8}  "
        f"{'max|dw| pu':>10}  {'<=0.9 s':>9}"
    )
    for r in rows:
        window = f"{r.max_domega_window_pu:9.2e}" if r.max_domega_window_pu is not None else ""
        print(
            f"{r.what:<{width}}  {r.states:>6d}  {r.step_ms:>7.2f}  {r.median_ms:>9.2f}  "
            f"{r.min_ms:>8.2f}  {r.max_domega_pu:>10.2e}  {window:>9}"
        )


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument(
        "--runs", type=int, default=7, help=f"timed runs per row (>= {MIN_RUNS}, default 7)"
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args(argv)
    if args.runs < MIN_RUNS:
        parser.error(f"--runs: expected >= {MIN_RUNS}, got {args.runs}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark, print the table and the ratios, optionally write JSON."""
    args = parse_args(argv)
    rows, ours_extra = bench_ours(runs=args.runs)
    andes_result = bench_andes(runs=args.runs)
    info = environment_info()
    print(
        f"python {info['python']}, numpy {info['numpy']}, numba {info['numba']}, "
        f"{info['cpus']} CPUs; {args.runs} timed runs per row (after 1 excluded call); "
        f"paper-fault, {T_END_S:g} s simulated"
    )
    print(f"first call (kernel compile or cache load): {ours_extra['first_call_s']:.1f} s")
    print()
    ratios: dict[str, float] = {}
    andes_extra = None
    if andes_result is not None:
        andes_row, andes_extra = andes_result
        rows.append(andes_row)
        for r in rows[:-1]:
            ratios[f"andes / {r.what}"] = andes_row.median_ms / r.median_ms
    print_table(rows)
    print()
    stop = ours_extra["tuned_default_stop"]
    print(f"tuned PSS, default divergence stop: {stop['cause'] or 'none (rides through)'}")
    if andes_extra is None:
        print("andes is not installed: ANDES comparison skipped (pip install -e '.[bench]')")
    else:
        for name, ratio in ratios.items():
            print(f"{name}: {ratio:.1f}x (medians)")
        print(
            f"andes {andes_extra['andes_version']}, {andes_extra['case']}: {andes_extra['steps']} "
            f"steps of 1/30 s, fault at bus 3 0.1-0.2 s; reference its own TDS at "
            f"{andes_extra['fine_step_s'] * 1e3:g} ms; load+setup+PF "
            f"{andes_extra['load_setup_pflow_s']:.2f} s (not timed)"
        )
    if args.json is not None:
        payload = {
            "environment": info,
            "runs": args.runs,
            "rows": [asdict(r) for r in rows],
            "ratios_median": ratios,
            "ours": ours_extra,
            "andes": andes_extra,
        }
        write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
