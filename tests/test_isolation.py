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
from cf_harness.experiment import make_experiment, run_direct  # noqa: E402
from test_graph import (PATIENT_S, assert_same_figures, read_bag,  # noqa: E402
                        wait_for_sim_time)

ROOT = Path(__file__).resolve().parent.parent
RUNS = [("idm", 2), ("bcm", 3), ("gipps", 2)]


def run_py(*arguments: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / "run.py"), "--quiet",
                             *arguments], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **popen)


def direct_summary(model: str, count: int, steps: int = 400) -> dict:
    return run_direct(make_experiment("ring_ramps", model, {"steps": steps,
                                                            "num_controlled": count}))


def test_three_graphs_at_once_each_equal_their_own_direct_run(tmp_path):
    """Three scripts/run.py graphs at once: each gets a domain of its own, whatever
    ROS_DOMAIN_ID says (here the same for all three)."""
    env = dict(os.environ, ROS_DOMAIN_ID="0")   # what a user who set nothing has
    runs = []
    for index, (model, count) in enumerate(RUNS):
        arguments = ["--scenario", "ring_ramps", "--controller", model, "--steps", "400",
                     "-p", f"num_controlled:={count}", "--command-timeout", str(PATIENT_S),
                     "--summary", str(tmp_path / f"{index}.json")]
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
    assert summary["rejected_commands"] == 0 and summary["fallback_steps"] == 0
    for snapshot in read_bag(bag)["/traffic/snapshot"]:
        index = [v.vehicle_id for v in snapshot.vehicles].index("av_0")
        assert snapshot.commanded_accel[index] == pytest.approx(0.01 * snapshot.step)
    recorded = read_bag(bag)["/vehicles/av_0/cmd_accel"]   # the foreign ones are not bagged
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
    nodes = []
    while len(nodes) < count and time.monotonic() < deadline:
        nodes = children_of(run.pid)
        time.sleep(0.2)
    assert len(nodes) >= count, nodes
    return nodes


def test_a_killed_run_py_takes_its_nodes_with_it():
    run = run_py("--scenario", "platoon", "--controller", "idm", "-p", "num_controlled:=2",
                 "-p", "road_length:=20000.0", "--steps", "3000", "--real-time-factor", "1")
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
    run = run_py("--scenario", "platoon", "--controller", "idm", "-p", "num_controlled:=2",
                 "-p", "road_length:=20000.0", "--steps", "3000", "--real-time-factor", "1")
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


def test_a_controller_that_dies_is_reported_on_the_console_and_in_the_summary(tmp_path):
    summary = tmp_path / "summary.json"
    # on this test's domain, to see its /clock: the controller is killed while the episode
    # runs (after 5 simulated s; the 195 left take 19.5 wall s at 10x), not after a sleep
    run = run_py("--scenario", "platoon", "--controller", "idm", "-p", "num_controlled:=2",
                 "-p", "road_length:=20000.0", "--steps", "2000", "--real-time-factor", "10",
                 "--summary", str(summary), "--domain-id", os.environ["ROS_DOMAIN_ID"])
    try:
        nodes = wait_for_nodes(run, 4)
        victim = next(pid for pid in nodes
                      if "controller_av_1" in Path(f"/proc/{pid}/cmdline").read_text())
        wait_for_sim_time(5.0)
        os.kill(victim, signal.SIGKILL)
        _, errors = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, errors
    assert "graph: controller_av_1 exited with status -9 while the episode ran" in errors
    failures = json.loads(summary.read_text())["node_failures"]
    assert [(f["node"], f["exit_code"]) for f in failures] == [("controller_av_1", -9)]
