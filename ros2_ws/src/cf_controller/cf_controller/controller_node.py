"""Controller node: subscribes one vehicle's state, publishes its acceleration command.

A centralized (CL) policy needs its whole group's states: with such a model the node also
subscribes to the other group members' state topics (the group: its policy's training
size of consecutive vehicles av_<i>, of ``num_controlled``) and answers once it holds every
member's state of the step, sending only its own vehicle's share of the joint action. A
member the bridge has announced on ``/vehicles/<id>/departed`` is left out from that step
on, so the answer never depends on a wall-clock wait; ``member_timeout_s`` is only the
last resort for a member that neither sends states nor is announced.

Parameters: ``vehicle_id`` (read-only), ``model`` (any registry name), ``dt`` and
``target_headway`` (read-only, from the scenario), and every model's own parameters as
``MODEL.NAME``. Changing ``model`` or a model parameter while running takes effect from
the next state; an invalid value is rejected with its reason and the old model keeps
driving. Each command echoes the state's step and episode_id and names the model that
produced it. With ``episode_id`` set (the graph runner and the launch files set it), states
of any other episode (another graph on the domain, a replayed bag) are counted and ignored.

Hostile input: a state (or departure notice) that does not decode, has a NaN, infinite or
physically impossible field, or is another vehicle's on a vehicle's topic, is counted, logged
(at most every 5 s per topic and kind) and dropped: no command answers it
(``cf_common.input_checks``). The next command reports how many were dropped since the
previous one (``dropped_inputs``), so the counts reach the bridge's snapshots and the summary.
A model that raises, or returns a non-finite acceleration, does not stop the node: that
step's command says so (``model_failed``, accel NaN), SUMO's model drives the vehicle for the
step (a fallback step), an error naming the vehicle and the model is logged (at most every
5 s), and the node answers the next state as usual.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import UInt64

from cf_common.cdr import (
    Command,
    DecodeError,
    decode_uint64,
    decode_vehicle_state,
    encode_command,
    episode_of,
    time_parts,
)
from cf_common.input_checks import LOG_EVERY_S, MALFORMED, NON_FINITE, DroppedInputs, state_problem
from cf_common.parameters import declare_from_specs, declare_plain
from cf_common.process import limit_teardown, run_node, spin_events, stop_on_signals
from cf_common.publishing import (
    acknowledge_before_exit,
    publish,
    reaches_every_subscriber,
)
from cf_common.qos import (
    CONTROL_QOS,
    CONTROL_WRITE_QOS,
    DEPARTURE_READ_QOS,
    EPISODE_END_QOS,
    EPISODE_END_TOPIC,
    command_topic,
    departure_topic,
    in_namespace,
    state_topic,
)
from cf_controller.group import GroupCollection, Readiness
from cf_core.control_settings import ControlSettings
from cf_core.parameters import ParameterError, from_values
from cf_core.vehicle_state import VehicleState
from cf_msgs.msg import AccelCommand, VehicleState as VehicleStateMsg
from policies.models.rl import group_members
from policies.observation import Observation
from policies.registry import MODELS, Controller, make_controller
from policies.safety import shield, shield_parameters

if TYPE_CHECKING:
    from rclpy.publisher import Publisher
    from rclpy.timer import Timer

# First command: wait up to this long for our publisher to match every subscriber the graph
# shows on the command topic, the bridge's among them (the wait ends as soon as it has):
# matching only the recorder's (which bags commands) once let the first command miss the
# bridge. The bridge starts once *its* side has
# matched us; DDS matches each side on its own, and under load ours can lag by seconds: with
# 2 s, beside two CPU burners, a first command went out unmatched and was lost (step 0 fell
# back). It waits the whole time only for states from a source that takes no commands.
MATCH_WAIT_S = 30.0
STEADY_CLOCK = Clock(clock_type=ClockType.STEADY_TIME)
ATTACH_BACKSTOP_S = 0.5  # the attach check's period when no matched event came


class ControllerNode(Node):
    """One vehicle's controller."""

    def __init__(
        self, node_name: str = "controller", vehicle_id: str | None = None, **kwargs: Any
    ) -> None:
        overrides = kwargs.pop("parameter_overrides", [])
        if vehicle_id is not None:
            overrides = [*overrides, Parameter("vehicle_id", value=vehicle_id)]
        super().__init__(node_name, parameter_overrides=overrides, **kwargs)
        self.namespace = self.get_namespace()  # a run's --namespace: its topics under it
        self.episode_end_topic = in_namespace(EPISODE_END_TOPIC, self.namespace)
        self.vehicle_id = declare_plain(
            self, "vehicle_id", "", "SUMO id of the vehicle this node drives", read_only=True
        )
        if not self.vehicle_id:
            raise ParameterError("parameter 'vehicle_id' must be set (e.g. -p vehicle_id:=av_0)")
        self.dt = declare_plain(
            self, "dt", 0.1, "simulation step length (s)", read_only=True, minimum=0.01, maximum=1.0
        )
        # the run's control settings: target headway and shield (safety_shield writable)
        self.control = from_values(ControlSettings, declare_from_specs(self, ControlSettings))
        self.target_headway = self.control.target_headway
        self.num_controlled = declare_plain(
            self,
            "num_controlled",
            5,
            "controllable vehicles of the scenario (groups of centralized policies)",
            read_only=True,
            minimum=1,
            maximum=100000,
        )
        self.member_timeout_s = declare_plain(
            self,
            "member_timeout_s",
            1.0,
            "centralized models: wall-clock wait for a group "
            "member that neither sent its state nor was announced departed (s)",
            minimum=0.01,
            maximum=600.0,
        )
        self.accel_min = declare_plain(
            self,
            "accel_min",
            -3.0,
            "actuator braking limit the bridge clips to (m/s^2)",
            read_only=True,
            minimum=-20.0,
            maximum=0.0,
        )
        self.shield = shield_parameters(self.control, self.accel_min)
        self.episode_id = declare_plain(
            self,
            "episode_id",
            0,
            "answer only states of this episode (0: of any episode, echoing theirs)",
            read_only=True,
            minimum=0,
            maximum=2**63 - 1,
        )
        self.foreign_states = 0
        self.dropped = DroppedInputs(self.get_logger())
        self.model_errors = 0
        self._model_error_logged_at = -math.inf
        self._episode = self.episode_id  # the episode of the states being answered
        self.stay_after_episode = declare_plain(
            self,
            "stay_after_episode",
            False,
            "keep running once the bridge has ended the "
            "episode (for the next one); default: end with it, exit status 0",
            read_only=True,
        )
        self.episode_over = False  # the bridge ended the episode this node drove in
        if not self.stay_after_episode:
            self._end_subscription = self.create_subscription(
                UInt64, self.episode_end_topic, self._on_episode_end_data, EPISODE_END_QOS, raw=True
            )
        model = declare_plain(self, "model", "idm", "car-following model: " + ", ".join(MODELS))
        for name, spec in MODELS.items():
            if spec.parameters is not None:
                defaults = {"time_headway": self.target_headway}
                declare_from_specs(self, spec.parameters, prefix=f"{name}.", defaults=defaults)
        self.controller: Controller = self._build(model, {})
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.publisher: Publisher | None = None  # made once our states are matched: _attach
        self.subscription = self.create_subscription(  # raw: decoded by cf_common.cdr
            VehicleStateMsg,
            state_topic(self.vehicle_id, self.namespace),
            # raw=True: rclpy passes the serialized bytes, which its types do not say
            lambda data: self._on_state_data(data, self.vehicle_id, self._on_state),  # type: ignore[arg-type]
            CONTROL_QOS,
            raw=True,
            event_callbacks=self._on_matched_events(),
        )
        self._matched = False
        self._group_subscriptions: dict[str, Any] = {}
        self._collection = GroupCollection(self.vehicle_id)  # cf_controller.group
        self._departure_subscriptions: dict[str, Any] = {}
        self._member_timer: Timer | None = None
        self._update_group()
        # a state publisher's match calls _attach at once (event_callbacks); the timer is
        # the backstop, slow: 200 waiting controllers polling every 20 ms took a third of
        # a core each (docs/PERFORMANCE.md, scaling)
        self._attach_timer = self.create_timer(ATTACH_BACKSTOP_S, self._attach, clock=STEADY_CLOCK)
        self.get_logger().info(f"driving {self.vehicle_id} with {self.controller.name}")

    def _on_matched_events(self) -> SubscriptionEventCallbacks:
        """A state subscription's matched event: try to attach (no polling needed)."""
        return SubscriptionEventCallbacks(matched=lambda status: self._attach())

    def _attach(self) -> None:
        """Offer commands (create the command publisher) once every state topic this
        controller needs has a matched publisher.

        The bridge counts a vehicle's controller as attached once it sees its command
        publisher (of a node that also takes the vehicle's states), and then starts
        stepping: a centralized controller that announced itself before its group members'
        states reached it would miss their first step.
        """
        subscriptions = [
            self.subscription,
            *(
                s
                for v, s in self._group_subscriptions.items()
                if v not in self._collection.departed
            ),
        ]
        if self.publisher is None and all(s.get_publisher_count() > 0 for s in subscriptions):
            self._offer_commands()

    def _offer_commands(self) -> None:
        """Create the command publisher (once); the attach timer has done its job."""
        self._attach_timer.cancel()
        if self.publisher is None:
            self.publisher = self.create_publisher(
                AccelCommand, command_topic(self.vehicle_id, self.namespace), CONTROL_WRITE_QOS
            )

    # ------------------------------------------------------------- parameters
    def _model_values(self, model: str, changes: dict[str, Any]) -> dict[str, Any]:
        spec = MODELS[model]
        if spec.parameters is None:
            return {}
        prefix = f"{model}."
        values = {}
        for full, parameter in self._parameters.items():
            if full.startswith(prefix):
                values[full[len(prefix) :]] = parameter.value
        for full, value in changes.items():
            if full.startswith(prefix):
                values[full[len(prefix) :]] = value
        return values

    def _build(self, model: str, changes: dict[str, Any]) -> Controller:
        if model not in MODELS:
            make_controller(model)  # raises the one-line "unknown model" error
        return make_controller(
            model, self._model_values(model, changes), target_headway=self.target_headway
        )

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        model = changes.get("model", self.get_parameter("model").value)
        try:
            self._build(model, changes)
            for name in changes:  # a change to a model not in use must be valid too
                owner = name.split(".", 1)[0]
                if "." in name and owner != model and owner in MODELS:
                    self._build(owner, changes)
        except ParameterError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: list[Parameter]) -> None:
        self.control = replace(
            self.control, safety_shield=self.get_parameter("safety_shield").value
        )
        self.member_timeout_s = self.get_parameter("member_timeout_s").value
        self.controller = self._build(self.get_parameter("model").value, {})
        self._update_group()
        self.get_logger().info(f"{self.vehicle_id} now driven by {self.controller.name}")

    def group(self) -> list[str]:
        """The vehicles whose joint observation a centralized policy needs (ours included)."""
        if not self.controller.joint:
            return [self.vehicle_id]
        return group_members(self.vehicle_id, self.controller.policy.agents, self.num_controlled)

    def _update_group(self) -> None:
        wanted = set(self.group()) - {self.vehicle_id}
        for vehicle_id in list(self._group_subscriptions):
            if vehicle_id not in wanted:
                self.destroy_subscription(self._group_subscriptions.pop(vehicle_id))
                self.destroy_subscription(self._departure_subscriptions.pop(vehicle_id))
        for vehicle_id in wanted - set(self._group_subscriptions):
            self._group_subscriptions[vehicle_id] = self.create_subscription(
                VehicleStateMsg,
                state_topic(vehicle_id, self.namespace),
                # mypy cannot type a lambda whose default binds the vehicle
                lambda data, v=vehicle_id: self._on_state_data(data, v, self._collect),  # type: ignore[misc]
                CONTROL_QOS,
                raw=True,
                event_callbacks=self._on_matched_events(),
            )
            self._departure_subscriptions[vehicle_id] = self.create_subscription(
                UInt64,
                departure_topic(vehicle_id, self.namespace),
                lambda data, v=vehicle_id: self._on_departure_data(v, data),  # type: ignore[misc]
                DEPARTURE_READ_QOS,
                raw=True,
            )
        self._collection.clear()

    # ----------------------------------------------------------------- control
    def _on_state_data(self, data: bytes, vehicle_id: str, handle) -> None:
        """Decode a state from ``vehicle_id``'s topic and hand it on if it is of our episode
        and usable; count and drop any other (module doc)."""
        try:
            state = decode_vehicle_state(data)
        except DecodeError as error:
            self.dropped.drop(state_topic(vehicle_id, self.namespace), MALFORMED, str(error))
            return
        episode = episode_of(data)
        if self.episode_id and episode != self.episode_id:
            self.foreign_states += 1
            self.get_logger().warning(
                f"ignored {self.foreign_states} state(s) of another episode ({episode}, not "
                f"{self.episode_id})",
                throttle_duration_sec=5.0,
            )
            return
        problem = state_problem(state, vehicle_id)
        if problem is not None:
            self.dropped.drop(state_topic(vehicle_id, self.namespace), problem.kind, problem.reason)
            return
        self._episode = episode
        handle(state)

    def _on_departure_data(self, vehicle_id: str, data: bytes) -> None:
        try:
            step = decode_uint64(data)
        except DecodeError as error:
            self.dropped.drop(departure_topic(vehicle_id, self.namespace), MALFORMED, str(error))
            return
        self._on_departed(vehicle_id, step)

    def _on_episode_end_data(self, data: bytes) -> None:
        """The bridge ended an episode: ours (this node's ``episode_id``, or without one the
        episode of the states it has taken), so the node's work is done; another graph's
        is ignored (a node that has taken no state yet has episode 0, which none is)."""
        try:
            episode = decode_uint64(data)
        except DecodeError as error:
            self.dropped.drop(self.episode_end_topic, MALFORMED, str(error))
            return
        if episode == self._episode:
            self.episode_over = True
            self.get_logger().info(f"{self.vehicle_id}: episode {episode} ended by the bridge")

    def report_dropped(self) -> None:
        """At exit: what this node dropped and how often its model failed, if anything."""
        if self.dropped.total or self.model_errors:
            self.get_logger().warning(
                f"{self.vehicle_id}: dropped inputs: "
                f"{self.dropped.describe()}; model errors: "
                f"{self.model_errors}"
            )

    def _model_failed(self, step: int, name: str, reason: str) -> None:
        """Count and report a model failure (an error at most every LOG_EVERY_S)."""
        self.model_errors += 1
        now = time.monotonic()
        if now - self._model_error_logged_at >= LOG_EVERY_S:
            self._model_error_logged_at = now
            self.get_logger().error(
                f"{self.vehicle_id}: model {name} failed at step {step} ({reason[:200]}); "
                f"SUMO's model drives the vehicle this step ({self.model_errors} failed "
                "step(s) so far)"
            )

    def _run_model(self, step: int, name: str, compute) -> float | None:
        """``compute()``'s acceleration, or None (counted, logged) if the model raised or
        gave a non-finite value. A model is arbitrary code (a learned policy, a checkpoint's
        metadata): whatever it raises is caught here, and only here."""
        try:
            accel = float(compute())
        except Exception as error:  # noqa: BLE001 - any model failure: fall back, go on
            self._model_failed(step, name, f"{type(error).__name__}: {error}")
            return None
        if not math.isfinite(accel):
            self._model_failed(step, name, f"{NON_FINITE} acceleration {accel}")
            return None
        return accel

    def _on_state(self, state: VehicleState) -> None:
        if self.controller.joint:
            self._collect(state)
            return
        controller = self.controller
        if controller.drives_itself:
            self._publish(state, math.nan, controller.name)
            return
        obs = Observation.from_state(state, self.dt)
        accel = self._run_model(state.step, controller.name, lambda: controller.command(obs))
        self._publish(state, accel, controller.name, obs)

    def _collect(self, state: VehicleState) -> None:
        """Gather the group's states of one step; answer when all are there."""
        if self.controller.joint and self._collection.add(state):
            self._try_answer(state.step)

    def _on_departed(self, vehicle_id: str, step: int) -> None:
        """The bridge says ``vehicle_id`` is out of the network from ``step`` on."""
        for pending in self._collection.depart(vehicle_id, step):
            self._try_answer(pending)

    def _try_answer(self, step: int) -> None:
        """Answer ``step`` if our state and every member still in the network are there,
        else wait for them (a wall-clock wait: sim time stands still)."""
        readiness = self._collection.readiness(step, self.group())
        if readiness is Readiness.ANSWER:
            self._answer_group(step)
        elif readiness is Readiness.WAIT and self._member_timer is None:
            self._member_timer = self.create_timer(
                self.member_timeout_s, lambda: self._give_up_waiting(step), clock=STEADY_CLOCK
            )

    def _give_up_waiting(self, step: int) -> None:
        """Last resort: members neither heard of nor announced departed are left out."""
        self._cancel_member_timer()
        missing = self._collection.give_up(step, self.group())
        if missing is None:
            return
        self.get_logger().warning(
            f"step {step}: no state from {', '.join(missing)} within {self.member_timeout_s} s "
            "and no departure notice; answering without them",
            throttle_duration_sec=5.0,
        )
        self._answer_group(step)

    def _cancel_member_timer(self) -> None:
        if self._member_timer is not None:
            self.destroy_timer(self._member_timer)
            self._member_timer = None

    def _answer_group(self, step: int) -> None:
        self._cancel_member_timer()
        states = self._collection.take(step)
        own = states[self.vehicle_id]
        controller, group = self.controller, self.group()
        accel = self._run_model(
            step,
            controller.name,
            lambda: controller.command_group(group, states, self.dt)[self.vehicle_id],
        )
        obs = Observation.from_state(own, self.dt)
        self._publish(own, accel, controller.name, obs)

    def _publish(
        self, state: VehicleState, accel: float | None, name: str, obs: Observation | None = None
    ) -> None:
        """Send the command answering ``state``; ``accel`` None: the model failed."""
        active, failed = False, accel is None
        accel = math.nan if accel is None else accel
        if self.control.safety_shield and obs is not None and math.isfinite(accel):
            accel, active = shield(obs, accel, self.shield)
        self._offer_commands()  # a no-op unless a state came before the timer saw it matched
        assert self.publisher is not None  # _offer_commands made it
        if not self._matched:
            deadline = time.monotonic() + MATCH_WAIT_S
            while not reaches_every_subscriber(self, self.publisher):
                if time.monotonic() >= deadline:
                    break
                time.sleep(0.005)
            self._matched = True
        sec, nanosec = time_parts(state.time_s)  # the state's stamp and step, echoed
        publish(
            self.publisher,
            encode_command(
                Command(
                    sec,
                    nanosec,
                    state.step,
                    self._episode,
                    self.vehicle_id,
                    float(accel),
                    name,
                    active,
                    failed,
                    self.dropped.take(),
                )
            ),
            self.get_logger(),
        )


def flush_commands(nodes: list[ControllerNode]) -> None:
    """At the episode's end, before the nodes go: wait (``ACKNOWLEDGE_WAIT_S`` at most, for
    all) until every reliable reader has acknowledged their commands. A writer resends a
    lost sample only while it exists: a controller that exited as soon as the bridge ended
    the episode took the last step's command with it from a recorder that had not yet
    acknowledged it (a bag without its last command, seen once under load)."""
    publishers = [n.publisher for n in nodes if n.episode_over and n.publisher is not None]
    if publishers:
        acknowledge_before_exit(publishers, nodes[0].get_logger(), "the episode's end")


def main() -> int:
    def spin() -> None:
        node = ControllerNode()
        stopped = stop_on_signals()
        try:
            spin_events(node, until=lambda: stopped() or node.episode_over)
            flush_commands([node])
        finally:
            limit_teardown()
            node.report_dropped()
            node.destroy_node()

    return run_node(spin, "controller_node", own_signals=True)


if __name__ == "__main__":
    sys.exit(main())
