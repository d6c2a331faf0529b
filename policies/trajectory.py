"""Per-step traces of an episode (what the figures are drawn from), from either path.

The direct runner fills one as it goes; ``scripts/plot.py`` fills one from a bag's
``/traffic/snapshot`` messages. Stored as a compressed ``.npz`` of named arrays.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cf_core.vehicle_state import VehicleState
from policies import metrics

FIELDS = ("position", "speed", "applied_accel", "headway", "ttc")


def trace_beside(summary_path: str | Path) -> Path:
    """Where a run's trace is kept next to its summary: ``out/run.json`` -> ``out/run.trace.npz``
    (the summary names it as ``trace``; ``scripts/plot.py`` draws from it)."""
    return Path(summary_path).with_suffix(".trace.npz")


@dataclass
class Trajectory:
    """time x vehicle arrays for the vehicles of interest (NaN where absent/undefined)."""

    vehicles: tuple[str, ...]
    dt: float
    steps: list[int] = field(default_factory=list)
    rows: dict[str, list[list[float]]] = field(default_factory=lambda: {f: [] for f in FIELDS})
    controller: dict[str, list[str]] = field(default_factory=dict)
    start_offsets: dict[str, float] = field(default_factory=dict)

    def _place(self, states: Mapping[str, VehicleState]) -> None:
        """Start positions along the road from the first step's gaps (first vehicle at 0).

        ``position`` in a state is an odometer (0 at insertion); adding these offsets gives
        positions on one common axis for the space-time diagram.
        """
        placed = {self.vehicles[0]: 0.0} if self.vehicles else {}
        for _ in range(len(self.vehicles)):
            for vehicle_id in self.vehicles:
                state = states.get(vehicle_id)
                if vehicle_id in placed or state is None or not state.has_leader:
                    continue
                leader = states.get(state.leader_id)
                if state.leader_id in placed and leader is not None:
                    placed[vehicle_id] = (
                        placed[state.leader_id]
                        + leader.position
                        - state.leader_length
                        - state.leader_gap
                        - state.position
                    )
        self.start_offsets = {v: placed.get(v, 0.0) for v in self.vehicles}

    def add(
        self,
        step: int,
        states: Mapping[str, VehicleState],
        applied: Mapping[str, float],
        controllers: Mapping[str, str] | None = None,
    ) -> None:
        """Record one step (states at the step, accelerations applied over it).

        An empty ``vehicles`` means every vehicle present at the first recorded step.
        """
        if not self.vehicles:
            self.vehicles = tuple(sorted(states))
        if not self.steps:
            self._place(states)
        self.steps.append(step)
        values: dict[str, list[float]] = {f: [] for f in FIELDS}
        for vehicle_id in self.vehicles:
            state = states.get(vehicle_id)
            if state is None:
                for f in FIELDS:
                    values[f].append(math.nan)
                continue
            values["position"].append(state.position + self.start_offsets.get(vehicle_id, 0.0))
            values["speed"].append(state.speed)
            values["applied_accel"].append(applied.get(vehicle_id, math.nan))
            headway = ttc = math.nan
            if state.has_leader:
                h = metrics.time_headway(state.leader_gap, state.leader_length, state.speed)
                headway = math.nan if h is None else h
                ttc = metrics.time_to_collision(state.leader_gap, state.speed, state.leader_speed)
            values["headway"].append(headway)
            values["ttc"].append(ttc)
        for f in FIELDS:
            self.rows[f].append(values[f])
        for vehicle_id, name in (controllers or {}).items():
            self.controller.setdefault(vehicle_id, []).append(name)

    def array(self, name: str) -> np.ndarray:
        return np.asarray(self.rows[name], dtype=float).reshape(len(self.steps), len(self.vehicles))

    @property
    def time_s(self) -> np.ndarray:
        return np.asarray(self.steps, dtype=float) * self.dt

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            vehicles=np.asarray(self.vehicles),
            dt=self.dt,
            steps=np.asarray(self.steps),
            # numpy's stub lets mypy match the **fields to allow_pickle
            **{f: self.array(f) for f in FIELDS},  # type: ignore[arg-type]
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        with np.load(path) as data:
            out = cls(tuple(str(v) for v in data["vehicles"]), float(data["dt"]))
            out.steps = [int(s) for s in data["steps"]]
            for f in FIELDS:
                out.rows[f] = data[f].tolist()
        return out


def vehicles_of_interest(controllable: Iterable[str], leader: str | None) -> tuple[str, ...]:
    """The scripted leader (if any) first, then the controllable vehicles."""
    return ((leader,) if leader else ()) + tuple(controllable)
