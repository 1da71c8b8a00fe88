"""Speed of the sparsity-promoting H2 path and of its convex (Clarabel) step, with the numbers.

Target (baselines issue): a path of >= 12 gamma values on the 93-state New England model (tuned
PSS) in <= 60 s. Prints, for PMU output feedback on generators 4-7:

- the time of the whole path (``sparse_lqr_path``: the centralized design, then ADMM with
  reweighting, the convex architecture step and polishing at every gamma), median and minimum
  over ``--runs`` runs, and its trade-off table;
- the time of one convex solve (the architecture step, cvxpy + Clarabel): the first (cold: cvxpy
  compiles the parametrized problem) and the median of the warm ones along the path, with the
  solver name and versions;
- the centralized references (full-state LQR on all nine and on 4-7, the PMU H2 optimum), the
  exhaustive single-link search, and the J(K) oracle, with their times.

``--state`` adds the full-state path (one run; much slower: the structured full-state problems
are stiff and nonconvex). BLAS threads are left as they are; the header lists them.

Run: ``python benchmarks/bench_sparse_lqr.py [--runs 3] [--count 12] [--state] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

import clarabel
import cvxpy as cp
import pandas as pd

from baselines.lqr import design_plant, h2_problem, lqr_design
from baselines.oracle import oracle_design
from baselines.sparse_lqr import SparsePath, single_link_search, sparse_lqr_path
from toolbox.control.pss import tuned_pss
from toolbox.model.case import load_case
from toolbox.model.dynamics import build_model
from toolbox.model.linearize import linearize

#: Target of a 12-gamma path (s), PMU and full state alike.
TARGET_S = 60.0


def _blas_threads() -> str:
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "threadpoolctl not installed"
    return ", ".join(f"{i['internal_api']} {i['num_threads']} threads" for i in threadpool_info())


def _path_runs(problem: Any, count: int, runs: int) -> tuple[list[float], list[float], SparsePath]:
    """Wall-clock and CPU seconds of ``runs`` paths, and the last path.

    The CPU time (this process's, BLAS threads included) is the steadier figure on shared
    cores: a path that waits for a core takes longer on the wall clock, not in CPU time.
    """
    times, cpu, path = [], [], None
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        path = sparse_lqr_path(problem, count=count)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    assert path is not None
    return times, cpu, path


def _time_line(what: str, times: list[float], cpu: list[float]) -> str:
    med, cmed = statistics.median(times), statistics.median(cpu)
    return (
        f"{what}: wall median {med:.1f} s, min {min(times):.1f} s; CPU median {cmed:.1f} s over "
        f"{len(times)} runs (target {TARGET_S:g} s; median / target: wall {med / TARGET_S:.2f}, "
        f"CPU {cmed / TARGET_S:.2f})"
    )


def _table(frame: pd.DataFrame) -> str:
    return str(frame.to_markdown(index=False, floatfmt=".4g"))


def main() -> None:
    """Run the benchmark and print the report."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=3, help="runs of the PMU path (median)")
    parser.add_argument("--count", type=int, default=12, help="gamma values of each path")
    parser.add_argument("--state", action="store_true", help="also the full-state path (slow)")
    parser.add_argument("--state-runs", type=int, default=1, help="runs of the full-state path")
    parser.add_argument("--json", default=None, help="write the numbers to this file")
    args = parser.parse_args()
    print(f"cores {os.cpu_count()}; BLAS: {_blas_threads()}")
    print(f"convex step: cvxpy {cp.__version__}, solver {cp.CLARABEL} {clarabel.__version__}")
    model = build_model(load_case("new-england"), pss=tuned_pss("new-england"))
    lin = linearize(model, relative_angles=True)
    plant = design_plant(lin)
    report: dict[str, Any] = {"n_states": lin.n_states, "open_loop_cost": plant.open_loop_cost}
    print(f"model: {lin.n_states} states, open-loop H2 cost {plant.open_loop_cost:.6g}")

    for acts in ("all", (4, 5, 6, 7)):
        d = lqr_design(plant, actuated=acts)
        s = d.spectrum
        print(
            f"{d.name}: H2 cost {d.cost:.6g}, inter-area zeta {s.interarea_zeta:.4f}, least "
            f"zeta {s.least_damped_zeta:.4f}, max Re {s.max_real:.4f}, {d.time_s * 1e3:.0f} ms"
        )
        report[f"lqr_{'all' if acts == 'all' else '4-7'}"] = d.to_record()

    pmu = h2_problem(plant)
    times, cpu, path = _path_runs(pmu, args.count, max(1, args.runs))
    solves = [d.convex_solve_s for d in path.designs]
    c = path.centralized
    vs_lqr = 100 * (c.cost / report["lqr_4-7"]["h2_cost"] - 1)
    print(
        f"\nPMU output feedback, generators 4-7: centralized H2 cost {c.cost:.6g} "
        f"(loss vs LQR 4-7 {vs_lqr:.2f} %)"
    )
    print(_time_line(f"path of {len(path.designs)} gamma values (+ gamma = 0)", times, cpu))
    warm = statistics.median(solves[1:] or solves)
    print(
        f"one convex solve (architecture step, {pmu.shape[0] * pmu.shape[1]} variables, "
        f"{cp.CLARABEL}): cold {solves[0] * 1e3:.1f} ms (with the cvxpy compilation), warm "
        f"median {warm * 1e3:.1f} ms"
    )
    print(_table(path.table()))
    report["pmu_path"] = {
        "times_s": times,
        "cpu_s": cpu,
        "convex_cold_s": solves[0],
        "convex_warm_median_s": warm,
        **path.to_record(),
    }

    t0 = time.perf_counter()
    search = single_link_search(pmu, reference_cost=c.cost)
    t_search = time.perf_counter() - t0
    best = search.table.iloc[0]
    dec_loss = 100 * (search.decentralized.cost / c.cost - 1)
    print(
        f"\nsingle-link search ({len(search.table)} links, {t_search:.1f} s): best "
        f"{int(best['remote'])} -> actuator {int(best['actuator'])}, H2 cost "
        f"{best['h2_cost']:.6g}, loss {best['loss_pct']:.2f} % (decentralized "
        f"{search.decentralized.cost:.6g}, loss {dec_loss:.2f} %)"
    )
    print(_table(search.table.head(5)))
    report["single_link"] = search.table.to_dict(orient="records")

    oracle = oracle_design(pmu)
    s = oracle.spectrum
    oc = oracle.objective_config
    print(
        f"\nJ(K) oracle ({oc.form}, alpha {oc.alpha:.4g}, beta {oc.beta:.4g}): J "
        f"{oracle.objective.value:.6f} (open loop {oracle.open_loop_objective:.6f}), inter-area "
        f"zeta {s.interarea_zeta:.4f}, least zeta {s.least_damped_zeta:.4f}, max Re "
        f"{s.max_real:.4f}, H2 cost {oracle.h2_cost:.6g}; {oracle.iterations} steps, "
        f"{oracle.convex_solves} Clarabel solves, {oracle.time_s:.2f} s"
    )
    report["oracle"] = oracle.to_record()

    if args.state:
        state = h2_problem(plant, feedback="state")
        times_s, cpu_s, spath = _path_runs(state, args.count, max(1, args.state_runs))
        what = f"full-state feedback, generators 4-7: path of {len(spath.designs)} gamma values"
        print("\n" + _time_line(what, times_s, cpu_s))
        print(_table(spath.table()))
        report["state_path"] = {"times_s": times_s, "cpu_s": cpu_s, **spath.to_record()}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2, default=float)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
