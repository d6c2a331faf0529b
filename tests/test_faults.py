"""Faults and bad input on the running graph: what the bridge, controllers and recorder do."""

import json
import math
import os
import signal
import threading
import time

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from cf_common.graph_runner import (  # noqa: E402
    GraphOptions,
    cpu_seconds,
    executable,
    params_document,
    run_graph,
)
from cf_common.qos import CONTROL_QOS, CONTROL_WRITE_QOS, FIGURES_TOPIC  # noqa: E402
from cf_harness.experiment import make_experiment, run_direct  # noqa: E402
from cf_msgs.msg import AccelCommand, VehicleState  # noqa: E402
from child_process import exit_codes_after_sigint  # noqa: E402
from test_graph import (  # noqa: E402
    FIGURE_KEYS,
    PATIENT_S,
    read_bag,
    start,
    start_controller,
    start_long_platoon,
    start_recorder,
    stop_all,
    wait_for_message,
)


class DdsPeer:
    """A test's own DDS participant (``context``, ``node``, ``executor``): spins until a
    graph process ends, then closes its context."""

    def spin_until(self, process, timeout=300.0):
        deadline = time.monotonic() + timeout
        while process.poll() is None and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


class FakeController(DdsPeer):
    """A real DDS peer on av_0's topics whose answers a test scripts step by step.

    ``answer(fake, step)`` runs for each of av_0's states; ``on_figures(fake, figures)``,
    if given, for each of the recorder's running figures (a dict; its ``step`` is the last
    snapshot the recorder has taken in). Nothing here reads the clock: a fault is tied to a
    step (an answer held back until the next state, a message sent once the recorder has a
    given step), never to a delay, so what the bridge sees does not depend on the load.
    (It watches the recorder's figures; a subscription to ``/traffic/snapshot`` would do
    too, since the bridge starts on the recorder's own subscription only.)
    """

    def __init__(self, answer, on_figures=None):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("controller_av_0", context=self.context)
        self.publisher = self.node.create_publisher(
            AccelCommand, "/vehicles/av_0/cmd_accel", CONTROL_WRITE_QOS
        )  # as controllers write
        self.node.create_subscription(
            VehicleState, "/vehicles/av_0/state", self.on_state, CONTROL_QOS
        )
        self.figures = None
        if on_figures is not None:
            self.figures = self.node.create_subscription(
                String, FIGURES_TOPIC, lambda m: on_figures(self, json.loads(m.data)), 10
            )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.answer = answer
        self.episode_id = 0  # the bridge's, from its states

    def send(self, step, accel, vehicle="av_0", episode_id=None):
        self.publisher.publish(
            AccelCommand(
                step=step,
                episode_id=self.episode_id if episode_id is None else episode_id,
                vehicle_id=vehicle,
                accel=accel,
                controller="fake",
            )
        )

    def on_state(self, message):
        self.episode_id = message.episode_id
        self.answer(self, message.step)

    def wait_for_recorder(self, timeout=120.0):
        """Until the recorder's figures reach this node (before the bridge starts)."""
        deadline = time.monotonic() + timeout
        while (
            self.figures is not None
            and self.figures.get_publisher_count() == 0
            and time.monotonic() < deadline
        ):
            self.executor.spin_once(timeout_sec=0.05)


EPISODE = 4242


def graph_without_controllers(tmp_path, steps, timeout):
    experiment = make_experiment("platoon", "idm", {"steps": steps, "num_controlled": 1})
    params = tmp_path / "params.yaml"
    params.write_text(
        yaml.safe_dump(params_document(experiment, {}, GraphOptions(command_timeout_s=timeout)))
    )
    # the bridge and the recorder share an episode id, as the graph runner gives them
    common = ["--ros-args", "--params-file", str(params), "-p", f"episode_id:={EPISODE}"]
    log = open(tmp_path / "graph.log", "w")
    summary, bag = tmp_path / "summary.json", tmp_path / "bag"
    recorder = start_recorder(common, log, f"summary_path:={summary}", f"bag_path:={bag}")
    return common, log, recorder, summary, bag


