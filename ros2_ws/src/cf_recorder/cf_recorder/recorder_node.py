"""Recorder node: metrics online from ``/traffic/snapshot``, the summary and the bag.

Computes the same figures as the direct path (``policies.episode_metrics``) from the
snapshots, publishes running figures on ``/recorder/figures`` (JSON in std_msgs/String,
once per simulated second), records the snapshot and every vehicle's state and command
topics into a rosbag2 MCAP bag (``bag_path``; with ``markers``, the bridge's road and vehicle
markers too), and writes the summary JSON
(``summary_path``, ``mode: ros``) when the last step is in or on SIGINT/SIGTERM. After the
last snapshot it keeps recording until the bag holds every state and command the snapshots
say were sent (``cf_recorder.ledger``) and the recorded topics are quiet (``FINAL_QUIET_S``;
``FINAL_MAX_WAIT_S`` at most, then a warning says what it closes without): the last step's
command, from another writer, can arrive after it, and after a stall the reliable repair
of what the recorder missed comes on each writer's heartbeat, seconds later.

One clock: every message is bagged at the simulation time it carries (its stamp), and the
bag's ``/clock`` is the bridge's clock of each step, written from the step's snapshot (so a
bag replays with ``ros2 bag play --clock`` semantics, and no other graph's /clock can enter
it). One episode: with ``episode_id`` 0 the recorder follows the first snapshot's episode;
snapshots, states and commands of any other episode are neither bagged nor counted.
Hostile input: a message that does not decode is counted and dropped, never bagged (a bag
reader would fail on it); a snapshot whose arrays are not parallel, with a NaN, infinite or
impossible number, another step length, or a step already recorded or past the episode,
is counted and dropped too (``cf_common.input_checks``). The summary's
``malformed_messages`` gives what each role dropped: the recorder's own count, and the
bridge's and the controllers' as the snapshots report them; ``model_errors`` the steps a
controller's model failed. Well-formed states and commands of the episode are bagged as
they came: the bag is the record of the wire.
The summary names the models that actually drove (from the snapshots' ``controller``
fields) with the model parameters this node was given, as the controllers were.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import rclpy
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from cf_common.cdr import (
    DecodeError,
    decode_command,
    decode_snapshot,
    decode_vehicle_state,
    episode_of,
    nanoseconds,
    stamp_ns_of,
)
from cf_common.input_checks import MALFORMED, DroppedInputs, snapshot_problem
from cf_common.parameters import declare_from_specs, declare_plain
from cf_common.process import limit_teardown, run_node, spin_events
from cf_common.publishing import publish
from cf_common.qos import (
    CLOCK_TOPIC,
    FIGURES_TOPIC,
    MARKERS_TOPIC,
    RECORD_QOS,
    ROAD_QOS,
    ROAD_TOPIC,
    SNAPSHOT_QOS,
    SNAPSHOT_TOPIC,
    command_topic,
    in_namespace,
    state_topic,
)
from cf_common.run_settings import declare_marker_settings, declare_run_settings
from cf_harness.experiment import (
    build_summary,
    make_experiment,
    mapping_label,
    new_metrics,
    new_trajectory,
)
from cf_msgs.msg import AccelCommand, TrafficSnapshot, VehicleState
from cf_recorder.ledger import BagLedger, Owed
from policies.registry import MODELS, SUMO_MODEL
from policies.trajectory import trace_beside
from sumo_bridge.scenarios import build_scenario

if TYPE_CHECKING:
    from rclpy.subscription import Subscription
    from rclpy.timer import Timer

# After the last snapshot, the last step's states and commands may still be on their way:
# they come from other writers than the snapshot, and DDS orders samples only per writer.
# The bag is closed once the recorded topics have been quiet this long (or at the latest).
FINAL_QUIET_S = 0.25
FINAL_MAX_WAIT_S = 10.0
FALLBACK_EVENTS_KEPT = 20  # the summary names the first fallback steps, so a run says where


class RecorderNode(Node):
    """Turns snapshots into the episode summary and a bag."""

    def __init__(self) -> None:
        super().__init__("recorder")
        self.namespace = self.get_namespace()  # a run's --namespace: its topics under it
        self.snapshot_topic = in_namespace(SNAPSHOT_TOPIC, self.namespace)
        self.figures_topic = in_namespace(FIGURES_TOPIC, self.namespace)
        self.clock_topic = in_namespace(CLOCK_TOPIC, self.namespace)
        self.settings = declare_run_settings(self)
        self.scenario_name, self.scenario = self.settings.scenario_name, self.settings.scenario
        self.episode_id = declare_plain(
            self,
            "episode_id",
            0,
            "record only this episode (0: the first snapshot's)",
            read_only=True,
            minimum=0,
            maximum=2**63 - 1,
        )
        self.foreign_messages = 0
        self.model_values: dict[str, dict] = {}  # the model parameters the controllers got
        for name, spec in MODELS.items():
            if spec.parameters is not None:
                self.model_values[name] = declare_from_specs(
                    self,
                    spec.parameters,
                    prefix=f"{name}.",
                    read_only=True,
                    defaults={"time_headway": self.settings.control.target_headway},
                )
        self.summary_path = declare_plain(
            self, "summary_path", "", "summary JSON to write ('' for none)", read_only=True
        )
        self.bag_path = declare_plain(
            self, "bag_path", "", "bag folder to record into ('' for none)", read_only=True
        )
        self.write_trace = declare_plain(
            self,
            "write_trace",
            True,
            "with a summary_path: also keep the episode's trace "
            "(the figures' data) beside it, <summary>.trace.npz, named in the summary",
            read_only=True,
        )
        self.trace_path = declare_plain(
            self,
            "trace_path",
            "",
            "where to keep that trace ('': beside the summary)",
            read_only=True,
        )
        self.attach_timeout_s = declare_plain(
            self,
            "attach_timeout_s",
            10.0,
            "once the bridge appears, wait this long for every "
            "recorded topic's publisher before taking snapshots (s); keep it below the "
            "bridge's own attach_timeout_s",
            read_only=True,
            minimum=0.0,
            maximum=600.0,
        )
        self.markers, marker_period_steps = declare_marker_settings(self)
        built = build_scenario(self.scenario_name, self.scenario, self.settings.control)
        self.metrics = new_metrics(built)
        self.trace = new_trajectory(built) if self.summary_path and self.write_trace else None
        self.ids = built.controllable_ids
        self.counts = {
            "collisions": 0,
            "fallback_steps": 0,
            "clipped": 0,
            "rejected": 0,
            "late": 0,
            "foreign": 0,
            "shield": 0,
            "malformed_commands": 0,
            "model_errors": 0,
            "controller_dropped": 0,
        }
        self.dropped = DroppedInputs(self.get_logger())
        self.timeline: list[dict] = []
        self.fallback_events: list[list] = []  # [step, vehicle] of the first fallback steps
        self.current: dict[str, str] = {}
        self.last_step = -1
        self.first_wall: float | None = None
        self.first_unix: float | None = None
        self.last_wall = 0.0
        self.finished = False
        self.last_recorded_at = time.monotonic()  # wall time of the last message recorded
        self.final_started_at = 0.0  # ... and of the last snapshot's arrival
        self.final_timer: Timer | None = None
        self.bag = None
        self.recorded_subscriptions = []
        self.ledger = BagLedger(
            tuple(self.ids), marker_period_steps if self.bag_path and self.markers else 0
        )
        self.bagged_marker_steps: set[int] = set()
        self.road_bagged = False
        if self.bag_path:
            from cf_recorder.bag import BagWriter

            self.bag = BagWriter(self.bag_path)
            self.bag.add_topic(self.snapshot_topic, "cf_msgs/msg/TrafficSnapshot")
            self.bag.add_topic(self.clock_topic, "rosgraph_msgs/msg/Clock")
            ns = self.namespace
            for vehicle_id in self.ids:
                self.bag.add_topic(state_topic(vehicle_id, ns), "cf_msgs/msg/VehicleState")
                self.bag.add_topic(command_topic(vehicle_id, ns), "cf_msgs/msg/AccelCommand")
            for vehicle_id in self.ids:
                for topic, kind, decode, owed in (
                    (
                        state_topic(vehicle_id, ns),
                        VehicleState,
                        decode_vehicle_state,
                        self.ledger.states[vehicle_id],
                    ),
                    (
                        command_topic(vehicle_id, ns),
                        AccelCommand,
                        decode_command,
                        self.ledger.commands[vehicle_id],
                    ),
                ):
                    self.recorded_subscriptions.append(
                        self.create_subscription(
                            kind, topic, self._recorder(topic, decode, owed), RECORD_QOS, raw=True
                        )
                    )
            if self.markers:
                self._record_markers()
        self.figures_publisher = self.create_publisher(String, self.figures_topic, 10)
        self.snapshot_subscription: Subscription | None = None
        self.bridge_seen_at: float | None = None
        self.readiness_timer = self.create_timer(
            0.02,
            self._subscribe_when_ready,
            clock=rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME),
        )

    def _subscribe_when_ready(self) -> None:
        """Subscribe to the snapshots only once the bridge and the recorded topics are matched.

        The bridge starts stepping when it sees this subscription, so creating it last means
        the first steps' snapshots, states and commands are not lost to discovery that is
        still under way (a reader only accepts samples from writers it has matched).
        Controllers that never appear are given up on after ``attach_timeout_s``.
        """
        if self.count_publishers(self.snapshot_topic) == 0:
            return
        now = time.monotonic()
        if self.bridge_seen_at is None:
            self.bridge_seen_at = now
        unmatched = [
            s.topic_name for s in self.recorded_subscriptions if s.get_publisher_count() == 0
        ]
        if unmatched and now - self.bridge_seen_at < self.attach_timeout_s:
            return
        if unmatched:
            self.get_logger().warning(f"recording without publishers on: {', '.join(unmatched)}")
        self.readiness_timer.cancel()
        self.snapshot_subscription = self.create_subscription(
            TrafficSnapshot, self.snapshot_topic, self._on_snapshot, SNAPSHOT_QOS, raw=True
        )

    def _ours(self, data: bytes) -> bool:
        """Whether a serialized state, command or snapshot belongs to the recorded episode."""
        episode = episode_of(data)
        if episode == self.episode_id or self.episode_id == 0:
            return True
        self.foreign_messages += 1
        self.get_logger().warning(
            f"not recording {self.foreign_messages} message(s) of another"
            f" episode ({episode}, not {self.episode_id})",
            throttle_duration_sec=5.0,
        )
        return False

    def _decodes(self, topic: str, data: bytes, decode):
        """``decode(data)``, or None (counted, logged) if ``data`` is not such a message."""
        try:
            return decode(data)
        except DecodeError as error:
            self.dropped.drop(topic, MALFORMED, str(error))
            return None

    def _recorder(self, topic: str, decode, owed: Owed):
        def write(data: bytes) -> None:
            if self.bag is None or self.finished:
                return
            message = self._decodes(topic, data, decode)
            if message is None or not self._ours(data):
                return
            self.bag.write(topic, stamp_ns_of(data), data)  # sim time, as the snapshot
            owed.bagged(message.step)
            self.last_recorded_at = time.monotonic()

        return write

    def _record_markers(self) -> None:
        """Bag the bridge's road (once) and vehicle markers (one array per published step,
        owed by the ledger like states and commands)."""
        assert self.bag is not None
        road, markers = (
            in_namespace(ROAD_TOPIC, self.namespace),
            in_namespace(MARKERS_TOPIC, self.namespace),
        )
        for topic in (road, markers):
            self.bag.add_topic(topic, "visualization_msgs/msg/MarkerArray")

        def marker_array(topic: str, data: bytes) -> MarkerArray | None:
            try:
                message = deserialize_message(data, MarkerArray)
            except Exception as error:  # what deserialize raises is not one type
                self.dropped.drop(topic, MALFORMED, str(error).splitlines()[0])
                return None
            if not message.markers:
                self.dropped.drop(topic, MALFORMED, "a marker array without markers")
                return None
            return message

        def on_road(data: bytes) -> None:
            if self.bag is None or self.finished or self.road_bagged:
                return
            if marker_array(road, data) is not None:
                self.road_bagged = True
                self.bag.write(road, 0, data)

        def on_markers(data: bytes) -> None:
            if self.bag is None or self.finished:
                return
            message = marker_array(markers, data)
            if message is None:
                return
            stamp = message.markers[0].header.stamp
            stamp_ns = nanoseconds(stamp.sec, stamp.nanosec)
            step = round(stamp_ns * 1e-9 / self.scenario.dt)
            if step in self.bagged_marker_steps:  # a second array for a step is not the bridge's
                self.dropped.drop(markers, MALFORMED, f"a second marker array for step {step}")
                return
            self.bagged_marker_steps.add(step)
            self.bag.write(markers, stamp_ns, data)
            self.ledger.markers.bagged(step)
            self.last_recorded_at = time.monotonic()

        self.recorded_subscriptions += [
            self.create_subscription(MarkerArray, road, on_road, ROAD_QOS, raw=True),
            self.create_subscription(MarkerArray, markers, on_markers, RECORD_QOS, raw=True),
        ]

    def _finish_when_quiet(self) -> None:
        """After the last snapshot: close once the bag holds every state and command the
        snapshots say were sent (``BagLedger``) and the recorded topics are quiet
        (FINAL_QUIET_S), or after FINAL_MAX_WAIT_S, saying what it closes without."""
        now = time.monotonic()
        states, commands, marker_arrays = self.ledger.owed()
        complete = states == commands == marker_arrays == 0
        if not (
            (complete and now - self.last_recorded_at >= FINAL_QUIET_S)
            or now - self.final_started_at >= FINAL_MAX_WAIT_S
        ):
            return
        if not complete:
            self.get_logger().warning(
                f"closing the bag without {states} states, {commands} commands and "
                f"{marker_arrays} marker arrays the snapshots say were sent (not received "
                f"within {FINAL_MAX_WAIT_S:.0f} s)"
            )
        assert self.final_timer is not None  # it runs this
        self.final_timer.cancel()
        self.finish()

    def _on_snapshot(self, data: bytes) -> None:
        if self.finished:
            return
        message = self._decodes(self.snapshot_topic, data, decode_snapshot)
        if message is None or (self.episode_id != 0 and not self._ours(data)):
            return
        problem = snapshot_problem(message, self.scenario.dt, self.scenario.steps, self.last_step)
        if problem is not None:
            self.dropped.drop(self.snapshot_topic, problem.kind, problem.reason)
            return
        if self.episode_id == 0:
            self.episode_id = message.episode_id  # the first usable snapshot fixes the episode
        if self.bag is not None:
            self.ledger.snapshot(
                message.step,
                {
                    vehicle.vehicle_id: message.fallback[index]
                    for index, vehicle in enumerate(message.vehicles)
                    if message.controllable[index]
                },
            )
            stamp_ns = nanoseconds(message.sec, message.nanosec)
            self.bag.write(
                self.clock_topic,
                stamp_ns,
                serialize_message(Clock(clock=Time(sec=message.sec, nanosec=message.nanosec))),
            )
            self.bag.write(self.snapshot_topic, stamp_ns, data)
        now = time.perf_counter()
        if self.first_wall is None:
            self.first_wall = now
            self.first_unix = time.time()
        self.last_wall = now
        states, applied = {}, {}
        for index, vehicle in enumerate(message.vehicles):
            states[vehicle.vehicle_id] = vehicle
            accel = message.applied_accel[index]
            if math.isfinite(accel):
                applied[vehicle.vehicle_id] = accel
            if message.controllable[index]:
                self.counts["fallback_steps"] += message.fallback[index]
                if message.fallback[index] and len(self.fallback_events) < FALLBACK_EVENTS_KEPT:
                    self.fallback_events.append([message.step, vehicle.vehicle_id])
                self.counts["clipped"] += message.clipped[index]
                self.counts["shield"] += message.shield_active[index]
                name = message.controller[index]
                if not message.fallback[index] and self.current.get(vehicle.vehicle_id) != name:
                    self.current[vehicle.vehicle_id] = name
                    self.timeline.append(
                        {"step": message.step, "vehicle": vehicle.vehicle_id, "controller": name}
                    )
        self.counts["collisions"] += len(message.collision_colliders)
        self.counts["rejected"] += message.rejected_commands
        self.counts["late"] += message.late_commands
        self.counts["foreign"] += message.foreign_commands
        self.counts["malformed_commands"] += message.malformed_commands
        self.counts["model_errors"] += message.model_errors
        self.counts["controller_dropped"] += message.controller_dropped_inputs
        self.metrics.add_step(message.step, states, applied)
        if self.trace is not None:
            self.trace.add(
                message.step,
                states,
                applied,
                {
                    vehicle.vehicle_id: message.controller[index]
                    for index, vehicle in enumerate(message.vehicles)
                    if message.controllable[index]
                },
            )
        self.last_step = message.step
        if message.step % max(1, round(1.0 / message.dt)) == 0:
            figures = {**self.metrics.summary()["controlled"], "step": message.step}
            publish(self.figures_publisher, String(data=json.dumps(figures)), self.get_logger())
        if message.step + 1 >= self.scenario.steps and self.final_timer is None:
            if self.bag is None:
                self.finish()
                return
            self.final_started_at = self.last_recorded_at = time.monotonic()
            self.final_timer = self.create_timer(
                0.05,
                self._finish_when_quiet,
                clock=rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME),
            )

    def experiment_that_drove(self):
        """The experiment as it ran: each vehicle's first model that drove, its parameters.

        A vehicle that no controller ever drove is labelled ``sumo`` (SUMO's model drove it).
        """
        first: dict[str, str] = {}
        for entry in self.timeline:
            first.setdefault(entry["vehicle"], entry["controller"])
        assignment = {v: first.get(v, SUMO_MODEL) for v in self.ids}
        names = set(assignment.values())
        label = next(iter(names)) if len(names) == 1 else mapping_label(assignment)
        known = {
            v: m if m in MODELS else SUMO_MODEL  # a model only a foreign peer knows
            for v, m in assignment.items()
        }
        in_use = set(known.values())
        values = {
            f"{model}.{name}": value
            for model in sorted(in_use & set(self.model_values))
            for name, value in self.model_values[model].items()
        }
        experiment = make_experiment(
            self.scenario_name, known, {**self.settings.values(), **values}
        )
        return replace(experiment, controller_label=label)

    def finish(self) -> None:
        """Close the bag and write the summary (once)."""
        if self.finished:
            return
        self.finished = True
        if self.bag is not None:
            self.bag.close()
        dropped = self.malformed_messages()
        if any(dropped.values()) or self.counts["model_errors"]:
            self.get_logger().warning(
                "malformed messages dropped: "
                + ", ".join(f"{n} by the {role}" for role, n in dropped.items())
                + f" (recorder: {self.dropped.describe()}); model errors: "
                f"{self.counts['model_errors']}"
            )
        if not self.summary_path:
            self.get_logger().info(f"recorded {self.last_step + 1} steps")
            return
        wall = (self.last_wall - self.first_wall) if self.first_wall is not None else 0.0
        summary = build_summary(
            self.experiment_that_drove(),
            "ros",
            wall,
            self.counts["fallback_steps"],
            self.counts["clipped"],
            self.counts["rejected"],
            self.counts["collisions"],
            self.metrics,
            self.counts["shield"],
        )
        summary["steps_recorded"] = self.last_step + 1
        summary["late_commands"] = self.counts["late"]
        summary["foreign_commands"] = self.counts["foreign"]
        summary["foreign_messages_not_recorded"] = self.foreign_messages
        summary["malformed_messages"] = self.malformed_messages()
        summary["dropped_by_recorder"] = dict(self.dropped.counts)
        summary["model_errors"] = self.counts["model_errors"]
        summary["episode_id"] = self.episode_id
        summary["controller_timeline"] = self.timeline
        summary["fallback_events"] = self.fallback_events  # the first [step, vehicle] pairs
        summary["first_snapshot_unix"] = self.first_unix
        if self.bag is not None:
            summary["bag"] = str(Path(self.bag_path).resolve())
        if self.trace is not None and self.trace.steps:
            where = self.trace_path or trace_beside(self.summary_path)
            summary["trace"] = str(self.trace.save(where).resolve())
        path = Path(self.summary_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(summary, indent=2) + "\n")
        self.get_logger().info(f"summary of {self.last_step + 1} steps written to {path}")

    def malformed_messages(self) -> dict[str, int]:
        """Hostile input dropped, per role: the bridge's (undecodable commands) and the
        controllers' (as the snapshots report them) and this node's own."""
        return {
            "bridge": self.counts["malformed_commands"],
            "controllers": self.counts["controller_dropped"],
            "recorder": self.dropped.total,
        }


def main() -> int:
    stop = []

    def request_stop(signum: int, frame: object) -> None:
        stop.append(signum)  # acted on between callbacks: a snapshot is never half-recorded

    def spin() -> None:
        signal.signal(signal.SIGINT, request_stop)
        signal.signal(signal.SIGTERM, request_stop)
        node = RecorderNode()
        try:
            spin_events(node, until=lambda: bool(stop) or node.finished)
        finally:
            node.finish()
            limit_teardown()  # after the bag and summary are written, however long that takes
            node.destroy_node()

    return run_node(spin, "recorder_node", own_signals=True)


if __name__ == "__main__":
    sys.exit(main())
