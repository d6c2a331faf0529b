"""The ROS graph in separate processes over DDS on small scenarios."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from cf_common.graph_runner import (
    GraphOptions,
    executable,
    params_document,
    run_graph,
    stop_process,
)
from cf_harness.experiment import make_experiment, run_direct
from child_process import exit_codes_after_sigint

# Lockstep's wait for each step's commands in every test that expects none to be missed (s).
# A controller answers within milliseconds of a state; a loaded machine may stretch that,
# never to this. The bridge only waits this long for an answer that does not come, so it
# costs nothing here, and no count in these tests depends on how busy the machine is.
PATIENT_S = 60.0

FIGURE_KEYS = (
    "controlled",
    "vehicles",
    "string_stability",
    "collisions",
    "fallback_steps",
    "clipped_commands",
    "rejected_commands",
    "params",
    "steps",
    "seed",
    "dt",
    "scenario",
    "controller",
)


def assert_same_figures(ros, direct):
    assert ros["mode"] == "ros" and direct["mode"] == "direct"
    for key in FIGURE_KEYS:
        if key in direct:
            assert ros[key] == direct[key], key


@pytest.mark.parametrize(
    "scenario, controller, values, container",
    [
        ("platoon", "av_0=bcm,av_1=gipps,av_2=idm", {"steps": 300, "num_controlled": 3}, False),
        ("ring_ramps", "cfm", {"steps": 300}, True),
        (
            "platoon",
            "gipps",
            {
                "steps": 300,
                "num_controlled": 3,
                "safety_shield": True,
                "leader_profile": "brake",
                "leader_brake_time": 5.0,
                "leader_brake_decel": 6.0,
            },
            False,
        ),
    ],
)
def test_ros_summary_equals_direct_summary(scenario, controller, values, container):
    from cf_harness.run_options import parse_controller_assignment

    experiment = make_experiment(scenario, parse_controller_assignment(controller), values)
    ros = run_graph(experiment, {}, GraphOptions(container=container, command_timeout_s=PATIENT_S))
    direct = run_direct(experiment)
    assert ros["steps_recorded"] == values["steps"]
    assert_same_figures(ros, direct)
    assert ros["shield_interventions"] == direct["shield_interventions"]
    if values.get("safety_shield"):
        assert direct["shield_interventions"] > 0


def read_bag(path):
    from rosbags.rosbag2 import Reader

    from cf_harness.reporting.bags import typestore_with_cf_msgs

    store = typestore_with_cf_msgs()
    out = {}
    with Reader(path) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype)
            )
    return out


def test_swap_at_changes_model_at_the_right_step_and_bag_holds_every_step(tmp_path):
    experiment = make_experiment("platoon", "idm", {"steps": 300, "num_controlled": 2})
    bag = tmp_path / "bag"
    summary = run_graph(
        experiment,
        {},
        GraphOptions(swaps=["15:av_1=bcm"], bag=str(bag), command_timeout_s=PATIENT_S),
    )
    assert {"step": 150, "vehicle": "av_1", "controller": "bcm"} in summary["controller_timeline"]
    assert (bag / "metadata.yaml").exists() and list(bag.glob("*.mcap"))
    topics = read_bag(bag)
    snapshots = topics["/traffic/snapshot"]
    assert [s.step for s in snapshots] == list(range(300))
    assert {v.vehicle_id for v in snapshots[10].vehicles} == {"leader", "av_0", "av_1", "tail"}
    # one clock, the simulation's: every message is logged at the sim time it carries, the
    # bag's /clock holds each step's time, and metadata.yaml spans the episode
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["starting_time"]["nanoseconds_since_epoch"] == 0
    assert metadata["duration"]["nanoseconds"] == 299 * 100_000_000
    from rosbags.rosbag2 import Reader

    from cf_harness.reporting.bags import typestore_with_cf_msgs

    store = typestore_with_cf_msgs()
    with Reader(bag) as reader:
        for connection, logged_ns, raw in reader.messages():
            message = store.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == "/clock":
                stamp = message.clock
            elif connection.msgtype == "visualization_msgs/msg/MarkerArray":
                stamp = message.markers[0].header.stamp  # the road's: sim time 0
            else:
                stamp = message.stamp
            assert logged_ns == stamp.sec * 1_000_000_000 + stamp.nanosec, connection.topic
    clocks = [c.clock.sec * 10 + c.clock.nanosec // 100_000_000 for c in topics["/clock"]]
    assert clocks == list(range(300))
    markers = ("/traffic/road", "/traffic/markers")  # on with a bag; no episode in them
    assert all(len(topics[name]) for name in markers)
    episodes = {
        m.episode_id for name in topics if name not in ("/clock", *markers) for m in topics[name]
    }
    assert episodes == {summary["episode_id"]}
    states = {m.step: m for m in topics["/vehicles/av_1/state"]}
    commands = topics["/vehicles/av_1/cmd_accel"]
    assert [c.controller for c in commands if c.step < 150] == ["idm"] * 150
    after = [c for c in commands if c.step >= 150]
    assert len(after) == 150 and all(c.controller == "bcm" for c in after)
    # BCM (the paper's eq. 10, default gains k_d = 0.2, k_v = 0.8), written out from av_1's
    # state: a = k_d (s_lead - s_follow) + k_v ((v_lead - v) - (v - v_follow)), capped by
    # k_v (v_limit - v); av_1 has av_0 ahead and the IDM tail behind it
    for command in after[:20]:
        state = states[command.step]
        assert state.has_leader and state.has_follower
        eq_10 = 0.2 * (state.leader_gap - state.follower_gap) + 0.8 * (
            (state.leader_speed - state.speed) - (state.speed - state.follower_speed)
        )
        expected = min(eq_10, 0.8 * (state.speed_limit - state.speed))
        assert command.accel == pytest.approx(expected, abs=1e-12)


def idm_by_hand(s, time_headway, max_accel=3.0, comfortable_decel=2.0, min_gap=2.0, delta=4.0):
    """IDM (the paper's eqs. 8-9; the defaults are the controlled vehicles' SUMO type) from
    a VehicleState message: a (1 - (v/v0)^delta - (s*/s)^2),
    s* = s0 + max(0, v T + v (v - v_lead) / (2 sqrt(a b)))."""
    v, approach = s.speed, s.speed - s.leader_speed
    s_star = min_gap + max(
        0.0, v * time_headway + v * approach / (2.0 * math.sqrt(max_accel * comfortable_decel))
    )
    return max_accel * (1.0 - (v / s.speed_limit) ** delta - (s_star / s.leader_gap) ** 2)


def gipps_by_hand(
    s, dt=0.1, max_accel=3.0, decel=3.0, leader_decel=3.0, reaction_time=1.0, min_gap=2.0
):
    """Gipps (the paper's eq. 7, default parameters) from a VehicleState message:
    (min(v + a dt, v0, v_safe) - v) / dt, v_safe = -b tau + sqrt(b^2 tau^2
    + b (2 (s - s0) - v tau + v_lead^2 / b^))."""
    b, tau, v = decel, reaction_time, s.speed
    v_safe = -b * tau + math.sqrt(
        b * b * tau * tau
        + b * (2.0 * (s.leader_gap - min_gap) - v * tau + s.leader_speed**2 / leader_decel)
    )
    return (min(v + max_accel * dt, s.speed_limit, v_safe) - v) / dt


def start(command, log):
    return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)


def start_recorder(common, log, *params):
    """A recorder node process (``common``: its ``--ros-args ...``; ``params``: more
    ``NAME:=VALUE`` settings, e.g. its summary and bag paths)."""
    settings = [part for value in params for part in ("-p", value)]
    return start([executable("cf_recorder", "recorder_node"), *common, *settings], log)


def start_controller(common, vehicle_id, log, *params):
    """A controller node process for ``vehicle_id`` (``common``: its ``--ros-args ...``;
    ``params``: more ``NAME:=VALUE`` settings), named as the graph runner names it."""
    settings = [part for value in (f"vehicle_id:={vehicle_id}", *params) for part in ("-p", value)]
    return start(
        [
            executable("cf_controller", "controller_node"),
            *common,
            "-r",
            f"__node:=controller_{vehicle_id}",
            *settings,
        ],
        log,
    )


def stop_all(processes, grace_s=10.0):
    """SIGINT every process still running; SIGKILL what does not exit in time."""
    for process in processes:
        stop_process(process, grace_s)


def wait_for_message(topic, kind, done, timeout_s=120.0):
    """Block until ``done(message)`` holds for a message on ``topic`` (a probe node in a
    private context); returns that message."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    seen = []
    try:
        probe = rclpy.create_node("topic_probe", context=context)
        probe.create_subscription(kind, topic, seen.append, 10)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        deadline = time.monotonic() + timeout_s
        while not (seen and done(seen[-1])) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        probe.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert seen and done(seen[-1]), f"no matching message on {topic} in {timeout_s} s"
    return seen[-1]


def wait_for_sim_time(time_s, timeout_s=120.0):
    """Block until /clock reaches ``time_s``."""
    from rosgraph_msgs.msg import Clock

    wait_for_message("/clock", Clock, lambda m: m.clock.sec >= time_s, timeout_s)


def vehicle_index(message, vehicle_id):
    return [v.vehicle_id for v in message.vehicles].index(vehicle_id)


def test_killed_controller_falls_back_and_a_restarted_one_reattaches(tmp_path):
    from rosgraph_msgs.msg import Clock

    from cf_common.qos import SNAPSHOT_TOPIC
    from cf_msgs.msg import AccelCommand, TrafficSnapshot

    experiment = make_experiment(
        "platoon", "idm", {"steps": 20000, "num_controlled": 2, "road_length": 60000.0}
    )
    # a silent controller costs this much per step until DDS sees it is gone; a live one
    # answers in milliseconds, so no live answer can miss it however loaded the machine
    options = GraphOptions(command_timeout_s=5.0)
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(params_document(experiment, {}, options)))
    common = ["--ros-args", "--params-file", str(params)]
    summary_path = tmp_path / "summary.json"
    bag = tmp_path / "bag"
    log = open(tmp_path / "graph.log", "w")
    processes = [start_recorder(common, log, f"summary_path:={summary_path}", f"bag_path:={bag}")]

    controllers = {v: start_controller(common, v, log) for v in ("av_0", "av_1")}
    processes += controllers.values()
    try:
        bridge = start([executable("cf_bridge", "bridge_node"), *common], log)
        processes.append(bridge)
        wait_for_sim_time(5.0, 120.0)  # kill mid-run: every step before 50 is done
        controllers["av_1"].send_signal(signal.SIGKILL)
        controllers["av_1"].wait(timeout=10)
        # SUMO drives av_1 meanwhile: a snapshot shows it before the controller restarts
        wait_for_message(
            SNAPSHOT_TOPIC, TrafficSnapshot, lambda m: m.fallback[vehicle_index(m, "av_1")], 120.0
        )
        processes.append(start_controller(common, "av_1", log))
        # the new controller starts, attaches and drives: then 20 simulated seconds more
        wait_for_message("/vehicles/av_1/cmd_accel", AccelCommand, lambda m: True, 120.0)
        now = wait_for_message("/clock", Clock, lambda m: True).clock.sec
        wait_for_sim_time(now + 20.0, 120.0)
        assert bridge.poll() is None
    finally:
        stop_all([bridge, *processes[1:], processes[0]])  # the bridge first, the recorder last
    summary = json.loads(summary_path.read_text())
    assert summary["collisions"] == 0
    snapshots = read_bag(bag)["/traffic/snapshot"]
    assert [s.step for s in snapshots] == list(range(len(snapshots)))
    assert summary["fallback_steps"] == sum(sum(s.fallback) for s in snapshots)
    assert not any(s.fallback[vehicle_index(s, "av_0")] for s in snapshots)  # never late
    fallback = [s.step for s in snapshots if s.fallback[vehicle_index(s, "av_1")]]
    # one outage, from the kill (after step 50 began) until the restarted controller's
    # first command, and none after it: no live answer ever missed the 5 s
    assert fallback and fallback[0] >= 50
    assert fallback == list(range(fallback[0], fallback[-1] + 1))
    after = snapshots[fallback[-1] + 1 :]
    assert len(after) >= 200  # the 20 simulated seconds
    assert all(s.controller[vehicle_index(s, "av_1")] == "idm" for s in after)
    # (the bridge warns only if it waited: once DDS has seen the publisher die it does not)


