"""The traffic world over libsumo: the only module that talks to SUMO.

``World`` resets a built scenario with a seed, reports every vehicle's state (leader and
follower included), applies external accelerations to controllable vehicles with exact
integration (v' = v + a dt, ballistic position update), enforces actuator limits, rejects
non-finite commands, lets SUMO's own model drive any controllable vehicle without a valid
command (the fallback), drives the scripted platoon leader and the noisy ring humans, and
detects collisions on real overlap.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cf_core.scene import LaneShape, VehiclePose
from cf_core.vehicle_state import VehicleState
from sumo_bridge.runtime import RuntimeSettings
from sumo_bridge.scenarios.common import BuiltScenario

SPEED_MODE_EXTERNAL = 0  # no SUMO checks: the command is applied exactly
SPEED_MODE_SUMO = 31  # SUMO's default: its own model with all safety checks


@dataclass
class StepOutcome:
    """What happened to the commands of one step (``step`` is the step they answered)."""

    step: int
    commanded: dict[str, float] = field(default_factory=dict)
    applied: dict[str, float] = field(default_factory=dict)
    fallback: set[str] = field(default_factory=set)
    clipped: set[str] = field(default_factory=set)
    rejected: set[str] = field(default_factory=set)
    collisions: list[tuple[str, str]] = field(default_factory=list)


# The records the readers below pass between them, slotted dataclasses: their fields read
# about as fast as a tuple index (a NamedTuple's field twice as slow). Neighbour and Reading
# are built for every vehicle at every step and are not frozen, which would make that
# slower, but never changed once built (dataclasses.replace makes a new one).
@dataclass(frozen=True, slots=True)
class Dimensions:
    """A vehicle's fixed size, read once when it enters the network."""

    length_m: float
    min_gap_m: float  # SUMO's minGap: the standstill gap its own model keeps
    width_m: float


@dataclass(slots=True)
class Neighbour:
    """Another vehicle and the bumper-to-bumper gap to it (a leader ahead or a follower)."""

    vehicle_id: str
    gap_m: float


@dataclass(slots=True)
class Reading:
    """One step's read of a vehicle, before leaders and followers are paired up."""

    position_m: float  # distance driven since insertion
    speed_mps: float
    accel_mps2: float
    length_m: float
    speed_limit_mps: float  # of the lane it is on
    leader: Neighbour | None  # nearest vehicle ahead within sensing range, if any


# The neighbour, and its reading, of a vehicle that has none: VehicleState's defaults.
NOBODY = Neighbour("", 0.0)
NO_READING = Reading(0.0, 0.0, 0.0, 0.0, 0.0, None)


@dataclass
class WorldCounters:
    """Running totals over the episode."""

    fallback_steps: int = 0
    clipped_commands: int = 0
    rejected_commands: int = 0
    collisions: int = 0
    departed: list[str] = field(default_factory=list)
    arrived: list[str] = field(default_factory=list)


def sumo_command_line(scenario: BuiltScenario, seed: int, binary: str = "sumo") -> list[str]:
    """The SUMO arguments every backend uses for ``scenario``."""
    return [
        binary,
        "--net-file",
        str(scenario.net_file),
        "--route-files",
        str(scenario.route_file),
        "--step-length",
        repr(scenario.dt),
        "--step-method.ballistic",
        "true",
        "--collision.mingap-factor",
        "0",
        "--collision.action",
        "warn",
        "--collision.check-junctions",
        "true",
        "--seed",
        str(seed),
        "--no-step-log",
        "true",
        "--no-warnings",
        "true",
        "--duration-log.disable",
        "true",
        "--time-to-teleport",
        "-1",
        "--default.speeddev",
        "0",
        *scenario.extra_args,
    ]


def sumo_binary(gui: bool) -> str:
    """The sumo (or sumo-gui) executable that ships with eclipse-sumo, else from PATH."""
    name = "sumo-gui" if gui else "sumo"
    try:
        import sumo  # eclipse-sumo wheel

        candidate = Path(sumo.SUMO_HOME) / "bin" / name
        if candidate.exists():
            return str(candidate)
    except ImportError:
        pass
    return shutil.which(name) or name