def run_with_fake_controller(tmp_path, steps, timeout, answer, on_figures=None):
    """Recorder and bridge in processes, av_0 answered by ``answer``; (summary, bag)."""
    common, log, recorder, summary_path, bag = graph_without_controllers(tmp_path, steps, timeout)
    fake = FakeController(answer, on_figures)
    fake.wait_for_recorder()
    bridge = start([executable("cf_bridge", "bridge_node"), *common], log)
    try:
        fake.spin_until(recorder)
    finally:
        stop_all([bridge, recorder])
        fake.close()
    return json.loads(summary_path.read_text()), bag


# seen once in CI: after the stall none of the in-process controller's commands reached
# the recorder again, though the bridge's states did (docs/RELIABILITY.md); rerun once
@pytest.mark.flaky(reruns=1)
def test_a_recorder_stalled_for_600_steps_still_bags_every_state_and_command(tmp_path):
    """The recorder stopped (SIGSTOP) when av_0's controller answers step 300 and continued
    when it answers step 900: the lockstep does not wait for the recorder, so it falls ~600
    steps behind. It still bags every step's snapshot, state and command: the writers keep
    the last 1000 samples (``CONTROL_WRITE_QOS``; with 10 the stalled span was lost) and
    the recorder closes only once the bag holds everything the snapshots say was sent (the
    repair of a stalled reader comes on the writer's heartbeat, seconds later), and the
    bridge exits only once its states are acknowledged (``wait_until_acknowledged``; before,
    it had often exited with the resends: every state after step ~471 was lost)."""
    steps = 1200
    common, log, recorder, summary_path, bag = graph_without_controllers(tmp_path, steps, PATIENT_S)

    def answer(fake, step):
        if step == 300:
            recorder.send_signal(signal.SIGSTOP)
        elif step == 900:
            recorder.send_signal(signal.SIGCONT)
        fake.send(step, 0.0)

    fake = FakeController(answer)
    fake.wait_for_recorder()
    bridge = start([executable("cf_bridge", "bridge_node"), *common], log)
    try:
        fake.spin_until(recorder)
    finally:
        recorder.send_signal(signal.SIGCONT)
        stop_all([bridge, recorder])
        fake.close()
    summary = json.loads(summary_path.read_text())
    assert summary["steps_recorded"] == steps and summary["fallback_steps"] == 0, summary.get(
        "fallback_events"
    )
    topics = read_bag(bag)
    assert [s.step for s in topics["/traffic/snapshot"]] == list(range(steps))
    assert [m.step for m in topics["/vehicles/av_0/state"]] == list(range(steps))
    assert sorted(c.step for c in topics["/vehicles/av_0/cmd_accel"]) == list(range(steps))


