"""ROS names: a run's namespace as the command lines take it, and the topics that plain
Python reads too (a bag's markers, the viewers' layouts); cf_common.qos gives their QoS."""

from __future__ import annotations

import re

# a ROS name token: a letter or underscore, then letters, digits, underscores
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def run_namespace(text: str) -> str:
    """'fleet/run1' or '/fleet/run1' -> '/fleet/run1', the absolute namespace a run's nodes,
    topics and services live under; a ValueError naming the text when it is not one."""
    tokens = text.strip("/").split("/")
    if not text.strip("/") or not all(_TOKEN.fullmatch(token) for token in tokens):
        raise ValueError(
            f"'{text}' is not a ROS namespace (tokens of letters, digits and "
            "underscores, not starting with a digit, joined by /)"
        )
    return "/" + "/".join(tokens)


SNAPSHOT_TOPIC = "/traffic/snapshot"
FIGURES_TOPIC = "/recorder/figures"
ROAD_TOPIC = "/traffic/road"  # visualization_msgs/MarkerArray, once (cf_bridge.markers)
MARKERS_TOPIC = "/traffic/markers"  # visualization_msgs/MarkerArray, each published step
MARKER_FRAME = "map"  # the markers' fixed frame: SUMO's network coordinates (m)
