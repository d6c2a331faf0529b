"""``platoon``: the perturbation test (paper Sec. IV-B, Fig. 6, Tables III-IV).

A long straight road; a scripted leader drives a speed profile around ``initial_speed``;
``num_controlled`` controllable followers; an IDM human tail vehicle closes the platoon.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cf_core.control_settings import ControlSettings
from cf_core.leader_profiles import PROFILES, LeaderProfile
from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_types import IDM_DEFAULTS
from sumo_bridge.scenarios.common import (
    CONTROLLED_TYPE,
    HUMAN_TYPE,
    LEADER_TYPE,
    BuiltScenario,
    ScenarioParameters,
    cached_directory,
    cached_network,
    parameters_key,
    routes_document,
    vehicle_xml,
)

LEADER_ID = "leader"
TAIL_ID = "tail"


@dataclass(frozen=True)
class PlatoonParameters(ScenarioParameters):
    """Parameters of ``platoon`` (defaults: the authors' bang-bang test at 20 m/s)."""

    num_controlled: int = parameter(10, "controllable followers", minimum=1, maximum=500)
    initial_speed: float = parameter(
        20.0, "leader's base speed v0 and everyone's initial speed (m/s)", minimum=0.0, maximum=45.0
    )
    initial_gap: float = parameter(
        30.0, "initial gap between consecutive vehicles (m)", minimum=1.0, maximum=500.0
    )
    speed_limit: float = parameter(30.0, "speed limit of the road (m/s)", minimum=1.0, maximum=50.0)
    road_length: float = parameter(
        12000.0, "length of the straight road (m)", minimum=100.0, maximum=200000.0
    )
    leader_profile: str = parameter("bangbang", "leader speed profile", choices=PROFILES)
    leader_amplitude: float = parameter(
        5.0, "speed amplitude A around v0 (m/s)", minimum=0.0, maximum=30.0
    )
    leader_accel: float = parameter(
        3.0, "bang-bang acceleration magnitude (m/s^2)", minimum=0.01, maximum=10.0
    )
    leader_period: float = parameter(
        20.0, "period of the sine profile (s)", minimum=0.5, maximum=1000.0
    )
    leader_brake_decel: float = parameter(
        3.0, "deceleration of the brake profile (m/s^2)", minimum=0.1, maximum=20.0
    )
    leader_brake_time: float = parameter(
        60.0, "time the brake profile starts braking (s)", minimum=0.0
    )
    leader_start_time: float = parameter(
        30.0, "steady warm-up before the bang-bang or sine perturbation starts (s)", minimum=0.0
    )

    def validate(self) -> None:
        super().validate()
        top_speed = self.initial_speed + (
            self.leader_amplitude if self.leader_profile != "brake" else 0.0
        )
        platoon = (self.num_controlled + 2) * (IDM_DEFAULTS.vehicle_length + self.initial_gap)
        needed = platoon + top_speed * self.steps * self.dt + 100.0
        if needed > self.road_length:
            raise ParameterError(
                f"road_length {self.road_length:.0f} m is too short: the platoon "
                f"needs about {needed:.0f} m for {self.steps} steps"
            )

    def perturbation_start(self) -> float:
        """Time the leader starts to perturb the platoon (s)."""
        return self.leader_brake_time if self.leader_profile == "brake" else self.leader_start_time

    def profile(self) -> LeaderProfile:
        """The leader's speed profile."""
        return LeaderProfile(
            kind=self.leader_profile,
            initial_speed=self.initial_speed,
            amplitude=self.leader_amplitude,
            accel=self.leader_accel,
            period=self.leader_period,
            brake_decel=self.leader_brake_decel,
            brake_time=self.leader_brake_time,
            start_time=self.leader_start_time,
        )


def build(params: PlatoonParameters, control: ControlSettings) -> BuiltScenario:
    """Write (or reuse) the road and the platoon."""
    network = cached_network(
        "platoon",
        {"road_length": params.road_length, "speed_limit": params.speed_limit},
        *_network_xml(params),
    )
    directory = cached_directory(
        "platoon", parameters_key(params, control), lambda d: _write_routes(d, params, control)
    )
    ids = tuple(f"av_{i}" for i in range(params.num_controlled))
    return BuiltScenario(
        name="platoon",
        parameters=params,
        control=control,
        directory=directory,
        net_file=network,
        route_file=directory / "routes.rou.xml",
        controllable_ids=ids,
        leader_id=LEADER_ID,
        leader_profile=params.profile(),
        network_length=params.road_length,
        platoon_order=(LEADER_ID, *ids),
        warmup_steps=round(params.perturbation_start() / params.dt),
    )


def _network_xml(p: PlatoonParameters) -> tuple[str, str]:
    """The plain nodes and edge of the straight road."""
    nodes_xml = (
        f'  <node id="start" x="0" y="0" type="priority"/>\n'
        f'  <node id="end" x="{p.road_length:.3f}" y="0" type="priority"/>'
    )
    return nodes_xml, (
        f'  <edge id="road" from="start" to="end" numLanes="1" speed="{p.speed_limit}"/>'
    )


def _write_routes(directory: Path, p: PlatoonParameters, control: ControlSettings) -> None:
    spacing = IDM_DEFAULTS.vehicle_length + p.initial_gap
    front = 10.0 + (p.num_controlled + 2) * spacing
    lines = [vehicle_xml(LEADER_ID, LEADER_TYPE, ["road"], front, p.initial_speed)]
    for i in range(p.num_controlled):
        lines.append(
            vehicle_xml(
                f"av_{i}", CONTROLLED_TYPE, ["road"], front - spacing * (i + 1), p.initial_speed
            )
        )
    lines.append(
        vehicle_xml(
            TAIL_ID, HUMAN_TYPE, ["road"], front - spacing * (p.num_controlled + 1), p.initial_speed
        )
    )
    (directory / "routes.rou.xml").write_text(routes_document(p, control, "\n".join(lines)))
