"""Measure H2 designs on WADC channels: linear P-bar ratio, margins, paper-fault ride-through.

Run ``python -m studies.wadc_channels --out DIR`` (a measurement script, not yet a registered
study): for every design of :data:`DESIGNS` it writes the gain file (with its channel) and one
row of ``wadc_channels.csv``: P-bar over 10 linear ringdowns relative to PSS only, gain margin,
delay margin, and the nonlinear paper fault at 0 and 800 ms (rides through or when it lost
synchronism). It also prints the anatomy of the H2 PMU gain's angle and speed paths.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from baselines.wadc_design import design_channel_h2
from toolbox.atomic import atomic_write_text
from toolbox.control.channel import WadcChannel
from toolbox.control.controllers import Controller, StaticGain, save_static_gain
from toolbox.control.dynamic import gain_margin, lti_spectrum
from toolbox.control.pss import tuned_pss
from toolbox.model.case import load_case
from toolbox.model.dynamics import build_model
from toolbox.model.linearize import LinearModel, linearize
from toolbox.simulation.closedloop import (
    EvaluationConfig,
    evaluate_linear,
    evaluate_nonlinear,
    ringdown_states,
)
from toolbox.simulation.scenario import load_scenario

#: (label, channel, min gain margin) of each design.
DESIGNS: tuple[tuple[str, WadcChannel, float | None], ...] = (
    ("H2 all", WadcChannel(), None),
    ("H2 all Tw3 lim0.1", WadcChannel(washout_s=3.0, u_max_pu=0.1), None),
    ("H2 angles", WadcChannel(measurement="angles"), None),
    ("H2 angles Tw3 lim0.1", WadcChannel(measurement="angles", washout_s=3.0, u_max_pu=0.1), None),
    ("H2 speeds", WadcChannel(measurement="speeds"), None),
    ("H2 speeds Tw3 lim0.1", WadcChannel(measurement="speeds", washout_s=3.0, u_max_pu=0.1), None),
    ("H2 speed-diff Tw3 lim0.1",
     WadcChannel(measurement="speed-differences", washout_s=3.0, u_max_pu=0.1), None),
    ("H2 all Tw3 lim0.1 GM2", WadcChannel(washout_s=3.0, u_max_pu=0.1), 2.0),
    ("H2 angles Tw3 lim0.1 GM2",
     WadcChannel(measurement="angles", washout_s=3.0, u_max_pu=0.1), 2.0),
)  # fmt: skip
#: Designs for a delay (label, channel, delay in s), with a Padé model of the delay.
DELAY_DESIGNS: tuple[tuple[str, WadcChannel, float], ...] = (
    ("H2 all Tw3 lim0.1 D800", WadcChannel(washout_s=3.0, u_max_pu=0.1), 0.8),
    ("H2 angles Tw3 lim0.1 D800",
     WadcChannel(measurement="angles", washout_s=3.0, u_max_pu=0.1), 0.8),
)  # fmt: skip


def linear_ratio(lin: LinearModel, controller: Controller | None, count: int = 10) -> float:
    """Mean P-bar over ``count`` ringdowns (seed 0) over that of PSS only."""
    xs = ringdown_states(lin, count=count, seed=0)
    ours = [evaluate_linear(lin, x, controller).metrics.cumulative_p for x in xs]
    base = [evaluate_linear(lin, x).metrics.cumulative_p for x in xs]
    return float(np.mean(ours) / np.mean(base))


def anatomy(lin: LinearModel, gain: StaticGain) -> dict[str, object]:
    """The angle and the speed columns of ``gain`` alone: spectrum, margins, where it breaks."""
    out: dict[str, object] = {}
    n_ang = len(lin.machine_numbers) - 1
    for part, keep in (("angles", slice(0, n_ang)), ("speeds", slice(n_ang, None))):
        k = np.zeros_like(gain.K)
        k[:, keep] = gain.K[:, keep]
        g = StaticGain(k, actuated=gain.actuated, name=part)
        spec = lti_spectrum(lin, g)
        gm = gain_margin(lin, g) if spec.stable else None
        out[part] = {"max_real": spec.max_real, "interarea_zeta": spec.interarea_zeta,
                     "least_zeta": spec.least_damped_zeta,
                     "gain_margin_upper": None if gm is None else gm.upper,
                     "linear_ratio": linear_ratio(lin, g)}  # fmt: skip
    gm = gain_margin(lin, gain)
    spec = lti_spectrum(lin, gain, scale=gm.upper * 1.02)
    lam = spec.eigenvalues
    worst = lam[int(np.argmax(lam.real))]
    out["breaks_at"] = {"scale": gm.upper, "eigenvalue": [worst.real, worst.imag],
                        "freq_hz": abs(worst.imag) / (2 * np.pi)}  # fmt: skip
    out["speed_row_sums"] = gain.K[:, n_ang:].sum(axis=1).tolist()
    return out


def main() -> None:
    """Design, measure and write the table (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--only", default="", help="comma-separated design labels")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    case = load_case("new-england")
    model = build_model(case, pss=tuned_pss("new-england"))
    lin = linearize(model, relative_angles=True)
    fault = load_scenario("paper-fault", case=case)
    pss_fault = evaluate_nonlinear(model, fault).metrics.cumulative_p
    rows = []
    every: list[tuple[str, WadcChannel, float | None, float | None]]
    every = [(lab, ch, gm, None) for lab, ch, gm in DESIGNS]
    every += [(lab, ch, None, tau) for lab, ch, tau in DELAY_DESIGNS]
    chosen = [d for d in every if not args.only or d[0] in args.only.split(",")]
    for label, channel, gm_min, tau in chosen:
        d = design_channel_h2(lin, channel, min_gain_margin=gm_min, design_delay_s=tau,
                              name=label)  # fmt: skip
        save_static_gain(d.gain, args.out / f"{label.replace(' ', '_')}.npz",
                         channel=channel.to_record(), record=d.to_record())  # fmt: skip
        row: dict[str, object] = {
            "design": label, "rho": d.rho, "h2_cost": d.design.cost,
            "gm_upper": d.gain_margin.upper, "delay_margin_s": d.delay_margin_s,
            "interarea_zeta": lti_spectrum(lin, d.controller).interarea_zeta,
            "linear_ratio": linear_ratio(lin, d.controller),
        }  # fmt: skip
        for delay in (0.0, 0.8):
            res = evaluate_nonlinear(model, fault, d.controller,
                                     config=replace(EvaluationConfig(), delay_s=delay))  # fmt: skip
            m = res.metrics
            tag = f"fault_{int(delay * 1000)}ms"
            row[tag] = f"lost at {m.diverged_at_s:.2f} s" if m.diverged else "rides through"
            row[f"{tag}_pbar_ratio"] = None if m.diverged else m.cumulative_p / pss_fault
            row[f"{tag}_max_u"] = float(np.abs(res.u_wac).max())
        rows.append(row)
        print(json.dumps(row), flush=True)
        if label == "H2 all":
            ana = anatomy(lin, d.gain)
            atomic_write_text(args.out / "h2_anatomy.json", json.dumps(ana, indent=2))
            print(json.dumps(ana), flush=True)
    frame = pd.DataFrame(rows)
    atomic_write_text(args.out / "wadc_channels.csv", frame.to_csv(index=False))
    print(f"PSS only paper fault P-bar {pss_fault:.4g}")


if __name__ == "__main__":  # pragma: no cover
    main()
