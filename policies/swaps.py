"""Scheduled controller changes: ``T:MODEL`` or ``T:VEHICLE=MODEL`` at simulation time T."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cf_core.parameters import ParameterError
from policies.registry import get_model


@dataclass(frozen=True)
class ScheduledSwap:
    """A model change for one vehicle (or all: ``vehicle`` None) before ``step``."""

    step: int
    vehicle: str | None
    model: str


def parse_swap(text: str, dt: float) -> ScheduledSwap:
    """``"12.5:av_0=bcm"`` or ``"12.5:bcm"`` -> ScheduledSwap; ParameterError if malformed."""
    when, sep, what = text.partition(":")
    try:
        time_s = float(when)
    except ValueError:
        raise ParameterError(f"swap '{text}': time '{when}' is not a number") from None
    if not sep or not what or not math.isfinite(time_s) or time_s < 0.0:
        raise ParameterError(f"swap '{text}' must read T:MODEL or T:VEHICLE=MODEL with T >= 0")
    vehicle, eq, model = what.partition("=")
    if not eq:
        vehicle, model = "", what
    get_model(model.strip())
    return ScheduledSwap(round(time_s / dt), vehicle.strip() or None, model.strip())
