"""toolbox.simulation.fault_family: the generated faults, their clearing times, islanding, TOML
round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from toolbox.model.case import load_case
from toolbox.simulation.fault_family import (
    FaultFamilyConfig,
    FaultFamilyError,
    fault_family,
    islanded_buses,
    scenario_toml,
    step_up_lines,
    write_scenario,
)
from toolbox.simulation.scenario import (
    BusFault,
    ClearFaultFarEnd,
    ClearFaultNearEnd,
    LineTrip,
    LoadStep,
    load_scenario,
)

NE_STEP_UPS = {(2, 30), (31, 6), (10, 32), (19, 33), (20, 34), (22, 35), (23, 36), (25, 37),
               (29, 38)}  # fmt: skip


def test_step_up_lines_of_new_england() -> None:
    case = load_case("new-england")
    assert set(step_up_lines(case)) == NE_STEP_UPS
    assert case.n_line == 46


def test_default_family_size_and_islanding() -> None:
    family = fault_family()
    # 46 branches - 9 step-ups = 37 lines, two ends each = 74; 16-19 and 19-20 island
    assert len(family) == 70 and len(family.skipped) == 4
    assert {m.line for m in family.skipped} == {(16, 19), (19, 20)}
    assert {m.islanded for m in family.skipped} == {(20, 34), (19, 20, 33, 34)}
    names = [s.name for s in family.scenarios]
    assert len(set(names)) == 70 and "fault-b3-l3-4" in names and "fault-b4-l3-4" in names
    assert all(not m.islanded for m in family.members)


def test_fault_events_and_seeded_clearing() -> None:
    family = fault_family()
    t_c = np.array([m.clearing_s for m in family.members])
    assert t_c.min() >= 0.08 and t_c.max() <= 0.1 and np.unique(t_c).size > 10
    # multiples of 1 ms
    assert np.allclose(np.round(t_c * 1000), t_c * 1000, atol=1e-9)
    for m in family.members:
        fault, clear = m.scenario.events
        assert fault == BusFault(t_s=0.1, bus=m.bus)
        far = m.line[1] if m.line[0] == m.bus else m.line[0]
        assert clear == ClearFaultFarEnd(t_s=round(0.1 + m.clearing_s, 9), bus=m.bus, far_bus=far)
    again = fault_family()
    assert again.scenarios == family.scenarios  # same seed: same family
    other = fault_family(FaultFamilyConfig(seed=1))
    assert other.scenarios != family.scenarios


def test_fixed_clearing_and_far_end_lag() -> None:
    cfg = FaultFamilyConfig(lines=((3, 4),), clearing_s=(0.1, 0.1), far_end_lag_s=0.3)
    family = fault_family(cfg)
    assert [s.name for s in family.scenarios] == ["fault-b3-l3-4", "fault-b4-l3-4"]
    assert family.scenarios[0].events == (
        BusFault(t_s=0.1, bus=3),
        ClearFaultNearEnd(t_s=0.2, bus=3, far_bus=4),
        ClearFaultFarEnd(t_s=0.5, bus=3, far_bus=4),
    )  # the paper's fault
    assert family.scenarios[0].events == load_scenario("paper-fault").events


def test_line_trips_and_load_steps() -> None:
    cfg = FaultFamilyConfig(lines=((4, 3), (19, 20)), faults=False, line_trips=True,
                            load_step_buses=(16,), load_step_pu=(1.0, 0.2))  # fmt: skip
    family = fault_family(cfg)
    assert [s.name for s in family.scenarios] == ["trip-l3-4", "load-b16"]
    assert family.scenarios[0].events == (LineTrip(t_s=0.1, from_bus=3, to_bus=4),)
    assert family.scenarios[1].events == (LoadStep(t_s=0.1, bus=16, dp_pu=1.0, dq_pu=0.2),)
    assert [m.scenario.name for m in family.skipped] == ["trip-l19-20"]
    kept = fault_family(FaultFamilyConfig(lines=((19, 20),), skip_islanding=False))
    assert len(kept) == 2 and all(m.islanded == (20, 34) for m in kept.members)


def test_islanded_buses() -> None:
    case = load_case("new-england")
    assert islanded_buses(case, ()) == ()
    assert islanded_buses(case, ((3, 4),)) == ()
    assert islanded_buses(case, ((20, 34),)) == (34,)
    assert islanded_buses(case, ((1, 2), (1, 39))) == (1,)


def test_toml_round_trip(tmp_path: Path) -> None:
    cfg = FaultFamilyConfig(lines=((3, 4), (16, 17)), far_end_lag_s=0.05, line_trips=True,
                            load_step_buses=(15,))  # fmt: skip
    family = fault_family(cfg)
    for scenario in family.scenarios:
        path = write_scenario(scenario, tmp_path)
        assert path == tmp_path / f"{scenario.name}.toml"
        assert load_scenario(path) == scenario
    paper = load_scenario("paper-fault")
    written = write_scenario(paper, tmp_path)
    assert load_scenario(written) == paper
    assert 'description = "three-phase fault' in scenario_toml(paper)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"clearing_s": (0.1, 0.08)}, "clearing_s"),
        ({"clearing_s": (0.0, 0.1)}, "clearing_s"),
        ({"fault_s": -1.0}, "fault_s"),
        ({"far_end_lag_s": float("nan")}, "far_end_lag_s"),
        ({"time_step_s": 0.0}, "time_step_s"),
        ({"t_end_s": 0.15}, "t_end_s"),
        ({"lines": ()}, "lines"),
        ({"lines": ((3, 3),)}, "lines"),
        ({"faults": False}, "at least one kind"),
        ({"load_step_pu": (1.0,)}, "load_step_pu"),
    ],
)
def test_config_errors(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(FaultFamilyError, match=match):
        FaultFamilyConfig(**kwargs)  # type: ignore[arg-type]


def test_unknown_line_or_bus() -> None:
    with pytest.raises(FaultFamilyError, match="no line between bus 3 and bus 5"):
        fault_family(FaultFamilyConfig(lines=((3, 5),)))
    with pytest.raises(FaultFamilyError, match="load-b99.*bus 99"):
        fault_family(FaultFamilyConfig(lines=((3, 4),), load_step_buses=(99,)))


def test_quick_family() -> None:
    family = fault_family(FaultFamilyConfig.quick())
    assert len(family) == 6 and not family.skipped
    assert all(s.t_end_s == 4.0 for s in family.scenarios)
