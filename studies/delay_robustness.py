"""Robustness to communication delay: every controller at 0–800 ms on the linear plant (Fig. 10).

The paper (Fig. 10) delays the wide-area measurement by a moderate 350 ms and a severe 800 ms
(typical delays: 100 ms over fibre to 700 ms over satellite) and claims that the agent with the
SCS stays effective. This study measures it for every controller of
:func:`studies.suite.controller_suite` on the linear plant (eq. (3)), over ``n_states`` ringdown
initial states along the inter-area mode (:func:`toolbox.simulation.closedloop.ringdown_states`):

- the sweep delays x controllers x states through
:func:`toolbox.simulation.closedloop.evaluate_linear`
  with ``EvaluationConfig(delay_s=...)``: cumulative ``P_bar`` (eq. (23)), settling time, peak
  speed deviation, divergence, and the decay ratio of ``P`` (mean over the last second over
  the first: above 1 a run grows even where it has not yet diverged). The full-state LQR needs
  every state, which no delayed PMU channel carries: it runs on the delay-free row only
  (:func:`baselines.lqr.simulate_state_feedback`), as the undelayed performance ceiling;
- for the static gains (H2 PMU feedback, sparse H2, the J(K) oracle) the delayed spectrum: the
  inter-area and least damping ratios of :func:`toolbox.simulation.closedloop.static_gain_spectrum`
  and the largest real part and the delay margin (:func:`toolbox.simulation.delay.delay_spectrum`,
  :func:`toolbox.simulation.delay.delay_margin`) of the swing model of
  :func:`baselines.lqr.design_plant` (the gains are blind to the neutral mode, so the full model's
  spectrum is the swing model's plus a structural zero root at every delay, which the margin must
  not see);
- for every PMU controller the largest tested delay up to which (every tested delay from the
  smallest on) no state diverges and the mean ``P_bar`` stays below PSS only's (by more than
  ``min_gain_pct``; for a static gain its spectrum stable too): the tolerance of
  the time-varying agent, for which no spectrum exists.

Figures: mean ``P_bar`` against the delay per controller (Fig. 10-like) and the damping ratio and
the largest real part against the delay for the static gains.

Verdict: the agent with the SCS is *robust* at a delay when no state diverges there and its mean
``P_bar`` is below PSS only's by more than ``min_gain_pct`` (1 %); ``"holds"`` at both 350 and
800 ms, ``"partly"`` at one, ``"does not hold"`` at neither.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from numpy.typing import NDArray

from baselines.lqr import DesignConfig, H2Problem, design_plant, h2_problem, simulate_state_feedback
from studies.common import (
    StudyContext,
    StudyError,
    StudyResult,
    Verdict,
    one_blas_thread,
    parallel_map,
)
from studies.figures import save_figure
from studies.suite import ControllerKind, SuiteEntry, controller_suite, plant
from toolbox.analysis.modal import mode_table
from toolbox.control.controllers import Controller, StaticGain
from toolbox.simulation.closedloop import (
    ClosedLoopResult,
    EvaluationConfig,
    evaluate_linear,
    ringdown_states,
    static_gain_spectrum,
)
from toolbox.simulation.delay import delay_margin, delay_spectrum
from toolbox.simulation.linear import LinearPlant

__all__ = ["NAME", "TITLE", "DelayRobustnessConfig", "run"]

NAME = "delay-robustness"
TITLE = "Robustness to communication delay on the linear plant (Fig. 10)"

FloatArray = NDArray[np.float64]

#: The label of the controller without wide-area control in the suite.
BASELINE = "PSS only"
#: Seconds at each end of a run over which :func:`_decay_ratio` averages ``P``.
DECAY_WINDOW_S = 1.0


def _delays(value: tuple[float, ...], name: str) -> None:
    if not (isinstance(value, tuple) and value):
        raise StudyError(f"{name}: expected a non-empty tuple of delays (s), got {value!r}")
    if not all(np.isfinite(d) and d >= 0.0 for d in value):
        raise StudyError(f"{name}: expected finite delays >= 0 s, got {value!r}")
    if list(value) != sorted(set(value)):
        raise StudyError(f"{name}: expected distinct delays in increasing order, got {value!r}")


def _positive(value: float, name: str) -> None:
    if not (isinstance(value, int | float) and np.isfinite(value) and value > 0.0):
        raise StudyError(f"{name}: expected a finite value > 0, got {value!r}")


@dataclass(frozen=True)
class DelayRobustnessConfig:
    """Settings of the delay-robustness study.

    Attributes
    ----------
    case_name : str
        Packaged case.
    delays_s : tuple of float
        Delays of the time-domain sweep (s), increasing; the paper's 350 and 800 ms among the
        typical 100 ms (fibre) to 700 ms (satellite).
    claim_delays_s : tuple of float
        Delays of the paper's claim (s), each one of ``delays_s``.
    n_states : int
        Ringdown initial states per controller and delay.
    dt_s : float
        Control interval (s).
    t_end_s : float
        Duration of each run (s).
    spectrum_delays_s : tuple of float
        Delays of the static gains' spectra (s), increasing (the damping figure).
    margin_tau_max_s : float
        Largest delay :func:`toolbox.simulation.delay.delay_margin` examines (s): a margin equal to
        it means "at least".
    margin_scan_step_s : float
        Scan spacing of the margin (s).
    featured : str
        The suite entry the verdict judges (the paper's agent with the SCS).
    min_gain_pct : float
        A controller is *better* than PSS only when its ``P_bar`` is lower by more than this
        (%), so that a gain too small to matter (an agent whose ``K(t)`` is near zero) does not
        count as an improvement.
    """

    case_name: str = "new-england"
    delays_s: tuple[float, ...] = (0.0, 0.1, 0.35, 0.7, 0.8)
    claim_delays_s: tuple[float, ...] = (0.35, 0.8)
    n_states: int = 8
    dt_s: float = 0.02
    t_end_s: float = 10.0
    spectrum_delays_s: tuple[float, ...] = tuple(round(0.05 * k, 2) for k in range(17))
    margin_tau_max_s: float = 1.5
    margin_scan_step_s: float = 0.05
    featured: str = "DDPG + SCS"
    min_gain_pct: float = 1.0

    def __post_init__(self) -> None:
        _delays(self.delays_s, "delays_s")
        if not (isinstance(self.min_gain_pct, int | float) and 0.0 <= self.min_gain_pct < 100.0):
            raise StudyError(
                f"min_gain_pct: expected a value in [0, 100), got {self.min_gain_pct!r}"
            )
        _delays(self.claim_delays_s, "claim_delays_s")
        _delays(self.spectrum_delays_s, "spectrum_delays_s")
        missing = [d for d in self.claim_delays_s if d not in self.delays_s]
        if missing:
            raise StudyError(
                f"claim_delays_s: expected delays of delays_s {self.delays_s}, got {missing} "
                "outside it"
            )
        if not (isinstance(self.n_states, int) and self.n_states >= 1):
            raise StudyError(f"n_states: expected an integer >= 1, got {self.n_states!r}")
        for name in ("dt_s", "t_end_s", "margin_tau_max_s", "margin_scan_step_s"):
            _positive(getattr(self, name), name)
        if self.t_end_s <= 2 * DECAY_WINDOW_S:
            raise StudyError(f"t_end_s: expected more than {2 * DECAY_WINDOW_S} s, got "
                             f"{self.t_end_s!r}")  # fmt: skip
        if self.featured == BASELINE:
            raise StudyError(f"featured: expected a wide-area controller, got {BASELINE!r}")

    @property
    def all_spectrum_delays_s(self) -> tuple[float, ...]:
        """The spectrum delays and the sweep delays, merged and sorted (s)."""
        return tuple(sorted(set(self.spectrum_delays_s) | set(self.delays_s)))

    @classmethod
    def quick(cls) -> DelayRobustnessConfig:
        """The small version the tests run: 0, 350 and 800 ms, two states, a coarse margin."""
        return cls(delays_s=(0.0, 0.35, 0.8), n_states=2, spectrum_delays_s=(0.0, 0.35, 0.8),
                   margin_tau_max_s=1.0, margin_scan_step_s=0.1)  # fmt: skip


# --------------------------------------------------------------------------- parallel tasks


@dataclass(frozen=True)
class _SweepTask:
    """One controller at one delay over every initial state (picklable)."""

    case_name: str
    label: str
    kind: ControllerKind
    controller: Controller | None
    state_gain: FloatArray | None
    actuated: tuple[int, ...]
    delay_s: float
    states: FloatArray
    dt_s: float
    t_end_s: float


@dataclass(frozen=True)
class _SpectrumTask:
    """One static gain's delayed spectra and delay margin (picklable)."""

    case_name: str
    label: str
    gain: StaticGain
    delays_s: tuple[float, ...]
    tau_max_s: float
    scan_step_s: float


@dataclass(frozen=True)
class _SpectrumOutcome:
    label: str
    rows: list[dict[str, Any]]
    delay_margin_s: float


@lru_cache(maxsize=4)
def _swing_problem(case_name: str, actuated: tuple[int, ...]) -> H2Problem:
    """The PMU design problem of the static gains (its swing model), once per process."""
    lin = plant(case_name).lin
    return h2_problem(design_plant(lin, config=DesignConfig()), actuated=actuated, feedback="pmu")


def _decay_ratio(result: ClosedLoopResult, dt_s: float) -> float:
    """Mean ``P`` over the last :data:`DECAY_WINDOW_S` over the mean over the first."""
    n = max(1, int(round(DECAY_WINDOW_S / dt_s)))
    p = result.p_index
    first = float(np.mean(p[:n]))
    return float(np.mean(p[-n:]) / first) if first > 0.0 else float("nan")


def _sweep(task: _SweepTask) -> list[dict[str, Any]]:
    lin = plant(task.case_name).lin
    if task.kind == "state":
        if task.delay_s != 0.0 or task.state_gain is None:
            raise StudyError(f"{task.label}: full-state feedback runs without delay only")
        results = [simulate_state_feedback(lin, task.state_gain, x, actuated=task.actuated,
                                           t_end_s=task.t_end_s, dt_s=task.dt_s, name=task.label)
                   for x in task.states]  # fmt: skip
    else:
        cfg = EvaluationConfig(dt_s=task.dt_s, t_end_s=task.t_end_s, delay_s=task.delay_s)
        linear_plant = LinearPlant.from_model(lin, task.dt_s)
        results = [evaluate_linear(lin, x, task.controller, config=cfg, plant=linear_plant)
                   for x in task.states]  # fmt: skip
    rows = []
    for i, res in enumerate(results):
        m = res.metrics
        rows.append({
            "controller": task.label, "kind": task.kind, "delay_ms": 1000.0 * task.delay_s,
            "state": i, "cumulative_p": m.cumulative_p,
            "peak_speed_dev_pu": m.peak_speed_dev_pu, "settling_time_s": m.settling_time_s,
            "control_effort": m.control_effort, "wac_on_fraction": m.wac_on_fraction,
            "p_decay_ratio": _decay_ratio(res, task.dt_s), "diverged": m.diverged,
            "diverged_at_s": np.nan if m.diverged_at_s is None else m.diverged_at_s,
            "cause": m.cause,
        })  # fmt: skip
    return rows


def _spectra(task: _SpectrumTask) -> _SpectrumOutcome:
    lin = plant(task.case_name).lin
    problem = _swing_problem(task.case_name, task.gain.actuated)
    k = problem.check_gain(task.gain.K, "K", blind=True)
    a_swing = problem.plant.a
    b_swing = -problem.b @ k @ problem.m
    rows = []
    for d in task.delays_s:
        _, least, ia = static_gain_spectrum(lin, task.gain, delay_s=d)
        max_real = delay_spectrum(a_swing, b_swing, d, n_rightmost=4).max_real
        rows.append({"controller": task.label, "delay_ms": 1000.0 * d, "interarea_zeta": ia,
                     "least_damped_zeta": least, "max_real_1_s": max_real,
                     "stable": bool(max_real < 0.0)})  # fmt: skip
    margin = delay_margin(a_swing, b_swing, tau_max_s=task.tau_max_s,
                          scan_step_s=task.scan_step_s)  # fmt: skip
    return _SpectrumOutcome(task.label, rows, float(margin))


def _run_task(task: _SweepTask | _SpectrumTask) -> list[dict[str, Any]] | _SpectrumOutcome:
    """The parallel task: a time-domain sweep row set, or a static gain's spectra."""
    with one_blas_thread():
        if isinstance(task, _SpectrumTask):
            return _spectra(task)
        return _sweep(task)


# --------------------------------------------------------------------------- tables


def _summary_frame(runs: pd.DataFrame, spectrum: pd.DataFrame, min_gain_pct: float) -> pd.DataFrame:
    """Per controller and delay: means over the states, and the comparison with PSS only.

    *Better* means a ``P_bar`` below ``(1 - min_gain_pct / 100)`` times PSS only's; ``robust``:
    a wide-area controller with no diverged state and a better mean ``P_bar``, and for a static
    gain a stable delayed spectrum as well.
    """
    factor = 1.0 - min_gain_pct / 100.0
    base = runs[runs["controller"] == BASELINE].set_index(["delay_ms", "state"])["cumulative_p"]
    ref = base.reindex(pd.MultiIndex.from_frame(runs[["delay_ms", "state"]])).to_numpy()
    runs = runs.assign(better=runs["cumulative_p"].to_numpy() < factor * ref)
    grouped = runs.groupby(["controller", "delay_ms"], sort=False)
    frame = grouped.agg(
        kind=("kind", "first"),
        n_states=("state", "size"),
        mean_cumulative_p=("cumulative_p", "mean"),
        std_cumulative_p=("cumulative_p", "std"),
        min_cumulative_p=("cumulative_p", "min"),
        max_cumulative_p=("cumulative_p", "max"),
        median_settling_time_s=("settling_time_s", "median"),
        unsettled=("settling_time_s", lambda s: int(np.isinf(s).sum())),
        mean_peak_speed_dev_pu=("peak_speed_dev_pu", "mean"),
        mean_wac_on_fraction=("wac_on_fraction", "mean"),
        mean_p_decay_ratio=("p_decay_ratio", "mean"),
        diverged=("diverged", "sum"),
        better_than_pss_fraction=("better", "mean"),
    ).reset_index()
    frame["std_cumulative_p"] = frame["std_cumulative_p"].fillna(0.0)
    base_mean = frame[frame["controller"] == BASELINE].set_index("delay_ms")["mean_cumulative_p"]
    frame["pss_only_mean_cumulative_p"] = frame["delay_ms"].map(base_mean)
    stable = spectrum.set_index(["controller", "delay_ms"])["stable"]
    key = pd.MultiIndex.from_frame(frame[["controller", "delay_ms"]])
    frame["spectrum_stable"] = stable.reindex(key).to_numpy()
    frame["robust"] = (
        (frame["controller"] != BASELINE)
        & (frame["diverged"] == 0)
        & (frame["mean_cumulative_p"] < factor * frame["pss_only_mean_cumulative_p"])
        & (frame["spectrum_stable"].fillna(True).astype(bool))
    )
    return frame


def _largest_robust_delay_ms(rows: pd.DataFrame) -> float:
    """The largest tested delay up to which every tested delay is robust (NaN: not even the
    smallest)."""
    ok = np.nan
    for row in rows.sort_values("delay_ms").to_dict("records"):
        if not row["robust"]:
            break
        ok = float(row["delay_ms"])
    return ok


def _tolerance_frame(
    summary: pd.DataFrame, margins: dict[str, float], cfg: DelayRobustnessConfig
) -> pd.DataFrame:
    rows = []
    wide_area = summary[(summary["controller"] != BASELINE) & (summary["kind"] != "state")]
    for name, group in wide_area.groupby("controller", sort=False):
        row: dict[str, Any] = {
            "controller": name,
            "kind": group["kind"].iloc[0],
            "delay_margin_s": margins.get(str(name), np.nan),
            "margin_at_scan_end": (
                bool(margins[str(name)] >= cfg.margin_tau_max_s) if str(name) in margins else None
            ),
            "largest_robust_delay_ms": _largest_robust_delay_ms(group),
        }
        robust = dict(zip(group["delay_ms"], group["robust"], strict=True))
        for d in cfg.claim_delays_s:
            row[f"robust_at_{1000 * d:.0f}ms"] = bool(robust.get(1000.0 * d, False))
        rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- figures


def _fig10(summary: pd.DataFrame, cfg: DelayRobustnessConfig) -> Figure:
    fig, ax = plt.subplots(figsize=(7.6, 4.6))
    groups = list(summary.groupby("controller", sort=False))
    span_ms = 1000.0 * (max(cfg.delays_s) - min(cfg.delays_s)) or 100.0
    for i, (name, group) in enumerate(groups):
        colour = f"C{i}"
        # a small horizontal offset per controller keeps the range bars apart
        x = group["delay_ms"] + (i - (len(groups) - 1) / 2) * 0.008 * span_ms
        mean = group["mean_cumulative_p"]
        bars = np.vstack([mean - group["min_cumulative_p"], group["max_cumulative_p"] - mean])
        if group["kind"].iloc[0] == "state":
            ax.errorbar(x, mean, yerr=bars, fmt="*", ms=13, color=colour, capsize=3,
                        label=f"{name} (no delay only)")  # fmt: skip
            continue
        style = "s--" if name == BASELINE else "o-"
        ax.errorbar(x, mean, yerr=bars, fmt=style, color=colour, ms=5, capsize=3, lw=1.2,
                    label=str(name))  # fmt: skip
        bad = group["diverged"].to_numpy() > 0
        ax.plot(x[bad], mean[bad], "x", color="k", ms=9, mew=2)
    for d in cfg.claim_delays_s:
        ax.axvline(1000.0 * d, color="0.5", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("communication delay (ms)")
    ax.set_ylabel(r"mean cumulative $\bar{P}$ over the initial states")
    ax.set_title(f"Linear plant, {cfg.n_states} ringdown states (bars: min-max over the states; "
                 "x: a state diverged)", fontsize=10)  # fmt: skip
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    return fig


def _fig_damping(
    spectra: pd.DataFrame, margins: dict[str, float], open_zeta: float, tau_max_s: float
) -> Figure:
    """Inter-area damping ratio and largest real part of the static gains against the delay."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11.0, 4.2), sharex=True)
    grid_end_ms = float(spectra["delay_ms"].max())
    for i, (name, group) in enumerate(spectra.groupby("controller", sort=False)):
        colour = f"C{i + 2}"
        margin_ms = 1000.0 * margins[str(name)]
        at_least = ">= " if margins[str(name)] >= tau_max_s else ""
        ax0.plot(group["delay_ms"], group["interarea_zeta"], "o-", ms=4, color=colour,
                 label=str(name))  # fmt: skip
        ax1.plot(group["delay_ms"], group["max_real_1_s"], "o-", ms=4, color=colour,
                 label=f"{name}: delay margin {at_least}{margin_ms:.0f} ms")  # fmt: skip
        if margin_ms <= grid_end_ms:
            ax1.axvline(margin_ms, color=colour, ls=":", lw=1)
    ax0.axhline(open_zeta, color="C0", ls="--", lw=1.2, label="PSS only (open loop)")
    ax0.axhline(0.0, color="k", lw=0.8)
    ax1.axhline(0.0, color="k", lw=0.8)
    ax0.set_ylabel(r"inter-area damping ratio $\zeta$")
    ax1.set_ylabel("largest real part of the delayed spectrum (1/s)")
    for ax in (ax0, ax1):
        ax.set_xlabel("communication delay (ms)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax0.set_title("Static gains: inter-area mode under delay", fontsize=10)
    ax1.set_title("Stability (swing model, neutral root left out; dotted: margin)", fontsize=10)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- study


def _verdict(tolerance: pd.DataFrame, cfg: DelayRobustnessConfig) -> tuple[Verdict, int]:
    row = tolerance[tolerance["controller"] == cfg.featured].iloc[0]
    held = sum(bool(row[f"robust_at_{1000 * d:.0f}ms"]) for d in cfg.claim_delays_s)
    n = len(cfg.claim_delays_s)
    verdict: Verdict = "holds" if held == n else ("partly" if held else "does not hold")
    return verdict, held


def _claim_text(summary: pd.DataFrame, name: str, cfg: DelayRobustnessConfig) -> str:
    by_delay = {float(r["delay_ms"]): r
                for r in summary[summary["controller"] == name].to_dict("records")}  # fmt: skip
    parts = []
    for d in cfg.claim_delays_s:
        r = by_delay[1000.0 * d]
        parts.append(
            f"{1000 * d:.0f} ms: mean P_bar {r['mean_cumulative_p']:.4g} vs "
            f"{r['pss_only_mean_cumulative_p']:.4g} for PSS only, {int(r['diverged'])}/"
            f"{int(r['n_states'])} diverged, P decay ratio {r['mean_p_decay_ratio']:.3g}, "
            f"WAC on {100 * r['mean_wac_on_fraction']:.0f} %"
        )
    return "; ".join(parts)


def _ms_or_none(delay_ms: float) -> str:
    return "none" if np.isnan(delay_ms) else f"{delay_ms:.0f} ms"


def _summary(
    summary: pd.DataFrame, tolerance: pd.DataFrame, cfg: DelayRobustnessConfig, held: int
) -> str:
    static = tolerance[tolerance["kind"] == "static"]
    margins = ", ".join(
        f"{r['controller']} {'>= ' if r['margin_at_scan_end'] else ''}"
        f"{1000 * r['delay_margin_s']:.0f} ms"
        for r in static.to_dict("records")
    )
    agents = tolerance[tolerance["kind"] == "agent"]
    tol = ", ".join(
        f"{r['controller']} " + _ms_or_none(r["largest_robust_delay_ms"])
        for r in agents.to_dict("records")
    )
    n = len(cfg.claim_delays_s)
    on = summary.loc[summary["controller"] == cfg.featured, "mean_wac_on_fraction"]
    idle = (
        f" The wide-area channel of {cfg.featured} never switched on over these ringdowns, so "
        "it acted as PSS only."
        if (on == 0.0).all()
        else ""
    )
    return (
        f"On the linear plant over {cfg.n_states} ringdown states and delays "
        f"{', '.join(f'{1000 * d:.0f}' for d in cfg.delays_s)} ms: {cfg.featured} at "
        f"{_claim_text(summary, cfg.featured, cfg)}. Largest tested delay up to which each "
        f"agent stays without divergence and below PSS only: {tol}. Delay margins of the "
        f"static gains (swing-model spectrum, scanned to {1000 * cfg.margin_tau_max_s:.0f} ms): "
        f"{margins}. The paper's claim that the agent with the SCS stays stable and better "
        f"(P_bar lower by more than {cfg.min_gain_pct:g} %) "
        f"than PSS only at {' and '.join(f'{1000 * d:.0f}' for d in cfg.claim_delays_s)} ms "
        + ("holds." if held == n else f"holds at {held} of the {n} delays.")
        + idle
    )


def _entries(ctx: StudyContext, cfg: DelayRobustnessConfig) -> tuple[SuiteEntry, ...]:
    suite = controller_suite(quick=ctx.quick, agent=ctx.agent_path(), case_name=cfg.case_name)
    names = [e.name for e in suite]
    if cfg.featured not in names:
        raise StudyError(f"featured: expected one of {names}, got {cfg.featured!r}")
    return suite


def run(ctx: StudyContext, config: DelayRobustnessConfig | None = None) -> StudyResult:
    """Every controller at every delay over the ringdown states, and the static gains' spectra.

    Parameters
    ----------
    ctx : StudyContext
        Output folder, size, agent, executor, seed (of the initial states).
    config : DelayRobustnessConfig, optional
        Default: :meth:`DelayRobustnessConfig.quick` if ``ctx.quick`` else the full one.

    Returns
    -------
    StudyResult
        Tables ``delay_runs`` (every run), ``delay_sweep`` (controller x delay),
        ``delay_spectrum`` (static gains x delay), ``delay_tolerance`` (per controller); the
        Fig. 10-like figure and the damping figure; the verdict on the paper's delay claim.

    Examples
    --------
    >>> from pathlib import Path
    >>> from studies.common import Executor
    >>> res = run(StudyContext(out_dir=Path("/tmp/r"), quick=True,
    ...                        executor=Executor("serial")))  # doctest: +SKIP
    >>> sorted(res.tables)  # doctest: +SKIP
    ['delay_runs', 'delay_spectrum', 'delay_sweep', 'delay_tolerance']
    """
    start = time.perf_counter()
    cfg = config or (DelayRobustnessConfig.quick() if ctx.quick else DelayRobustnessConfig())
    with one_blas_thread():
        suite = _entries(ctx, cfg)
        lin = plant(cfg.case_name).lin
        states = ringdown_states(lin, count=cfg.n_states, seed=ctx.seed)
        open_zeta = float(mode_table(lin).interarea()["zeta"])
    tasks: list[_SweepTask | _SpectrumTask] = [
        _SpectrumTask(cfg.case_name, e.name, e.static_gain, cfg.all_spectrum_delays_s,
                      cfg.margin_tau_max_s, cfg.margin_scan_step_s)
        for e in suite if e.static_gain is not None
    ]  # fmt: skip
    for e in suite:
        delays = (0.0,) if e.kind == "state" else cfg.delays_s
        tasks.extend(_SweepTask(cfg.case_name, e.name, e.kind, e.controller, e.state_gain,
                                e.actuated, float(d), states, cfg.dt_s, cfg.t_end_s)
                     for d in delays)  # fmt: skip
    outcomes = parallel_map(_run_task, tasks, executor=ctx.executor)
    spectra = [o for o in outcomes if isinstance(o, _SpectrumOutcome)]
    runs = pd.DataFrame([row for o in outcomes if isinstance(o, list) for row in o])
    margins = {o.label: o.delay_margin_s for o in spectra}
    spectrum = pd.DataFrame([row for o in spectra for row in o.rows])
    summary = _summary_frame(runs, spectrum, cfg.min_gain_pct)
    tolerance = _tolerance_frame(summary, margins, cfg)
    verdict, held = _verdict(tolerance, cfg)

    folder = ctx.folder(NAME)
    figures = (
        save_figure(_fig10(summary, cfg), folder / "delay_fig10_cumulative_p.png"),
        save_figure(
            _fig_damping(spectrum, margins, open_zeta, cfg.margin_tau_max_s),
            folder / "delay_damping.png",
        ),
    )
    feat = summary[summary["controller"] == cfg.featured].set_index("delay_ms")
    base = summary[summary["controller"] == BASELINE].set_index("delay_ms")
    numbers: dict[str, Any] = {
        "featured": cfg.featured,
        "delays_ms": [1000.0 * d for d in cfg.delays_s],
        "n_states": cfg.n_states,
        "featured_mean_cumulative_p": {f"{d:g}": float(v)
                                       for d, v in feat["mean_cumulative_p"].items()},
        "pss_only_mean_cumulative_p": {f"{d:g}": float(v)
                                       for d, v in base["mean_cumulative_p"].items()},
        "featured_diverged": {f"{d:g}": int(v) for d, v in feat["diverged"].items()},
        "featured_robust_claim_delays": held,
        "delay_margin_s": margins,
        "largest_robust_delay_ms": {
            str(r["controller"]): (None if np.isnan(r["largest_robust_delay_ms"])
                                   else float(r["largest_robust_delay_ms"]))
            for r in tolerance.to_dict("records")
        },
        "open_loop_interarea_zeta": open_zeta,
    }  # fmt: skip
    return StudyResult(
        name=NAME,
        title=TITLE,
        summary=_summary(summary, tolerance, cfg, held),
        verdict=verdict,
        tables={
            "delay_runs": runs,
            "delay_sweep": summary,
            "delay_spectrum": spectrum,
            "delay_tolerance": tolerance,
        },  # fmt: skip
        figures=figures,
        numbers=numbers,
        wall_s=time.perf_counter() - start,
    )
