"""How the controlled vehicles are driven, whoever drives them (a model, a policy or SUMO).

Shared by the world and the science: the target headway is what every controller aims for
and the ``tau`` of the controlled vehicles' own SUMO model (the fallback and the ``sumo``
controller); the shield's settings say whether commands are filtered, how hard a
controlled vehicle is guaranteed to brake when the shield overrides it (the World lets such
a command go below the actuator limit ``accel_min``, down to ``emergency_decel``) and how
hard the shield assumes any leader may brake (``leader_max_decel``).
"""

from __future__ import annotations

from dataclasses import dataclass

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S, PHYSICAL_EMERGENCY_DECEL


@dataclass(frozen=True)
class ControlSettings:
    """The controllers' common settings: target headway and the safety shield.

    The shield's two braking assumptions are separate, as in RSS: what this vehicle is
    guaranteed to brake (``emergency_decel``) and the hardest its leader may brake
    (``leader_max_decel``, chosen conservatively).
    """

    target_headway: float = parameter(
        HUMAN_TIME_HEADWAY_S,
        "desired time headway T of the controllers and of the controlled vehicles' SUMO IDM (s)",
        minimum=0.1,
        maximum=5.0,
        read_only=True,
    )
    safety_shield: bool = parameter(
        False,
        "filter every command through the safe-distance "
        "shield (off: the models are measured raw, as in the paper)",
    )
    emergency_decel: float = parameter(
        6.0,
        "braking a controlled vehicle is guaranteed when "
        "the safety shield overrides its command (m/s^2)",
        minimum=0.5,
        maximum=15.0,
        read_only=True,
    )
    leader_max_decel: float = parameter(
        PHYSICAL_EMERGENCY_DECEL,
        "hardest braking the safety shield assumes of any leader "
        "(m/s^2); the default is the simulated vehicles' physical emergency deceleration",
        minimum=0.5,
        maximum=30.0,
        read_only=True,
    )
