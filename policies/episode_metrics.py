"""Per-step accumulation of the metrics into an episode summary.

Used identically by the direct runner and the recorder node, so both paths produce the
same figures from the same states and applied accelerations.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from cf_core.vehicle_state import VehicleState
from policies import metrics
from policies.figures import EpisodeFigures, PooledFigures


@dataclass
class VehicleSeries:
    """Samples of one vehicle over the episode."""

    steps: int = 0
    finite_ttc: list[float] = field(default_factory=list)
    unsafe_steps: int = 0
    safety_sum: float = 0.0
    headways: list[float] = field(default_factory=list)
    abs_jerks: list[float] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    previous_applied: float | None = None


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _figures(series: Iterable[VehicleSeries]) -> PooledFigures:
    """Pooled figures over one or several vehicles' samples."""
    pooled = list(series)
    steps = sum(s.steps for s in pooled)
    ttc = [t for s in pooled for t in s.finite_ttc]
    return {
        "samples": steps,
        "headway_mean_s": _mean([h for s in pooled for h in s.headways]),
        "jerk_abs_mean": _mean([j for s in pooled for j in s.abs_jerks]),
        "ttc_min_s": float(min(ttc)) if ttc else None,
        "ttc_p5_s": float(np.percentile(ttc, 5)) if ttc else None,
        "ttc_median_s": float(np.median(ttc)) if ttc else None,
        "unsafe_ttc_share": (sum(s.unsafe_steps for s in pooled) / steps) if steps else None,
        "safety_mean": (sum(s.safety_sum for s in pooled) / steps) if steps else None,
        "speed_mean": _mean([v for s in pooled for v in s.speeds]),
    }


class EpisodeMetrics:
    """Accumulates TTC, headway, jerk, safety and speed per vehicle, step by step.

    TTC statistics are over the steps where the vehicle closes in on its leader (TTC
    finite); ``unsafe_ttc_share`` and ``safety_mean`` are over all of its steps.
    """

    def __init__(
        self,
        dt: float,
        controllable_ids: Iterable[str],
        platoon_order: Iterable[str] | None = None,
        warmup_steps: int = 0,
    ) -> None:
        self.dt = dt
        self.controllable_ids = tuple(controllable_ids)
        self.platoon_order = tuple(platoon_order) if platoon_order else ()
        self.warmup_steps = warmup_steps
        self.series: dict[str, VehicleSeries] = {v: VehicleSeries() for v in self.controllable_ids}
        self.platoon_speeds: dict[str, list[float]] = {v: [] for v in self.platoon_order}

    def add_step(
        self, step: int, states: Mapping[str, VehicleState], applied: Mapping[str, float]
    ) -> None:
        """Record step ``step``: states at the step, accelerations applied over it."""
        for vehicle_id, series in self.series.items():
            state = states.get(vehicle_id)
            if state is None:
                continue
            series.steps += 1
            series.speeds.append(state.speed)
            if state.has_leader:
                ttc = metrics.time_to_collision(state.leader_gap, state.speed, state.leader_speed)
                headway = metrics.time_headway(state.leader_gap, state.leader_length, state.speed)
                if headway is not None:
                    series.headways.append(headway)
            else:
                ttc = math.inf
            if math.isfinite(ttc):
                series.finite_ttc.append(ttc)
            if ttc < metrics.TTC_SAFETY_THRESHOLD_S:
                series.unsafe_steps += 1
            series.safety_sum += metrics.safety_term(ttc)
            accel = applied.get(vehicle_id)
            if accel is not None:
                if series.previous_applied is not None:
                    series.abs_jerks.append(
                        abs(metrics.jerk(accel, series.previous_applied, self.dt))
                    )
                series.previous_applied = accel
        if step >= self.warmup_steps:
            for vehicle_id, speeds in self.platoon_speeds.items():
                state = states.get(vehicle_id)
                if state is not None:
                    speeds.append(state.speed)

    def summary(self) -> EpisodeFigures:
        """``controlled`` (pooled), ``vehicles`` (per id) and, for a platoon, string stability."""
        out: EpisodeFigures = {
            "controlled": _figures(self.series.values()),
            "vehicles": {v: _figures([s]) for v, s in self.series.items()},
        }
        if self.platoon_order:
            out["string_stability"] = metrics.string_stability(
                [self.platoon_speeds[v] for v in self.platoon_order]
            )
        return out
