"""How well DMD estimates the inter-area eigenvalue during damping control (paper §II-C, Fig. 3).

The paper's reward needs the closed-loop eigenvalues from measured data only, and estimates them
by exact DMD (eqs. (18)–(21)). It reports (Fig. 3) that "the average AEs for the real part and the
imaginary part of eigenvalues are below 0.10 and 0.13" during an oscillation damping control
simulation of the New England model. This study repeats that measurement:

1. the linear plant with the tuned PSS (:func:`studies.suite.plant`), driven by the paper's
   mechanical-power noise (:class:`toolbox.linear.MechanicalNoise`, ``sigma = 0.01``), rings
   down from :func:`toolbox.closedloop.ringdown_states` under PSS only and under a static
   wide-area gain (the H2-optimal PMU feedback on generators 4–7,
   :func:`baselines.sparse_lqr.sparse_lqr` at ``gamma = 0``), simulated by
   :func:`toolbox.linear.simulate_linear`; the wide-area runs are repeated without noise as a
   reference that separates the error of DMD itself from the effect of the noise;
2. at every control step once a window is full, the last ``window`` PMU measurements, scaled
   as the DRL agent sees them (:meth:`drl.env.GainScaling.observation`), go to each DMD method
   of :func:`toolbox.dmd.estimate_modes` (``exact``, ``tls``, ``fb``, ``hankel``) at rank
   ``rank``, and to the batched exact DMD of the reward (:func:`drl.reward.dmd_eigenvalues`,
   the row ``"reward (exact DMD, rank r)"``);
3. the estimate nearest to the exact closed-loop inter-area eigenvalue (eigenvalues of
   ``A - B K C``, :func:`toolbox.closedloop.static_gain_spectrum`, paired with the open-loop
   inter-area mode by :func:`toolbox.dmd.pair_eigenvalues`) is its estimate, as the reward
   pairs them; its absolute errors ``|Re est - Re exact|`` and ``|Im est - Im exact|`` (1/s
   and rad/s) are averaged over every step and run.

Verdict: on the paper's method (exact DMD, as the reward runs it) and the paper's noise,
``"holds"`` when both mean AEs are below the paper's 0.10 / 0.13 in both scenarios,
``"partly"`` when some of the four (two parts x two scenarios) are, ``"does not hold"`` when
none is. The noise-free reference is reported, not judged.

A window whose data have a numerical rank below ``rank`` gives no estimate (counted as
``missing``): the noise-free ringdown under PSS only is one such case, since it starts on the
inter-area eigenvector and holds that mode alone (rank 2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from baselines.lqr import design_plant, h2_problem
from baselines.sparse_lqr import sparse_lqr
from drl.env import EnvConfig, GainScaling
from drl.reward import dmd_eigenvalues
from studies.common import (
    StudyContext,
    StudyError,
    StudyResult,
    Verdict,
    one_blas_thread,
    parallel_map,
)
from studies.figures import save_figure
from studies.suite import plant
from toolbox.closedloop import ringdown_states, static_gain_spectrum
from toolbox.controllers import PAPER_ACTUATED, StaticGain
from toolbox.dmd import METHODS, DmdInputError, Method, estimate_modes, pair_eigenvalues
from toolbox.linear import LinearPlant, MechanicalNoise, simulate_linear
from toolbox.modal import mode_table

__all__ = [
    "NAME",
    "NOISE_FREE",
    "PAPER_MEAN_AE_IMAG",
    "PAPER_MEAN_AE_REAL",
    "TITLE",
    "DmdAccuracyConfig",
    "DmdRun",
    "DmdTask",
    "Scenario",
    "dmd_task",
    "reward_label",
    "run",
]

NAME = "dmd-accuracy"
TITLE = "Accuracy of the DMD eigenvalue estimates during damping control (Fig. 3)"

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: The paper's mean absolute errors of the real and imaginary parts (§II-C, Fig. 3).
PAPER_MEAN_AE_REAL = 0.10
PAPER_MEAN_AE_IMAG = 0.13
_ENV = EnvConfig()
#: Label of the noise-free reference scenario.
NOISE_FREE = "H2 PMU feedback, no noise"


def reward_label(rank: int) -> str:
    """Row label of the reward's batched DMD."""
    return f"reward (exact DMD, rank {rank})"


