"""The controller node in-process with rclpy: parameters, runtime swap, one command per state."""

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from cf_controller.controller_node import ControllerNode  # noqa: E402
from cf_msgs.msg import AccelCommand, VehicleState  # noqa: E402


@pytest.fixture
def graph():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = ControllerNode(
        "controller_av_0",
        vehicle_id="av_0",
        context=context,
        parameter_overrides=[Parameter("target_headway", value=0.8)],
    )
    probe = rclpy.create_node("probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)
    yield node, probe, executor
    node.destroy_node()
    probe.destroy_node()
    rclpy.shutdown(context=context)


def test_parameters_declared_with_descriptors(graph):
    node, _, _ = graph
    assert node.get_parameter("model").value == "idm"
    assert node.get_parameter("idm.time_headway").value == 0.8  # follows the scenario
    descriptor = node.describe_parameter("idm.max_accel")
    assert descriptor.floating_point_range[0].from_value == pytest.approx(0.01)
    assert node.describe_parameter("vehicle_id").read_only


@pytest.mark.parametrize(
    "parameter, reason",
    [
        (Parameter("model", value="pid"), "unknown model 'pid'"),
        (Parameter("idm.max_accel", value=-2.0), "out of range"),
        (Parameter("bcm.gap_gain", value=99.0), "out of range"),
    ],
)
def test_invalid_changes_rejected_with_reason(graph, parameter, reason):
    node, _, _ = graph
    result = node.set_parameters([parameter])[0]
    assert not result.successful
    assert reason in result.reason
    assert node.controller.name == "idm"


def test_wrong_type_rejected(graph):
    node, _, _ = graph
    result = node.set_parameters([Parameter("idm.max_accel", value="fast")])[0]
    assert not result.successful
    assert node.controller.parameters.max_accel == 3.0


def test_swap_and_parameter_change_take_effect(graph):
    node, _, _ = graph
    assert node.set_parameters([Parameter("model", value="bcm")])[0].successful
    assert node.controller.name == "bcm"
    assert node.set_parameters([Parameter("bcm.gap_gain", value=0.4)])[0].successful
    assert node.controller.parameters.gap_gain == 0.4


def state(step, speed=20.0):
    return VehicleState(
        step=step,
        vehicle_id="av_0",
        speed=speed,
        accel=0.1,
        length=5.0,
        speed_limit=28.0,
        has_leader=True,
        leader_id="x",
        leader_gap=25.0,
        leader_speed=19.0,
        leader_length=5.0,
        has_follower=True,
        follower_id="y",
        follower_gap=30.0,
        follower_speed=20.5,
    )


def test_a_command_for_every_state_echoing_the_step(graph):
    node, probe, executor = graph
    commands = []
    probe.create_subscription(AccelCommand, "/vehicles/av_0/cmd_accel", commands.append, 10)
    publisher = probe.create_publisher(VehicleState, "/vehicles/av_0/state", 10)
    deadline = time.monotonic() + 60.0
    while (
        publisher.get_subscription_count() == 0
        or node.publisher is None
        or node.publisher.get_subscription_count() == 0
    ) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for step in range(5):
        if step == 3:
            assert node.set_parameters([Parameter("model", value="bcm")])[0].successful
        publisher.publish(state(step, 20.0 + step))
        deadline = time.monotonic() + 30.0
        while len(commands) <= step and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    assert [c.step for c in commands] == [0, 1, 2, 3, 4]
    assert all(c.vehicle_id == "av_0" for c in commands)
    assert [c.controller for c in commands] == ["idm", "idm", "idm", "bcm", "bcm"]
    # step 1, IDM (eqs. 8-9; a = 3, b = 2, s0 = 2, delta = 4, T = the target headway 0.8):
    # v = 21, v_lead = 19, s = 25, v0 = the limit 28
    # s* = 2 + 21 * 0.8 + 21 * (21 - 19) / (2 sqrt(3 * 2)) = 18.8 + 42 / (2 sqrt 6)
    s_star = 18.8 + 42.0 / (2.0 * math.sqrt(6.0))
    assert commands[1].accel == pytest.approx(
        3.0 * (1.0 - (21.0 / 28.0) ** 4 - (s_star / 25.0) ** 2), abs=1e-12
    )
    # step 4, BCM (eq. 10; k_d = 0.2, k_v = 0.8): v = 24, leader 19 m/s at 25 m, follower
    # 20.5 m/s at 30 m: 0.2 (25 - 30) + 0.8 ((19 - 24) - (24 - 20.5)) = -1 - 6.8 = -7.8,
    # below the speed-limit cap 0.8 (28 - 24) = 3.2
    assert commands[4].accel == pytest.approx(-7.8, abs=1e-12)
    assert all(math.isfinite(c.accel) for c in commands)


def test_centralized_node_leaves_out_a_member_the_bridge_announced_departed(graph):
    """A CL node answers once every member sent its state or was announced departed: no
    wall-clock wait decides it (the last-resort timeout is set far beyond the test)."""
    from std_msgs.msg import UInt64

    from cf_common.conversions import state_to_msg
    from cf_common.qos import DEPARTURE_QOS
    from cf_core.vehicle_state import VehicleState as State
    from policies.inference.observation_vector import vectorize
    from policies.observation import Observation

    node, probe, executor = graph
    results = node.set_parameters(
        [Parameter("model", value="bcm_clrl"), Parameter("member_timeout_s", value=600.0)]
    )
    assert all(r.successful for r in results)
    assert node.group() == ["av_0", "av_1", "av_2", "av_3", "av_4"]
    commands = []
    probe.create_subscription(AccelCommand, "/vehicles/av_0/cmd_accel", commands.append, 10)
    present = {
        f"av_{i}": State(
            vehicle_id=f"av_{i}",
            step=7,
            time_s=0.7,
            position=100.0 - 25.0 * i,
            speed=20.0 + 0.5 * i,
            accel=0.1 * i,
            length=5.0,
            speed_limit=28.0,
            has_leader=True,
            leader_id=f"av_{i - 1}",
            leader_gap=20.0 + i,
            leader_speed=20.0,
            leader_length=5.0,
        )
        for i in range(4)
    }
    publishers = {
        v: probe.create_publisher(VehicleState, f"/vehicles/{v}/state", 10) for v in present
    }
    departure = probe.create_publisher(UInt64, "/vehicles/av_4/departed", DEPARTURE_QOS)
    # av_4's state topic has a publisher that never sends: the node offers its commands
    # once every member's state topic is matched (``_attach``), and av_4 sends no state
    silent = probe.create_publisher(VehicleState, "/vehicles/av_4/state", 10)
    everyone = [*publishers.values(), departure, silent]
    deadline = time.monotonic() + 60.0
    while (
        any(p.get_subscription_count() == 0 for p in everyone)
        or node.publisher is None
        or node.publisher.get_subscription_count() == 0
    ) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for vehicle_id, publisher in publishers.items():
        publisher.publish(state_to_msg(present[vehicle_id]))
    waited = time.monotonic() + 1.0
    while time.monotonic() < waited:
        executor.spin_once(timeout_sec=0.05)
    assert commands == []  # av_4 neither sent step 7 nor was announced: the node waits
    departure.publish(UInt64(data=7))
    deadline = time.monotonic() + 60.0
    while not commands and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert [c.step for c in commands] == [7]
    # by hand: the four members' observation rows in id order, then a row of zeros for av_4
    # (the documented padding of an absent member), through the policy's joint actor
    policy = node.controller.policy
    rows = [
        vectorize(Observation.from_state(present[f"av_{i}"], 0.1), policy.spec) for i in range(4)
    ] + [np.zeros(7)]
    expected = float(policy.act(np.concatenate(rows)[None, :])[0, 0])
    assert commands[0].accel == pytest.approx(expected, abs=1e-12)
    assert commands[0].controller == "bcm_clrl"
