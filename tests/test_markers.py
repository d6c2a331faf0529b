"""The road and the vehicles as markers (issue #28): geometry by hand, messages, graph runs.

The graph tests read the bag with rosbags and compare every vehicle box with what SUMO
itself reported at that step (``World.step`` observed in an in-process run of the same
experiment, which the graph run equals): the box's front bumper, half a length ahead of its
centre along its heading, is SUMO's ``getPosition`` to 1e-6 m.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cf_core.scene import LaneShape, VehiclePose, box_of, yaw_of, yaw_quaternion
from cf_harness.scene import (
    DRIVER_COLOURS,
    FALLBACK,
    FLAG_COLOURS,
    SHIELD,
    UNKNOWN_DRIVER_COLOUR,
    flag_of,
    vehicle_views,
)

ROOT = Path(__file__).resolve().parent.parent


# ------------------------------------------------------------------ by hand
@pytest.mark.parametrize(
    "angle, yaw", [(0.0, math.pi / 2), (90.0, 0.0), (180.0, -math.pi / 2), (45.0, math.pi / 4)]
)
def test_sumo_headings_become_ros_yaws(angle, yaw):
    assert yaw_of(angle) == pytest.approx(yaw, abs=1e-12)
    assert abs(yaw_of(270.0)) == pytest.approx(math.pi)  # west, either end of the range


def test_a_box_is_centred_half_a_length_behind_the_front_bumper():
    east = box_of(VehiclePose(10.0, 2.0, 90.0, 5.0, 1.8))
    assert (east.x_m, east.y_m, east.length_m, east.width_m) == pytest.approx((7.5, 2.0, 5, 1.8))
    north = box_of(VehiclePose(0.0, 10.0, 0.0, 4.0, 2.0))
    assert (north.x_m, north.y_m) == pytest.approx((0.0, 8.0))
    assert yaw_quaternion(math.pi / 2) == pytest.approx((0, 0, math.sqrt(0.5), math.sqrt(0.5)))


def test_every_registered_model_has_its_own_colour_and_sumo_is_grey():
    from policies.registry import MODELS, SUMO_MODEL

    assert sorted(DRIVER_COLOURS) == sorted(MODELS)
    assert len(set(DRIVER_COLOURS.values())) == len(DRIVER_COLOURS)
    red, green, blue, _ = DRIVER_COLOURS[SUMO_MODEL]
    assert red == green == blue
    assert UNKNOWN_DRIVER_COLOUR not in DRIVER_COLOURS.values()


def test_views_follow_the_snapshot_and_flag_fallbacks_over_shields():
    assert (flag_of(True, True), flag_of(False, True), flag_of(False, False)) == (
        FALLBACK,
        SHIELD,
        "",
    )
    poses = {v: VehiclePose(float(i), 0.0, 90.0, 5.0, 2.0) for i, v in enumerate("abc")}
    views = vehicle_views(
        ["c", "a", "gone"],
        [3.0, 1.0, 9.0],
        ["bcm", "sumo", "idm"],
        [False, True, False],
        [True, True, False],
        poses,
    )
    assert [(v.vehicle_id, v.driver, v.flag) for v in views] == [
        ("c", "bcm", SHIELD),
        ("a", "sumo", FALLBACK),
    ]
    assert views[0].colour == DRIVER_COLOURS["bcm"]
    assert views[0].label == "c 3.0 m/s shield"
    assert views[1].box.x_m == pytest.approx(-2.5)


def test_vehicle_markers_clear_first_keep_ids_and_flag_with_a_ball():
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import Marker, MarkerArray

    from cf_bridge.markers import FLAG_NAMESPACE, VEHICLE_NAMESPACE, VehicleMarkers, road_markers

    builder = VehicleMarkers()
    poses = {v: VehiclePose(10.0 * i, 0.0, 90.0, 5.0, 2.0) for i, v in enumerate(["x", "y"])}

    def array(controllers, fallback, shield=(False, False)):
        views = vehicle_views(["x", "y"], [1.0, 2.0], controllers, fallback, shield, poses)
        data = builder.encode(views, (3, 5))
        # the hand-written CDR has the layout rclpy itself writes: rclpy reads it and
        # writes it back as long (rclpy leaves its alignment padding unset, so the padding
        # bytes differ); the bag tests read the same bytes with rosbags' own CDR reader
        message = deserialize_message(data, MarkerArray)
        assert len(serialize_message(message)) == len(data)
        return message.markers

    first = array(["idm", "idm"], [False, False])
    assert first[0].action == Marker.DELETEALL and first[0].pose.orientation.w == 1.0
    cubes = [m for m in first if m.ns == VEHICLE_NAMESPACE]
    assert [(m.id, m.type, m.text) for m in cubes] == [
        (0, Marker.CUBE, "idm"),
        (1, Marker.CUBE, "idm"),
    ]
    assert all(m.header.frame_id == "map" and m.header.stamp.sec == 3 for m in first)
    assert all(m.header.stamp.nanosec == 5 for m in first)
    assert (cubes[1].pose.position.x, cubes[1].scale.x, cubes[1].scale.y) == (7.5, 5.0, 2.0)
    expected = Marker(ns=VEHICLE_NAMESPACE, id=1, type=Marker.CUBE, text="idm")  # rclpy's own
    expected.header.frame_id, expected.header.stamp.sec, expected.header.stamp.nanosec = (
        "map",
        3,
        5,
    )
    expected.pose.position.x, expected.pose.position.y, expected.pose.position.z = 7.5, 0, 0.75
    q = yaw_quaternion(0.0)
    expected.pose.orientation.z, expected.pose.orientation.w = q[2], q[3]
    expected.scale.x, expected.scale.y, expected.scale.z = 5.0, 2.0, 1.5
    r, g, b, a = (
        float(struct.unpack("<f", struct.pack("<f", c))[0]) for c in DRIVER_COLOURS["idm"]
    )
    expected.color.r, expected.color.g, expected.color.b, expected.color.a = r, g, b, a
    assert cubes[1] == expected  # every field, defaults (lifetime, mesh, texture) included
    labels = [m.text for m in first if m.type == Marker.TEXT_VIEW_FACING]
    assert labels == ["x 1.0 m/s", "y 2.0 m/s"]
    assert not [m for m in first if m.ns == FLAG_NAMESPACE]
    second = array(["bcm", "sumo"], [False, True], (True, False))
    cubes = {m.id: m for m in second if m.ns == VEHICLE_NAMESPACE}
    colour = cubes[0].color
    assert (colour.r, colour.g, colour.b, colour.a) == pytest.approx(DRIVER_COLOURS["bcm"])
    flags = [m for m in second if m.ns == FLAG_NAMESPACE]
    assert [(m.id, m.type, m.text) for m in flags] == [
        (0, Marker.SPHERE, SHIELD),
        (1, Marker.SPHERE, FALLBACK),
    ]
    assert flags[1].color.r == pytest.approx(FLAG_COLOURS[FALLBACK][0])
    assert array(["idm", "idm"], [False, False]) == first  # flags lifted, ids kept
    from builtin_interfaces.msg import Time

    road = road_markers([LaneShape("e_0", ((0.0, 0.0), (5.0, 1.0)), 3.2)], Time()).markers
    assert [(m.type, m.scale.x, [(p.x, p.y) for p in m.points]) for m in road] == [
        (Marker.LINE_STRIP, 3.2, [(0.0, 0.0), (5.0, 1.0)])
    ]


def test_the_viewer_layouts_in_the_repo_are_what_the_script_writes():
    """docs/viz/foxglove_layout.json and docs/viz/traffic.rviz name the topics as the code
    spells them (scripts/viewer_layouts.py --check fails when they drift)."""
    import json

    from in_process import call_main

    checked = call_main("viewer_layouts", "--check")
    assert checked.returncode == 0, checked.stderr
    layout = json.loads((ROOT / "docs/viz/foxglove_layout.json").read_text())
    text = json.dumps(layout)
    for topic in ("/traffic/road", "/traffic/markers", "/recorder/figures", "/traffic/snapshot"):
        assert topic in text
    assert "/traffic/road" in (ROOT / "docs/viz/traffic.rviz").read_text()


def test_snapshots_become_json_without_nan():
    from dataclasses import dataclass

    from cf_recorder.foxglove_scene import plain

    @dataclass
    class Inner:
        value: float

    assert plain([Inner(math.nan), (1.0, math.inf)]) == [{"value": None}, [1.0, None]]


# --------------------------------------------------------------- the graph
def sumo_poses(experiment, monkeypatch) -> dict[int, dict[str, VehiclePose]]:
    """Every step's poses as SUMO reported them in an in-process run of ``experiment``."""
    from cf_harness.experiment import run_direct
    from sumo_bridge.world import World

    seen: dict[int, dict[str, VehiclePose]] = {}
    step = World.step

    def observed(world, *args, **kwargs):
        seen[world.step_index] = world.poses()
        return step(world, *args, **kwargs)

    monkeypatch.setattr(World, "step", observed)
    run_direct(experiment)
    monkeypatch.undo()
    return seen


