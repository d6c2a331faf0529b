"""SUMO bridge node: the one libsumo World of the graph.

Publishes ``/clock``, ``/vehicles/<id>/state`` per controllable vehicle and
``/traffic/snapshot`` every step (with ``markers``, the road and the vehicles as
``visualization_msgs`` markers too: ``cf_bridge.markers``); subscribes
``/vehicles/<id>/cmd_accel``. When a controllable vehicle leaves the network it publishes,
once and before that step's states, the step on ``/vehicles/<id>/departed``: centralized
controllers then stop waiting for it.

Lockstep (default): publish step k, wait until every attached controller (a node that
publishes the vehicle's commands and takes its states) has answered step k or
``command_timeout_s`` (wall clock) passed, apply, advance. A vehicle without an answer is
driven by SUMO's own model that step (a fallback step); late answers for an older step are
discarded and counted. Real time:
step on a wall-clock period (``real_time_factor``) with the freshest command.
Scheduled swaps (``swap_schedule``: ``"T:VEHICLE=MODEL"``) are made through the controller
nodes' parameter services just before step round(T/dt) is published, so they land exactly.

Every state and snapshot carries the run's ``episode_id`` (a parameter; 0: drawn at random at
start) and a command is applied only if it echoes it: commands of another graph on the same
domain, a replayed bag or a hand-published message are rejected and counted as foreign.
Each step's ``/clock`` goes out before that step's states (while anything subscribes to it).
A message on a command topic that does not decode is dropped and counted (the snapshot's
``malformed_commands``), with a warning per topic at most every 5 s; the node runs on. A
command whose model failed (``model_failed``) drives nothing: SUMO's model does (a fallback
step), and it is counted in the snapshot's ``model_errors``.

The decisions are made in plain modules without ROS, tested by hand: ``cf_bridge.lockstep``
(which commands count, the wait, attached controllers, departures) and ``cf_bridge.snapshot``
(the snapshot of a step); this node moves messages, reads the clock, spins and logs.
"""

from __future__ import annotations

import json
import secrets
import sys
import time

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from std_msgs.msg import UInt64

from cf_bridge.lockstep import (  # noqa: I100
    AttachTracker,
    CommandInbox,
    LockstepWait,
    newly_departed,
    one_node_controls,
    recorder_listening,
    step_commands,
)
from cf_bridge.scene_publisher import ScenePublisher
from cf_bridge.snapshot import assemble_snapshot
from cf_common.cdr import DecodeError, decode_command, encode_snapshot, encode_vehicle_state
from cf_common.conversions import sim_time
from cf_common.input_checks import MALFORMED, DroppedInputs
from cf_common.node_plan import CONTROLLABLE_IDS_PARAMETER, RECORDER_NODE, controller_node_name
from cf_common.parameters import declare_plain, descriptor
from cf_common.process import (
    SWAP_TIMEOUT_S,
    NodeFailure,
    interrupt_on_signals,
    limit_teardown,
    run_node,
)
from cf_common.publishing import (
    acknowledge_before_exit,
    compatible_subscribers,
    endpoint_nodes,
    every_discovered_matched,
    publish,
)
from cf_common.qos import (
    CLOCK_QOS,
    CLOCK_TOPIC,
    CONTROL_QOS,
    CONTROL_WRITE_QOS,
    DEPARTURE_QOS,
    EPISODE_END_QOS,
    EPISODE_END_TOPIC,
    SNAPSHOT_QOS,
    SNAPSHOT_TOPIC,
    command_topic,
    departure_topic,
    in_namespace,
    state_topic,
)
from cf_common.run_settings import declare_marker_settings, declare_run_settings
from cf_core.parameters import ParameterError, Spec
from cf_harness.settings import shield_assumption_warning
from cf_msgs.msg import AccelCommand, TrafficSnapshot, VehicleState
from policies.swaps import parse_swap
from sumo_bridge.scenarios import build_scenario
from sumo_bridge.world import World

MODES = ("lockstep", "realtime")


def write_step_stats(path: str, step_times: list[float], wait_times: list[float]) -> None:
    """Median and p99 of the wall time per step and of the wait for commands (ms)."""

    def figures(values: list[float]) -> dict:
        if not values:
            return {}
        ordered = sorted(values)
        pick = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1e3  # noqa: E731
        return {
            "median_ms": pick(0.5),
            "p99_ms": pick(0.99),
            "mean_ms": sum(values) / len(values) * 1e3,
            "max_ms": ordered[-1] * 1e3,
        }

    with open(path, "w") as handle:
        json.dump(
            {
                "steps": len(step_times),
                "step": figures(step_times),
                "wait_for_commands": figures(wait_times),
            },
            handle,
            indent=2,
        )


