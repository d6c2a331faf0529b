"""The scenario as ROS parameters: ``scenario`` plus that scenario's own parameters."""
from __future__ import annotations

from rclpy.node import Node

from cf_common.parameters import declare_from_specs, declare_plain
from sumo_bridge.scenarios import SCENARIOS, scenario_parameters
from sumo_bridge.scenarios.common import ScenarioParameters


def declare_scenario(node: Node) -> tuple[str, ScenarioParameters]:
    """Declare ``scenario`` and its parameters (read-only); return the validated set."""
    name = declare_plain(node, "scenario", "ring_ramps", "scenario: " + ", ".join(SCENARIOS),
                         read_only=True)
    if name not in SCENARIOS:
        scenario_parameters(name)  # raises the one-line "unknown scenario" error
    values = declare_from_specs(node, SCENARIOS[name][0], read_only=True)
    return name, scenario_parameters(name, values)