def front_and_heading(cube) -> tuple[float, float, float]:
    """The front bumper (x, y) and the yaw of a vehicle box marker."""
    q = cube.pose.orientation
    yaw = 2.0 * math.atan2(q.z, q.w)
    half = cube.scale.x / 2.0
    return (
        cube.pose.position.x + half * math.cos(yaw),
        cube.pose.position.y + half * math.sin(yaw),
        yaw,
    )


def bagged_scene(bag: Path) -> tuple[list, dict[int, list], dict[int, object]]:
    """(road arrays, markers per step, snapshot per step) of a bag."""
    from test_graph import read_bag

    topics = read_bag(bag)
    markers = {}
    for array in topics["/traffic/markers"]:
        stamp = array.markers[0].header.stamp
        markers[round((stamp.sec + stamp.nanosec * 1e-9) / 0.1)] = array.markers
    snapshots = {s.step: s for s in topics["/traffic/snapshot"]}
    return topics["/traffic/road"], markers, snapshots


@pytest.mark.graph
@pytest.mark.parametrize(
    "scenario, settings, period",
    [
        ("platoon", {"steps": 150, "num_controlled": 3, "leader_profile": "sine"}, 1),
        ("ring_ramps", {"steps": 200}, 4),
    ],
)
def test_bagged_markers_put_every_vehicle_where_sumo_has_it(
    scenario, settings, period, tmp_path, monkeypatch
):
    from cf_bridge.markers import VEHICLE_NAMESPACE
    from cf_common.graph_runner import GraphOptions, run_graph
    from cf_harness.experiment import make_experiment
    from test_graph import PATIENT_S

    experiment = make_experiment(scenario, "idm", settings)
    bag = tmp_path / "bag"
    summary = run_graph(
        experiment,
        {},
        GraphOptions(bag=str(bag), command_timeout_s=PATIENT_S, marker_period_steps=period),
    )
    assert summary["fallback_steps"] == 0, summary.get(
        "fallback_events"
    )  # else the in-process run is not this run
    sumo = sumo_poses(experiment, monkeypatch)
    road, markers, snapshots = bagged_scene(bag)
    assert len(road) == 1
    assert sorted(markers) == list(range(0, settings["steps"], period))
    checked = 0
    for step, array in markers.items():
        cubes = [m for m in array if m.ns == VEHICLE_NAMESPACE]
        vehicles = [v.vehicle_id for v in snapshots[step].vehicles]
        assert len(cubes) == len(vehicles) == len(sumo[step]), step  # the vehicles on the road
        for cube, vehicle_id in zip(cubes, vehicles, strict=True):
            pose = sumo[step][vehicle_id]
            x, y, yaw = front_and_heading(cube)
            assert (x, y) == pytest.approx((pose.x_m, pose.y_m), abs=1e-6), (step, vehicle_id)
            assert math.cos(yaw - yaw_of(pose.angle_deg)) == pytest.approx(1.0, abs=1e-9)
            assert (cube.scale.x, cube.scale.y) == (pose.length_m, pose.width_m)
            checked += 1
    assert checked > 3 * len(markers)


