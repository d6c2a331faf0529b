"""One run's settings, from the flat names users write (``-p name:=value``, params files).

A user names every setting in one flat namespace, as the ROS params files and the command
line always have; here each name goes to the group that uses it: the scenario's road and
traffic (``ScenarioParameters`` of that scenario), the controllers' target and shield
(``ControlSettings``), and how SUMO runs (``RuntimeSettings``). Model parameters
(``model.name``) are not settings of the run; ``cf_harness.experiment.split_values`` takes
them apart first.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cf_core.control_settings import ControlSettings
from cf_core.parameters import ParameterError, as_dict, from_values, specs
from sumo_bridge.runtime import RuntimeSettings
from sumo_bridge.scenarios import SCENARIOS, scenario_parameters
from sumo_bridge.scenarios.common import (
    BuiltScenario,
    ScenarioParameters,
    check_settings,
    hardest_leader_braking,
)


@dataclass(frozen=True)
class RunSettings:
    """Everything but the controllers: which scenario, its parameters, control and runtime."""

    scenario_name: str
    scenario: ScenarioParameters
    control: ControlSettings
    runtime: RuntimeSettings

    def values(self) -> dict[str, Any]:
        """Every setting under its flat name (what ``run_settings`` takes back)."""
        return {**as_dict(self.scenario), **as_dict(self.control), **as_dict(self.runtime)}


def setting_groups(scenario_name: str) -> dict[str, type]:
    """Group name -> the dataclass declaring that group's settings for ``scenario_name``."""
    if scenario_name not in SCENARIOS:
        scenario_parameters(scenario_name)  # the one-line "unknown scenario" error
    return {
        "scenario": SCENARIOS[scenario_name][0],
        "control": ControlSettings,
        "runtime": RuntimeSettings,
    }


def run_settings(scenario_name: str, values: Mapping[str, Any] | None = None) -> RunSettings:
    """Validated settings of a run of ``scenario_name`` with the flat ``values`` applied."""
    groups = setting_groups(scenario_name)
    owner = {name: group for group, cls in groups.items() for name in specs(cls)}
    split: dict[str, dict[str, Any]] = {group: {} for group in groups}
    for name, value in (values or {}).items():
        if name not in owner:
            raise ParameterError(f"unknown parameter '{name}' (known: {', '.join(sorted(owner))})")
        split[owner[name]][name] = value
    scenario = scenario_parameters(scenario_name, split["scenario"])
    control = from_values(ControlSettings, split["control"])
    runtime = from_values(RuntimeSettings, split["runtime"])
    check_settings(scenario, control)
    return RunSettings(scenario_name, scenario, control, runtime)


def shield_assumption_warning(built: BuiltScenario, control: ControlSettings) -> str | None:
    """One line when the shield is on and a leader of ``built`` can brake harder than the
    shield assumes (its guarantee then does not hold), else None."""
    hardest = hardest_leader_braking(built)
    if not control.safety_shield or hardest <= control.leader_max_decel:
        return None
    return (
        f"safety shield: a leader in {built.name} can brake at {hardest:g} m/s^2, harder "
        f"than the shield assumes (leader_max_decel {control.leader_max_decel:g} m/s^2); "
        f"its no-collision guarantee does not hold"
    )
