"""A family of disturbance scenarios: three-phase faults at each end of a list of lines.

:func:`fault_family` turns a frozen :class:`FaultFamilyConfig` into
:class:`~toolbox.simulation.scenario.Scenario` objects, the same objects
:func:`toolbox.simulation.scenario.load_scenario` reads, so that every simulator and study takes
them unchanged:

* **faults** -- for every line of the list and each of its two ends, a three-phase fault
  (:class:`~toolbox.simulation.scenario.BusFault`, PST's 1e-7 pu reactance) at that end at
  ``fault_s``, cleared after the clearing time ``t_c`` by tripping the line: with ``far_end_lag_s =
  0`` (default) both breakers open at ``fault_s + t_c`` (one
  :class:`~toolbox.simulation.scenario.ClearFaultFarEnd`, which opens the line and removes the
  fault); with a lag the faulted end opens at ``fault_s + t_c`` and the far end ``far_end_lag_s``
  later (:class:`~toolbox.simulation.scenario.ClearFaultNearEnd` then ``ClearFaultFarEnd``, as in
  the paper's fault);
* **line trips** (``line_trips=True``) -- every line of the list opened at ``fault_s`` without a
  fault;
* **load steps** (``load_step_buses``) -- a constant-impedance load change ``load_step_pu`` at
  each bus of the list at ``fault_s``.

**Clearing times.** Each fault gets its own ``t_c`` drawn uniformly from ``clearing_s``
(default 0.08-0.1 s) with ``numpy.random.default_rng(seed)``, in the order of the family (line
by line, the from end first), so that the family is the same for the same config on every
machine; ``clearing_s = (t, t)`` gives every fault the same clearing time. The drawn time is
rounded to ``time_step_s`` (default 1 ms), so that a scenario file written with
:func:`write_scenario` reads back to the same floats.

**The default lines** are every line that is not a generator step-up transformer: a branch is a
step-up when one of its ends is a machine bus joined to the rest of the network by that branch
alone (tripping it would island the machine). On the New England case that leaves 37 of the 46
branches, 74 faults.

**Islanding.** A disturbance whose final network (every tripped line out) splits the buses into
more than one connected part would leave an island without a machine or a load bus without
supply, which the reduced-network model cannot represent: such members are left out of
:attr:`FaultFamily.scenarios` and listed in :attr:`FaultFamily.skipped` with the buses cut off
(``skip_islanding=False`` keeps them, still flagged). On the New England case two lines island:
19-20 (buses 20 and 34, generator 5) and 16-19 (buses 19, 20, 33, 34, generators 4 and 5), so
the default family has 70 faults and 4 left out.

Scenario names: ``fault-b{bus}-l{from}-{to}`` (fault at ``bus`` on line ``from-to``),
``trip-l{from}-{to}``, ``load-b{bus}``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from toolbox.atomic import atomic_write_text
from toolbox.model.case import Case, load_case
from toolbox.simulation.scenario import (
    BusFault,
    ClearFaultFarEnd,
    ClearFaultNearEnd,
    Event,
    LineTrip,
    LoadStep,
    Scenario,
    ScenarioError,
    validate_scenario,
)

__all__ = [
    "FaultFamily",
    "FaultFamilyConfig",
    "FaultFamilyError",
    "FamilyMember",
    "fault_family",
    "islanded_buses",
    "scenario_toml",
    "step_up_lines",
    "write_scenario",
]

Line = tuple[int, int]


class FaultFamilyError(ScenarioError):
    """A fault-family setting is invalid or does not fit the case."""


@dataclass(frozen=True)
class FaultFamilyConfig:
    """What :func:`fault_family` generates.

    Attributes
    ----------
    case_name : str
        Packaged case (or case folder) the family is written for.
    lines : tuple of (int, int) or None
        Lines to fault, as ``(from_bus, to_bus)`` (either order); ``None``: every line that is
        not a generator step-up (:func:`step_up_lines`).
    fault_s : float
        Time of every disturbance (s).
    clearing_s : (float, float)
        Range of the clearing time ``t_c`` (s), drawn per fault (module docstring); the issue's
        0.08-0.1 s.
    far_end_lag_s : float
        The far-end breaker opens this long after the faulted end (s); 0: both at once.
    seed : int
        Seed of the clearing times.
    time_step_s : float
        Clearing times are rounded to multiples of this (s).
    t_end_s : float
        End of every scenario (s).
    faults : bool
        Generate the three-phase faults.
    line_trips : bool
        Also every line of the list tripped without a fault.
    load_step_buses : tuple of int
        Also a load step at each of these buses.
    load_step_pu : (float, float)
        ``(dP, dQ)`` of each load step (pu, system base, at the bus's load-flow voltage).
    skip_islanding : bool
        Leave out (True, default) the members whose final network islands a bus; they are
        listed in :attr:`FaultFamily.skipped` either way.
    """

    case_name: str = "new-england"
    lines: tuple[Line, ...] | None = None
    fault_s: float = 0.1
    clearing_s: tuple[float, float] = (0.08, 0.1)
    far_end_lag_s: float = 0.0
    seed: int = 0
    time_step_s: float = 0.001
    t_end_s: float = 10.0
    faults: bool = True
    line_trips: bool = False
    load_step_buses: tuple[int, ...] = ()
    load_step_pu: tuple[float, float] = (0.5, 0.0)
    skip_islanding: bool = True

    def __post_init__(self) -> None:
        for name in ("fault_s", "far_end_lag_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise FaultFamilyError(f"{name}: expected a time >= 0 s, got {value!r}")
        lo_hi = self.clearing_s
        if not (
            isinstance(lo_hi, tuple)
            and len(lo_hi) == 2
            and all(isinstance(v, int | float) and math.isfinite(v) for v in lo_hi)
            and 0 < lo_hi[0] <= lo_hi[1]
        ):
            raise FaultFamilyError(
                f"clearing_s: expected (low, high) with 0 < low <= high seconds, got {lo_hi!r}"
            )
        if not (math.isfinite(self.time_step_s) and self.time_step_s > 0):
            raise FaultFamilyError(f"time_step_s: expected a step > 0 s, got {self.time_step_s!r}")
        last = self.fault_s + lo_hi[1] + self.far_end_lag_s + self.time_step_s
        if not (math.isfinite(self.t_end_s) and self.t_end_s > last):
            raise FaultFamilyError(
                f"t_end_s: expected an end after the last clearing ({last:g} s), "
                f"got {self.t_end_s!r}"
            )
        if self.lines is not None:
            if not (isinstance(self.lines, tuple) and self.lines):
                raise FaultFamilyError(
                    f"lines: expected None or a non-empty tuple of (from_bus, to_bus), "
                    f"got {self.lines!r}"
                )
            for line in self.lines:
                if not (isinstance(line, tuple) and len(line) == 2 and line[0] != line[1]):
                    raise FaultFamilyError(
                        f"lines: expected pairs of two different bus numbers, got {line!r}"
                    )
        if not (self.faults or self.line_trips or self.load_step_buses):
            raise FaultFamilyError(
                "faults, line_trips, load_step_buses: expected at least one kind of member, "
                "got none"
            )
        if len(self.load_step_pu) != 2:
            raise FaultFamilyError(f"load_step_pu: expected (dP, dQ), got {self.load_step_pu!r}")

    @classmethod
    def quick(cls) -> FaultFamilyConfig:
        """A small family for tests: both ends of lines 3-4, 16-17 and 28-29, 4 s (PSS only
        loses synchronism in the two faults on 28-29)."""
        return cls(lines=((3, 4), (16, 17), (28, 29)), t_end_s=4.0)


@dataclass(frozen=True)
class FamilyMember:
    """One disturbance of the family.

    Attributes
    ----------
    scenario : Scenario
        The events.
    kind : {"fault", "line-trip", "load-step"}
        What happens.
    line : (int, int) or None
        The line faulted or tripped (its case orientation).
    bus : int or None
        The faulted bus, or the bus of a load step.
    clearing_s : float or None
        Clearing time of a fault (s, from the fault to the faulted end opening).
    islanded : tuple of int
        Buses cut off from the largest part of the final network (empty: none).
    """

    scenario: Scenario
    kind: str
    line: Line | None
    bus: int | None
    clearing_s: float | None
    islanded: tuple[int, ...] = ()


@dataclass(frozen=True)
class FaultFamily:
    """The generated family.

    Attributes
    ----------
    config : FaultFamilyConfig
        The settings.
    members : tuple of FamilyMember
        The members kept (islanding ones too when ``skip_islanding`` is off).
    skipped : tuple of FamilyMember
        The members left out because their final network islands a bus.
    """

    config: FaultFamilyConfig
    members: tuple[FamilyMember, ...]
    skipped: tuple[FamilyMember, ...]

    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        """The scenarios of :attr:`members`, in order."""
        return tuple(m.scenario for m in self.members)

    def __len__(self) -> int:
        return len(self.members)


def _case_lines(case: Case) -> list[Line]:
    return [(int(a), int(b)) for a, b in zip(case.line.from_bus, case.line.to_bus, strict=True)]


def step_up_lines(case: Case) -> tuple[Line, ...]:
    """The generator step-up branches of ``case``: those joining a machine bus that has no
    other branch to the network (module docstring).

    Examples
    --------
    >>> len(step_up_lines(load_case("new-england")))
    9
    """
    lines = _case_lines(case)
    degree: dict[int, int] = {}
    for a, b in lines:
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1
    machine_buses = {int(b) for b in case.machine.bus}
    return tuple(
        (a, b) for a, b in lines if (a in machine_buses and degree[a] == 1)
        or (b in machine_buses and degree[b] == 1)
    )  # fmt: skip


def islanded_buses(case: Case, tripped: tuple[Line, ...]) -> tuple[int, ...]:
    """Buses outside the largest connected part of ``case``'s network with ``tripped`` out.

    Parameters
    ----------
    case : Case
        The case.
    tripped : tuple of (int, int)
        Lines opened (either orientation; one case line per entry).

    Returns
    -------
    tuple of int
        Bus numbers cut off, sorted (empty when the network stays connected).
    """
    numbers = [int(n) for n in case.bus.number]
    pos = {n: i for i, n in enumerate(numbers)}
    out = [frozenset(t) for t in tripped]
    keep = []
    for a, b in _case_lines(case):
        ends = frozenset((a, b))
        if ends in out:
            out.remove(ends)  # one line per entry: a parallel line stays in
            continue
        keep.append((pos[a], pos[b]))
    n = len(numbers)
    rows = np.array([k[0] for k in keep], dtype=np.int64)
    cols = np.array([k[1] for k in keep], dtype=np.int64)
    graph = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    count, labels = connected_components(graph, directed=False)
    if count == 1:
        return ()
    main = int(np.argmax(np.bincount(labels)))
    return tuple(sorted(numbers[i] for i in range(n) if labels[i] != main))


def _resolve_lines(case: Case, lines: tuple[Line, ...] | None) -> list[Line]:
    """The lines of the family in case orientation (errors name an unknown line)."""
    all_lines = _case_lines(case)
    if lines is None:
        ups = set(step_up_lines(case))
        return [ln for ln in all_lines if ln not in ups]
    out = []
    for a, b in lines:
        match = [ln for ln in all_lines if set(ln) == {int(a), int(b)}]
        if not match:
            raise FaultFamilyError(
                f"lines: no line between bus {a} and bus {b} in case {case.name!r}"
            )
        out.append(match[0])
    return out


def _fault_events(bus: int, far: int, cfg: FaultFamilyConfig, t_c: float) -> tuple[Event, ...]:
    t_f = float(cfg.fault_s)
    t_open = round(t_f + t_c, 9)
    if cfg.far_end_lag_s == 0:
        return (BusFault(t_s=t_f, bus=bus), ClearFaultFarEnd(t_s=t_open, bus=bus, far_bus=far))
    return (
        BusFault(t_s=t_f, bus=bus),
        ClearFaultNearEnd(t_s=t_open, bus=bus, far_bus=far),
        ClearFaultFarEnd(t_s=round(t_open + cfg.far_end_lag_s, 9), bus=bus, far_bus=far),
    )


def fault_family(
    config: FaultFamilyConfig | None = None, *, case: Case | None = None
) -> FaultFamily:
    """Generate the family of ``config`` (module docstring).

    Parameters
    ----------
    config : FaultFamilyConfig, optional
        The settings (default: every non-step-up line of New England, both ends, 0.08-0.1 s).
    case : Case, optional
        The case (default ``load_case(config.case_name)``); every scenario is validated on it.

    Returns
    -------
    FaultFamily

    Raises
    ------
    FaultFamilyError
        For a line or load bus that is not in the case.

    Examples
    --------
    >>> family = fault_family()
    >>> len(family), len(family.skipped)
    (70, 4)
    >>> family.members[0].scenario.name
    'fault-b1-l1-2'
    """
    cfg = config or FaultFamilyConfig()
    the_case = case if case is not None else load_case(cfg.case_name)
    lines = _resolve_lines(the_case, cfg.lines)
    rng = np.random.default_rng(cfg.seed)
    members: list[FamilyMember] = []
    for a, b in lines if cfg.faults else []:
        for bus, far in ((a, b), (b, a)):
            t_c = float(rng.uniform(*cfg.clearing_s))
            t_c = round(round(t_c / cfg.time_step_s) * cfg.time_step_s, 9)
            t_c = min(max(t_c, cfg.clearing_s[0]), cfg.clearing_s[1])
            where = f"at {1000 * cfg.fault_s:g} ms" if cfg.fault_s < 1 else f"at {cfg.fault_s:g} s"
            lag = f", far end {1000 * cfg.far_end_lag_s:g} ms later" if cfg.far_end_lag_s else ""
            scenario = Scenario(
                name=f"fault-b{bus}-l{a}-{b}",
                events=_fault_events(bus, far, cfg, t_c),
                t_end_s=float(cfg.t_end_s),
                description=(
                    f"three-phase fault at bus {bus} on line {a}-{b} {where}, cleared in "
                    f"{1000 * t_c:g} ms by tripping the line{lag}"
                ),
                case_name=cfg.case_name,
            )
            members.append(FamilyMember(scenario, "fault", (a, b), bus, t_c,
                                        islanded_buses(the_case, ((a, b),))))  # fmt: skip
    for a, b in lines if cfg.line_trips else []:
        scenario = Scenario(
            name=f"trip-l{a}-{b}",
            events=(LineTrip(t_s=float(cfg.fault_s), from_bus=a, to_bus=b),),
            t_end_s=float(cfg.t_end_s),
            description=f"line {a}-{b} tripped at {cfg.fault_s:g} s without a fault",
            case_name=cfg.case_name,
        )
        members.append(FamilyMember(scenario, "line-trip", (a, b), None, None,
                                    islanded_buses(the_case, ((a, b),))))  # fmt: skip
    dp, dq = (float(v) for v in cfg.load_step_pu)
    for bus in cfg.load_step_buses:
        scenario = Scenario(
            name=f"load-b{bus}",
            events=(LoadStep(t_s=float(cfg.fault_s), bus=int(bus), dp_pu=dp, dq_pu=dq),),
            t_end_s=float(cfg.t_end_s),
            description=f"load step {dp:+g}{dq:+g}j pu at bus {bus} at {cfg.fault_s:g} s",
            case_name=cfg.case_name,
        )
        members.append(FamilyMember(scenario, "load-step", None, int(bus), None))
    for m in members:
        try:
            validate_scenario(m.scenario, the_case)
        except ScenarioError as error:
            raise FaultFamilyError(f"{m.scenario.name}: {error}") from None
    kept = tuple(m for m in members if not (m.islanded and cfg.skip_islanding))
    skipped = tuple(m for m in members if m.islanded)
    return FaultFamily(config=cfg, members=kept, skipped=skipped)


# --------------------------------------------------------------------------- files


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest repr: reads back to the same float
    text = str(value).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{text}"'


def scenario_toml(scenario: Scenario) -> str:
    """The scenario as the TOML text :func:`toolbox.simulation.scenario.load_scenario` reads back.

    Examples
    --------
    >>> from toolbox.simulation.scenario import load_scenario
    >>> print(scenario_toml(load_scenario("paper-fault")).splitlines()[0])
    name = "paper-fault"
    """
    lines = [f"name = {_toml_value(scenario.name)}"]
    if scenario.description:
        lines.append(f"description = {_toml_value(scenario.description)}")
    if scenario.case_name is not None:
        lines.append(f"case = {_toml_value(scenario.case_name)}")
    lines.append(f"t_end_s = {_toml_value(float(scenario.t_end_s))}")
    for event in scenario.events:
        lines += ["", "[[events]]", f"kind = {_toml_value(event.kind)}"]
        for name, value in vars(event).items():
            lines.append(f"{name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def write_scenario(scenario: Scenario, folder: str | os.PathLike[str]) -> Path:
    """Write ``scenario`` to ``folder / <name>.toml`` atomically; returns the path."""
    return atomic_write_text(Path(folder) / f"{scenario.name}.toml", scenario_toml(scenario))
