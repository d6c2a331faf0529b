"""``ring_ramps``: the paper's closed-loop network (Fig. 2).

A loop of two straights joined by two bends, driven counter-clockwise; an entrance ramp
merges into the bottom straight near its right end and an exit ramp leaves near its left
end, so human vehicles (SUMO IDM) drive most of a lap between them. The controllable
vehicles circulate for the whole episode, starting bunched behind a human leader with a
human follower.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from cf_core.control_settings import ControlSettings
from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_types import IDM_DEFAULTS
from sumo_bridge.scenarios.common import (
    CONTROLLED_TYPE,
    HUMAN_TYPE,
    BuiltScenario,
    Merge,
    ScenarioParameters,
    cached_directory,
    cached_network,
    parameters_key,
    routes_document,
    vehicle_xml,
)
from sumo_bridge.scenarios.geometry import arc, shape_attribute

LOOP_EDGES = ("top", "bend_left", "bottom_west", "bottom_middle", "bottom_east", "bend_right")
HUMAN_ROUTE_FROM_RAMP = (
    "ramp_in",
    "bottom_east",
    "bend_right",
    "top",
    "bend_left",
    "bottom_west",
    "ramp_out",
)


@dataclass(frozen=True)
class RingRampsParameters(ScenarioParameters):
    """Parameters of ``ring_ramps`` (defaults: the paper's setup)."""

    inflow_vph: float = parameter(
        180.0, "human inflow on the entrance ramp (veh/h)", minimum=0.0, maximum=2000.0
    )
    straight_length: float = parameter(
        985.0, "length of each straight (m)", minimum=400.0, maximum=20000.0
    )
    bend_radius: float = parameter(
        50.0, "radius of the two bends (m)", minimum=20.0, maximum=2000.0
    )
    straight_speed_limit: float = parameter(
        28.0, "speed limit on the straights (m/s)", minimum=1.0, maximum=50.0
    )
    bend_speed_limit: float = parameter(
        20.0, "speed limit in the bends (m/s)", minimum=1.0, maximum=50.0
    )
    ramp_speed_limit: float = parameter(
        20.0, "speed limit on the ramps (m/s)", minimum=1.0, maximum=50.0
    )
    ramp_length: float = parameter(250.0, "length of each ramp (m)", minimum=50.0, maximum=2000.0)
    ramp_offset: float = parameter(
        150.0,
        "distance of each ramp from its end of the bottom straight (m)",
        minimum=20.0,
        maximum=5000.0,
    )
    inflow_random: bool = parameter(
        False,
        "ramp arrivals at random (Poisson, drawn from the seed) at the mean rate "
        "inflow_vph, instead of one every 3600/inflow_vph s",
    )
    merge_type: str = parameter(
        "zipper", "SUMO junction type of the merge", choices=("priority", "zipper")
    )
    initial_speed: float = parameter(
        10.0, "speed of the initial vehicles (m/s)", minimum=0.0, maximum=50.0
    )
    initial_gap: float = parameter(
        10.0, "gap between the bunched initial vehicles (m)", minimum=1.0, maximum=200.0
    )
    extra_humans: int = parameter(
        3,
        "human vehicles on the loop at the start besides the "
        "leader and follower of the controlled group",
        minimum=0,
        maximum=50,
    )
    num_controlled: int = parameter(5, "number of controllable vehicles", minimum=1, maximum=100)

    def validate(self) -> None:
        super().validate()
        if 2 * self.ramp_offset + 100.0 > self.straight_length:
            raise ParameterError(
                "ramp_offset too large: the ramps must be at least 100 m apart "
                "on the bottom straight"
            )
        needed = self._group_length() + self.extra_humans * 60.0 + 20.0
        if needed > self.straight_length:
            raise ParameterError(
                f"{self.num_controlled} controlled and {self.extra_humans} extra human vehicles "
                f"need {needed:.0f} m but the straight is {self.straight_length:.0f} m long"
            )

    def _group_length(self) -> float:
        return (self.num_controlled + 2) * (IDM_DEFAULTS.vehicle_length + self.initial_gap)


# the parameters the road itself depends on (the rest only change its traffic)
LAYOUT = (
    "straight_length",
    "bend_radius",
    "straight_speed_limit",
    "bend_speed_limit",
    "ramp_speed_limit",
    "ramp_length",
    "ramp_offset",
    "merge_type",
)


def build(params: RingRampsParameters, control: ControlSettings) -> BuiltScenario:
    """Write (or reuse) the network and routes of ``params``."""
    network = cached_network(
        "ring_ramps", {name: getattr(params, name) for name in LAYOUT}, *_network_xml(params)
    )
    directory = cached_directory(
        "ring_ramps", parameters_key(params, control), lambda d: _write_routes(d, params, control)
    )
    ids = tuple(f"av_{i}" for i in range(params.num_controlled))
    length = 2 * params.straight_length + 2 * math.pi * params.bend_radius
    return BuiltScenario(
        name="ring_ramps",
        parameters=params,
        control=control,
        directory=directory,
        net_file=network,
        route_file=directory / "routes.rou.xml",
        controllable_ids=ids,
        network_length=length,
        merges=(Merge("bottom_east", "bottom_middle", "ramp_in"),),
    )


def _network_xml(p: RingRampsParameters) -> tuple[str, str]:
    """The plain nodes and edges of the loop, its bends and ramps."""
    length, radius = p.straight_length, p.bend_radius
    x_exit, x_merge = p.ramp_offset, length - p.ramp_offset
    drop = p.ramp_length * 0.6
    run_in = math.sqrt(p.ramp_length**2 - drop**2)
    nodes = {
        "bottom_left": (0.0, 0.0),
        "diverge": (x_exit, 0.0),
        "merge": (x_merge, 0.0),
        "bottom_right": (length, 0.0),
        "top_right": (length, 2 * radius),
        "top_left": (0.0, 2 * radius),
        "ramp_in_start": (x_merge - run_in, -drop),
        "ramp_out_end": (x_exit + run_in, -drop),
    }
    nodes_xml = "\n".join(
        f'  <node id="{name}" x="{x:.3f}" y="{y:.3f}" '
        f'type="{p.merge_type if name == "merge" else "priority"}"/>'
        for name, (x, y) in nodes.items()
    )
    right = shape_attribute(arc((length, radius), radius, -90.0, 90.0))
    left = shape_attribute(arc((0.0, radius), radius, 90.0, 270.0))
    edges = [
        ("bottom_west", "bottom_left", "diverge", p.straight_speed_limit, 2, ""),
        ("bottom_middle", "diverge", "merge", p.straight_speed_limit, 2, ""),
        ("bottom_east", "merge", "bottom_right", p.straight_speed_limit, 2, ""),
        ("bend_right", "bottom_right", "top_right", p.bend_speed_limit, 2, right),
        ("top", "top_right", "top_left", p.straight_speed_limit, 2, ""),
        ("bend_left", "top_left", "bottom_left", p.bend_speed_limit, 2, left),
        ("ramp_in", "ramp_in_start", "merge", p.ramp_speed_limit, 1, ""),
        ("ramp_out", "diverge", "ramp_out_end", p.ramp_speed_limit, 1, ""),
    ]
    edges_xml = "\n".join(
        f'  <edge id="{eid}" from="{a}" to="{b}" numLanes="1" speed="{speed}" '
        f'priority="{prio}"' + (f' shape="{shape}"' if shape else "") + "/>"
        for eid, a, b, speed, prio, shape in edges
    )
    return nodes_xml, edges_xml


def _write_routes(directory: Path, p: RingRampsParameters, control: ControlSettings) -> None:
    (directory / "routes.rou.xml").write_text(routes_document(p, control, _routes_body(p)))


def _routes_body(p: RingRampsParameters) -> str:
    loop_length = 2 * p.straight_length + 2 * math.pi * p.bend_radius
    laps = math.ceil(p.steps * p.dt * 50.0 / loop_length) + 1
    av_route = list(LOOP_EDGES) * laps
    human_route = ["top", "bend_left", "bottom_west", "ramp_out"]
    spacing = IDM_DEFAULTS.vehicle_length + p.initial_gap
    # positions on "top" are measured along its travel direction (right to left)
    front = 10.0 + p._group_length()
    lines = []
    for k in range(p.extra_humans):
        lines.append(
            vehicle_xml(
                f"human_{k}",
                HUMAN_TYPE,
                human_route,
                front + 60.0 * (p.extra_humans - k),
                p.initial_speed,
            )
        )
    lines.append(vehicle_xml("human_leader", HUMAN_TYPE, human_route, front, p.initial_speed))
    for i in range(p.num_controlled):
        lines.append(
            vehicle_xml(
                f"av_{i}", CONTROLLED_TYPE, av_route, front - spacing * (i + 1), p.initial_speed
            )
        )
    lines.append(
        vehicle_xml(
            "human_follower",
            HUMAN_TYPE,
            human_route,
            front - spacing * (p.num_controlled + 1),
            p.initial_speed,
        )
    )
    if p.inflow_vph > 0 and 3600.0 / p.inflow_vph < p.steps * p.dt:
        period = 3600.0 / p.inflow_vph  # first ramp vehicle one period in: 10 vehicles at t=0
        # Poisson arrivals: SUMO's per-second insertion probability at the same mean rate
        arrivals = (
            f'probability="{p.inflow_vph / 3600.0:.6f}"'
            if p.inflow_random
            else f'period="{period:.6f}"'
        )
        lines.append(
            f'  <flow id="ramp" type="{HUMAN_TYPE}" begin="{period:.6f}" '
            f'end="{p.steps * p.dt:.3f}" {arrivals} departLane="0" departPos="base" '
            f'departSpeed="max">\n    <route edges="{" ".join(HUMAN_ROUTE_FROM_RAMP)}"/>\n'
            "  </flow>"
        )
    return "\n".join(lines)