@dataclass(frozen=True)
class DmdAccuracyConfig:
    """Settings of the DMD accuracy study.

    Attributes
    ----------
    case_name : str
        Packaged case.
    actuated : tuple of int
        Generators of the wide-area gain (the paper's 4–7).
    runs : int
        Ringdowns (initial state and noise seed) per scenario.
    t_end_s : float
        Duration of each run (s).
    dt_s : float
        Control and sampling interval (s).
    noise_sigma_pu : float
        Standard deviation of the mechanical-power noise (pu), the paper's 0.01.
    window : int
        Snapshots per DMD window (default the environment's ``dmd_window``).
    rank : int
        DMD rank, the number of poles estimated (default the environment's ``dmd_rank``).
    methods : tuple of str
        Methods of :func:`toolbox.dmd.estimate_modes`.
    noise_free_reference : bool
        Add the wide-area scenario without noise, a reference that separates the error of DMD
        itself from that of the noise (not the paper's setting; no part of the verdict).
    """

    case_name: str = "new-england"
    actuated: tuple[int, ...] = PAPER_ACTUATED
    runs: int = 10
    t_end_s: float = 10.0
    dt_s: float = 0.02
    noise_sigma_pu: float = 0.01
    window: int = _ENV.dmd_window
    rank: int = _ENV.dmd_rank
    methods: tuple[Method, ...] = ("exact", "tls", "fb", "hankel")
    noise_free_reference: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise StudyError(f"runs: expected an integer >= 1, got {self.runs!r}")
        for name in ("t_end_s", "dt_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise StudyError(f"{name}: expected a finite value > 0, got {value!r}")
        if not (np.isfinite(self.noise_sigma_pu) and self.noise_sigma_pu >= 0):
            raise StudyError(
                f"noise_sigma_pu: expected a finite value >= 0, got {self.noise_sigma_pu!r}"
            )
        steps = int(round(self.t_end_s / self.dt_s)) + 1
        if not (isinstance(self.window, int) and 3 <= self.window <= steps):
            raise StudyError(
                f"window: expected an integer in [3, {steps}] (the samples of one run), got "
                f"{self.window!r}"
            )
        if not (isinstance(self.rank, int) and 1 <= self.rank <= self.window - 1):
            raise StudyError(
                f"rank: expected an integer in [1, window - 1 = {self.window - 1}], got "
                f"{self.rank!r}"
            )
        unknown = [m for m in self.methods if m not in METHODS]
        if not self.methods or unknown:
            raise StudyError(
                f"methods: expected a non-empty subset of {METHODS}, got {self.methods!r}"
            )

    @classmethod
    def quick(cls) -> DmdAccuracyConfig:
        """The small version the tests run: 2 runs of 4 s per scenario."""
        return cls(runs=2, t_end_s=4.0)


@dataclass(frozen=True)
class Scenario:
    """A controller, its exact inter-area eigenvalue and the noise level of its runs.

    Attributes
    ----------
    name : str
        Label in the table and figure.
    controller : StaticGain or None
        The wide-area gain (``None``: PSS only).
    exact : complex
        The exact closed-loop inter-area eigenvalue the estimates are paired with.
    noise_sigma_pu : float
        Standard deviation of the mechanical-power noise (pu).
    """

    name: str
    controller: StaticGain | None
    exact: complex
    noise_sigma_pu: float


@dataclass(frozen=True)
class DmdTask:
    """One run and its sliding-window estimates (picklable; carries its seed).

    Attributes
    ----------
    case_name : str
        Packaged case of :func:`studies.suite.plant`.
    scenario : Scenario
        Controller, exact eigenvalue and noise level.
    x_init : ndarray, shape (n,)
        Initial deviation.
    noise_seed : int
        Seed of the mechanical-power noise.
    config : DmdAccuracyConfig
        Interval, duration, window, rank and methods.
    """

    case_name: str
    scenario: Scenario
    x_init: FloatArray
    noise_seed: int
    config: DmdAccuracyConfig


@dataclass(frozen=True)
class DmdRun:
    """The inter-area estimates of one run, one per full window.

    Attributes
    ----------
    scenario : str
        Label of the scenario.
    noise_sigma_pu : float
        Its noise level (pu).
    t_s : ndarray, shape (W,)
        Time of the newest sample of each window (s).
    estimates : dict of str to ndarray of complex, shape (W,)
        Per method (and the reward's DMD): the estimate nearest the exact eigenvalue (NaN where
        the window gave none).
    exact : complex
        The exact eigenvalue.
    """

    scenario: str
    noise_sigma_pu: float
    t_s: FloatArray
    estimates: dict[str, ComplexArray]
    exact: complex


@lru_cache(maxsize=4)
def _linear_plant(case_name: str, dt_s: float) -> LinearPlant:
    return LinearPlant.from_model(plant(case_name).lin, dt_s)


def _nearest(estimates: ComplexArray, exact: complex) -> complex:
    """The finite estimate nearest ``exact`` (:func:`toolbox.dmd.pair_eigenvalues`), or NaN."""
    ok = estimates[np.isfinite(estimates)]
    if ok.size == 0:
        return complex(np.nan, np.nan)
    return complex(ok[pair_eigenvalues(ok, [exact]).indices[0]])


def _poles(window: FloatArray, method: Method, cfg: DmdAccuracyConfig) -> ComplexArray:
    """The DMD poles of one ``(channels, snapshots)`` window; none (empty) where the window's
    numerical rank is below ``cfg.rank`` (as the reward's DMD reports NaN for such a window)."""
    try:
        return estimate_modes(window, cfg.dt_s, method=method, rank=cfg.rank).eigenvalues
    except DmdInputError:  # the only data-dependent error: rank above the data rank
        return np.zeros(0, dtype=np.complex128)


def dmd_task(task: DmdTask) -> DmdRun:
    """Simulate one noisy run and estimate the inter-area eigenvalue on every full window.

    Returns
    -------
    DmdRun
    """
    with one_blas_thread():
        return _estimates(task)


def _estimates(task: DmdTask) -> DmdRun:
    cfg = task.config
    lin = plant(task.case_name).lin
    scene = task.scenario
    noise = MechanicalNoise(scene.noise_sigma_pu, seed=task.noise_seed)
    linear = _linear_plant(task.case_name, cfg.dt_s)
    traj = simulate_linear(
        linear, task.x_init, controller=scene.controller, t_end_s=cfg.t_end_s, noise=noise
    )
    scaling = GainScaling.from_config(_ENV, n_mac=len(lin.machine_numbers))
    obs = scaling.observation(traj.y)  # (T, m): what the agent's reward sees
    if obs.shape[0] < cfg.window:
        empty = np.zeros(0, dtype=np.complex128)
        labels = (*cfg.methods, reward_label(cfg.rank))
        return DmdRun(scene.name, scene.noise_sigma_pu, np.zeros(0),
                      {k: empty for k in labels}, scene.exact)  # fmt: skip
    windows = np.lib.stride_tricks.sliding_window_view(obs, cfg.window, axis=0)  # (W, m, T)
    estimates: dict[str, ComplexArray] = {}
    for method in cfg.methods:
        estimates[method] = np.array([
            _nearest(_poles(w, method, cfg), scene.exact) for w in windows
        ])  # fmt: skip
    batched = dmd_eigenvalues(windows.transpose(0, 2, 1), cfg.dt_s, rank=cfg.rank)
    estimates[reward_label(cfg.rank)] = np.array([_nearest(lam, scene.exact) for lam in batched])
    return DmdRun(scene.name, scene.noise_sigma_pu, traj.t_s[cfg.window - 1 :], estimates,
                  scene.exact)  # fmt: skip


def _scenarios(cfg: DmdAccuracyConfig) -> list[Scenario]:
    """PSS only and the H2 PMU feedback with the paper's noise (and the noise-free reference)."""
    lin = plant(cfg.case_name).lin
    ia = mode_table(lin).interarea()
    open_ia = complex(float(ia["real"]), float(ia["imag"]))
    problem = h2_problem(design_plant(lin), actuated=cfg.actuated, feedback="pmu")
    gain = StaticGain(sparse_lqr(problem, 0.0).K, actuated=problem.actuated,
                      name="H2 PMU feedback")  # fmt: skip
    lam, _, _ = static_gain_spectrum(lin, gain)
    upper = lam[lam.imag > 0]
    closed_ia = complex(upper[pair_eigenvalues(upper, [open_ia]).indices[0]])
    out = [Scenario("PSS only", None, open_ia, cfg.noise_sigma_pu),
           Scenario("H2 PMU feedback", gain, closed_ia, cfg.noise_sigma_pu)]  # fmt: skip
    if cfg.noise_free_reference and cfg.noise_sigma_pu > 0:
        out.append(Scenario(NOISE_FREE, gain, closed_ia, 0.0))
    return out


def _errors(runs: list[DmdRun], label: str) -> tuple[FloatArray, FloatArray]:
    """Absolute errors (real, imaginary) of ``label`` over every window of ``runs``."""
    est = np.concatenate([r.estimates[label] for r in runs])
    exact = np.concatenate([np.full(r.t_s.size, r.exact) for r in runs])
    return np.abs(est.real - exact.real), np.abs(est.imag - exact.imag)


def _table(runs: list[DmdRun], labels: list[str]) -> pd.DataFrame:
    rows = []
    for scenario in dict.fromkeys(r.scenario for r in runs):
        mine = [r for r in runs if r.scenario == scenario]
        for label in labels:
            ae_re, ae_im = _errors(mine, label)
            ok = np.isfinite(ae_re) & np.isfinite(ae_im)
            rows.append({
                "scenario": scenario,
                "noise_sigma_pu": mine[0].noise_sigma_pu,
                "method": label,
                "exact_real": mine[0].exact.real,
                "exact_imag": mine[0].exact.imag,
                "windows": int(ae_re.size),
                "missing": int((~ok).sum()),
                "mean_ae_real": float(ae_re[ok].mean()) if ok.any() else np.nan,
                "mean_ae_imag": float(ae_im[ok].mean()) if ok.any() else np.nan,
                "median_ae_real": float(np.median(ae_re[ok])) if ok.any() else np.nan,
                "median_ae_imag": float(np.median(ae_im[ok])) if ok.any() else np.nan,
                "p90_ae_real": float(np.quantile(ae_re[ok], 0.9)) if ok.any() else np.nan,
                "p90_ae_imag": float(np.quantile(ae_im[ok], 0.9)) if ok.any() else np.nan,
            })  # fmt: skip
    table = pd.DataFrame(rows)
    table["meets_paper"] = (table["mean_ae_real"] < PAPER_MEAN_AE_REAL) & (
        table["mean_ae_imag"] < PAPER_MEAN_AE_IMAG
    )
    return table


def _figure(runs: list[DmdRun], labels: list[str]) -> plt.Figure:
    """Fig. 3: AE of the real and imaginary parts over time (mean over runs), per method.

    The paper's bounds on the *mean* AE are drawn dashed; the reward's DMD (the same poles as
    ``"exact"``) is drawn dotted so that the exact-DMD line stays visible beneath it.
    """
    scenarios = list(dict.fromkeys(r.scenario for r in runs))
    fig, axes = plt.subplots(len(scenarios), 2, figsize=(10, 3.3 * len(scenarios)),
                             squeeze=False, sharex=True)  # fmt: skip
    colours = plt.get_cmap("tab10")
    parts = (("real", "1/s", PAPER_MEAN_AE_REAL), ("imaginary", "rad/s", PAPER_MEAN_AE_IMAG))
    for row, scenario in enumerate(scenarios):
        mine = [r for r in runs if r.scenario == scenario]
        steps = min(r.t_s.size for r in mine)
        t = mine[0].t_s[:steps]
        for col, (part, unit, bound) in enumerate(parts):
            ax = axes[row, col]
            for k, label in enumerate(labels):
                ae = np.array([_errors([r], label)[col][:steps] for r in mine])  # (runs, steps)
                style = ":" if label.startswith("reward") else "-"
                ax.plot(t, np.nanmean(ae, axis=0), style, lw=1.2, color=colours(k),
                        label=f"{label} (mean {np.nanmean(ae):.3f})")  # fmt: skip
            ax.axhline(bound, ls="--", color="k", lw=1.0, label=f"paper: mean AE < {bound:g}")
            ax.set_ylabel(f"AE of the {part} part ({unit})")
            letter = "abcdefgh"[2 * row + col]
            ax.set_title(f"({letter}) {scenario}: {part} part AEs", fontsize=10)
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=6.5, loc="best")
            if row == len(scenarios) - 1:
                ax.set_xlabel("time (s) of the newest sample in the window")
    fig.tight_layout()
    return fig