@pytest.mark.graph
def test_box_colours_follow_a_runtime_swap_on_its_step(tmp_path):
    from cf_bridge.markers import VEHICLE_NAMESPACE
    from cf_common.graph_runner import GraphOptions, run_graph
    from cf_harness.experiment import make_experiment
    from test_graph import PATIENT_S

    experiment = make_experiment("platoon", "idm", {"steps": 60, "num_controlled": 2})
    bag = tmp_path / "bag"
    run_graph(
        experiment,
        {},
        GraphOptions(swaps=["3:av_1=bcm"], bag=str(bag), command_timeout_s=PATIENT_S),
    )
    _, markers, snapshots = bagged_scene(bag)
    for step, array in markers.items():
        index = [v.vehicle_id for v in snapshots[step].vehicles].index("av_1")
        cube = [m for m in array if m.ns == VEHICLE_NAMESPACE][index]
        driver = "bcm" if step >= 30 else "idm"
        assert snapshots[step].controller[index] == cube.text == driver, step
        colour = (cube.color.r, cube.color.g, cube.color.b, cube.color.a)
        assert colour == pytest.approx(DRIVER_COLOURS[driver]), step
    # the offline view of the same bag (scripts/plot_scene.py), and its refusals
    from in_process import call_main

    png = tmp_path / "scene.png"
    drawn = call_main("plot_scene", str(bag), "--step", "40", "--around", "av_1", "--out", str(png))
    assert drawn.returncode == 0 and png.stat().st_size > 10_000, drawn.stderr
    for argv, said in (
        (["--step", "4000"], "no markers of step 4000"),
        (["--around", "nobody"], "no vehicle nobody at step 0"),
    ):
        refused = call_main("plot_scene", str(bag), *argv, "--out", str(png))
        assert refused.returncode == 2 and said in refused.stderr, refused.stderr
        assert len(refused.stderr.strip().splitlines()) == 1


