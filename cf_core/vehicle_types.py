"""Driver and vehicle constants shared by SUMO vehicle types and the ``idm`` controller.

The controllable vehicles' SUMO type is IDM with exactly these values, so SUMO's fallback
and the ``idm`` controller drive alike (``policies.models.idm`` takes its defaults here).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class IDMDefaults:
    """Intelligent Driver Model values (Treiber; the paper's authors used a = 3)."""

    max_accel: float = 3.0  # a (m/s^2)
    comfortable_decel: float = 2.0  # b (m/s^2)
    min_gap: float = 2.0  # s0 (m)
    delta: float = 4.0  # free-road exponent
    vehicle_length: float = 5.0  # (m)


IDM_DEFAULTS = IDMDefaults()
# the protocol's target time headways, the one definition every script, the Makefile and
# the checkpoint names (``_h1.26``) follow: the mode of human headways in the Shanghai
# naturalistic study (the paper's main target, and every default) and the paper's shorter one
HUMAN_TIME_HEADWAY_S = 1.26
SHORT_TIME_HEADWAY_S = 0.8
PROTOCOL_HEADWAYS_S = (HUMAN_TIME_HEADWAY_S, SHORT_TIME_HEADWAY_S)
# SUMO's emergencyDecel of the human and the scripted-leader types (m/s^2): the hardest any
# simulated leader brakes unless a scripted profile is told to brake harder
PHYSICAL_EMERGENCY_DECEL = 9.0