class BridgeNode(Node):
    """Owns the World; publishes states and snapshots; applies commands."""

    def __init__(self) -> None:
        super().__init__("sumo_bridge")
        self.namespace = self.get_namespace()  # a run's --namespace: its topics under it
        self.snapshot_topic = in_namespace(SNAPSHOT_TOPIC, self.namespace)
        self.episode_end_topic = in_namespace(EPISODE_END_TOPIC, self.namespace)
        self.clock_topic = in_namespace(CLOCK_TOPIC, self.namespace)
        self.settings = declare_run_settings(self)
        self.scenario_name, self.scenario = self.settings.scenario_name, self.settings.scenario
        self.mode = declare_plain(self, "mode", "lockstep", "lockstep or realtime", read_only=True)
        if self.mode not in MODES:
            raise ParameterError(
                f"parameter 'mode': '{self.mode}' is not one of lockstep, realtime"
            )
        self.command_timeout_s = declare_plain(
            self,
            "command_timeout_s",
            1.0,
            "wall-clock wait for a command before the fallback "
            "drives (s); may be changed while running",
            minimum=0.001,
            maximum=60.0,
        )
        self.episode_id = (
            declare_plain(
                self,
                "episode_id",
                0,
                "id every state carries and every applied command must "
                "echo (0: drawn at random at start)",
                read_only=True,
                minimum=0,
                maximum=2**63 - 1,
            )
            or secrets.randbits(63)
            or 1
        )
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.attach_timeout_s = declare_plain(
            self,
            "attach_timeout_s",
            20.0,
            "wait at start for every controller and the recorder to appear (s)",
            read_only=True,
            minimum=0.0,
            maximum=600.0,
        )
        self.wait_for_recorder = declare_plain(
            self,
            "wait_for_recorder",
            True,
            "do not start before the recorder takes the snapshots",
            read_only=True,
        )
        self.recorder_node = declare_plain(
            self,
            "recorder_node",
            RECORDER_NODE,
            "the node name whose /traffic/snapshot "
            "subscription lets the bridge start ('': any subscriber's)",
            read_only=True,
        )
        self.real_time_factor = declare_plain(
            self,
            "real_time_factor",
            1.0,
            "realtime mode: simulated seconds per wall second",
            read_only=True,
            minimum=0.01,
            maximum=1000.0,
        )
        self.stats_path = declare_plain(
            self,
            "stats_path",
            "",
            "write per-step timing statistics (JSON) here at the end ('' for none)",
            read_only=True,
        )
        swaps = declare_plain(
            self,
            "swap_schedule",
            [""],
            "model changes 'T:VEHICLE=MODEL' or 'T:MODEL' (all vehicles)",
            read_only=True,
        )
        self.swaps = sorted(
            (parse_swap(s, self.scenario.dt) for s in swaps if s), key=lambda s: s.step
        )
        self.swap_failures: list[str] = []  # the bridge exits 1 naming them after the episode
        self.built = build_scenario(self.scenario_name, self.scenario, self.settings.control)
        self.world = World(self.built, self.settings.runtime)
        caution = shield_assumption_warning(self.built, self.settings.control)
        if caution is not None:
            self.get_logger().warning(caution)
        self.ids = self.built.controllable_ids
        # what scripts/swap.py --all waits for: a controller per controllable vehicle
        self.declare_parameter(
            CONTROLLABLE_IDS_PARAMETER,
            list(self.ids) or [""],
            descriptor(
                list,
                Spec(
                    help="the scenario's controllable vehicles (set by the "
                    "bridge; a controller node per vehicle drives them)"
                ),
                read_only=True,
            ),
            ignore_override=True,
        )
        self.clock_publisher = self.create_publisher(Clock, self.clock_topic, CLOCK_QOS)
        self.end_publisher = self.create_publisher(UInt64, self.episode_end_topic, EPISODE_END_QOS)
        self.snapshot_publisher = self.create_publisher(
            TrafficSnapshot, self.snapshot_topic, SNAPSHOT_QOS
        )
        self.state_publishers = {
            v: self.create_publisher(
                VehicleState, state_topic(v, self.namespace), CONTROL_WRITE_QOS
            )
            for v in self.ids
        }
        self.departure_publishers = {
            v: self.create_publisher(UInt64, departure_topic(v, self.namespace), DEPARTURE_QOS)
            for v in self.ids
        }
        markers, marker_period_steps = declare_marker_settings(self)
        self.scene = ScenePublisher(self, self.world, marker_period_steps) if markers else None
        self.departed: set[str] = set()
        self.inbox = CommandInbox(self.episode_id, lockstep=self.mode == "lockstep")
        self.dropped = DroppedInputs(self.get_logger())
        self.command_subscriptions = {
            v: self.create_subscription(  # raw: cf_common.cdr
                AccelCommand,
                command_topic(v, self.namespace),
                # mypy cannot type a lambda whose default binds the vehicle
                lambda data, v=v: self._on_command(v, data),  # type: ignore[misc]
                CONTROL_QOS,
                raw=True,
            )
            for v in self.ids
        }
        self.attach = AttachTracker()
        self.publisher_counts: dict[str, int] = {}  # per command topic, at the last refresh
        self.executor_ = EventsExecutor()  # C++ dispatch: see cf_common.process.spin_events
        self.executor_.add_node(self)
        self.clients_: dict[str, AsyncParameterClient] = {}

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        """The one writable parameter takes effect from the next step's wait."""
        for parameter in parameters:
            if parameter.name == "command_timeout_s":
                self.command_timeout_s = parameter.value
                self.get_logger().info(f"command_timeout_s is now {parameter.value} s")

    # ---------------------------------------------------------------- commands
    def _on_command(self, vehicle_id: str, data: bytes) -> None:
        """Judge a command for the current step; count and drop what does not decode."""
        try:
            message = decode_command(data)
        except DecodeError as error:
            self.inbox.note_malformed()
            self.dropped.drop(command_topic(vehicle_id, self.namespace), MALFORMED, str(error))
            return
        self.inbox.offer(vehicle_id, message, self.world.step_index)

    def attached(self) -> set[str]:
        """Vehicles with a live controller: a matched publisher on their command topic, of a
        node that also takes their states (``lockstep.one_node_controls``).

        Asked of DDS at most every ``AttachTracker.refresh_s`` of wall time (see there); the
        graph is looked up only for a vehicle whose publisher count changed, or that is not
        yet attached.
        """
        now = time.monotonic()
        if self.attach.due(now):
            counts = {v: s.get_publisher_count() for v, s in self.command_subscriptions.items()}
            live = {
                v
                for v, count in counts.items()
                if count > 0
                and (
                    (v in self.attach.attached and self.publisher_counts.get(v) == count)
                    or self._controlled(v)
                )
            }
            self.publisher_counts = counts
            change = self.attach.update(live, now, self.departed)
            for vehicle_id in change.gone:
                self.get_logger().warning(
                    f"step {self.world.step_index}: the controller of "
                    f"{vehicle_id} is gone; SUMO drives it"
                )
            for vehicle_id in change.joined:
                self.get_logger().info(
                    f"step {self.world.step_index}: a controller for {vehicle_id} attached"
                )
        return self.attach.attached

    def _controlled(self, vehicle_id: str) -> bool:
        """One node in the graph publishes ``vehicle_id``'s commands and takes its states."""
        return one_node_controls(
            endpoint_nodes(
                self.get_publishers_info_by_topic(command_topic(vehicle_id, self.namespace))
            ),
            endpoint_nodes(
                self.get_subscriptions_info_by_topic(state_topic(vehicle_id, self.namespace))
            ),
        )

    def _controller_ready(self, vehicle_id: str) -> bool:
        """A controller takes ``vehicle_id``'s states and publishes its commands, and every
        subscriber the graph shows on its state topic is matched to this node's publisher."""
        if self.command_subscriptions[vehicle_id].get_publisher_count() == 0:
            return False
        subscribers = compatible_subscribers(self, state_topic(vehicle_id, self.namespace))
        return (
            subscribers is not None
            and every_discovered_matched(
                self.state_publishers[vehicle_id].get_subscription_count(), len(subscribers)
            )
            and self._controlled(vehicle_id)
        )

    def _recorder_ready(self) -> bool:
        """The recorder's snapshot subscription is matched (``lockstep.recorder_listening``)."""
        subscribers = compatible_subscribers(self, self.snapshot_topic)
        return subscribers is not None and recorder_listening(
            self.snapshot_publisher.get_subscription_count(), subscribers, self.recorder_node
        )

    def wait_for_graph(self) -> None:
        """Wait until every controller and the recorder are matched, or the attach timeout
        (the command timeout if longer).

        Matched to this node's own endpoints (state publisher, command subscription), not
        merely discovered in the graph: a state published to a subscriber that is known but
        not yet matched can miss it, and step 0 would then fall back to SUMO's model. Only a
        node that takes the states and publishes the commands counts as a vehicle's
        controller, and only the recorder's snapshot subscription (``recorder_node``) lets
        the bridge start: a ``ros2 topic pub`` or ``ros2 topic echo`` started first does not.
        """
        # as patient as step 0 (lockstep.step_timeout): a run told to wait 60 s for a
        # command must not start without a controller that took 25 s to come up
        deadline = time.monotonic() + max(self.attach_timeout_s, self.command_timeout_s)
        ready: set[str] = set()
        recorder = not self.wait_for_recorder
        while time.monotonic() < deadline:
            ready |= {v for v in self.ids if v not in ready and self._controller_ready(v)}
            recorder = recorder or self._recorder_ready()
            if recorder and len(ready) == len(self.ids):
                return
            self.executor_.spin_once(timeout_sec=0.02)
        missing = [v for v in self.ids if v not in ready]
        if missing:
            self.get_logger().warning(f"starting without controllers for: {', '.join(missing)}")
        if not recorder:
            self.get_logger().warning(
                "starting without a recorder: no matched subscription of "
                f"{self.recorder_node or 'any node'} on {self.snapshot_topic}"
            )

    # ------------------------------------------------------------------- swaps
    def _apply_swaps(self, step: int) -> None:
        while self.swaps and self.swaps[0].step <= step:
            swap = self.swaps.pop(0)
            for vehicle_id in [swap.vehicle] if swap.vehicle else self.ids:
                node_name = controller_node_name(vehicle_id)
                client = self.clients_.get(node_name)
                if client is None:
                    client = self.clients_[node_name] = AsyncParameterClient(self, node_name)
                if not client.wait_for_services(timeout_sec=SWAP_TIMEOUT_S):
                    self.get_logger().error(f"swap at step {step}: {node_name} not reachable")
                    self.swap_failures.append(f"{vehicle_id} at step {step}: not reachable")
                    continue
                future = client.set_parameters([Parameter("model", value=swap.model)])
                self.executor_.spin_until_future_complete(future, timeout_sec=SWAP_TIMEOUT_S)
                result = future.result()
                ok = result is not None and all(r.successful for r in result.results)
                self.get_logger().info(
                    f"step {step}: {vehicle_id} -> {swap.model}" + ("" if ok else " (rejected)")
                )
                if not ok:
                    reason = (
                        "no answer"
                        if result is None
                        else "; ".join(r.reason for r in result.results if not r.successful)
                    )
                    self.swap_failures.append(f"{vehicle_id} at step {step}: {reason}")

    # -------------------------------------------------------------------- loop
    def _publish_step(self, states: dict) -> None:
        """/clock, departures, then the step's states (each carries its own stamp).

        /clock only while something takes it (no node of ours does; ``ros2 topic echo``, a
        ``use_sim_time`` node or ``ros2 bag record`` would): a publish nobody reads costs the
        bridge a DDS write on every step's critical path, and a late subscriber of this
        volatile topic never gets an earlier step's clock either way."""
        if self.clock_publisher.get_subscription_count() > 0:
            publish(
                self.clock_publisher, Clock(clock=sim_time(self.world.time_s)), self.get_logger()
            )
        for vehicle_id in newly_departed(self.ids, states, self.departed):
            self.departed.add(vehicle_id)
            publish(
                self.departure_publishers[vehicle_id],
                UInt64(data=self.world.step_index),
                self.get_logger(),
            )
        for vehicle_id in self.ids:
            state = states.get(vehicle_id)
            if state is not None:
                publish(
                    self.state_publishers[vehicle_id],
                    encode_vehicle_state(state, self.episode_id),
                    self.get_logger(),
                )

    def _wait_lockstep(self, step: int, present: dict) -> None:
        """Wait for every attached controller whose vehicle is in the network this step."""
        wait = LockstepWait.begin(
            step,
            self.attached(),
            present,
            time.monotonic(),
            self.command_timeout_s,
            self.attach_timeout_s,
        )
        while not wait.complete(self.inbox.received):
            remaining = wait.remaining(time.monotonic())
            if remaining <= 0.0:
                self.get_logger().warning(
                    f"step {step}: no command from "
                    f"{', '.join(wait.missing(self.inbox.received))} within "
                    f"{wait.timeout_s} s; SUMO drives them",
                    throttle_duration_sec=5.0,
                )
                return
            self.executor_.spin_once(timeout_sec=remaining)

    def _start_step(self, states: dict) -> float:
        """Apply the step's swaps, forget the last step's commands, publish; the start time."""
        self._apply_swaps(self.world.step_index)
        self.inbox.new_step()
        started = time.perf_counter()
        self._publish_step(states)
        return started

    def run(self) -> None:
        """Run the whole episode, then flush the snapshots.

        Step k's snapshot is built and published after step k+1's states have gone out, so
        its cost overlaps the controllers' work instead of adding to the step's round trip.
        """
        controllable = frozenset(self.ids)
        self.get_logger().info(
            f"episode {self.episode_id}: {self.scenario_name}, "
            f"{len(self.ids)} controllable vehicles, {self.mode}"
        )
        self.wait_for_graph()
        states = self.world.reset()
        period = self.built.dt / self.real_time_factor
        next_tick = time.monotonic()
        step_times, wait_times = [], []
        try:
            if self.scene is not None:
                self.scene.publish_road()
            started = self._start_step(states)
            if self.scene is not None:
                self.scene.read_poses()
            while not self.world.done and rclpy.ok():
                step = self.world.step_index
                if self.mode == "lockstep":
                    self._wait_lockstep(step, states)
                    wait_times.append(time.perf_counter() - started)
                else:
                    next_tick += period
                    while (remaining := next_tick - time.monotonic()) > 0.0:
                        self.executor_.spin_once(timeout_sec=remaining)
                given = step_commands(self.inbox.source(step))
                outcome = self.world.step(given.commands, given.sumo_driven, given.shielded)
                snapshot_states, states = states, self.world.states()
                counts = self.inbox.close_step(len(outcome.rejected))
                if counts.first_foreign:
                    self.get_logger().warning(
                        f"step {step}: rejected a command of another episode (not "
                        f"{self.episode_id}): another graph on this domain, a replayed bag or "
                        "a hand-published message"
                    )
                step_times.append(time.perf_counter() - started)
                if not self.world.done:
                    started = self._start_step(states)
                    if self.scene is not None:  # while the controllers work on the step
                        self.scene.read_poses()
                snapshot = assemble_snapshot(
                    snapshot_states,
                    outcome,
                    controllable=controllable,
                    names=given.names,
                    shielded=given.shielded,
                    counts=counts,
                    episode_id=self.episode_id,
                    dt=self.built.dt,
                )
                if self.scene is not None:
                    self.scene.publish_step(snapshot)
                publish(self.snapshot_publisher, encode_snapshot(snapshot), self.get_logger())
            # the episode is over: controllers started by hand end with it
            publish(self.end_publisher, UInt64(data=self.episode_id), self.get_logger())
            acknowledge_before_exit(
                [self.snapshot_publisher, *self.state_publishers.values(), self.end_publisher],
                self.get_logger(),
                "the last step",
            )
            counters = self.world.counters
            self.get_logger().info(
                f"done: {self.world.step_index} steps, {counters.collisions} collisions, "
                f"{counters.fallback_steps} fallback steps, {self.inbox.late_total} late commands, "
                f"{self.inbox.foreign_total} foreign commands, {self.inbox.malformed_total} "
                f"malformed messages on command topics, {self.inbox.model_errors_total} model "
                f"errors, {self.inbox.controller_dropped_total} inputs dropped by controllers"
            )
            if self.stats_path:
                write_step_stats(self.stats_path, step_times, wait_times)
            if self.swap_failures:  # the episode is whole; the run did not do what it was told
                raise NodeFailure("scheduled swaps failed: " + "; ".join(self.swap_failures))
        finally:
            self.world.close()


def main() -> int:
    def spin() -> None:
        interrupt_on_signals()
        node = BridgeNode()
        try:
            node.run()
        finally:
            limit_teardown()
            node.executor_.shutdown()
            node.destroy_node()

    return run_node(spin, "bridge_node", own_signals=True)


if __name__ == "__main__":
    sys.exit(main())
