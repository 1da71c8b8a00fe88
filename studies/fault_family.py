"""Every controller through every fault of the family: who rides through, and at what cost.

The paper tests its controllers on one fault. This study runs every PMU-implementable
controller of :func:`studies.suite.controller_suite` (the full-state LQR has no nonlinear
counterpart) through every member of a fault family
(:func:`toolbox.simulation.fault_family.fault_family`; default: a three-phase fault at each end of
every line that is not a generator step-up, cleared in 80-100 ms by tripping the line, 70 faults on
the New England case) on the nonlinear plant
(:func:`toolbox.simulation.closedloop.evaluate_nonlinear`), one run per controller and fault through
:func:`studies.common.parallel_map`.

Metrics are measured about the **post-fault** equilibrium (``EvaluationConfig.reference``,
:mod:`toolbox.model.equilibrium`): the plant's own equilibrium on the network with the line out,
the common-mode speed (no governors, ``D = 0``) removed from P(t). The peak ``|d omega|`` is
absolute (the common mode included). Where that equilibrium cannot be found, the run is
measured about the pre-fault point and its ``reference`` column says so.

Tables:

- ``fault_family_runs``: one row per controller and fault: rides through (no loss of
  synchronism), ``P_bar``, ``P_bar`` / PSS only's on that fault, peak ``|d omega|``, max
  ``|u|``, settling time, when synchronism was lost and why;
- ``fault_family_summary``: one row per controller over the faults PSS only rides through: the
  share it rides through too, the mean and median ``P_bar`` ratio over the faults both ride
  through, the share of those where it is below PSS only, the largest peak ``|d omega|`` and
  max ``|u|``, the earliest and median time to lose synchronism;
- ``fault_family_pss_lost`` (when there are any): the faults PSS only itself does not survive,
  listed apart, with every controller's outcome on them.

Verdict: ``"n/a"`` (the paper makes no claim about a fault family); the summary says which
controllers ride through every fault PSS only survives.

**Operating points.** ``operating_points`` is the hook for the same runs on derived operating
points (load scaling, N-1 outages: ``toolbox.model.operating_point``, not part of this branch): a
non-empty tuple is refused until that module provides the plants.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import pandas as pd

from drl.finetune import split_faults
from studies.common import (
    StudyContext,
    StudyError,
    StudyResult,
    one_blas_thread,
    parallel_map,
)
from studies.suite import controller_suite, plant
from toolbox.control.controllers import Controller, OutputLimit
from toolbox.model.equilibrium import EquilibriumError
from toolbox.simulation.closedloop import EvaluationConfig, evaluate_nonlinear
from toolbox.simulation.fault_family import FaultFamilyConfig, fault_family
from toolbox.simulation.scenario import Scenario

__all__ = ["NAME", "TITLE", "FaultFamilyStudyConfig", "run"]

NAME = "fault-family"
TITLE = "Every controller through a family of three-phase faults (nonlinear plant)"

#: The label of the controller without wide-area control in the suite.
BASELINE = "PSS only"
#: The suite kinds that run on the nonlinear plant.
PMU_KINDS = ("none", "static", "dynamic", "agent")
#: Faults per parallel task (one plant build per task).
CHUNK = 10


@dataclass(frozen=True)
class FaultFamilyStudyConfig:
    """Settings of the fault-family study.

    Attributes
    ----------
    family : FaultFamilyConfig
        The faults (:mod:`toolbox.simulation.fault_family`); its ``t_end_s`` is each run's duration.
    dt_s : float
        Control interval (s).
    delay_s : float
        Communication delay of the wide-area measurement (s).
    reference : {"post-fault", "pre-fault"}
        Point about which P(t), the settling time and the SCS's P are measured
        (:class:`toolbox.simulation.closedloop.EvaluationConfig`).
    output_limit_pu : float or None
        Also run every wide-area controller that has no limit of its own with its signal
        clipped to this (rows ``"<name>, |u| <= L pu"``; default 0.05 pu: the static gains,
        unlimited, lose synchronism in nearly every fault, clipped they ride through most of
        them, and a comparison with the limited agents is fair only against them limited too);
        ``None``: no such rows.
    held_out_every : int
        The fault split of the nonlinear stage (:func:`drl.finetune.split_faults`): the runs
        say which faults the fine-tuned agent never trained on (``held_out``), and the summary
        gives the counts on those apart.
    include_agent : bool
        Include the two DDPG entries of the suite.
    operating_points : tuple of str
        Hook for derived operating points (module docstring); must be empty for now.
    """

    family: FaultFamilyConfig = field(default_factory=FaultFamilyConfig)
    dt_s: float = 0.02
    delay_s: float = 0.0
    reference: Literal["post-fault", "pre-fault"] = "post-fault"
    output_limit_pu: float | None = 0.05
    held_out_every: int = 2
    include_agent: bool = True
    operating_points: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise StudyError(f"dt_s: expected a finite interval > 0 s, got {self.dt_s!r}")
        if not (np.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise StudyError(f"delay_s: expected a delay >= 0 s, got {self.delay_s!r}")
        if self.reference not in ("post-fault", "pre-fault"):
            raise StudyError(
                f"reference: expected 'post-fault' or 'pre-fault', got {self.reference!r}"
            )
        lim = self.output_limit_pu
        if lim is not None and not (isinstance(lim, int | float) and np.isfinite(lim) and lim > 0):
            raise StudyError(f"output_limit_pu: expected None or a limit > 0 pu, got {lim!r}")
        if isinstance(self.held_out_every, bool) or not (
            isinstance(self.held_out_every, int) and self.held_out_every >= 2
        ):
            raise StudyError(
                f"held_out_every: expected an integer >= 2, got {self.held_out_every!r}"
            )
        if self.operating_points:
            raise StudyError(
                "operating_points: derived operating points need toolbox.model.operating_point, "
                f"which this study does not use yet; expected (), got {self.operating_points!r}"
            )

    @classmethod
    def quick(cls) -> FaultFamilyStudyConfig:
        """The small version the tests run: 6 faults (2 lost by PSS only), 4 s, no agent, no
        limited rows."""
        return cls(family=FaultFamilyConfig.quick(), include_agent=False, output_limit_pu=None)


@dataclass(frozen=True)
class _Task:
    """Some faults for one controller (picklable)."""

    case_name: str
    label: str
    controller: Controller | None
    scenarios: tuple[Scenario, ...]
    config: EvaluationConfig


def _run_chunk(task: _Task) -> list[dict[str, Any]]:
    """Evaluate one controller through some faults (the parallel task)."""
    rows = []
    with one_blas_thread():
        model = plant(task.case_name).model
        for scenario in task.scenarios:
            reference: str = task.config.reference
            try:
                res = evaluate_nonlinear(model, scenario, task.controller, config=task.config)
            except EquilibriumError:  # no post-fault point: measured about the pre-fault one
                cfg = replace(task.config, reference="pre-fault")
                res = evaluate_nonlinear(model, scenario, task.controller, config=cfg)
                reference = "pre-fault (no post-fault equilibrium)"
            m = res.metrics
            rows.append({
                "controller": task.label,
                "scenario": scenario.name,
                "reference": reference,
                "rides_through": not m.diverged,
                "cumulative_p": m.cumulative_p,
                "peak_speed_dev_pu": m.peak_speed_dev_pu,
                "max_u_pu": float(np.abs(res.u_wac).max()) if res.u_wac.size else 0.0,
                "settling_time_s": m.settling_time_s,
                "lost_synchronism_at_s": np.nan if m.diverged_at_s is None else m.diverged_at_s,
                "cause": m.cause,
            })  # fmt: skip
    return rows


def limited_label(name: str, limit: float) -> str:
    """Label of a controller run with its output clipped."""
    return f"{name}, |u| <= {limit:g} pu"


def _controllers(cfg: FaultFamilyStudyConfig, ctx: StudyContext) -> list[tuple[str, Any]]:
    suite = controller_suite(quick=ctx.quick, agent=ctx.agent, case_name=cfg.family.case_name,
                             include_agent=cfg.include_agent)  # fmt: skip
    out: list[tuple[str, Any]] = [(e.name, e.controller) for e in suite if e.kind in PMU_KINDS]
    if cfg.output_limit_pu is not None:
        lim = float(cfg.output_limit_pu)
        out += [(limited_label(name, lim), OutputLimit(c, lim)) for name, c in out
                if c is not None and not isinstance(c, OutputLimit)]  # fmt: skip
    return out


def _runs_frame(rows: list[dict[str, Any]], held_out: set[str]) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    frame["held_out"] = frame["scenario"].isin(held_out)
    base = frame[frame["controller"] == BASELINE].set_index("scenario")
    frame["p_ratio_vs_pss_only"] = frame["cumulative_p"].to_numpy() / frame["scenario"].map(
        base["cumulative_p"]
    ).to_numpy(dtype=np.float64)
    frame["pss_only_rides_through"] = frame["scenario"].map(base["rides_through"]).astype(bool)
    return frame


def _summary_frame(runs: pd.DataFrame) -> pd.DataFrame:
    """Per controller, over the faults PSS only rides through (module docstring)."""
    fair = runs[runs["pss_only_rides_through"]]
    rows = []
    for name, g in fair.groupby("controller", sort=False):
        ok = g[g["rides_through"]]
        lost = g[~g["rides_through"]]["lost_synchronism_at_s"]
        ratio = ok["p_ratio_vs_pss_only"]
        held = g[g["held_out"]]
        held_ratio = held[held["rides_through"]]["p_ratio_vs_pss_only"]
        rows.append({
            "controller": name,
            "faults": len(g),
            "rides_through": int(g["rides_through"].sum()),
            "rides_through_share": float(g["rides_through"].mean()),
            "held_out_faults": len(held),
            "held_out_rides_through": int(held["rides_through"].sum()),
            "held_out_mean_p_ratio": float(held_ratio.mean()) if len(held_ratio) else np.nan,
            "mean_p_ratio": float(ratio.mean()) if len(ok) else np.nan,
            "median_p_ratio": float(ratio.median()) if len(ok) else np.nan,
            "below_pss_only_share": float((ratio < 1.0).mean()) if len(ok) else np.nan,
            "max_peak_speed_dev_pu": float(ok["peak_speed_dev_pu"].max()) if len(ok) else np.nan,
            "max_u_pu": float(g["max_u_pu"].max()),
            "first_loss_of_synchronism_s": float(lost.min()) if len(lost) else np.nan,
            "median_loss_of_synchronism_s": float(lost.median()) if len(lost) else np.nan,
        })  # fmt: skip
    return pd.DataFrame(rows)


def _pss_lost_frame(runs: pd.DataFrame) -> pd.DataFrame:
    lost = runs[~runs["pss_only_rides_through"]]
    cols = ["scenario", "controller", "rides_through", "cumulative_p", "lost_synchronism_at_s",
            "cause"]  # fmt: skip
    return lost[cols].reset_index(drop=True)


def _text(summary: pd.DataFrame, runs: pd.DataFrame, n_faults: int, n_skipped: int,
          cfg: FaultFamilyStudyConfig) -> str:  # fmt: skip
    n_fair = int(summary["faults"].iloc[0]) if len(summary) else 0
    parts = [
        f"{n_faults} faults ({n_skipped} left out: their line trip islands a bus), "
        f"{cfg.family.t_end_s:g} s each, metrics about the {cfg.reference} equilibrium; PSS only "
        f"rides through {n_fair} of them."
    ]
    for _, r in summary.iterrows():
        if r["controller"] == BASELINE:
            continue
        text = f"{r['controller']}: rides through {int(r['rides_through'])}/{int(r['faults'])}"
        if np.isfinite(r["median_p_ratio"]):
            text += (
                f", P_bar ratio vs PSS only mean {r['mean_p_ratio']:.3g}, median "
                f"{r['median_p_ratio']:.3g} (below PSS only on "
                f"{100 * r['below_pss_only_share']:.0f} % of those it survives)"
            )
        if np.isfinite(r["first_loss_of_synchronism_s"]):
            text += (
                f", loses synchronism from {r['first_loss_of_synchronism_s']:.2f} s "
                f"(median {r['median_loss_of_synchronism_s']:.2f} s)"
            )
        parts.append(text + ".")
    every = [
        r["controller"] for _, r in summary.iterrows()
        if r["controller"] != BASELINE and r["rides_through"] == r["faults"]
    ]  # fmt: skip
    parts.append(
        "Riding through every fault PSS only survives: "
        + (", ".join(every) if every else "no wide-area controller")
        + "."
    )
    lost = runs[~runs["pss_only_rides_through"]]["scenario"].unique()
    if len(lost):
        parts.append(f"PSS only itself loses synchronism in {', '.join(lost)} (listed apart).")
    return " ".join(parts)


def run(context: StudyContext, config: FaultFamilyStudyConfig | None = None) -> StudyResult:
    """Run the study (module docstring)."""
    start = time.perf_counter()
    cfg = config or (FaultFamilyStudyConfig.quick() if context.quick
                     else FaultFamilyStudyConfig())  # fmt: skip
    family = fault_family(cfg.family)
    if not len(family):
        raise StudyError("family: expected at least one scenario, got none (all islanding?)")
    evaluation = EvaluationConfig(dt_s=cfg.dt_s, t_end_s=cfg.family.t_end_s,
                                  delay_s=cfg.delay_s, reference=cfg.reference)  # fmt: skip
    scenarios = family.scenarios
    tasks = [
        _Task(cfg.family.case_name, label, ctrl, scenarios[i : i + CHUNK], evaluation)
        for label, ctrl in _controllers(cfg, context)
        for i in range(0, len(scenarios), CHUNK)
    ]
    rows = [row for chunk in parallel_map(_run_chunk, tasks, executor=context.executor)
            for row in chunk]  # fmt: skip
    held = {s.name for s in split_faults(scenarios, cfg.held_out_every)[1]}
    runs = _runs_frame(rows, held)
    summary = _summary_frame(runs)
    pss_lost = _pss_lost_frame(runs)
    numbers: dict[str, Any] = {
        "faults": len(family),
        "skipped_islanding": [m.scenario.name for m in family.skipped],
        "runs": len(runs),
        "reference": cfg.reference,
        "pss_only_lost": sorted(pss_lost["scenario"].unique().tolist()),
        "summary": summary.to_dict(orient="records"),
    }
    return StudyResult(
        name=NAME,
        title=TITLE,
        summary=_text(summary, runs, len(family), len(family.skipped), cfg),
        verdict="n/a",
        tables={
            "fault_family_runs": runs,
            "fault_family_summary": summary,
            **({"fault_family_pss_lost": pss_lost} if len(pss_lost) else {}),
        },
        numbers=numbers,
        wall_s=time.perf_counter() - start,
    )
