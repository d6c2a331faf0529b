"""The run's settings as ROS parameters: ``scenario``, its parameters, control and runtime."""
from __future__ import annotations

from rclpy.node import Node

from cf_common.parameters import declare_from_specs, declare_plain
from cf_harness.settings import RunSettings, run_settings, setting_groups
from sumo_bridge.scenarios import SCENARIOS


def declare_run_settings(node: Node) -> RunSettings:
    """Declare ``scenario`` and every setting of that scenario's run (read-only, flat names
    as in the params files); return them validated (ParameterError, one line)."""
    name = declare_plain(node, "scenario", "ring_ramps", "scenario: " + ", ".join(SCENARIOS),
                         read_only=True)
    values = {}
    for cls in setting_groups(name).values():  # raises the one-line "unknown scenario" error
        values.update(declare_from_specs(node, cls, read_only=True))
    return run_settings(name, values)
