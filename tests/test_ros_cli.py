"""Acceptance tests with the real ROS 2 command line: ros2 launch / run / node / topic / param.

They use the ``ros2`` command on PATH (a ROS 2 install) or the one in this virtualenv (from
``../shared/ros2-tools``, which ``.ci/run`` installs). Without one they skip, saying why;
with ``CF_REQUIRE_ROS2_CLI=1`` (set by ``.ci/run`` when it installed the tools) a missing
command is a failure, so CI can never skip them silently.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cf_common.qos import FIGURES_TOPIC
from child_process import default_sigint, exit_codes_after_sigint
from test_graph import FIGURE_KEYS, PATIENT_S, wait_for_message

ROOT = Path(__file__).resolve().parent.parent


def ros2_command() -> str | None:
    local = Path(sys.prefix) / "bin" / "ros2"
    return shutil.which("ros2") or (str(local) if local.exists() else None)


ROS2 = ros2_command()


@pytest.fixture(autouse=True)
def needs_ros2_cli():
    if ROS2 is None:
        if os.environ.get("CF_REQUIRE_ROS2_CLI") == "1":
            pytest.fail("CF_REQUIRE_ROS2_CLI=1 but there is no ros2 command")
        pytest.skip(
            "no ros2 command line here: source a ROS 2 install or run "
            "../shared/ros2-tools/install .venv"
        )


@pytest.fixture(autouse=True, scope="module")
def no_daemon_left_behind():
    """The CLI starts a ros2 daemon for this domain; stop it when the module is done."""
    yield
    if ROS2 is not None:
        subprocess.run([ROS2, "daemon", "stop"], capture_output=True, timeout=60)


def ros2(
    *arguments: str, timeout: float = 60.0, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    assert ROS2 is not None  # needs_ros2_cli skipped the test without it
    return subprocess.run(
        [ROS2, *arguments],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=None if env is None else {**os.environ, **env},
    )


def launch(launch_file: str, *arguments: str, log: Path, **popen) -> subprocess.Popen:
    assert ROS2 is not None  # needs_ros2_cli skipped the test without it
    return subprocess.Popen(
        [ROS2, "launch", "cf_bringup", launch_file, *arguments],
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        preexec_fn=default_sigint,
        **popen,
    )


def launch_to_the_end(
    launch_file: str, *arguments: str, log: Path, timeout: float = 180.0
) -> tuple[int | str, str]:
    """Run a launch until it ends by itself: (exit status, its log); interrupted if not."""
    process = launch(launch_file, *arguments, log=log)
    try:
        code = process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        code = exit_codes_after_sigint([process])[0]
    return code, log.read_text()


def run_py_direct(scenario: str, model: str, values: dict, path: Path) -> dict:
    """scripts/run.py --direct for the same scenario, model and parameters."""
    command = [
        sys.executable,
        str(ROOT / "scripts" / "run.py"),
        "--direct",
        "--quiet",
        "--scenario",
        scenario,
        "--controller",
        model,
        "--summary",
        str(path),
    ]
    for name, value in values.items():
        command += ["-p", f"{name}:={value}"]
    subprocess.run(command, check=True, capture_output=True, timeout=120)
    return json.loads(path.read_text())


CASES = [
    (
        "platoon",
        "gipps",
        {
            "num_controlled": 3,
            "steps": 200,
            "seed": 4,
            "target_headway": 0.8,
            "gipps.reaction_time": 0.8,
        },
    ),
    ("ring_ramps", "bcm", {"steps": 200, "seed": 2, "bcm.gap_gain": 0.3}),
    ("ring", "idm", {"steps": 200, "num_controlled": 2, "idm.max_accel": 2.0}),
]


@pytest.mark.parametrize("launch_file", ["graph.launch.py", "container.launch.py"])
@pytest.mark.parametrize("scenario, model, values", CASES)
def test_launch_ends_by_itself_with_the_summary_of_run_py(
    launch_file, scenario, model, values, tmp_path
):
    summary_path = tmp_path / "summary.json"
    arguments = [
        f"scenario:={scenario}",
        f"model:={model}",
        f"summary_path:={summary_path}",
        f"command_timeout_s:={PATIENT_S}",  # no answer can miss it, however loaded
        *(f"{name}:={value}" for name, value in values.items()),
    ]
    code, log = launch_to_the_end(launch_file, *arguments, log=tmp_path / "launch.log")
    assert code == 0, log[-3000:]
    ros = json.loads(summary_path.read_text())
    direct = run_py_direct(scenario, model, values, tmp_path / "direct.json")
    assert ros["controller"] == model  # what drove, not a YAML default
    for key in FIGURE_KEYS:  # params: every value that drove
        if key in direct:  # string_stability: platoons only
            assert ros[key] == direct[key], key
    assert ros["fallback_steps"] == 0 and ros["foreign_commands"] == 0, ros.get("fallback_events")


@pytest.mark.parametrize(
    "arguments, failure, started",
    [
        # the recorder refuses the bridge's setting too: whichever fails first ends it
        (
            ("num_controlled:=1", "leader_profile:=zigzag"),
            r"the (bridge|recorder) failed \(exit status 2\)",
            True,
        ),
        # a per-vehicle model for a vehicle it does not have: refused before any node
        (
            ("num_controlled:=2", "model:=av_0=bcm,av_7=idm"),
            r"no controllable vehicle av_7 in model:= \(have av_0, av_1\)",
            False,
        ),
    ],
)
def test_a_launch_that_fails_or_is_refused_ends_with_status_1(
    arguments, failure, started, tmp_path
):
    code, log = launch_to_the_end(
        "graph.launch.py",
        "scenario:=platoon",
        *arguments,
        log=tmp_path / "launch.log",
        timeout=120.0,
    )
    assert code == 1, log[-3000:]
    assert re.search(failure, log), log[-3000:]
    assert ("process started" in log) is started, log[-3000:]


@pytest.mark.parametrize(
    "package, executable, arguments, node",
    [
        (
            "cf_controller",
            "controller_node",
            ["-p", "vehicle_id:=av_0", "-r", "__node:=controller_av_0"],
            "/controller_av_0",
        ),
        (
            "cf_controller",
            "controller_container",
            ["-p", "vehicle_ids:=['av_0','av_1']"],
            "/controller_av_1",
        ),
        ("cf_recorder", "recorder_node", ["-p", "scenario:=platoon"], "/recorder"),
        (
            "cf_bridge",
            "bridge_node",
            ["-p", "scenario:=platoon", "-p", "attach_timeout_s:=60.0"],
            "/sumo_bridge",
        ),
    ],
)
def test_ros2_run_starts_each_executable(package, executable, arguments, node, tmp_path):
    log = tmp_path / "node.log"
    process = subprocess.Popen(
        [ROS2, "run", package, executable, "--ros-args", *arguments],
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        names = ""
        while node not in names.split() and time.monotonic() < deadline:
            names = ros2("node", "list").stdout
        assert node in names.split(), log.read_text()[-2000:]
    finally:
        # Ctrl-C in a terminal: SIGINT to the whole foreground group, ros2 run and its node
        # (ros2 run relies on the node getting it too)
        os.killpg(process.pid, signal.SIGINT)
        try:
            code = process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            code = "hung"
    assert code == 0, log.read_text()[-2000:]


def wait_for_nodes(expected: set[str], timeout: float = 90.0) -> set[str]:
    deadline = time.monotonic() + timeout
    names: set[str] = set()
    while not expected <= names and time.monotonic() < deadline:
        names = set(ros2("node", "list").stdout.split())
    return names


@pytest.mark.slow
def test_a_running_graph_through_the_cli(tmp_path):
    """node list, topic info/echo of every message type, param get/set, on one launch."""
    summary_path = tmp_path / "summary.json"
    # 60000 steps at 10x real time outlast the test's own timeout: the graph never ends by
    # itself while the checks below wait for it, however slow the machine
    process = launch(
        "graph.launch.py",
        "scenario:=platoon",
        "num_controlled:=2",
        "steps:=60000",
        "road_length:=160000.0",
        "mode:=realtime",
        "real_time_factor:=10.0",
        f"summary_path:={summary_path}",
        log=tmp_path / "launch.log",
    )
    try:
        graph = {"/sumo_bridge", "/recorder", "/controller_av_0", "/controller_av_1"}
        assert graph <= wait_for_nodes(graph), (tmp_path / "launch.log").read_text()[-3000:]
        # no node takes /clock: none reads sim time. Without a bag the recorder takes only
        # the snapshot: a state has one reader (its controller), a command one (the bridge).
        # Each asked until the graph shows it, for up to 60 s: the CLI's daemon can lag the
        # graph by seconds under load (an unknown /clock just after the nodes were listed;
        # a controller's command writer, made once its states are matched, not yet seen),
        # and the previous test's nodes on these topics exited cleanly, but the CLI's graph
        # can still list one of their endpoints for a while (seen beside two CPU burners: 2
        # readers of a state); a recorder that subscribed never leaves
        for topic, readers in (
            ("/clock", 0),
            ("/vehicles/av_0/state", 1),
            ("/vehicles/av_0/cmd_accel", 1),
        ):
            wanted = ("Publisher count: 1", f"Subscription count: {readers}")
            deadline = time.monotonic() + 60.0
            info = ros2("topic", "info", topic).stdout
            while not all(w in info for w in wanted) and time.monotonic() < deadline:
                time.sleep(0.5)
                info = ros2("topic", "info", topic).stdout
            assert all(w in info for w in wanted), (topic, info)
        for topic, field in (
            ("/vehicles/av_0/state", "episode_id:"),
            ("/vehicles/av_0/cmd_accel", "controller: idm"),
            ("/traffic/snapshot", "foreign_commands:"),
            ("/clock", "nanosec:"),
            ("/recorder/figures", "data:"),
        ):
            echoed = ros2("topic", "echo", "--once", topic, timeout=60)
            assert echoed.returncode == 0 and field in echoed.stdout, (topic, echoed.stderr)
        refused = ros2("param", "set", "/controller_av_1", "model", "nosuch")
        assert "unknown model 'nosuch'" in refused.stdout + refused.stderr
        swapped = ros2("param", "set", "/controller_av_1", "model", "bcm")
        assert "Set parameter successful" in swapped.stdout, swapped.stdout + swapped.stderr
        timeout = ros2("param", "set", "/sumo_bridge", "command_timeout_s", "2.5")
        assert "Set parameter successful" in timeout.stdout
        assert ros2("param", "get", "/sumo_bridge", "command_timeout_s").stdout.split()[-1] == "2.5"
        read_only = ros2("param", "set", "/sumo_bridge", "mode", "lockstep")
        assert "Set parameter successful" not in read_only.stdout
        # bcm drives av_1 (not the realtime fallback) and the recorder has that step: an
        # event, not a sleep, so a loaded machine only makes it come later
        from std_msgs.msg import String

        from cf_common.qos import SNAPSHOT_TOPIC
        from cf_msgs.msg import TrafficSnapshot

        assert process.poll() is None, (tmp_path / "launch.log").read_text()[-3000:]
        driven = wait_for_message(
            SNAPSHOT_TOPIC,
            TrafficSnapshot,
            lambda m: any(
                v.vehicle_id == "av_1" and m.controller[i] == "bcm" and not m.fallback[i]
                for i, v in enumerate(m.vehicles)
            ),
            120.0,
        )
        wait_for_message(
            FIGURES_TOPIC, String, lambda m: json.loads(m.data)["step"] > driven.step, 120.0
        )
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            exit_codes_after_sigint([process])
    log = (tmp_path / "launch.log").read_text()
    assert "command_timeout_s is now 2.5 s" in log
    timeline = json.loads(summary_path.read_text())["controller_timeline"]
    assert [e["controller"] for e in timeline if e["vehicle"] == "av_1"] == ["idm", "bcm"]
    assert [e["controller"] for e in timeline if e["vehicle"] == "av_0"] == ["idm"]


@pytest.mark.slow
def test_a_discovery_server_graph_through_the_cli_as_a_super_client(tmp_path):
    """A graph whose nodes are clients of a discovery server: the CLI, a super client of
    the same server, lists its nodes and swaps a controller."""
    from cf_common import discovery

    server, address = discovery.start_server()
    process = launch(
        "graph.launch.py",
        "scenario:=platoon",
        "num_controlled:=2",
        "steps:=60000",
        "road_length:=160000.0",
        "mode:=realtime",
        "real_time_factor:=10.0",
        f"discovery_server:={address}",
        f"summary_path:={tmp_path / 'summary.json'}",
        log=tmp_path / "launch.log",
    )
    cli = {"ROS_DISCOVERY_SERVER": address, "ROS_SUPER_CLIENT": "TRUE"}
    try:
        graph = {"/sumo_bridge", "/recorder", "/controller_av_0", "/controller_av_1"}
        deadline = time.monotonic() + 90.0
        names: set[str] = set()
        while not graph <= names and time.monotonic() < deadline:
            names = set(
                ros2("node", "list", "--no-daemon", "--spin-time", "2", env=cli).stdout.split()
            )
        assert graph <= names, (tmp_path / "launch.log").read_text()[-3000:]
        # without the daemon, param set/get spin for --spin-time twice whatever they find
        # (ros2cli's DirectNode): a short spin, and --timeout waits for the node by events
        patient = ("--no-daemon", "--spin-time", "1", "--timeout", "30")
        swapped = ros2("param", "set", *patient, "/controller_av_1", "model", "bcm", env=cli)
        assert "Set parameter successful" in swapped.stdout, swapped.stdout + swapped.stderr
        got = ros2("param", "get", *patient, "/controller_av_1", "model", env=cli)
        assert got.stdout.split()[-1] == "bcm"
        assert process.poll() is None, (tmp_path / "launch.log").read_text()[-3000:]
    finally:
        exit_codes_after_sigint([process])
        discovery.stop_server(server)