@pytest.mark.parametrize(
    "package, name, extra",
    [
        (
            "cf_controller",
            "controller_node",
            ["-p", "vehicle_id:=av_0", "-r", "__node:=controller_av_0"],
        ),
        ("cf_controller", "controller_container", ["-p", "vehicle_ids:=['av_0','av_1']"]),
        ("cf_recorder", "recorder_node", ["-p", "scenario:=platoon"]),
        ("cf_bridge", "bridge_node", ["-p", "scenario:=platoon", "-p", "attach_timeout_s:=30.0"]),
    ],
)
def test_each_executable_starts_and_answers(package, name, extra, tmp_path):
    import rclpy

    path = executable(package, name)
    assert Path(path).parent.name == package
    log_path = tmp_path / f"{name}.log"
    # a file, not a pipe nobody reads: a full pipe would block the node's logging. SIGINT is
    # inherited as ignored, as by a background job of a non-interactive shell (nohup ... &):
    # the node must still stop on SIGINT.
    process = subprocess.Popen(
        [path, "--ros-args", *extra],
        stdout=log_path.open("w"),
        stderr=subprocess.STDOUT,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        probe = rclpy.create_node("probe", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(probe)
        expected = {
            "controller_node": "controller_av_0",
            "controller_container": "controller_av_1",
            "recorder_node": "recorder",
            "bridge_node": "sumo_bridge",
        }[name]
        deadline = time.monotonic() + 120  # a start-up on a loaded machine
        names = []
        while expected not in names and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            names = probe.get_node_names()
        assert expected in names
        probe.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        codes = exit_codes_after_sigint([process])
    assert codes == [0], f"{name}: {codes}; log: {log_path.read_text()[-2000:]}"


def test_node_configuration_error_is_one_line_exit_2():
    result = subprocess.run(
        [executable("cf_bridge", "bridge_node"), "--ros-args", "-p", "scenario:=highway"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2
    assert "unknown scenario 'highway'" in result.stderr


@pytest.mark.slow
def test_swap_script_changes_a_running_graph(tmp_path):
    summary_path = tmp_path / "summary.json"
    run = subprocess.Popen(
        [
            sys.executable,
            "scripts/run.py",
            "--scenario",
            "platoon",
            "--controller",
            "idm",
            "-p",
            "num_controlled:=2",
            "--steps",
            "3000",
            "-p",
            "road_length:=20000.0",
            "--real-time-factor",
            "10",
            "--summary",
            str(summary_path),
            "--container",
            "--domain-id",
            os.environ["ROS_DOMAIN_ID"],
        ],
        cwd=Path(__file__).resolve().parent.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        wait_for_sim_time(10.0)
        # 290 simulated s (29 wall s at 10x) are left for the two swap.py calls below, each
        # a few seconds (an interpreter, discovery and one service call per controller)
        rejected = subprocess.run(
            [sys.executable, "scripts/swap.py", "--all", "--model", "pid", "--timeout", "30"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert rejected.returncode == 1 and "unknown model 'pid'" in rejected.stderr
        swapped = subprocess.run(
            [sys.executable, "scripts/swap.py", "--all", "--model", "bcm", "--timeout", "30"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert swapped.returncode == 0, swapped.stdout + swapped.stderr
        assert "controller_av_0: set model" in swapped.stdout
        output, _ = run.communicate(timeout=240)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)  # run.py and every node it started
            run.wait()
    assert run.returncode == 0, output
    timeline = json.loads(summary_path.read_text())["controller_timeline"]
    # Realtime mode does not wait for commands, so the first step(s) may be SUMO-driven
    # (fallback steps are not in the timeline): compare each vehicle's sequence of models.
    sequences = {
        v: [e["controller"] for e in timeline if e["vehicle"] == v] for v in ("av_0", "av_1")
    }
    assert sequences == {"av_0": ["idm", "bcm"], "av_1": ["idm", "bcm"]}, timeline
    assert all(e["step"] > 100 for e in timeline if e["controller"] == "bcm")


@pytest.fixture(scope="module")
def tiny_policies(tmp_path_factory):
    """A DL and a CL policy trained for a few steps on a 3-vehicle platoon."""
    from cf_harness.training.trainer import TrainConfig, Trainer
    from policies.learning.learner_config import LearnerConfig

    folder = tmp_path_factory.mktemp("policies")
    paths = {}
    for agent in ("bcm_dlrl", "bcm_clrl"):
        config = TrainConfig(
            agent=agent,
            algo="td3",
            scenario="platoon",
            episodes=1,
            steps=100,
            seed=1,
            out=str(folder / agent),
            warmup_steps=20,
            batch_size=16,
            eval_every=0,
            save_every=0,
            learner=LearnerConfig(hidden=(16, 16)),
            scenario_values={"num_controlled": 3},
        )
        trainer = Trainer(config)
        trainer.train()
        paths[agent] = folder / f"{agent}.pt"
        trainer.save_policy(paths[agent], {}, "test")
    return paths


@pytest.mark.parametrize("agent", ["bcm_dlrl", "bcm_clrl"])
def test_learned_controllers_through_the_graph_equal_direct(tiny_policies, agent):
    values = {"steps": 200, "num_controlled": 3, f"{agent}.checkpoint": str(tiny_policies[agent])}
    experiment = make_experiment("platoon", agent, values)
    ros = run_graph(
        experiment,
        {agent: {"checkpoint": str(tiny_policies[agent])}},
        GraphOptions(command_timeout_s=PATIENT_S),
    )
    direct = run_direct(experiment)
    assert ros["fallback_steps"] == 0, ros.get("fallback_events")
    assert_same_figures(ros, direct)


def start_long_platoon(tmp_path, *recorder_params):
    """A 2-controller platoon long enough to interrupt: the recorder (with ``-p`` for each
    of ``recorder_params``) and the controllers started; returns them, the bridge's command
    (not started yet) and the log."""
    experiment = make_experiment(
        "platoon", "idm", {"steps": 20000, "num_controlled": 2, "road_length": 60000.0}
    )
    params = tmp_path / "params.yaml"
    params.write_text(
        yaml.safe_dump(params_document(experiment, {}, GraphOptions(command_timeout_s=PATIENT_S)))
    )
    common = ["--ros-args", "--params-file", str(params)]
    log = open(tmp_path / "graph.log", "w")
    recorder = start_recorder(common, log, *recorder_params)
    controllers = [start_controller(common, v, log) for v in ("av_0", "av_1")]
    return recorder, controllers, [executable("cf_bridge", "bridge_node"), *common], log


@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_recorder_closes_bag_and_summary(tmp_path, signal_number):
    summary_path, bag = tmp_path / "summary.json", tmp_path / "bag"
    recorder, controllers, bridge, log = start_long_platoon(
        tmp_path, f"summary_path:={summary_path}", f"bag_path:={bag}"
    )
    processes = [recorder, *controllers]
    try:
        from std_msgs.msg import String

        from cf_common.qos import FIGURES_TOPIC

        processes.append(start(bridge, log))
        # the recorder's own figures, not /clock: the recorder may be some steps behind
        # the bridge (a snapshot is published after the next step's states, and read later)
        wait_for_message(FIGURES_TOPIC, String, lambda m: json.loads(m.data)["step"] >= 50)
        recorder.send_signal(signal_number)
        assert recorder.wait(timeout=30) == 0
    finally:
        stop_all(processes)
    summary = json.loads(summary_path.read_text())
    recorded = summary["steps_recorded"]
    assert 51 <= recorded < 20000  # it had step 50 when it was interrupted
    assert summary["controlled"]["samples"] == 2 * recorded
    snapshots = read_bag(bag)["/traffic/snapshot"]
    assert [s.step for s in snapshots] == list(range(recorded))


def test_killed_recorder_leaves_a_bag_recoverable_up_to_its_last_chunk(tmp_path):
    from std_msgs.msg import String

    from cf_common.qos import FIGURES_TOPIC
    from cf_harness.reporting.bag_recovery import recover_bag

    bag = tmp_path / "bag"
    recorder, controllers, bridge, log = start_long_platoon(tmp_path, f"bag_path:={bag}")
    processes = [recorder, *controllers]
    try:
        processes.append(start(bridge, log))
        figures = wait_for_message(
            FIGURES_TOPIC, String, lambda m: json.loads(m.data)["step"] >= 3000, 120.0
        )
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=10)
        killed_at = json.loads(figures.data)["step"]
        # the graph goes on without its recorder
        wait_for_sim_time(killed_at * 0.1 + 5.0)
        assert processes[-1].poll() is None
    finally:
        stop_all(processes)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(FileNotFoundError):  # rosbags' Reader: no metadata.yaml
        read_bag(bag)
    content = recover_bag(bag, tmp_path / "recovered")
    assert content.complete_chunks >= 2
    topics = read_bag(tmp_path / "recovered")
    steps = [s.step for s in topics["/traffic/snapshot"]]
    assert 500 <= len(steps) < 20000  # (the recorder may record on after the probe's figure)
    assert steps == list(range(len(steps)))  # every step up to the last complete chunk
    for vehicle_id in ("av_0", "av_1"):
        commands = [c.step for c in topics[f"/vehicles/{vehicle_id}/cmd_accel"]]
        assert commands[: len(steps) - 50] == list(range(len(steps) - 50))


def test_lockstep_trajectories_equal_direct_to_1e9(tmp_path):
    from cf_harness.experiment import new_trajectory
    from cf_harness.reporting.bags import trajectory_from_bag

    experiment = make_experiment("ring_ramps", "bcm", {"steps": 300})
    bag = tmp_path / "bag"
    run_graph(experiment, {}, GraphOptions(bag=str(bag), command_timeout_s=PATIENT_S))
    trace = new_trajectory(experiment.build())
    run_direct(experiment, trajectory=trace)
    recorded = trajectory_from_bag(bag)
    assert recorded.vehicles == trace.vehicles and recorded.steps == trace.steps
    import numpy as np

    for field in ("position", "speed", "applied_accel"):
        assert np.nanmax(np.abs(recorded.array(field) - trace.array(field))) < 1e-9


@pytest.mark.slow
def test_centralized_policy_equals_direct_when_group_members_leave_the_network(tmp_path):
    """The shipped cfm_clrl (0.8 s) drives av_4 and av_9 off the end of a 6 km platoon road
    at step 656: each group's node learns it from the bridge's departure notice, not from a
    wall-clock wait, so the graph still equals the in-process run."""
    import numpy as np

    from cf_harness.experiment import new_trajectory
    from cf_harness.reporting.bags import trajectory_from_bag

    experiment = make_experiment(
        "platoon", "cfm_clrl", {"steps": 700, "target_headway": 0.8, "road_length": 6000.0}
    )
    bag = tmp_path / "bag"
    run_graph(
        experiment,
        {},
        GraphOptions(  # a wall-clock wait would outlast the bridge's
            bag=str(bag),
            controller_parameters={"member_timeout_s": 600.0},
            command_timeout_s=PATIENT_S,
        ),
    )
    trace = new_trajectory(experiment.build())
    run_direct(experiment, trajectory=trace)
    recorded = trajectory_from_bag(bag)
    positions = trace.array("position")
    left = [v for i, v in enumerate(trace.vehicles) if np.isnan(positions[-1, i])]
    assert {"av_4", "av_9"} <= set(left)  # the premise: a member of each group has left
    assert recorded.vehicles == trace.vehicles and recorded.steps == trace.steps
    for field in ("position", "applied_accel"):
        assert np.nanmax(np.abs(recorded.array(field) - trace.array(field))) < 1e-9
        assert np.array_equal(np.isnan(recorded.array(field)), np.isnan(trace.array(field)))


def test_realtime_mode_runs_at_the_wall_clock_rate(tmp_path):
    experiment = make_experiment("platoon", "idm", {"steps": 100, "num_controlled": 2})
    params = tmp_path / "params.yaml"
    document = params_document(experiment, {}, GraphOptions())
    stats_path = tmp_path / "bridge_stats.json"
    document["sumo_bridge"]["ros__parameters"].update(
        mode="realtime", real_time_factor=5.0, stats_path=str(stats_path)
    )
    params.write_text(yaml.safe_dump(document))
    common = ["--ros-args", "--params-file", str(params)]
    summary_path = tmp_path / "summary.json"
    log = open(tmp_path / "graph.log", "w")
    processes = [start_recorder(common, log, f"summary_path:={summary_path}")]
    processes += [start_controller(common, v, log) for v in ("av_0", "av_1")]
    try:
        bridge = start([executable("cf_bridge", "bridge_node"), *common], log)
        processes.append(bridge)
        assert bridge.wait(timeout=60) == 0
        processes[0].wait(timeout=30)
    finally:
        stop_all(processes)
    summary = json.loads(summary_path.read_text())
    assert summary["steps_recorded"] == 100 and summary["collisions"] == 0
    assert summary["fallback_steps"] < 100  # the controllers' commands were applied
    # Paced, never faster than the wall clock allows: the bridge's own step times (the
    # wait for each tick included) add up to at least 100 periods of 0.1 s / 5 = 20 ms.
    # Only this bound is load-proof (a busy machine can make steps later, never earlier),
    # so there is no upper one.
    stats = json.loads(stats_path.read_text())
    assert stats["steps"] == 100
    assert stats["step"]["mean_ms"] >= 20.0 * 0.9


@pytest.mark.parametrize(
    "headway, shielded", [(1.26, True), (0.8, True), (1.26, False), (0.8, False)]
)
def test_shield_through_the_graph_behind_a_leader_braking_at_the_physical_limit(headway, shielded):
    """Every model a node can run, one per vehicle, behind a leader braking at 9 m/s^2 (the
    simulated vehicles' physical limit) from 30 m/s: no collision with the shield, through
    the graph as in process; without it, at least one (the premise: in process only, as
    the graph equals it and every other graph test runs unshielded)."""
    from policies.models.rl import shipped_models

    models = ["idm", "gipps", "bcm", "cfm", *shipped_models(headway)]
    values = {
        "steps": 350,
        "num_controlled": len(models),
        "initial_speed": 30.0,
        "leader_profile": "brake",
        "leader_brake_time": 20.0,
        "leader_brake_decel": 9.0,
        "target_headway": headway,
        "safety_shield": shielded,
    }
    experiment = make_experiment("platoon", {f"av_{i}": m for i, m in enumerate(models)}, values)
    direct = run_direct(experiment)
    if not shielded:
        assert direct["collisions"] >= 1 and direct["shield_interventions"] == 0
        return
    assert direct["collisions"] == 0 and direct["shield_interventions"] > 0
    ros = run_graph(experiment, {}, GraphOptions(command_timeout_s=PATIENT_S))
    assert ros["fallback_steps"] == 0, ros.get("fallback_events")
    assert_same_figures(ros, direct)
    assert ros["shield_interventions"] == direct["shield_interventions"]
