"""The run's settings as ROS parameters: ``scenario``, its parameters, control and runtime."""

from __future__ import annotations

from rclpy.node import Node

from cf_common.parameters import declare_from_specs, declare_plain
from cf_common.qos import MARKERS_TOPIC, ROAD_TOPIC
from cf_harness.settings import RunSettings, run_settings, setting_groups
from sumo_bridge.scenarios import SCENARIOS


def declare_run_settings(node: Node) -> RunSettings:
    """Declare ``scenario`` and every setting of that scenario's run (read-only, flat names
    as in the params files); return them validated (ParameterError, one line)."""
    name = declare_plain(
        node, "scenario", "ring_ramps", "scenario: " + ", ".join(SCENARIOS), read_only=True
    )
    values = {}
    for cls in setting_groups(name).values():  # raises the one-line "unknown scenario" error
        values.update(declare_from_specs(node, cls, read_only=True))
    return run_settings(name, values)


def declare_marker_settings(node: Node) -> tuple[bool, int]:
    """``markers`` and ``marker_period_steps``, declared alike by the bridge (which
    publishes the markers) and the recorder (which bags them): (on, period in steps)."""
    on = declare_plain(
        node,
        "markers",
        False,
        f"the road ({ROAD_TOPIC}, once) and every vehicle ({MARKERS_TOPIC}) as "
        "visualization_msgs markers: the bridge publishes them, the recorder bags them",
        read_only=True,
    )
    period = declare_plain(
        node,
        "marker_period_steps",
        1,
        f"{MARKERS_TOPIC} every this many steps (with markers)",
        read_only=True,
        minimum=1,
        maximum=100_000,
    )
    return on, period
