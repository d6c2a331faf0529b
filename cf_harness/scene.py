"""The scene of one step as the viewers show it (plain Python, no ROS).

Each vehicle is a box (``cf_core.scene.box_of``) coloured by who drove it that step: every
registered model its own colour, SUMO's model grey; a fallback step (SUMO drove a
controllable vehicle because no valid command came) or a shield intervention is flagged,
drawn as a coloured ball above the box and named in the label. The bridge turns a scene
into ``visualization_msgs`` markers (``cf_bridge.markers``), ``scripts/plot_scene.py`` into
a picture; both read the colours here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from cf_core.scene import Box, VehiclePose, box_of
from policies.registry import SUMO_MODEL

RGBA = tuple[float, float, float, float]

DRIVER_COLOURS: dict[str, RGBA] = {
    SUMO_MODEL: (0.6, 0.6, 0.6, 1.0),
    "idm": (0.12, 0.47, 0.71, 1.0),
    "gipps": (0.17, 0.63, 0.17, 1.0),
    "bcm": (1.0, 0.5, 0.05, 1.0),
    "cfm": (0.58, 0.4, 0.74, 1.0),
    "bcm_dlrl": (0.84, 0.15, 0.16, 1.0),
    "cfm_dlrl": (0.55, 0.34, 0.29, 1.0),
    "bcm_clrl": (0.89, 0.47, 0.76, 1.0),
    "cfm_clrl": (0.09, 0.75, 0.81, 1.0),
    "bcm_dlrl_eq16": (0.74, 0.74, 0.13, 1.0),
    "cfm_dlrl_eq17": (0.5, 0.0, 0.25, 1.0),
}
UNKNOWN_DRIVER_COLOUR: RGBA = (1.0, 1.0, 1.0, 1.0)  # a model registered after this table

FALLBACK, SHIELD = "fallback", "shield"
FLAG_COLOURS: dict[str, RGBA] = {FALLBACK: (1.0, 0.0, 0.0, 1.0), SHIELD: (1.0, 0.85, 0.0, 1.0)}


@dataclass(frozen=True, slots=True)
class VehicleView:
    """One vehicle of the scene: its box, speed, who drove it, and a flag ('' for none)."""

    vehicle_id: str
    box: Box
    speed_mps: float
    driver: str
    flag: str

    @property
    def colour(self) -> RGBA:
        return DRIVER_COLOURS.get(self.driver, UNKNOWN_DRIVER_COLOUR)

    @property
    def label(self) -> str:
        text = f"{self.vehicle_id} {self.speed_mps:.1f} m/s"
        return f"{text} {self.flag}" if self.flag else text


def flag_of(fallback: bool, shield: bool) -> str:
    """What to mark on a vehicle: a fallback step wins over a shield intervention."""
    return FALLBACK if fallback else SHIELD if shield else ""


def vehicle_views(
    vehicle_ids: Sequence[str],
    speeds: Sequence[float],
    controllers: Sequence[str],
    fallback: Sequence[bool],
    shield: Sequence[bool],
    poses: Mapping[str, VehiclePose],
) -> list[VehicleView]:
    """The scene of a step from its snapshot's parallel arrays and the step's poses (every
    vehicle of the snapshot, in its order; one without a pose is left out)."""
    return [
        VehicleView(
            vehicle_id,
            box_of(poses[vehicle_id]),
            speeds[index],
            controllers[index],
            flag_of(fallback[index], shield[index]),
        )
        for index, vehicle_id in enumerate(vehicle_ids)
        if vehicle_id in poses
    ]
