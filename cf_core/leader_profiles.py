"""Speed profiles of the scripted platoon leader, as pure functions of time.

The leader drives exactly ``speed(t)``; its acceleration is the finite difference between
steps. ``bangbang`` is the authors' test: +-a between v0 - A and v0 + A (a triangle wave).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PROFILES = ("bangbang", "sine", "brake")


@dataclass(frozen=True)
class LeaderProfile:
    """One leader profile; ``start_time`` is the steady warm-up before the perturbation."""

    kind: str
    initial_speed: float
    amplitude: float
    accel: float
    period: float
    brake_decel: float
    brake_time: float
    start_time: float

    def max_decel(self) -> float:
        """The hardest braking (m/s^2) this profile asks of the leader."""
        if self.kind == "brake":
            return self.brake_decel
        if self.kind == "sine":
            return self.amplitude * 2.0 * math.pi / self.period
        return self.accel

    def speed(self, time_s: float) -> float:
        """Leader speed (m/s) at ``time_s``."""
        v0 = self.initial_speed
        if self.kind == "brake":
            if time_s <= self.brake_time:
                return v0
            return max(0.0, v0 - self.brake_decel * (time_s - self.brake_time))
        t = time_s - self.start_time
        if t <= 0.0:
            return v0
        if self.kind == "sine":
            return max(0.0, v0 + self.amplitude * math.sin(2.0 * math.pi * t / self.period))
        # bang-bang: v0 -> v0+A -> v0-A -> v0+A ... at constant |accel|
        quarter = self.amplitude / self.accel
        phase = (t + quarter) % (4.0 * quarter)  # phase 0 at v0 - A, rising
        rising = phase < 2.0 * quarter
        offset = phase if rising else 4.0 * quarter - phase
        return max(0.0, v0 - self.amplitude + self.accel * offset)
