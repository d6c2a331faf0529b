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

from cf_common.graph_runner import GraphOptions, run_graph  # noqa: E402
from policies.experiment import make_experiment, run_direct  # noqa: E402
from test_graph import assert_same_figures  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RUNS = [("idm", 2), ("bcm", 3), ("gipps", 2)]


def run_py(*arguments: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / "run.py"), "--quiet",
                             *arguments], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **popen)


def direct_summary(model: str, count: int, steps: int = 400) -> dict:
    return run_direct(make_experiment("ring_ramps", model, {"steps": steps,
                                                            "num_controlled": count}))


@pytest.mark.parametrize("shared_domain", [False, True], ids=["default", "same-domain"])
def test_three_graphs_at_once_each_equal_their_own_direct_run(shared_domain, tmp_path):
    """Three scripts/run.py graphs at once. By default each gets a domain of its own, whatever
    ROS_DOMAIN_ID says; forced onto one domain, the episode ids still keep them apart."""
    env = dict(os.environ, ROS_DOMAIN_ID="0")   # what a user who set nothing has
    runs = []
    for index, (model, count) in enumerate(RUNS):
        arguments = ["--scenario", "ring_ramps", "--controller", model, "--steps", "400",
                     "-p", f"num_controlled:={count}",
                     "--summary", str(tmp_path / f"{index}.json")]
        if shared_domain:
            arguments += ["--domain-id", os.environ["ROS_DOMAIN_ID"]]
        runs.append(run_py(*arguments, env=env))
    outputs = [run.communicate(timeout=300) for run in runs]
    assert [run.returncode for run in runs] == [0, 0, 0], outputs
    domains = set()
    for index, (model, count) in enumerate(RUNS):
        ros = json.loads((tmp_path / f"{index}.json").read_text())
        assert_same_figures(ros, direct_summary(model, count))
        assert ros["fallback_steps"] == 0 and ros["late_commands"] == 0
        assert ros["node_failures"] == []
        domains.add(ros["ros_domain_id"])
    assert len(domains) == (1 if shared_domain else 3)


class ForeignPublisher:
    """A DDS peer that answers av_0's every state with a command of another episode, as a
    second graph's controller, a replayed bag or ``ros2 topic pub`` would."""

    def __init__(self):
        from cf_common.qos import CONTROL_QOS
        from cf_msgs.msg import AccelCommand, VehicleState
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("intruder", context=self.context)
        self.publisher = self.node.create_publisher(AccelCommand, "/vehicles/av_0/cmd_accel",
                                                    CONTROL_QOS)
        self.sent = 0

        def answer(state):
            self.publisher.publish(AccelCommand(step=state.step, vehicle_id="av_0",
                                                episode_id=state.episode_id ^ 1, accel=-3.0,
                                                controller="intruder"))
            self.sent += 1
        self.node.create_subscription(VehicleState, "/vehicles/av_0/state", answer,
                                      CONTROL_QOS)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_commands_of_another_episode_are_rejected_and_counted():
    import threading
    experiment = make_experiment("platoon", "idm", {"steps": 300, "num_controlled": 2})
    intruder = ForeignPublisher()
    done = threading.Event()
    spinner = threading.Thread(target=lambda: [intruder.executor.spin_once(timeout_sec=0.01)
                                               for _ in iter(done.is_set, True)])
    spinner.start()
    try:
        ros = run_graph(experiment, {}, GraphOptions(
            domain_id=int(os.environ["ROS_DOMAIN_ID"]), command_timeout_s=5.0))
    finally:
        done.set()
        spinner.join()
        sent = intruder.sent
        intruder.close()
    assert_same_figures(ros, run_direct(experiment))  # not one of them was applied
    assert sent >= 250
    # each answered a state of the episode; all but the last steps' arrived while it ran
    assert sent - 5 <= ros["foreign_commands"] <= sent
    assert ros["rejected_commands"] == 0 and ros["fallback_steps"] == 0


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
    nodes = []
    while len(nodes) < count and time.monotonic() < deadline:
        nodes = children_of(run.pid)
        time.sleep(0.2)
    assert len(nodes) >= count, nodes
    return nodes


def test_a_killed_run_py_takes_its_nodes_with_it():
    run = run_py("--scenario", "platoon", "--controller", "idm", "-p", "num_controlled:=2",
                 "-p", "road_length:=60000.0", "--steps", "30000", "--real-time-factor", "1")
    nodes = wait_for_nodes(run, 4)  # recorder, two controllers, bridge
    run.send_signal(signal.SIGKILL)
    run.wait()
    deadline = time.monotonic() + 20
    while any(alive(pid) for pid in nodes) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [pid for pid in nodes if alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert left == []


def test_a_controller_that_dies_is_reported_on_the_console_and_in_the_summary(tmp_path):
    summary = tmp_path / "summary.json"
    run = run_py("--scenario", "platoon", "--controller", "idm", "-p", "num_controlled:=2",
                 "-p", "road_length:=60000.0", "--steps", "600", "--real-time-factor", "20",
                 "--summary", str(summary))
    try:
        nodes = wait_for_nodes(run, 4)
        victim = next(pid for pid in nodes
                      if "controller_av_1" in Path(f"/proc/{pid}/cmdline").read_text())
        time.sleep(2.0)
        os.kill(victim, signal.SIGKILL)
        _, errors = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, errors
    assert "graph: controller_av_1 exited with status -9 while the episode ran" in errors
    failures = json.loads(summary.read_text())["node_failures"]
    assert [(f["node"], f["exit_code"]) for f in failures] == [("controller_av_1", -9)]
