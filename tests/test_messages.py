"""cf_msgs built from msgs_schema: each type published and received through rclpy over DDS."""

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")
from cf_msgs.msg import AccelCommand, TrafficSnapshot, VehicleState  # noqa: E402


def sample_state(vehicle_id="av_0"):
    return VehicleState(
        step=7,
        vehicle_id=vehicle_id,
        position=12.5,
        speed=20.0,
        accel=-0.5,
        length=5.0,
        speed_limit=28.0,
        has_leader=True,
        leader_id="human_leader",
        leader_gap=30.25,
        leader_speed=19.0,
        leader_length=5.0,
        has_follower=False,
    )


def test_each_message_type_round_trips_over_dds():
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("message_round_trip", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        received = {}
        samples = {
            "/test/state": (VehicleState, sample_state()),
            "/test/command": (
                AccelCommand,
                AccelCommand(step=7, vehicle_id="av_0", accel=1.25, controller="idm"),
            ),
            "/test/snapshot": (
                TrafficSnapshot,
                TrafficSnapshot(
                    step=7,
                    dt=0.1,
                    vehicles=[sample_state(), sample_state("human_1")],
                    controllable=[True, False],
                    commanded_accel=[1.25, math.nan],
                    applied_accel=[1.25, 0.3],
                    controller=["idm", "sumo"],
                    fallback=[False, False],
                    clipped=[False, False],
                    shield_active=[False, False],
                    collision_colliders=["a"],
                    collision_victims=["b"],
                ),
            ),
        }
        publishers = {}
        for topic, (kind, _) in samples.items():
            node.create_subscription(kind, topic, lambda m, t=topic: received.setdefault(t, m), 10)
            publishers[topic] = node.create_publisher(kind, topic, 10)
        deadline = time.monotonic() + 60.0
        while len(received) < len(samples) and time.monotonic() < deadline:
            for topic, (_, message) in samples.items():
                if topic not in received:
                    publishers[topic].publish(message)
            executor.spin_once(timeout_sec=0.05)
        assert set(received) == set(samples)
        state = received["/test/state"]
        assert (state.step, state.vehicle_id, state.leader_gap, state.has_follower) == (
            7,
            "av_0",
            30.25,
            False,
        )
        command = received["/test/command"]
        assert (command.accel, command.controller) == (1.25, "idm")
        snapshot = received["/test/snapshot"]
        assert [v.vehicle_id for v in snapshot.vehicles] == ["av_0", "human_1"]
        assert math.isnan(snapshot.commanded_accel[1])
        assert list(snapshot.collision_victims) == ["b"]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