def run(ctx: StudyContext, config: DmdAccuracyConfig | None = None) -> StudyResult:
    """Absolute errors of the DMD inter-area estimates under PSS only and the H2 PMU feedback.

    Parameters
    ----------
    ctx : StudyContext
        Output folder, size, executor and seed (initial states ``ringdown_states(seed=ctx.seed)``
        and the noise seeds ``ctx.seed * 1000 + run``).
    config : DmdAccuracyConfig, optional
        Default :meth:`DmdAccuracyConfig.quick` when ``ctx.quick``, else
        :class:`DmdAccuracyConfig`.

    Returns
    -------
    StudyResult
        Table ``errors`` (per scenario and method: mean, median and 90th-percentile AE of the
        real and imaginary parts); figure ``ae_over_time.png`` (Fig. 3).
    """
    cfg = config if config is not None else (
        DmdAccuracyConfig.quick() if ctx.quick else DmdAccuracyConfig()
    )  # fmt: skip
    with one_blas_thread():
        return _study(ctx, cfg)


def _study(ctx: StudyContext, cfg: DmdAccuracyConfig) -> StudyResult:
    started = time.perf_counter()
    folder = ctx.folder(NAME)
    states = ringdown_states(plant(cfg.case_name).lin, count=cfg.runs, seed=ctx.seed)
    tasks = [
        DmdTask(cfg.case_name, scene, states[i], ctx.seed * 1000 + i, cfg)
        for scene in _scenarios(cfg)
        for i in range(cfg.runs)
    ]
    runs = parallel_map(dmd_task, tasks, executor=ctx.executor)
    labels = [*cfg.methods, reward_label(cfg.rank)]
    table = _table(runs, labels)
    figure = save_figure(_figure(runs, labels), folder / "ae_over_time.png")
    numbers = _numbers(table, cfg)
    verdict, summary = _verdict(table, cfg)
    return StudyResult(
        name=NAME,
        title=TITLE,
        summary=summary,
        verdict=verdict,
        tables={"errors": table},
        figures=(figure,),
        numbers=numbers,
        wall_s=time.perf_counter() - started,
    )


