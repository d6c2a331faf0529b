"""Scenario registry: name -> (parameter class, builder)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from cf_core.control_settings import ControlSettings
from cf_core.parameters import ParameterError, from_values
from sumo_bridge.scenarios import platoon, ring, ring_ramps
from sumo_bridge.scenarios.common import BuiltScenario, ScenarioParameters, check_settings

SCENARIOS: dict[
    str, tuple[type[ScenarioParameters], Callable[[Any, ControlSettings], BuiltScenario]]
] = {
    "ring_ramps": (ring_ramps.RingRampsParameters, ring_ramps.build),
    "ring": (ring.RingParameters, ring.build),
    "platoon": (platoon.PlatoonParameters, platoon.build),
}


def scenario_parameters(name: str, values: Mapping[str, Any] | None = None) -> ScenarioParameters:
    """Validated parameters of scenario ``name`` with ``values`` applied."""
    if name not in SCENARIOS:
        raise ParameterError(f"unknown scenario '{name}' (known: {', '.join(SCENARIOS)})")
    return from_values(SCENARIOS[name][0], values or {})


def build_scenario(
    name: str, params: ScenarioParameters, control: ControlSettings = ControlSettings()
) -> BuiltScenario:
    """Generate (or reuse from the cache) the SUMO files of scenario ``name``, its controlled
    vehicles' SUMO type following ``control``."""
    check_settings(params, control)
    return SCENARIOS[name][1](params, control)


__all__ = [
    "SCENARIOS",
    "BuiltScenario",
    "ScenarioParameters",
    "build_scenario",
    "scenario_parameters",
]
