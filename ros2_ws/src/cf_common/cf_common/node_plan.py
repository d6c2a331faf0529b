"""The nodes of one experiment's graph, defined once for the launch files and the graph runner.

``graph_plan`` says which executables run, under which node names and with which
parameters given on their command line (``-p NAME:=VALUE``, which win over any params
file). ``cf_bringup``'s launch files turn the plan into ``launch_ros`` Node actions and
``cf_common.graph_runner`` into processes, so what ``ros2 launch`` starts and what
``scripts/run.py`` starts cannot drift apart. No rclpy or launch import here.
"""

from __future__ import annotations

import json
import secrets
from collections.abc import Mapping
from dataclasses import dataclass, field

from cf_core.network import host_port

BRIDGE_NODE = "sumo_bridge"
RECORDER_NODE = "recorder"
SCENE_SERVER_NODE = "scene_server"
CONTROLLER_PREFIX = "controller_"  # controller_<vehicle id>
CONTROLLER_HOST_NODE = "controller_container_host"  # a container process, not a controller
CONTROLLABLE_IDS_PARAMETER = "controllable_ids"  # the bridge's read-only list of vehicles


@dataclass(frozen=True)
class PlannedNode:
    """One process of the graph."""

    label: str  # process label: log file name, console prefix
    role: str  # "bridge", "controller", "recorder" or "viewer"
    package: str
    executable: str
    node_name: str | None  # remapped with __node (None: a process of several nodes)
    parameters: dict[str, str] = field(default_factory=dict)  # -p NAME:=VALUE (YAML text)
    namespace: str | None = None  # the run's namespace (cf_core.ros_names.run_namespace)

    def ros_arguments(self, params_file: str | None = None) -> list[str]:
        """What follows ``--ros-args``: the params file, the node name and namespace, the
        parameters."""
        arguments = ["--params-file", params_file] if params_file else []
        if self.node_name:
            arguments += ["-r", f"__node:={self.node_name}"]
        if self.namespace:
            arguments += ["-r", f"__ns:={self.namespace}"]
        for name, value in self.parameters.items():
            arguments += ["-p", f"{name}:={value}"]
        return arguments


def typed_overrides(values: Mapping[str, str]) -> dict[str, str]:
    """Launch-argument text with every ``MODEL.NAME`` in its parameter's declared type, as
    the YAML text a ``-p`` needs (``bcm.speed_gain:=1`` is the float 1.0, which a node
    declaring a double accepts; an integer literal would be refused). A bad name or value
    raises ``ParameterError`` with the reason; other names pass through as given."""
    from cf_harness.experiment import split_values

    settings, models = split_values(values)
    return {
        **settings,
        **{
            f"{model}.{name}": json.dumps(value)
            for model, typed in models.items()
            for name, value in typed.items()
        },
    }


def controller_node_name(vehicle_id: str) -> str:
    """The controller node of a vehicle (``ros2 param set /controller_av_1 model bcm``)."""
    return f"{CONTROLLER_PREFIX}{vehicle_id}"


def new_episode_id() -> int:
    """A random episode id (1 … 2^63 - 1): states carry it, valid commands echo it."""
    return secrets.randbits(63) or 1


def foxglove_parameters(address: str) -> dict[str, str]:
    """The scene server's host and port of "PORT" or "HOST:PORT" (ValueError, one line)."""
    host, port = host_port(address, default_host="127.0.0.1")
    return {"host": host, "port": str(port)}


def graph_plan(
    models: Mapping[str, str | None],
    episode_id: int,
    container: bool = False,
    shared: Mapping[str, str] | None = None,
    bridge: Mapping[str, str] | None = None,
    recorder: Mapping[str, str] | None = None,
    namespace: str | None = None,
    scene_server: Mapping[str, str] | None = None,
) -> list[PlannedNode]:
    """Recorder, controllers (one per vehicle, or one container), bridge: in start order.

    ``models``: vehicle id -> model (None: the params file's ``model``). ``shared``: given
    to every node (launch-file overrides of the scenario or model parameters). The bridge
    starts last: it waits for the others to match before its first step. ``namespace``:
    every node, so every topic and service of the run, lives under it. ``scene_server``
    (None: none): the Foxglove scene server's parameters, started after the recorder.
    """
    common = {**(shared or {}), "episode_id": str(episode_id)}
    nodes = [
        PlannedNode(
            "recorder",
            "recorder",
            "cf_recorder",
            "recorder_node",
            RECORDER_NODE,
            {**common, **(recorder or {})},
            namespace,
        )
    ]
    if scene_server is not None:
        nodes.append(
            PlannedNode(
                "scene_server",
                "viewer",
                "cf_recorder",
                "scene_server",
                SCENE_SERVER_NODE,
                {**common, **scene_server},
                namespace,
            )
        )
    ids = list(models)
    if container:
        given = [models[v] for v in ids]
        per_vehicle = {"models": json.dumps(given)} if all(given) else {}
        nodes.append(
            PlannedNode(
                "controllers",
                "controller",
                "cf_controller",
                "controller_container",
                None,
                {**common, "vehicle_ids": json.dumps(ids), **per_vehicle},
                namespace,
            )
        )
    else:
        for vehicle_id in ids:
            model = models[vehicle_id]
            nodes.append(
                PlannedNode(
                    controller_node_name(vehicle_id),
                    "controller",
                    "cf_controller",
                    "controller_node",
                    controller_node_name(vehicle_id),
                    {**common, "vehicle_id": vehicle_id, **({"model": model} if model else {})},
                    namespace,
                )
            )
    nodes.append(
        PlannedNode(
            "bridge",
            "bridge",
            "cf_bridge",
            "bridge_node",
            BRIDGE_NODE,
            {**common, **(bridge or {})},
            namespace,
        )
    )
    return nodes