def _key(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text.lower()).strip("_")


def _numbers(table: pd.DataFrame, cfg: DmdAccuracyConfig) -> dict[str, Any]:
    out: dict[str, Any] = {"runs": cfg.runs, "window": cfg.window, "rank": cfg.rank,
                           "noise_sigma_pu": cfg.noise_sigma_pu,
                           "paper_mean_ae_real": PAPER_MEAN_AE_REAL,
                           "paper_mean_ae_imag": PAPER_MEAN_AE_IMAG}  # fmt: skip
    for _, row in table.iterrows():
        tag = f"{_key(str(row['scenario']))}__{_key(str(row['method']))}"
        out[f"mean_ae_real__{tag}"] = float(row["mean_ae_real"])
        out[f"mean_ae_imag__{tag}"] = float(row["mean_ae_imag"])
    for scenario, group in table.groupby("scenario", sort=False):
        out[f"exact_interarea__{_key(str(scenario))}"] = complex(
            float(group["exact_real"].iloc[0]), float(group["exact_imag"].iloc[0])
        )
    return out


def _verdict(table: pd.DataFrame, cfg: DmdAccuracyConfig) -> tuple[Verdict, str]:
    reward = table[table["method"] == reward_label(cfg.rank)]
    paper = reward[reward["noise_sigma_pu"] == cfg.noise_sigma_pu]
    checks = np.concatenate([(paper["mean_ae_real"] < PAPER_MEAN_AE_REAL).to_numpy(),
                             (paper["mean_ae_imag"] < PAPER_MEAN_AE_IMAG).to_numpy()])  # fmt: skip
    verdict: Verdict = "holds" if checks.all() else ("partly" if checks.any() else "does not hold")
    parts = []
    for scenario, group in table.groupby("scenario", sort=False):
        total = (group["mean_ae_real"] + group["mean_ae_imag"]).to_numpy()
        best = group.iloc[int(np.nanargmin(total))] if np.isfinite(total).any() else None
        rows = "; ".join(
            f"{r['method']} {r['mean_ae_real']:.3f} / {r['mean_ae_imag']:.3f}"
            for _, r in group.iterrows()
        )
        lam = complex(float(group["exact_real"].iloc[0]), float(group["exact_imag"].iloc[0]))
        parts.append(
            f"{scenario} (sigma {float(group['noise_sigma_pu'].iloc[0]):g} pu, exact "
            f"{lam.real:.3f}{lam.imag:+.3f}j): {rows}; most accurate "
            f"{best['method'] if best is not None else 'none'}"
        )
    met = int(checks.sum())
    return verdict, (
        f"Mean absolute errors (real / imaginary part, 1/s and rad/s) of the DMD estimate of "
        f"the inter-area eigenvalue at every step of {cfg.runs} ringdowns of {cfg.t_end_s:g} s "
        f"per scenario, windows of {cfg.window} samples, rank {cfg.rank}. "
        + ". ".join(parts)
        + ". "
        f"With the paper's noise (sigma = {cfg.noise_sigma_pu:g} pu) the reward's exact DMD "
        f"meets the paper's bounds (mean AE below {PAPER_MEAN_AE_REAL:g} real and "
        f"{PAPER_MEAN_AE_IMAG:g} imaginary) in {met} of {checks.size} checks (2 parts x "
        f"{len(paper)} scenarios): {verdict}."
    )
