"""``ring``: the stop-and-go benchmark (Sugiyama et al. 2008; FLOW's ring).

A circular single-lane road with human IDM drivers whose acceleration carries Gaussian
noise, which grows a stop-and-go wave; ``num_controlled`` of the vehicles, spread evenly,
are controllable.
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
    ScenarioParameters,
    cached_directory,
    parameters_key,
    routes_document,
    run_netconvert,
    vehicle_xml,
)
from sumo_bridge.scenarios.geometry import arc, shape_attribute

QUARTERS = ("ring_south", "ring_east", "ring_north", "ring_west")


@dataclass(frozen=True)
class RingParameters(ScenarioParameters):
    """Parameters of ``ring`` (defaults: FLOW's ring with one controlled vehicle)."""

    ring_length: float = parameter(
        260.0, "circumference of the ring (m)", minimum=50.0, maximum=20000.0
    )
    num_vehicles: int = parameter(
        22, "vehicles on the ring, controlled included", minimum=1, maximum=2000
    )
    num_controlled: int = parameter(1, "number of controllable vehicles", minimum=0, maximum=2000)
    human_noise: float = parameter(
        0.2,
        "standard deviation of the human acceleration noise (m/s^2 per sqrt(s))",
        minimum=0.0,
        maximum=5.0,
    )
    speed_limit: float = parameter(30.0, "speed limit of the ring (m/s)", minimum=1.0, maximum=50.0)
    initial_speed: float = parameter(
        0.0, "initial speed of every vehicle (m/s)", minimum=0.0, maximum=50.0
    )
    # FLOW's human IDM (a = 1, b = 1.5, T = 1 s): string-unstable, so waves grow
    human_headway: float = parameter(
        1.0, "time headway of the human IDM drivers (s)", minimum=0.1, maximum=5.0
    )
    human_max_accel: float = parameter(
        1.0, "IDM a of the human drivers (m/s^2)", minimum=0.1, maximum=10.0
    )
    human_comfortable_decel: float = parameter(
        1.5, "IDM b of the human drivers (m/s^2)", minimum=0.1, maximum=10.0
    )

    def validate(self) -> None:
        super().validate()
        if self.num_controlled > self.num_vehicles:
            raise ParameterError("num_controlled cannot exceed num_vehicles")
        needed = self.num_vehicles * (IDM_DEFAULTS.vehicle_length + 1.0)
        if needed > self.ring_length:
            raise ParameterError(
                f"{self.num_vehicles} vehicles need at least {needed:.0f} m "
                f"but ring_length is {self.ring_length:.0f} m"
            )


def controlled_indices(num_vehicles: int, num_controlled: int) -> set[int]:
    """Indices (in ring order) of the controllable vehicles, spread evenly."""
    return (
        {round(i * num_vehicles / num_controlled) for i in range(num_controlled)}
        if num_controlled
        else set()
    )


def build(params: RingParameters, control: ControlSettings) -> BuiltScenario:
    """Write (or reuse) the ring network and its vehicles."""
    directory = cached_directory(
        "ring", parameters_key(params, control), lambda d: _write(d, params, control)
    )
    ids = tuple(f"av_{i}" for i in range(params.num_controlled))
    return BuiltScenario(
        name="ring",
        parameters=params,
        control=control,
        directory=directory,
        net_file=directory / "net.net.xml",
        route_file=directory / "routes.rou.xml",
        controllable_ids=ids,
        human_noise=params.human_noise,
        network_length=params.ring_length,
    )


def _write(directory: Path, p: RingParameters, control: ControlSettings) -> None:
    radius = p.ring_length / (2 * math.pi)
    corners = {"south": -90.0, "east": 0.0, "north": 90.0, "west": 180.0}
    nodes_xml = "\n".join(
        f'  <node id="{name}" x="{radius * math.cos(math.radians(a)):.3f}" '
        f'y="{radius * math.sin(math.radians(a)):.3f}" type="priority"/>'
        for name, a in corners.items()
    )
    names = list(corners)
    edges_xml = "\n".join(
        f'  <edge id="{QUARTERS[i]}" from="{names[i]}" to="{names[(i + 1) % 4]}" numLanes="1" '
        f'speed="{p.speed_limit}" shape="'
        + shape_attribute(arc((0.0, 0.0), radius, -90.0 + 90 * i, 90 * i))
        + '"/>'
        for i in range(4)
    )
    run_netconvert(directory, nodes_xml, edges_xml, ["--no-internal-links", "true"])
    (directory / "routes.rou.xml").write_text(
        routes_document(p, control, _routes_body(directory, p))
    )


def _quarter_lengths(directory: Path) -> list[float]:
    """Edge lengths of the built ring, read from the network file."""
    import xml.etree.ElementTree as ElementTree

    root = ElementTree.parse(directory / "net.net.xml").getroot()
    lengths = {}
    for edge in root.iter("edge"):
        if edge.get("id") in QUARTERS:
            lane = edge.find("lane")
            assert lane is not None, f"edge {edge.get('id')} has no lane"
            lengths[edge.get("id")] = float(lane.attrib["length"])
    return [lengths[q] for q in QUARTERS]


def _routes_body(directory: Path, p: RingParameters) -> str:
    quarter = _quarter_lengths(directory)
    total = sum(quarter)
    laps = math.ceil(p.steps * p.dt * p.speed_limit / total) + 2
    controlled = controlled_indices(p.num_vehicles, p.num_controlled)
    lines, av, human = [], 0, 0
    spacing = total / p.num_vehicles
    # vehicle 0 is the frontmost; place from the back so every position is on some quarter
    for index in range(p.num_vehicles):
        offset = total - index * spacing - 0.5 * spacing
        edge = 0
        while offset > quarter[edge] and edge < 3:
            offset -= quarter[edge]
            edge += 1
        offset = min(max(offset, IDM_DEFAULTS.vehicle_length), quarter[edge])
        route = [QUARTERS[(edge + j) % 4] for j in range(4 * laps)]
        if index in controlled:
            vehicle_id, vtype, av = f"av_{av}", CONTROLLED_TYPE, av + 1
        else:
            vehicle_id, vtype, human = f"human_{human}", HUMAN_TYPE, human + 1
        lines.append((offset, edge, vehicle_xml(vehicle_id, vtype, route, offset, p.initial_speed)))
    return "\n".join(line for _, _, line in lines)
