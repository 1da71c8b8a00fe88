"""``iao case derive``: write the case folder of a derived operating point.

``iao case derive --from new-england --load-scale S --outage A-B [--outage C-D ...]
[--load-buses 3,4,7] --out DIR`` derives the operating point
(:func:`toolbox.model.operating_point.derive_case`), checks that its load flow converges, and writes
a case folder (:func:`toolbox.model.case.write_case`) that every command takes as ``--case DIR``.

The folder also holds the parent's tuned PSS table (``pss_tuned.csv``, what ``--pss tuned``
reads): the PSS are local controllers tuned once on the nominal case and stay in the field when
a line trips or the load moves, so a derived point is studied with the same PSS
(``--no-tuned-pss`` leaves it out; ``--pss tuned`` then tunes on the derived case, about 10 s),
and ``operating_point.json`` records the parent and the point.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from toolbox.atomic import atomic_write_text
from toolbox.control.pss import TUNED_PSS_FILE
from toolbox.model.case import (
    available_cases,
    case_folder,
    load_case,
    load_pss_table,
    write_case,
    write_pss_table,
)
from toolbox.model.operating_point import OperatingPoint, format_line, solve_operating_point

__all__ = ["POINT_FILE", "add_derive_parser"]

_Handler = Callable[[argparse.Namespace], int]

#: Provenance record written beside the derived case's tables.
POINT_FILE = "operating_point.json"


def _load_buses_option(value: str | None) -> tuple[int, ...] | None:
    """``--load-buses 3,4,7`` (bus numbers) or None (every bus)."""
    if value is None:
        return None
    try:
        return tuple(int(v) for v in value.split(","))
    except ValueError:
        raise ValueError(
            f"--load-buses: expected comma-separated bus numbers such as 3,4,7, got {value!r}"
        ) from None


def _cmd_case_derive(args: argparse.Namespace) -> int:
    parent = load_case(args.parent)
    point = OperatingPoint(
        name=args.name or "",
        load_scale=args.load_scale,
        load_buses=_load_buses_option(args.load_buses),
        outages=tuple(args.outage),
    )
    flow = solve_operating_point(parent, point)
    lf = flow.require()  # a load flow that fails is reported (exit 2), nothing is written
    out = Path(args.out)
    notes = (
        f"Operating point {point.name} of case {parent.name!r}, written by iao case derive.\n"
        f"Load x{point.load_scale:g} at "
        f"{'every bus' if point.load_buses is None else list(point.load_buses)}; lines out: "
        f"{', '.join(map(format_line, point.outages)) or 'none'}.\n"
    )
    write_case(flow.case, out, notes=notes)
    tuned = case_folder(args.parent) / TUNED_PSS_FILE
    carried = not args.no_tuned_pss and tuned.is_file()
    if carried:
        write_pss_table(load_pss_table(tuned), out / TUNED_PSS_FILE)
    else:
        (out / TUNED_PSS_FILE).unlink(missing_ok=True)
    record = {"parent": str(args.parent), "point": point.to_record(),
              "tuned_pss_from_parent": carried}  # fmt: skip
    atomic_write_text(out / POINT_FILE, json.dumps(record, indent=2) + "\n")
    pss = "the parent's pss_tuned.csv" if carried else "no tuned PSS table (--pss tuned tunes)"
    print(
        f"wrote {out}: case {flow.case.name!r}, {flow.case.n_line} lines, load flow converged in "
        f"{lf.iterations} iterations (max mismatch {lf.max_mismatch_pu:.1e} pu); PSS: {pss}"
    )
    return 0


def add_derive_parser(case_sub: Any) -> None:
    """Register ``iao case derive`` on the sub-parsers of the ``case`` group
    (:func:`studies.import_cli.add_case_group`)."""
    d = case_sub.add_parser(
        "derive", help="write the case folder of a load scaling and/or line outages"
    )
    d.add_argument(
        "--from", dest="parent", default="new-england",
        help=f"parent case: packaged name ({', '.join(available_cases())}) or a case folder",
    )  # fmt: skip
    d.add_argument("--load-scale", type=float, default=1.0, help="load multiplier S (P and Q)")
    d.add_argument(
        "--load-buses",
        default=None,
        help="comma-separated buses whose load is scaled (default all)",
    )
    d.add_argument(
        "--outage", action="append", default=[], metavar="A-B",
        help="a line out of service, by its end buses (repeat for several)",
    )  # fmt: skip
    d.add_argument("--name", default=None, help="point name (default e.g. load1p05+out16-17)")
    d.add_argument(
        "--no-tuned-pss", action="store_true",
        help="do not carry the parent's pss_tuned.csv into the folder",
    )  # fmt: skip
    d.add_argument("--out", required=True, help="output case folder")
    d.set_defaults(case_handler=_cmd_case_derive)