def test_controllers_stay_until_a_stalled_recorder_has_their_last_commands(tmp_path):
    """The recorder stopped (SIGSTOP) from av_0's state of step 500 on and continued 3 s
    after the episode's end reached this test: the controller processes stay until it has
    acknowledged their commands (``flush_commands``), so the bag holds every step's
    command. Before, a
    controller exited on the bridge's episode end and took its unacknowledged commands with
    it (a bag without the last step's command, seen once under load; here 500 were lost).
    Both moments are tied to messages, not to delays: the controllers start only once
    this test's probe has discovered the bridge, so it sees every step. (Stopped in the
    first steps, a recorder may not have matched a controller's command writer yet, which
    is made once the bridge is there: what it then misses, Fast DDS does not resend.)"""
    from std_msgs.msg import UInt64

    from cf_common.qos import EPISODE_END_QOS, EPISODE_END_TOPIC, state_topic

    steps = 1000  # the last 500 fit in the writers' history (CONTROL_WRITE_QOS: 1000)
    experiment = make_experiment("platoon", "idm", {"steps": steps, "num_controlled": 2})
    params = tmp_path / "params.yaml"
    params.write_text(
        yaml.safe_dump(params_document(experiment, {}, GraphOptions(command_timeout_s=PATIENT_S)))
    )
    common = ["--ros-args", "--params-file", str(params)]
    summary_path, bag = tmp_path / "summary.json", tmp_path / "bag"
    log = open(tmp_path / "graph.log", "w")
    recorder = start_recorder(common, log, f"summary_path:={summary_path}", f"bag_path:={bag}")
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = rclpy.create_node("stall_probe", context=context)
    stalled, ended = [], []

    def on_state(message):
        if not stalled and message.step >= steps // 2:
            recorder.send_signal(signal.SIGSTOP)
            stalled.append(message.step)

    av_0_states = state_topic("av_0")
    probe.create_subscription(VehicleState, av_0_states, on_state, CONTROL_QOS)
    probe.create_subscription(UInt64, EPISODE_END_TOPIC, ended.append, EPISODE_END_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    bridge = start([executable("cf_bridge", "bridge_node"), *common], log)
    controllers = []
    try:
        deadline = time.monotonic() + 120.0
        while not probe.count_publishers(av_0_states) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        vehicles = ("av_0", "av_1")
        controllers = [start_controller(common, v, log) for v in vehicles]
        while not ended and bridge.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert stalled and ended, (
            f"stalled at {stalled}, end {ended}, bridge {bridge.poll()}: "
            + (tmp_path / "graph.log").read_text()[-2000:]
        )
        time.sleep(3.0)  # the episode's end has reached the controllers too
        recorder.send_signal(signal.SIGCONT)
        codes = [p.wait(timeout=60) for p in (bridge, recorder, *controllers)]
    finally:
        recorder.send_signal(signal.SIGCONT)
        stop_all([bridge, *controllers, recorder])
        probe.destroy_node()
        rclpy.shutdown(context=context)
    assert codes == [0] * 4, (tmp_path / "graph.log").read_text()[-3000:]
    topics = read_bag(bag)
    assert [s.step for s in topics["/traffic/snapshot"]] == list(range(steps))
    # every command from the stall on (the first ones can miss a recorder that matched a
    # controller's new writer late, seen once in CI: another race, docs/RELIABILITY.md)
    for v in vehicles:
        bagged = sorted(c.step for c in topics[f"/vehicles/{v}/cmd_accel"])
        assert bagged[-(steps // 2) :] == list(range(steps // 2, steps)), v


def test_bad_commands_are_rejected_clipped_or_discarded_and_counted(tmp_path):
    def answer(fake, step):
        kind = step % 5
        if kind == 0:
            fake.send(step, math.nan)
        elif kind == 1:
            fake.send(step, math.inf if step % 2 else -math.inf)
        elif kind == 2:
            fake.send(step, 1e9)
        elif kind == 3:
            fake.send(step, 0.5, vehicle="av_1")  # wrong vehicle on av_0's topic
            fake.send(step, 0.25)
        else:
            fake.send(step + 1, 0.5)  # a future step
            fake.send(step - 1, 0.5)  # a past step: late
            fake.send(step, 0.125)

    # every step gets one valid command for av_0 or a non-finite one, so the bridge never
    # waits out its timeout: it only has to be long enough that a real answer cannot miss it
    summary, bag = run_with_fake_controller(tmp_path, 100, PATIENT_S, answer)
    assert summary["steps_recorded"] == 100
    # 100 steps, 20 of each kind k = step % 5 (kind 4: steps 4, 9, ..., 99, none before 0)
    assert summary["rejected_commands"] == 80  # NaN, inf, wrong id, future: 20 each
    assert summary["clipped_commands"] == 20  # 1e9
    assert summary["late_commands"] == 20  # the past step of kind 4
    assert summary["fallback_steps"] == 40  # NaN and inf steps: SUMO drove
    assert summary["collisions"] == 0
    snapshots = read_bag(bag)["/traffic/snapshot"]
    for snapshot in snapshots:
        index = [v.vehicle_id for v in snapshot.vehicles].index("av_0")
        applied = snapshot.applied_accel[index]
        assert math.isfinite(applied) and -3.0 - 1e-9 <= applied <= 3.0 + 1e-9
        if snapshot.step % 5 in (3, 4):
            assert snapshot.commanded_accel[index] == (0.25 if snapshot.step % 5 == 3 else 0.125)


def test_a_late_answer_is_never_applied_to_a_later_step(tmp_path):
    """av_0's controller holds back its answers to steps 5 and 10 and sends each one
    only once it has the state of the next step, so it arrives after that step closed,
    whatever the load. The bridge waits ``command_timeout_s`` (5 s) for each, SUMO drives
    it, and the answer, when it comes, is discarded and counted as late. Every other answer
    leaves within milliseconds of its state: 5 s is far beyond what load can add to that."""
    held_back = {5, 10}
    held = []

    def answer(fake, step):
        for late in held:  # the previous step's answer: it closed without it
            fake.send(late, 0.01 * late)
        held.clear()
        if step in held_back:
            held.append(step)
        else:
            fake.send(step, 0.01 * step)

    summary, bag = run_with_fake_controller(tmp_path, 40, 5.0, answer)
    assert summary["steps_recorded"] == 40
    assert summary["fallback_steps"] == 2
    assert summary["fallback_events"] == [[5, "av_0"], [10, "av_0"]]
    assert summary["late_commands"] == 2
    topics = read_bag(bag)
    for snapshot in topics["/traffic/snapshot"]:
        index = [v.vehicle_id for v in snapshot.vehicles].index("av_0")
        commanded = snapshot.commanded_accel[index]
        if snapshot.step in held_back:
            assert math.isnan(commanded) and snapshot.fallback[index]
            assert snapshot.controller[index] == "sumo"
        else:
            assert commanded == pytest.approx(0.01 * snapshot.step)
            assert not snapshot.fallback[index] and snapshot.controller[index] == "fake"
        # the late answer to step k is counted in the snapshot of step k + 1
        assert snapshot.late_commands == (1 if snapshot.step - 1 in held_back else 0)
    # every answer was sent, the late ones too (in the bag, after the next step's state)
    assert sorted(c.step for c in topics["/vehicles/av_0/cmd_accel"]) == list(range(40))
    # the bridge's warning names the vehicle and the first step it missed
    assert "step 5: no command from av_0 within 5.0 s" in (tmp_path / "graph.log").read_text()


def test_a_command_arriving_after_the_last_snapshot_is_still_in_the_bag(tmp_path):
    """The last step's messages come from other writers than the snapshot and may arrive
    after it; the recorder keeps the bag open until its topics are quiet. The second answer
    to the last step (40) is sent when the recorder's running figures (published once per
    simulated second, so also for step 40) say it has taken in the last snapshot: after it
    by construction, not after a delay that the load could stretch."""
    steps = 41

    def answer(fake, step):
        fake.send(step, 0.1)

    def on_figures(fake, figures):
        if figures["step"] == steps - 1:
            fake.send(steps - 1, 0.2)

    summary, bag = run_with_fake_controller(tmp_path, steps, PATIENT_S, answer, on_figures)
    assert summary["steps_recorded"] == steps
    commands = [(c.step, c.accel) for c in read_bag(bag)["/vehicles/av_0/cmd_accel"]]
    assert [step for step, _ in commands] == [*range(steps), steps - 1]
    assert commands[-1][1] == pytest.approx(0.2)


def test_controllers_and_recorder_idle_and_exit_cleanly_when_the_bridge_dies(tmp_path):
    recorder, controllers, bridge_command, log = start_long_platoon(
        tmp_path, f"summary_path:={tmp_path / 'summary.json'}"
    )
    others = [recorder, *controllers]
    bridge = start(bridge_command, log)
    try:
        # the recorder's running figures prove it has recorded steps before the bridge dies
        wait_for_message(FIGURES_TOPIC, String, lambda m: json.loads(m.data)["step"] >= 30)
        bridge.send_signal(signal.SIGKILL)
        assert bridge.wait(timeout=60) == -signal.SIGKILL
        # Idle: a 2 s window in which none of them uses 0.2 s of CPU. Whatever they do
        # when they notice the bridge is gone may take a while on a loaded machine, so the
        # windows are tried one after another for up to 60 s; a node that spins never has
        # one (even a quarter of a core is 0.5 s of CPU per window).
        deadline, used = time.monotonic() + 60.0, None
        while used is None or (any(u >= 0.2 for u in used) and time.monotonic() < deadline):
            before = [cpu_seconds(p.pid) for p in others]
            time.sleep(2.0)  # the measuring window, not a wait for an event
            used = [cpu_seconds(p.pid) - b for p, b in zip(others, before, strict=True)]
        assert all(u < 0.2 for u in used), used  # waiting, not spinning
        assert all(p.poll() is None for p in others)
        codes = exit_codes_after_sigint(others)
        assert codes == [0, 0, 0], f"{codes}; log: {(tmp_path / 'graph.log').read_text()[-6000:]}"
    finally:
        stop_all([bridge, *others])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert 31 <= summary["steps_recorded"] < 20000


def test_two_graphs_on_different_domains_do_not_see_each_other():
    experiments = [
        make_experiment("platoon", model, {"steps": 300, "num_controlled": 2})
        for model in ("idm", "bcm")
    ]
    results = [None, None]

    def run(index):  # each graph on a domain reserved for it (domain_coordinator)
        results[index] = run_graph(
            experiments[index], {}, GraphOptions(command_timeout_s=PATIENT_S)
        )

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=300)
    assert results[0]["ros_domain_id"] != results[1]["ros_domain_id"]
    assert str(results[0]["ros_domain_id"]) != os.environ["ROS_DOMAIN_ID"]
    for experiment, ros in zip(experiments, results, strict=True):
        direct = run_direct(experiment)
        assert ros["fallback_steps"] == 0 and ros["rejected_commands"] == 0, ros.get(
            "fallback_events"
        )
        assert ros["late_commands"] == 0
        for key in FIGURE_KEYS:
            if key in direct:
                assert ros[key] == direct[key], key


def test_a_failed_publish_is_retried_then_dropped_with_a_warning_not_raised():
    """Fast DDS can fail a publish while a reliable subscriber dies uncleanly (seen here when
    the recorder is SIGKILLed: the bridge crashed with 'cannot publish data'). The graph's
    nodes publish through cf_common.publishing, which retries and then drops."""
    from rclpy._rclpy_pybind11 import RCLError
    from std_msgs.msg import String

    from cf_common.publishing import RETRIES, publish

    class Warnings:
        def __init__(self):
            self.lines = []

        def warning(self, text, **_):
            self.lines.append(text)

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("publish_probe", context=context)
        real = node.create_publisher(String, "/publish_probe", 10)

        class Failing:  # a real publisher whose first ``failures`` publishes fail in rcl
            def __init__(self, failures):
                self.failures, self.calls, self.topic_name = failures, 0, real.topic_name

            def publish(self, message):
                self.calls += 1
                if self.calls <= self.failures:
                    raise RCLError("Failed to publish: cannot publish data, at rmw_publish.cpp")
                real.publish(message)

        warnings = Warnings()
        recovering = Failing(failures=2)
        assert publish(recovering, String(data="a"), warnings) is True
        assert recovering.calls == 3 and warnings.lines == []
        failing = Failing(failures=100)
        assert publish(failing, String(data="b"), warnings) is False
        assert failing.calls == RETRIES + 1
        assert len(warnings.lines) == 1 and "/publish_probe" in warnings.lines[0]
        assert "cannot publish data" in warnings.lines[0]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
