"""``iao scenarios list|write``: the fault family (:mod:`toolbox.simulation.fault_family`) on the
command line.

``iao scenarios list`` prints the family as a table (name, kind, line, bus, clearing time,
islanded buses; the members left out for islanding are marked ``skipped``);
``iao scenarios write --out DIR`` writes one TOML file per member into ``DIR`` (read back by
``--scenario DIR/NAME.toml`` of ``iao simulate`` and by
:func:`toolbox.simulation.scenario.load_scenario`). Both take the family's settings: ``--case``,
``--lines 3-4,16-17`` (default every line that is not a generator step-up), ``--clearing LOW,HIGH``
(s), ``--far-end-lag`` (s), ``--fault-time`` (s), ``--t-end`` (s), ``--seed``, ``--line-trips``,
``--load-steps BUS,BUS`` with ``--load-step DP,DQ`` (pu), ``--no-faults``, ``--keep-islanding``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from toolbox.simulation.fault_family import (
    FaultFamily,
    FaultFamilyConfig,
    FaultFamilyError,
    fault_family,
    write_scenario,
)

__all__ = ["add_scenario_parsers", "family_config", "family_frame"]

_Handler = Callable[[argparse.Namespace], int]


def _pairs(text: str, name: str) -> tuple[tuple[int, int], ...]:
    out = []
    for item in text.split(","):
        parts = item.strip().split("-")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise FaultFamilyError(f"{name}: expected lines like 3-4,16-17, got {item!r}")
        out.append((int(parts[0]), int(parts[1])))
    return tuple(out)


def _floats(text: str, name: str, count: int) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count:
        raise FaultFamilyError(f"{name}: expected {count} comma-separated numbers, got {text!r}")
    return values


def _buses(text: str) -> tuple[int, ...]:
    items = [v.strip() for v in text.split(",")]
    if not all(v.isdigit() for v in items):
        raise FaultFamilyError(f"--load-steps: expected bus numbers like 15,16, got {text!r}")
    return tuple(int(v) for v in items)


def family_config(args: argparse.Namespace) -> FaultFamilyConfig:
    """The :class:`~toolbox.simulation.fault_family.FaultFamilyConfig` of the parsed options."""
    lo, hi = _floats(args.clearing, "--clearing", 2)
    dp, dq = _floats(args.load_step, "--load-step", 2)
    buses = _buses(args.load_steps) if args.load_steps else ()
    return FaultFamilyConfig(
        case_name=args.case,
        lines=_pairs(args.lines, "--lines") if args.lines else None,
        fault_s=args.fault_time,
        clearing_s=(lo, hi),
        far_end_lag_s=args.far_end_lag,
        seed=args.seed,
        t_end_s=args.t_end,
        faults=not args.no_faults,
        line_trips=args.line_trips,
        load_step_buses=buses,
        load_step_pu=(dp, dq),
        skip_islanding=not args.keep_islanding,
    )


def family_frame(family: FaultFamily) -> pd.DataFrame:
    """One row per member (kept and skipped): name, kind, line, bus, clearing_ms, islanded,
    skipped, description."""
    rows = []
    kept = {id(m) for m in family.members}
    seen = set()
    for m in (*family.members, *family.skipped):
        if id(m) in seen:
            continue
        seen.add(id(m))
        rows.append({
            "name": m.scenario.name,
            "kind": m.kind,
            "line": f"{m.line[0]}-{m.line[1]}" if m.line else "",
            "bus": m.bus if m.bus is not None else "",
            "clearing_ms": round(1000 * m.clearing_s, 6) if m.clearing_s is not None else "",
            "islanded": " ".join(str(b) for b in m.islanded),
            "skipped": id(m) not in kept,
            "description": m.scenario.description,
        })  # fmt: skip
    return pd.DataFrame(rows)


def _cmd_list(args: argparse.Namespace) -> int:
    family = fault_family(family_config(args))
    frame = family_frame(family)
    if args.format == "csv":
        sys.stdout.write(frame.to_csv(index=False))
    else:
        sys.stdout.write(frame.to_markdown(index=False) + "\n")
    print(f"{len(family)} scenarios, {len(family.skipped)} left out for islanding",
          file=sys.stderr)  # fmt: skip
    return 0


def _cmd_write(args: argparse.Namespace) -> int:
    family = fault_family(family_config(args))
    folder = Path(args.out)
    for scenario in family.scenarios:
        write_scenario(scenario, folder)
    print(f"wrote {len(family)} scenario files to {folder} ({len(family.skipped)} left out for "
          "islanding)")  # fmt: skip
    return 0


def _add_family_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", default="new-england", help="packaged case or case folder")
    p.add_argument(
        "--lines",
        default=None,
        help="lines to fault, e.g. 3-4,16-17 (default: every non-step-up line)",
    )
    p.add_argument("--fault-time", type=float, default=0.1, help="time of the disturbances (s)")
    p.add_argument("--clearing", default="0.08,0.1", help="clearing-time range LOW,HIGH (s)")
    p.add_argument(
        "--far-end-lag",
        type=float,
        default=0.0,
        help="far-end breaker opens this much later (s; 0: both at once)",
    )
    p.add_argument("--t-end", type=float, default=10.0, help="end of every scenario (s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the clearing times")
    p.add_argument("--line-trips", action="store_true", help="also each line tripped, no fault")
    p.add_argument("--load-steps", default="", help="also a load step at these buses (15,16)")
    p.add_argument("--load-step", default="0.5,0.0", help="load step DP,DQ (pu, system base)")
    p.add_argument("--no-faults", action="store_true", help="leave the three-phase faults out")
    p.add_argument("--keep-islanding", action="store_true",
                   help="keep the members whose final network islands a bus")  # fmt: skip


def add_scenario_parsers(subparsers: Any, handlers: dict[str, _Handler]) -> None:
    """Add ``scenarios list`` and ``scenarios write`` to the ``iao`` subcommands."""
    p = subparsers.add_parser("scenarios", help="the fault family: list it or write its files")
    inner = p.add_subparsers(dest="scenarios_command", required=True)
    q = inner.add_parser("list", help="print the family as a table")
    _add_family_options(q)
    q.add_argument("--format", choices=("md", "csv"), default="md")
    q.set_defaults(scenarios_handler=_cmd_list)
    q = inner.add_parser("write", help="write one TOML scenario file per member")
    _add_family_options(q)
    q.add_argument("--out", required=True, help="output folder")
    q.set_defaults(scenarios_handler=_cmd_write)

    def dispatch(args: argparse.Namespace) -> int:
        handler: _Handler = args.scenarios_handler
        return handler(args)

    handlers["scenarios"] = dispatch