@pytest.mark.graph
def test_no_markers_without_a_bag_unless_asked(tmp_path):
    """Markers off: the bridge creates no marker publisher (nothing is read or published)."""
    from cf_common.graph_runner import GraphOptions, params_document
    from cf_harness.experiment import make_experiment

    experiment = make_experiment("platoon", "idm", {"steps": 10})
    shared = lambda options: params_document(experiment, {}, options)["/**"]["ros__parameters"]  # noqa: E731
    assert "markers" not in shared(GraphOptions())
    assert shared(GraphOptions(bag="b"))["markers"] is True
    assert "markers" not in shared(GraphOptions(bag="b", markers=False))
    assert shared(GraphOptions(markers=True, marker_period_steps=5))["marker_period_steps"] == 5


@contextlib.contextmanager
def beside_a_run(name: str, *options: str):
    """A node ``name`` of this test beside ``scripts/run.py`` (a platoon of idm in real time,
    on this test's domain), yielded once the run's bridge is up and stepping; the run must
    then end with status 0."""
    import rclpy

    from cf_common.qos import SNAPSHOT_TOPIC

    domain = os.environ["ROS_DOMAIN_ID"]
    command = [sys.executable, "scripts/run.py", "--controller", "idm", "-p", "scenario:=platoon"]
    command += ["--real-time-factor", "1", "--domain-id", domain, "--quiet", *options]
    run = subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(domain))
    try:
        node = rclpy.create_node(name, context=context)
        deadline = time.monotonic() + 60
        while node.count_publishers(SNAPSHOT_TOPIC) == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.0)  # the bridge is stepping: everything it publishes once has gone out
        yield node
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        output, _ = run.communicate(timeout=120)
    assert run.returncode == 0, output[-2000:]


@pytest.mark.graph
def test_the_road_is_published_once_and_a_late_subscriber_gets_it(tmp_path):
    """A viewer that subscribes while the run is under way still gets the road (transient
    local): the same lanes as SUMO's network and as the bag's one road message."""
    import rclpy.executors
    from visualization_msgs.msg import MarkerArray

    from cf_common.qos import ROAD_QOS, ROAD_TOPIC
    from cf_harness.experiment import make_experiment
    from sumo_bridge.world import World

    bag = tmp_path / "bag"
    received: list = []
    with beside_a_run("late_viewer", "--steps", "100", "--bag", str(bag)) as node:
        node.create_subscription(MarkerArray, ROAD_TOPIC, received.append, ROAD_QOS)
        executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
    assert len(received) == 1
    road, _, _ = bagged_scene(bag)
    assert len(road) == 1
    built = make_experiment("platoon", "idm", {}).build()
    world = World(built)
    world.reset()
    lanes = world.lane_shapes()
    world.close()
    assert [m.text for m in received[0].markers] == [lane.lane_id for lane in lanes]
    for marker, lane in zip(received[0].markers, lanes, strict=True):
        assert [(p.x, p.y) for p in marker.points] == list(lane.points)
    assert [(m.text, len(m.points)) for m in road[0].markers] == [
        (lane.lane_id, len(lane.points)) for lane in lanes
    ]


# ----------------------------------------------------------------- Foxglove
def free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def protobuf_class(channel: dict):
    """The message class of an advertised protobuf channel, from its own schema."""
    import base64

    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


