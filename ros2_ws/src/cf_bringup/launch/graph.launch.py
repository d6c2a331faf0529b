"""The graph of one experiment, the node plan scripts/run.py starts (cf_common.node_plan).

  ros2 launch cf_bringup graph.launch.py scenario:=platoon model:=bcm steps:=600 \
      bag_path:=/data/bags/platoon summary_path:=/data/platoon.json

Starts the recorder, one controller node per vehicle (av_0 ... av_{n-1}, each driving
``model:=`` or, as ``scripts/run.py --controller`` takes it, its own:
``model:=av_0=bcm,av_1=gipps``; with ``container:=true`` all in one process) and the
bridge, with the scenario's params file from cf_bringup/config (or ``params_file:=``).
Every other ``NAME:=VALUE`` on the command
line (``num_controlled``, ``seed``, ``target_headway``, ``idm.max_accel``, ``mode``,
``command_timeout_s``, ...) is given to every node as ``-p NAME:=VALUE`` and so wins over
the params file; model parameters in their declared types (``bcm.speed_gain:=1`` is 1.0).
The launch ends by itself once the recorder has written the episode (status 0), or with
status 1 as soon as the bridge or the recorder fails. ``discovery_server:=true`` starts a
Fast DDS discovery server for the graph (stopped with it) and makes every node its client;
``discovery_server:=HOST:PORT`` uses one that runs (cf_common.discovery).
``markers:=true`` publishes the road and the vehicles as markers (bagged with
``bag_path``); ``foxglove:=[HOST:]PORT`` also serves them live to Foxglove
(cf_recorder.scene_server).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    ExecuteProcess,
    OpaqueFunction,
    RegisterEventHandler,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node

from cf_common import discovery
from cf_common.node_plan import foxglove_parameters, graph_plan, new_episode_id, typed_overrides
from cf_core.ros_names import run_namespace
from cf_harness.run_options import (
    load_params_file,
    parse_controller_assignment,
    vehicle_assignment,
)

# Arguments of the launch itself; every other one is a node parameter.
LAUNCH_ONLY = (
    "params_file",
    "container",
    "bag_path",
    "summary_path",
    "discovery_server",
    "namespace",
    "foxglove",
)


class EpisodeEnd:
    """Ends the launch once the bridge has exited 0 and the recorder has written the episode.

    A bridge that exits non-zero ends it at once with status 1 (launch turns an exception
    in an event handler into that).
    """

    def __init__(self):
        self.exited = set()

    def __call__(self, role, event, context):
        self.exited.add(role)
        if role in ("bridge", "recorder") and event.returncode != 0:
            raise RuntimeError(f"the {role} failed (exit status {event.returncode})")
        if {"bridge", "recorder"} <= self.exited:
            return [EmitEvent(event=Shutdown(reason="the episode is recorded"))]
        return None


def nodes(context):
    given = {name: value for name, value in context.launch_configurations.items() if value != ""}
    scenario = given.get("scenario", "ring_ramps")
    params = given.get("params_file") or os.path.join(
        get_package_share_directory("cf_bringup"), "config", f"{scenario}.yaml"
    )
    defaults = load_params_file(params)  # the '/**' section every node shares
    if "num_controlled" in given:
        count = int(given["num_controlled"])
    elif "num_controlled" in defaults:
        count = int(defaults["num_controlled"])
    else:
        from sumo_bridge.scenarios import scenario_parameters

        count = scenario_parameters(scenario).num_controlled
    shared = typed_overrides(
        {name: value for name, value in given.items() if name not in LAUNCH_ONLY}
    )
    models = vehicle_models(shared.pop("model", None), count)
    episode = int(shared.pop("episode_id", 0)) or new_episode_id()
    recorder = {name: given[name] for name in ("bag_path", "summary_path") if name in given}
    namespace = run_namespace(given["namespace"]) if "namespace" in given else None
    scene_server = foxglove_parameters(given["foxglove"]) if "foxglove" in given else None
    if scene_server is not None:
        shared.setdefault("markers", "true")  # YAML text, as every -p value
    plan = graph_plan(
        models,
        episode,
        container=given.get("container", "false").lower() == "true",
        shared=shared,
        recorder=recorder,
        namespace=namespace,
        scene_server=scene_server,
    )
    server = given.get("discovery_server", "false")
    address = None
    if server.lower() == "true":
        domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
        port = discovery.free_udp_port(avoid=discovery.domain_ports(domain))
        address = f"{discovery.DEFAULT_HOST}:{port}"
        yield ExecuteProcess(
            cmd=[
                str(discovery.server_executable()),
                "-i",
                "0",
                "-l",
                discovery.DEFAULT_HOST,
                "-p",
                str(port),
            ],
            env=discovery.server_environment(),
            output="screen",
        )
    elif server.lower() != "false":
        discovery.parse_address(server)
        address = server
    actions = {}
    for planned in plan:
        environment = {} if address is None else discovery.node_environment(planned.role, address)
        actions[planned.role] = Node(
            package=planned.package,
            executable=planned.executable,
            ros_arguments=planned.ros_arguments(params),
            additional_env=environment,
            output="screen",
        )
        yield actions[planned.role]
    end = EpisodeEnd()
    for role in ("bridge", "recorder"):
        yield RegisterEventHandler(
            OnProcessExit(
                target_action=actions[role],
                on_exit=lambda event, context, role=role: end(role, event, context),
            )
        )


def vehicle_models(model: str | None, count: int) -> dict[str, str | None]:
    """Each vehicle's model: ``model:=idm`` for all, ``model:=av_0=bcm,av_1=gipps`` per
    vehicle (the others SUMO's driver), as ``scripts/run.py --controller`` takes it; None
    (no ``model:=``): the params file's."""
    ids = [f"av_{i}" for i in range(count)]
    assignment = parse_controller_assignment(model) if model else None
    if not isinstance(assignment, dict):
        return dict.fromkeys(ids, assignment)
    return dict(vehicle_assignment(assignment, ids, "model:="))


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "scenario", default_value="ring_ramps", description="ring_ramps, ring or platoon"
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value="",
                description="params file (default: the scenario's in config/)",
            ),
            DeclareLaunchArgument(
                "container",
                default_value="false",
                description="true: every controller node in one process",
            ),
            DeclareLaunchArgument(
                "bag_path",
                default_value="",
                description="record a rosbag2 (MCAP) bag into this folder",
            ),
            DeclareLaunchArgument(
                "summary_path", default_value="", description="write the episode summary JSON here"
            ),
            DeclareLaunchArgument(
                "namespace",
                default_value="",
                description="every node, topic and service under /NAME",
            ),
            DeclareLaunchArgument(
                "discovery_server",
                default_value="false",
                description="true: a Fast DDS discovery server for the graph; "
                "HOST:PORT: the one running there",
            ),
            OpaqueFunction(function=lambda context: list(nodes(context))),
        ]
    )
