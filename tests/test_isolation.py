"""Graph runs on one host are isolated; commands of another episode are never applied;
a graph's nodes never outlive it, and a node that dies is reported."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from cf_common.graph_runner import GraphOptions  # noqa: E402
from cf_harness.experiment import make_experiment, run_direct  # noqa: E402
from test_graph import PATIENT_S, assert_same_figures, read_bag, wait_for_sim_time  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RUNS = [("idm", 2), ("bcm", 3), ("gipps", 2)]


def run_py(*arguments: str, **popen) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "run.py"), "--quiet", *arguments],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )


def direct_summary(model: str, count: int, steps: int = 400) -> dict:
    return run_direct(
        make_experiment("ring_ramps", model, {"steps": steps, "num_controlled": count})
    )


def test_three_graphs_at_once_each_equal_their_own_direct_run(tmp_path):
    """Three scripts/run.py graphs at once: each gets a domain of its own, whatever
    ROS_DOMAIN_ID says (here the same for all three)."""
    env = dict(os.environ, ROS_DOMAIN_ID="0")  # what a user who set nothing has
    runs = []
    for index, (model, count) in enumerate(RUNS):
        arguments = [
            "--scenario",
            "ring_ramps",
            "--controller",
            model,
            "--steps",
            "400",
            "-p",
            f"num_controlled:={count}",
            "--command-timeout",
            str(PATIENT_S),
            "--summary",
            str(tmp_path / f"{index}.json"),
        ]
        runs.append(run_py(*arguments, env=env))
    outputs = [run.communicate(timeout=300) for run in runs]
    assert [run.returncode for run in runs] == [0, 0, 0], outputs
    domains = set()
    for index, (model, count) in enumerate(RUNS):
        ros = json.loads((tmp_path / f"{index}.json").read_text())
        assert_same_figures(ros, direct_summary(model, count))
        assert ros["fallback_steps"] == 0 and ros["late_commands"] == 0, ros.get("fallback_events")
        assert ros["node_failures"] == []
        domains.add(ros["ros_domain_id"])
    assert len(domains) == 3


def test_commands_of_another_episode_are_rejected_and_counted(tmp_path):
    """av_0's controller sends, before each real answer, the same command with another
    episode id, as a second graph's controller, a replayed bag or ``ros2 topic pub`` would:
    none is applied, each is counted."""
    from test_faults import run_with_fake_controller

    def answer(fake, step):
        fake.send(step, -3.0, episode_id=fake.episode_id ^ 1)  # same step, other episode
        fake.send(step, 0.01 * step)

    summary, bag = run_with_fake_controller(tmp_path, 200, PATIENT_S, answer)
    assert summary["foreign_commands"] == 200
    assert summary["rejected_commands"] == 0 and summary["fallback_steps"] == 0, summary.get(
        "fallback_events"
    )
    for snapshot in read_bag(bag)["/traffic/snapshot"]:
        index = [v.vehicle_id for v in snapshot.vehicles].index("av_0")
        assert snapshot.commanded_accel[index] == pytest.approx(0.01 * snapshot.step)
    recorded = read_bag(bag)["/vehicles/av_0/cmd_accel"]  # the foreign ones are not bagged
    assert [c.step for c in recorded] == list(range(200))
    assert summary["foreign_messages_not_recorded"] == 200


def children_of(pid: int) -> list[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        for child, its_parent in parents.items():
            if its_parent == parent:
                found.append(child)
                frontier.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_for_nodes(run: subprocess.Popen, count: int, timeout: float = 60.0) -> list[int]:
    deadline = time.monotonic() + timeout
    nodes: list[int] = []
    while len(nodes) < count and time.monotonic() < deadline:
        nodes = children_of(run.pid)
        time.sleep(0.2)
    assert len(nodes) >= count, nodes
    return nodes


def test_a_killed_run_py_takes_its_nodes_with_it():
    run = run_py(
        "--scenario",
        "platoon",
        "--controller",
        "idm",
        "-p",
        "num_controlled:=2",
        "-p",
        "road_length:=20000.0",
        "--steps",
        "3000",
        "--real-time-factor",
        "1",
    )
    nodes = wait_for_nodes(run, 4)  # recorder, two controllers, bridge
    run.send_signal(signal.SIGKILL)
    run.wait()
    deadline = time.monotonic() + 60
    while any(alive(pid) for pid in nodes) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [pid for pid in nodes if alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert left == []


@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGTERM])
def test_a_stopped_run_py_stops_every_node_it_started_before_it_exits(signal_number):
    run = run_py(
        "--scenario",
        "platoon",
        "--controller",
        "idm",
        "-p",
        "num_controlled:=2",
        "-p",
        "road_length:=20000.0",
        "--steps",
        "3000",
        "--real-time-factor",
        "1",
    )
    nodes = wait_for_nodes(run, 4)  # recorder, two controllers, bridge
    run.send_signal(signal_number)
    try:
        _, errors = run.communicate(timeout=120)
    finally:
        left = [pid for pid in nodes if alive(pid)]
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    assert run.returncode == 130, errors
    assert "run.py: interrupted; the graph was stopped" in errors
    assert left == []  # gone when run.py exited, not later through PR_SET_PDEATHSIG


@pytest.mark.slow
def test_a_controller_that_dies_is_reported_on_the_console_and_in_the_summary(tmp_path):
    summary = tmp_path / "summary.json"
    # on this test's domain, to see its /clock: the controller is killed while the episode
    # runs (after 5 simulated s; the 195 left take 19.5 wall s at 10x), not after a sleep
    run = run_py(
        "--scenario",
        "platoon",
        "--controller",
        "idm",
        "-p",
        "num_controlled:=2",
        "-p",
        "road_length:=20000.0",
        "--steps",
        "2000",
        "--real-time-factor",
        "10",
        "--summary",
        str(summary),
        "--domain-id",
        os.environ["ROS_DOMAIN_ID"],
    )
    try:
        nodes = wait_for_nodes(run, 4)
        victim = next(
            pid for pid in nodes if "controller_av_1" in Path(f"/proc/{pid}/cmdline").read_text()
        )
        wait_for_sim_time(5.0)
        os.kill(victim, signal.SIGKILL)
        _, errors = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, errors
    assert "graph: controller_av_1 exited with status -9 (SIGKILL) while the episode ran" in errors
    failures = json.loads(summary.read_text())["node_failures"]
    assert [(f["node"], f["exit_code"]) for f in failures] == [("controller_av_1", -9)]


def test_probes_started_first_neither_start_the_bridge_nor_count_as_its_controllers(tmp_path):
    """A ``ros2 topic echo`` of the snapshots and of the states and a ``ros2 topic pub`` on
    every command topic, all matched with the bridge before any real node exists: the bridge
    does not start on them (no state or snapshot reaches the probes), it waits for the
    recorder and the controllers, and then the recorder has every step and no step falls
    back."""
    import yaml
    from rclpy.executors import SingleThreadedExecutor

    from cf_common.graph_runner import executable, params_document
    from cf_common.qos import CONTROL_QOS, SNAPSHOT_QOS, SNAPSHOT_TOPIC
    from cf_msgs.msg import AccelCommand, TrafficSnapshot, VehicleState
    from test_graph import start, start_controller, start_recorder, stop_all

    vehicles = ("av_0", "av_1")
    experiment = make_experiment("platoon", "idm", {"steps": 40, "num_controlled": 2})
    params = tmp_path / "params.yaml"
    document = params_document(experiment, {}, GraphOptions(command_timeout_s=PATIENT_S))
    document["sumo_bridge"]["ros__parameters"]["attach_timeout_s"] = 300.0
    params.write_text(yaml.safe_dump(document))
    common = ["--ros-args", "--params-file", str(params)]
    context = rclpy.Context()
    rclpy.init(context=context)
    echo = rclpy.create_node("probe_echo", context=context)
    publisher_node = rclpy.create_node("probe_pub", context=context)
    snapshots = []
    subscriptions = [
        echo.create_subscription(TrafficSnapshot, SNAPSHOT_TOPIC, snapshots.append, SNAPSHOT_QOS)
    ]
    states = []  # a bridge that started publishes step 0's states at once
    subscriptions += [
        echo.create_subscription(VehicleState, f"/vehicles/{v}/state", states.append, CONTROL_QOS)
        for v in vehicles
    ]
    publishers = [
        publisher_node.create_publisher(AccelCommand, f"/vehicles/{v}/cmd_accel", CONTROL_QOS)
        for v in vehicles
    ]
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(echo)
    executor.add_node(publisher_node)
    log = open(tmp_path / "graph.log", "w")
    processes = [start([executable("cf_bridge", "bridge_node"), *common], log)]
    try:
        deadline = time.monotonic() + 120.0
        while any(s.get_publisher_count() == 0 for s in subscriptions) or any(
            p.get_subscription_count() == 0 for p in publishers
        ):
            assert time.monotonic() < deadline, "the bridge never matched the probes"
            executor.spin_once(timeout_sec=0.05)
        # the window in which a bridge that took the probes for its graph would start: this
        # is what makes the test fail without the rule; passing does not depend on its length
        window = time.monotonic() + 3.0
        while time.monotonic() < window:
            executor.spin_once(timeout_sec=0.05)
        assert states == [] and snapshots == [] and processes[0].poll() is None
        summary_path = tmp_path / "summary.json"
        processes.append(start_recorder(common, log, f"summary_path:={summary_path}"))
        processes += [start_controller(common, v, log) for v in vehicles]
        assert processes[0].wait(timeout=240) == 0
        assert processes[1].wait(timeout=60) == 0
    finally:
        stop_all(processes)
        executor.shutdown()
        rclpy.shutdown(context=context)
    summary = json.loads(summary_path.read_text())
    assert summary["steps_recorded"] == 40 and summary["fallback_steps"] == 0, summary.get(
        "fallback_events"
    )
    assert summary["late_commands"] == 0