class World:
    """One SUMO simulation of a built scenario.

    ``runtime.backend`` ``libsumo`` (default) runs SUMO in this process (one per process);
    ``traci`` drives a separate SUMO process over a socket (what FLOW and the paper's code
    do), and with ``gui`` that process is sumo-gui, to watch a run where a display exists.
    """

    def __init__(
        self, scenario: BuiltScenario, runtime: RuntimeSettings = RuntimeSettings()
    ) -> None:
        self.runtime = runtime
        self.backend = runtime.backend
        if self.backend == "traci":
            import traci

            self._sumo = traci
        else:
            import libsumo  # SUMO is imported here only, nowhere else in the project

            self._sumo = libsumo
        self.scenario = scenario
        self.controllable_ids: tuple[str, ...] = scenario.controllable_ids
        self._controllable = frozenset(scenario.controllable_ids)
        self._running = False
        self.step_index = 0
        self.counters = WorldCounters()
        self._states: dict[str, VehicleState] = {}
        self._external: set[str] = set()
        self._dimensions: dict[str, Dimensions] = {}
        self._last_collisions: set[tuple[str, str]] = set()
        self._rng = np.random.default_rng(0)

    # ----------------------------------------------------------------- lifecycle
    def reset(self, seed: int | None = None) -> dict[str, VehicleState]:
        """Start the scenario afresh; return the states at step 0."""
        seed = self.scenario.parameters.seed if seed is None else seed
        self.close()
        gui = self.runtime.gui and self.backend == "traci"
        self._sumo.start(sumo_command_line(self.scenario, seed, sumo_binary(gui)))
        self._running = True
        self._rng = np.random.default_rng(seed)
        self.step_index = 0
        self.counters = WorldCounters()
        self._external = set()
        self._dimensions = {}
        self._last_collisions = set()
        self._sumo.simulationStep()  # inserts the vehicles departing at t = 0
        self._note_departures_and_arrivals()
        if self.scenario.leader_id is not None:
            self._sumo.vehicle.setSpeedMode(self.scenario.leader_id, SPEED_MODE_EXTERNAL)
        missing = [v for v in self.controllable_ids if v not in self._dimensions]
        if missing:
            raise RuntimeError(f"controllable vehicles not inserted at reset: {missing}")
        self._states = self._read_states()
        return self._states

    def close(self) -> None:
        """End the SUMO simulation (safe to call twice)."""
        if self._running:
            self._sumo.close()
            self._running = False

    @property
    def time_s(self) -> float:
        """Simulation time of the current step, counted from step 0."""
        return self.step_index * self.scenario.dt

    @property
    def done(self) -> bool:
        """True once the episode's steps are used up."""
        return self.step_index >= self.scenario.steps

    def states(self) -> dict[str, VehicleState]:
        """Every vehicle's state at the current step."""
        return self._states

    def poses(self) -> dict[str, VehiclePose]:
        """Where every vehicle is on the plane at the current step, as SUMO reports it (its
        front bumper's centre and heading) with its size; read only when asked (markers)."""
        vehicle = self._sumo.vehicle
        poses = {}
        for vehicle_id in vehicle.getIDList():
            x, y = vehicle.getPosition(vehicle_id)
            dimensions = self._dimensions[vehicle_id]
            poses[vehicle_id] = VehiclePose(
                x, y, vehicle.getAngle(vehicle_id), dimensions.length_m, dimensions.width_m
            )
        return poses

    def lane_shapes(self) -> list[LaneShape]:
        """Every lane of the network (junction-internal ones too) as SUMO's centre line."""
        lane = self._sumo.lane
        return [
            LaneShape(lane_id, tuple(lane.getShape(lane_id)), lane.getWidth(lane_id))
            for lane_id in sorted(lane.getIDList())
        ]

    # ---------------------------------------------------------------------- step
    def step(
        self,
        commands: Mapping[str, float],
        sumo_driven: Iterable[str] = (),
        shielded: Iterable[str] = (),
    ) -> StepOutcome:
        """Apply ``commands`` (m/s^2 per controllable vehicle) and advance one step.

        Vehicles in ``sumo_driven`` are driven by SUMO's model on purpose (controller
        ``sumo``); any other controllable vehicle without a valid command falls back to it
        and the step counts as a fallback step. Commands of vehicles in ``shielded`` come
        from the safety shield and may brake down to ``emergency_decel``.
        """
        params = self.scenario.parameters
        emergency_decel = self.scenario.control.emergency_decel
        dt = self.scenario.dt
        outcome = StepOutcome(step=self.step_index)
        on_purpose = set(sumo_driven)
        emergency = set(shielded)
        for vehicle_id, value in commands.items():
            if vehicle_id not in self._controllable or vehicle_id not in self._states:
                outcome.rejected.add(vehicle_id)
                continue
            accel = float(value)
            outcome.commanded[vehicle_id] = accel
            if not math.isfinite(accel):
                outcome.rejected.add(vehicle_id)
        vehicle = self._sumo.vehicle
        for vehicle_id in self.controllable_ids:
            state = self._states.get(vehicle_id)
            if state is None:
                continue
            commanded = outcome.commanded.get(vehicle_id)
            if commanded is None or vehicle_id in outcome.rejected:
                if vehicle_id not in on_purpose:
                    outcome.fallback.add(vehicle_id)
                self._hand_to_sumo(vehicle_id)
                continue
            floor = -emergency_decel if vehicle_id in emergency else params.accel_min
            limited = min(max(commanded, floor), params.accel_max)
            if limited != commanded:
                outcome.clipped.add(vehicle_id)
            if vehicle_id not in self._external:
                vehicle.setSpeedMode(vehicle_id, SPEED_MODE_EXTERNAL)
                self._external.add(vehicle_id)
            vehicle.setSpeed(vehicle_id, max(0.0, state.speed + limited * dt))
        self._drive_scripted_vehicles()
        self._sumo.simulationStep()
        self.step_index += 1
        self._note_departures_and_arrivals()
        outcome.collisions = self._new_collisions()
        self._states = self._read_states()
        for vehicle_id, state in self._states.items():
            outcome.applied[vehicle_id] = state.accel
        counters = self.counters
        counters.fallback_steps += len(outcome.fallback)
        counters.clipped_commands += len(outcome.clipped)
        counters.rejected_commands += len(outcome.rejected)
        counters.collisions += len(outcome.collisions)
        return outcome

    def _hand_to_sumo(self, vehicle_id: str) -> None:
        if vehicle_id in self._external:
            self._sumo.vehicle.setSpeedMode(vehicle_id, SPEED_MODE_SUMO)
            self._sumo.vehicle.setSpeed(vehicle_id, -1.0)
            self._external.discard(vehicle_id)

    def _drive_scripted_vehicles(self) -> None:
        """The platoon leader follows its profile; ring humans get acceleration noise."""
        vehicle = self._sumo.vehicle
        dt = self.scenario.dt
        leader = self.scenario.leader_id
        if leader is not None and leader in self._states:
            profile = self.scenario.leader_profile
            assert profile is not None, "a scripted leader without a profile"
            vehicle.setSpeed(leader, profile.speed(self.time_s + dt))
        sigma = self.scenario.human_noise
        if sigma <= 0.0:
            return
        for vehicle_id, state in self._states.items():
            if vehicle_id in self._controllable or not state.has_leader:
                continue
            gap_minus_min_gap = state.leader_gap - self._dimensions[vehicle_id].min_gap_m
            follow = vehicle.getFollowSpeed(
                vehicle_id,
                state.speed,
                gap_minus_min_gap,
                state.leader_speed,
                vehicle.getDecel(state.leader_id),
                state.leader_id,
            )
            noise = sigma * math.sqrt(dt) * float(self._rng.standard_normal())
            if vehicle_id not in self._external:
                vehicle.setSpeedMode(vehicle_id, SPEED_MODE_EXTERNAL)
                self._external.add(vehicle_id)
            vehicle.setSpeed(vehicle_id, max(0.0, follow + noise * dt))

    # ------------------------------------------------------------------ sensing
    def _note_departures_and_arrivals(self) -> None:
        simulation, vehicle = self._sumo.simulation, self._sumo.vehicle
        for vehicle_id in simulation.getDepartedIDList():
            self.counters.departed.append(vehicle_id)
            self._dimensions[vehicle_id] = Dimensions(
                vehicle.getLength(vehicle_id),
                vehicle.getMinGap(vehicle_id),
                vehicle.getWidth(vehicle_id),
            )
        for vehicle_id in simulation.getArrivedIDList():
            self.counters.arrived.append(vehicle_id)
            self._dimensions.pop(vehicle_id, None)
            self._external.discard(vehicle_id)

    def _new_collisions(self) -> list[tuple[str, str]]:
        pairs = {(c.collider, c.victim) for c in self._sumo.simulation.getCollisions()}
        new = sorted(pairs - self._last_collisions)
        self._last_collisions = pairs
        return new

    def _merging_leaders(self, raw: Mapping[str, Reading]) -> dict[str, Neighbour]:
        """Controlled vehicles' nearest merging minor-road vehicle ahead, with its gap."""
        found: dict[str, Neighbour] = {}
        vehicle, edge = self._sumo.vehicle, self._sumo.edge
        sensing = self.scenario.parameters.sensing_range
        for merge in self.scenario.merges:
            majors = [
                v for v in edge.getLastStepVehicleIDs(merge.major_edge) if v in self._controllable
            ]
            minors = edge.getLastStepVehicleIDs(merge.minor_edge)
            if not majors or not minors:
                continue
            to_merge = {
                v: vehicle.getDrivingDistance(v, merge.out_edge, 0.0) for v in (*majors, *minors)
            }
            for major in majors:
                for minor in minors:
                    gap = to_merge[major] - to_merge[minor] - raw[minor].length_m
                    if 0.0 <= gap <= sensing:  # wholly ahead; alongside, SUMO's zipper yields
                        best = found.get(major)
                        if best is None or gap < best.gap_m:
                            found[major] = Neighbour(minor, gap)
        return found

    def _read_states(self) -> dict[str, VehicleState]:
        """Read every vehicle; followers are derived from leaders (reliable on loops)."""
        vehicle, lane = self._sumo.vehicle, self._sumo.lane
        sensing = self.scenario.parameters.sensing_range
        raw: dict[str, Reading] = {}
        for vehicle_id in vehicle.getIDList():
            dimensions = self._dimensions[vehicle_id]
            # SUMO's (id, gap beyond minGap), or None / ("", -1) when nothing is ahead
            found = vehicle.getLeader(vehicle_id, sensing)
            leader = (
                Neighbour(found[0], found[1] + dimensions.min_gap_m) if found and found[0] else None
            )
            if leader is not None and leader.gap_m > sensing:
                leader = None
            raw[vehicle_id] = Reading(
                vehicle.getDistance(vehicle_id),
                vehicle.getSpeed(vehicle_id),
                vehicle.getAcceleration(vehicle_id),
                dimensions.length_m,
                lane.getMaxSpeed(vehicle.getLaneID(vehicle_id)),
                leader,
            )
        for follower_id, leader in self._merging_leaders(raw).items():
            current = raw[follower_id].leader
            if current is None or leader.gap_m < current.gap_m:
                raw[follower_id] = dataclasses.replace(raw[follower_id], leader=leader)
        followers: dict[str, Neighbour] = {}
        for vehicle_id, reading in raw.items():
            leader = reading.leader
            if leader is None or leader.vehicle_id not in raw:
                continue
            best = followers.get(leader.vehicle_id)
            if best is None or leader.gap_m < best.gap_m:
                followers[leader.vehicle_id] = Neighbour(vehicle_id, leader.gap_m)
        states = {}
        step, time_s = self.step_index, self.time_s
        for vehicle_id, reading in raw.items():
            leader = reading.leader
            if leader is None or leader.vehicle_id not in raw:
                leader = NOBODY
            ahead = raw.get(leader.vehicle_id, NO_READING)  # the leader's own reading
            follower = followers.get(vehicle_id, NOBODY)
            states[vehicle_id] = VehicleState(
                vehicle_id=vehicle_id,
                step=step,
                time_s=time_s,
                position=reading.position_m,
                speed=reading.speed_mps,
                accel=reading.accel_mps2,
                length=reading.length_m,
                speed_limit=reading.speed_limit_mps,
                has_leader=leader is not NOBODY,
                leader_id=leader.vehicle_id,
                leader_gap=leader.gap_m,
                leader_speed=ahead.speed_mps,
                leader_length=ahead.length_m,
                has_follower=follower is not NOBODY,
                follower_id=follower.vehicle_id,
                follower_gap=follower.gap_m,
                follower_speed=raw.get(follower.vehicle_id, NO_READING).speed_mps,
            )
        return states
