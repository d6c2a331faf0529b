"""How the cost of a step grows with the fleet: message counts, a linear fit, the plot.

``scripts/scaling.py`` measures steps/s and CPU per step of each loop against the number
of vehicles on a ring (half of them controlled); this module turns those rows into the
per-vehicle and per-message figures of docs/PERFORMANCE.md and the scaling plot.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from cf_harness.reporting.figures import plt, save_figure

LOOPS = ("direct", "container", "processes", "processes_ds")
LOOP_LABELS = {
    "direct": "in-process loop (libsumo)",
    "container": "graph, controllers in one container",
    "processes": "graph, one process per controller",
    "processes_ds": "graph, one process per controller, discovery server",
}
# the loops with one process per controller (simple discovery, a discovery server)
PROCESS_LOOPS = ("processes", "processes_ds")


def messages_per_step(loop: str, controlled: int) -> int:
    """DDS writes plus takes on one lockstep step of a graph without a bag (0 in-process).

    The bridge writes one state per controlled vehicle and the snapshot; each controller
    takes its state and writes its command; the bridge takes every command and the
    recorder the snapshot. /clock is written only while something subscribes to it, and
    no node of the graph does (none reads sim time).
    """
    if loop == "direct":
        return 0
    writes = controlled + controlled + 1
    takes = controlled + controlled + 1
    return writes + takes


def graph_bound(
    cpu_s: Mapping[str, float],
    steps: int,
    steps_per_s: float,
    loop: str,
    controlled: int,
    cores: int,
) -> str:
    """What bounds a lockstep graph's rate, from its own figures: the busiest process's CPU
    per step against the wall time of a step, all processes' CPU against the machine's
    cores, and the CPU per DDS message. ``cpu_s``: each process's CPU over the episode."""
    wall_ms = 1e3 / steps_per_s
    per_process = {label: 1e3 * cpu / steps for label, cpu in cpu_s.items()}
    busiest = max(per_process, key=lambda label: per_process[label])
    total = sum(per_process.values())
    messages = messages_per_step(loop, controlled)
    return (
        f"{busiest}: {per_process[busiest]:.2f} CPU ms per {wall_ms:.2f} ms step "
        f"({per_process[busiest] / wall_ms:.0%} of a core); all {len(per_process)} "
        f"processes: {total:.2f} CPU ms per step ({total / wall_ms:.1f} of {cores} cores); "
        f"{messages} DDS messages per step, {1e3 * total / messages:.0f} µs of CPU each"
    )


def linear_cost(vehicles: Sequence[float], cost_ms: Sequence[float]) -> tuple[float, float]:
    """Least-squares ``cost = fixed + per_vehicle * vehicles``: (fixed ms, ms per vehicle)."""
    if len(vehicles) < 2:
        return float("nan"), float("nan")
    slope, intercept = np.polyfit(np.asarray(vehicles, float), np.asarray(cost_ms, float), 1)
    return float(intercept), float(slope)


def scaling_figure(rows: Mapping[str, Sequence[dict]], path: Path) -> Path:
    """Two log-log panels: steps/s and CPU ms per step against vehicles, one line per loop."""
    figure, (rate_axis, cpu_axis) = plt.subplots(1, 2, figsize=(10.0, 3.8))
    for loop, measured in rows.items():
        done = [r for r in measured if r.get("steps_per_s")]
        if not done:
            continue
        vehicles = [r["vehicles"] for r in done]
        rate_axis.plot(
            vehicles,
            [r["steps_per_s"] for r in done],
            marker="o",
            label=LOOP_LABELS.get(loop, loop),
        )
        cpu_axis.plot(
            vehicles,
            [r["cpu_ms_per_step"] for r in done],
            marker="o",
            label=LOOP_LABELS.get(loop, loop),
        )
    for axis, label in ((rate_axis, "steps/s"), (cpu_axis, "CPU ms per step (all processes)")):
        axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel("vehicles on the ring (half controlled)")
        axis.set_ylabel(label)
        axis.grid(True, which="both", alpha=0.3)
    rate_axis.axhline(10.0, color="grey", linestyle=":", label="real time (dt 0.1 s)")
    rate_axis.legend(fontsize=8)
    figure.suptitle("Cost of a step against the number of vehicles")
    return save_figure(figure, path)