@pytest.mark.graph
def test_foxglove_clients_get_the_scene_with_sumos_positions(monkeypatch):
    """run.py --foxglove: a WebSocket client reads the advertised channels, subscribes to the
    vehicles and decodes a SceneUpdate whose boxes stand where SUMO has the vehicles."""
    import json

    import websocket

    from cf_harness.experiment import make_experiment
    from test_graph import PATIENT_S

    steps, port = 2500, free_port()
    settings = {"scenario": "platoon", "num_controlled": "3", "leader_profile": "sine"}
    command = [sys.executable, "scripts/run.py", "--controller", "idm", "--quiet"]
    for name, value in settings.items():
        command += ["-p", f"{name}:={value}"]
    command += ["--steps", str(steps), "--foxglove", str(port)]
    command += ["--command-timeout", str(PATIENT_S), "--domain-id", os.environ["ROS_DOMAIN_ID"]]
    run = subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                client = websocket.create_connection(
                    f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], timeout=30
                )
                break
            except OSError:
                assert time.monotonic() < deadline and run.poll() is None, "no server"
                time.sleep(0.2)
        channels: dict[str, dict] = {}
        wanted = {"/traffic/markers", "/traffic/road", "/recorder/figures", "/traffic/snapshot"}
        while not wanted <= set(channels):
            message = json.loads(client.recv())
            if message["op"] == "advertise":
                channels.update({c["topic"]: c for c in message["channels"]})
        markers = channels["/traffic/markers"]
        assert (markers["encoding"], markers["schemaName"]) == ("protobuf", "foxglove.SceneUpdate")
        assert channels["/traffic/road"]["schemaName"] == "foxglove.SceneUpdate"
        assert channels["/recorder/figures"]["encoding"] == "json"
        assert channels["/traffic/snapshot"]["encoding"] == "json"
        client.send(
            json.dumps(
                {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": markers["id"]}]}
            )
        )
        while True:
            frame = client.recv()
            if isinstance(frame, bytes) and frame[0] == 1:
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                if subscription == 7:
                    break
        client.close()
        scene = protobuf_class(markers).FromString(frame[13:])
        output, _ = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 0, output[-2000:]
    step = round(log_time * 1e-9 / 0.1)
    assert 0 <= step < steps
    experiment = make_experiment(
        "platoon", "idm", {"steps": steps, "num_controlled": 3, "leader_profile": "sine"}
    )
    sumo = sumo_poses(experiment, monkeypatch)[step]
    boxes = [e for e in scene.entities if e.id.startswith("vehicles/")]
    assert len(boxes) == len(sumo) and [len(d.id) for d in scene.deletions] == [0]
    labels = {e.id.split("/")[1]: e.texts[0].text.split()[0] for e in scene.entities if e.texts}
    for entity in boxes:
        cube = entity.cubes[0]
        yaw = 2.0 * math.atan2(cube.pose.orientation.z, cube.pose.orientation.w)
        pose = sumo[labels[entity.id.split("/")[1]]]
        front = (
            cube.pose.position.x + cube.size.x / 2 * math.cos(yaw),
            cube.pose.position.y + cube.size.x / 2 * math.sin(yaw),
        )
        assert front == pytest.approx((pose.x_m, pose.y_m), abs=1e-6)
        assert entity.frame_id == "map"


@pytest.mark.graph
def test_a_scene_server_on_a_port_in_use_says_so_in_one_line():
    import socket

    from cf_common.graph_runner import executable

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run(
            [executable("cf_recorder", "scene_server"), "--ros-args", "-p", f"port:={port}"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert done.returncode == 2, done.stdout + done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"127.0.0.1:{port}" in lines[0], done.stderr


@pytest.mark.graph
def test_without_markers_the_bridge_has_no_marker_publisher():
    """Markers off (no bag, no --markers): the running bridge publishes its snapshot but
    creates no road or marker publisher, so nothing of the scene is read or sent."""
    from cf_common.qos import MARKERS_TOPIC, ROAD_TOPIC, SNAPSHOT_TOPIC

    with beside_a_run("marker_counter", "--steps", "60") as node:
        counts = [node.count_publishers(t) for t in (SNAPSHOT_TOPIC, ROAD_TOPIC, MARKERS_TOPIC)]
    assert counts == [1, 0, 0]
