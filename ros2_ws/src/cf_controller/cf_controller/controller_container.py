"""Every controller node of a run in one process, spun by one (events) executor.

``--ros-args -p vehicle_ids:="['av_0','av_1']"``; the other parameters (``model``, model
parameters, a params file) apply to every node, as in a ROS component container.
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.parameter import Parameter

from cf_common.node_plan import CONTROLLER_HOST_NODE
from cf_common.parameters import declare_plain
from cf_common.process import limit_teardown, run_node, spin_events, stop_on_signals
from cf_controller.controller_node import ControllerNode, flush_commands
from cf_core.parameters import ParameterError


def main() -> int:
    def spin() -> None:
        holder = Node(CONTROLLER_HOST_NODE)
        ids = declare_plain(
            holder, "vehicle_ids", [""], "vehicles to drive, one node each", read_only=True
        )
        models = declare_plain(
            holder,
            "models",
            [""],
            "model per vehicle, parallel to vehicle_ids (empty: the shared 'model' parameter)",
            read_only=True,
        )
        ids = [v for v in ids if v]
        models = [m for m in models if m]
        if not ids:
            raise ParameterError("parameter 'vehicle_ids' must list at least one vehicle")
        if models and len(models) != len(ids):
            raise ParameterError("parameter 'models' must have one entry per vehicle id")
        nodes = [
            ControllerNode(
                f"controller_{v}",
                vehicle_id=v,
                parameter_overrides=([Parameter("model", value=models[i])] if models else []),
            )
            for i, v in enumerate(ids)
        ]
        try:
            stopped = stop_on_signals()
            spin_events(
                *nodes, holder, until=lambda: stopped() or all(n.episode_over for n in nodes)
            )
            flush_commands(nodes)
        finally:
            limit_teardown()
            for node in nodes:
                node.report_dropped()
                node.destroy_node()
            holder.destroy_node()

    return run_node(spin, "controller_container", own_signals=True)


if __name__ == "__main__":
    sys.exit(main())
