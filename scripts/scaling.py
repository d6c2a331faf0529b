#!/usr/bin/env python3
"""The scaling curve: steps/s and CPU per step against the number of vehicles.

  scripts/scaling.py [--vehicles 10,50,100,200,500,1000] [--steps 500]
                     [--loops direct,container,processes] [--processes-up-to 200]
                     [--out docs/PERFORMANCE.md] [--json results/scaling.json]
                     [--figure docs/figures/scaling.png]

Each point is the ``ring`` scenario with N vehicles, N/2 controlled by idm, 12 m of ring
per vehicle, driven by: the in-process loop over libsumo, the lockstep ROS graph with all
controllers in one container process, and the graph with one process per controller (up
to ``--processes-up-to`` vehicles, and only while the memory it needs, estimated from the
last measured controller process, fits in what this machine has free). CPU per step is
the CPU time of every process of the run after its first step, over the steps (start-up
excluded); the in-process loop is one thread, so its CPU per step is its wall time per step.
Writes the ``scaling`` block of docs/PERFORMANCE.md, a JSON record and the plot; one
progress line per point on stderr.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import ParameterError, parameter
from cf_harness.config_cli import parse_options
from cf_harness.experiment import make_experiment, run_direct
from cf_harness.overlay import ensure_overlay
from cf_harness.reporting.documents import replace_generated
from cf_harness.reporting.scaling import (
    LOOP_LABELS,
    LOOPS,
    PROCESS_LOOPS,
    linear_cost,
    messages_per_step,
    scaling_figure,
)
from policies.figures import HEADWAY, JERK, SPEED

METRES_PER_VEHICLE = 12.0
# what a graph needs besides its controllers (bridge, recorder, the runner), MB
GRAPH_BASE_MB = 400.0
FIRST_CONTROLLER_MB = 70.0  # a controller process, until one has been measured
# a point counts if its controllers drove all but this share of the vehicle-steps (a
# command later than the bridge's command_timeout_s falls back to SUMO for that step)
FALLBACK_TOLERATED = 0.01
LOG_DIR = None  # where the graphs write their node logs (None: a temporary folder)


def available_mb() -> float:
    """MemAvailable of this machine (MB)."""
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) / 1024
    return 0.0


def refuse(message: str) -> None:
    """Bad input: one line on stderr, exit status 2 (as argparse does)."""
    print(f"scaling.py: error: {message}", file=sys.stderr)
    sys.exit(2)


def vehicle_counts(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        refuse(f"--vehicles wants numbers like 10,50, got '{text}'")
    if any(v < 2 or v > 2000 for v in values):
        refuse(f"--vehicles takes 2 to 2000 vehicles per point, got '{text}'")
    return values


def experiment_for(vehicles: int, steps: int):
    return make_experiment(
        "ring",
        "idm",
        {
            "steps": steps,
            "num_vehicles": vehicles,
            "num_controlled": vehicles // 2,
            "ring_length": max(METRES_PER_VEHICLE * vehicles, 50.0),
        },
    )


def measure_direct(vehicles: int, steps: int) -> dict:
    summary = run_direct(experiment_for(vehicles, steps))
    rate = summary["steps_per_s"]
    return {"steps_per_s": rate, "cpu_ms_per_step": 1e3 / rate}


def measure_graph(
    vehicles: int, steps: int, container: bool, discovery_server: bool = False
) -> dict:
    from cf_common.graph_runner import START_SERVER, GraphOptions, run_graph
    from cf_common.process import remove_stale_shm_files

    remove_stale_shm_files()  # a killed run's leftovers can stall a participant's creation
    controlled = vehicles // 2
    experiment = experiment_for(vehicles, steps)
    # discovery among many processes on two cores takes long: wait for it, then require it
    summary = run_graph(
        experiment,
        {},
        GraphOptions(
            container=container,
            profile=True,
            timeout_s=1800.0,
            attach_timeout_s=min(600.0, 20.0 + 2.0 * controlled),
            log_dir=LOG_DIR,
            discovery_server=START_SERVER if discovery_server else None,
        ),
    )
    vehicle_steps = steps * controlled
    if not summary["steps_per_s"]:
        raise RuntimeError(
            f"no step was recorded ({summary.get('steps_recorded', 0)} of "
            f"{steps}): the graph did not come up in time"
        )
    if summary["fallback_steps"] > FALLBACK_TOLERATED * vehicle_steps:
        raise RuntimeError(
            f"the controllers did not drive ({summary['fallback_steps']} "
            f"fallback steps of {vehicle_steps}: not attached in time)"
        )
    twin = run_direct(experiment)["controlled"]  # the same episode in process
    equal = all(summary["controlled"][f.key] == twin[f.key] for f in (HEADWAY, JERK, SPEED))
    if not equal:
        raise RuntimeError("the graph's figures differ from its in-process twin's")
    stats = summary["graph_stats"]
    running = stats["cpu_s_running"]
    peak = stats["peak_rss_mb"]
    controllers = [v for k, v in peak.items() if k.startswith("controller")]
    return {
        "steps_per_s": summary["steps_per_s"],
        "cpu_ms_per_step": 1e3 * sum(running.values()) / steps,
        "cpu_ms_per_step_by_role": {
            role: 1e3 * sum(v for k, v in running.items() if k.startswith(role)) / steps
            for role in ("bridge", "controller", "recorder")
        },
        "fallback_steps": summary["fallback_steps"],
        "startup_s": stats["startup_s"],
        "memory_mb": sum(peak.values()),
        "controller_process_mb": max(controllers) if controllers else 0.0,
        "equal_to_in_process": equal,
        "rss_mb_per_controller": (sum(controllers) / len(controllers) if controllers else 0.0),
        "messages_per_step": messages_per_step(
            "container" if container else "processes", vehicles // 2
        ),
    }


def row_text(loop: str, vehicles: int, row: dict) -> str:
    if "skipped" in row:
        return f"| {vehicles} | {loop} | - | - | - | - | - | - | not run: {row['skipped']} |"
    messages = row.get("messages_per_step", 0)
    per_message = f"{1e3 * row['cpu_ms_per_step'] / messages:.0f}" if messages else "-"
    by_role = row.get("cpu_ms_per_step_by_role")
    roles = (
        " / ".join(f"{by_role[r]:.1f}" for r in ("bridge", "controller", "recorder"))
        if by_role
        else "-"
    )
    graph = (
        f"{row['startup_s']:.1f} s, {row['memory_mb']:.0f} MB, "
        f"{row['fallback_steps']} fallback steps"
        if row.get("startup_s") is not None
        else "-"
    )
    return (
        f"| {vehicles} | {loop} | {row['steps_per_s']:.1f} | {row['steps_per_s'] * 0.1:.1f} | "
        f"{row['cpu_ms_per_step']:.2f} | {roles} | {messages or '-'} | {per_message} | "
        f"{graph} |"
    )


def document(
    rows: dict[str, list[dict]],
    command: str,
    figure: Path,
    out: Path,
    kept: dict[str, str] | None = None,
) -> str:
    """The scaling block of docs/PERFORMANCE.md (``kept``: loop -> the command of an earlier
    run whose rows it keeps)."""
    origin = (
        "all points from one run"
        if not kept
        else (
            "the loops "
            + ", ".join(sorted(set(rows) - set(kept)))
            + " from this run, "
            + "; ".join(f"{loop} from `{earlier}`" for loop, earlier in sorted(kept.items()))
        )
    )
    lines = [
        f"Produced by `{command}` on this 2-core machine, {origin}; "
        "ring scenario, half the vehicles controlled by idm, 12 m of ring per vehicle, "
        "lockstep graphs without a bag.",
        "",
        f"![scaling curve]({os.path.relpath(figure, out.parent)})",
        "",
        "| vehicles | loop | steps/s | × real time | CPU ms/step | bridge / controllers / "
        "recorder ms | DDS messages/step | CPU µs per message | start-up, memory, fallbacks |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for loop in LOOPS:
        for row in rows.get(loop, []):
            lines.append(row_text(loop, row["vehicles"], row))
    lines += [
        "",
        "| loop | fixed CPU ms per step | CPU ms per added vehicle (fit over the points run) |",
        "|---|---|---|",
    ]
    for loop in LOOPS:
        done = [r for r in rows.get(loop, []) if "steps_per_s" in r]
        fixed, per_vehicle = linear_cost(
            [r["vehicles"] for r in done], [r["cpu_ms_per_step"] for r in done]
        )
        if done:
            lines.append(f"| {LOOP_LABELS[loop]} | {fixed:.2f} | {per_vehicle:.3f} |")
    return "\n".join(lines)


def record(path: str, command: str, rows: dict, kept: dict[str, str] | None = None) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(
        json.dumps({"command": command, "rows": rows, "kept": kept or {}}, indent=2)
    )


def earlier_rows(path: str, loops: list[str]) -> tuple[dict[str, list[dict]], dict[str, str]]:
    """--merge: the rows of the loops not run now, from the record at ``path``, and the
    command that measured each."""
    if not Path(path).exists():
        return {}, {}
    earlier = json.loads(Path(path).read_text())
    commands = earlier.get("kept", {})
    rows = {loop: r for loop, r in earlier["rows"].items() if loop not in loops and r}
    return rows, {loop: commands.get(loop, earlier["command"]) for loop in rows}


@dataclass(frozen=True)
class ScalingOptions:
    """The command line."""

    vehicles: str = parameter("10,50,100,200,500,1000", "comma-separated fleet sizes")
    steps: int = parameter(500, "steps of each run")
    loops: str = parameter(",".join(LOOPS), "comma-separated loops to run")
    processes_up_to: int = parameter(200, "largest fleet run with one process per controller")
    out: str = parameter("docs/PERFORMANCE.md", "the document whose block is rewritten")
    json: str = parameter("results/scaling.json", "the record of every run")
    figure: str = parameter("docs/figures/scaling.png", "the figure to write")
    merge: bool = parameter(
        False, "keep the rows of the loops not run from --json's earlier record"
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_options(ScalingOptions, argv, "scaling.py", __doc__)
    ensure_overlay("scaling.py")
    sizes = vehicle_counts(args.vehicles)
    loops = args.loops.split(",")
    if any(loop not in LOOPS for loop in loops):
        refuse(f"--loops takes {', '.join(LOOPS)}, got '{args.loops}'")
    if args.steps < 10:
        refuse(f"--steps must be at least 10, got {args.steps}")
    command = (
        "scripts/scaling.py " + " ".join(sys.argv[1:]) if sys.argv[1:] else "scripts/scaling.py"
    )
    points = [(loop, n) for loop in loops for n in sizes]
    kept_rows, kept = earlier_rows(args.json, loops) if args.merge else ({}, {})
    rows: dict[str, list[dict]] = {**kept_rows, **{loop: [] for loop in loops}}
    controller_mb = FIRST_CONTROLLER_MB
    started = time.perf_counter()
    for index, (loop, vehicles) in enumerate(points, 1):
        try:
            if loop == "direct":
                row = measure_direct(vehicles, args.steps)
            elif loop == "container":
                row = measure_graph(vehicles, args.steps, container=True)
            elif loop in PROCESS_LOOPS:
                needed = GRAPH_BASE_MB + controller_mb * (vehicles // 2)
                if vehicles > args.processes_up_to:
                    row = {
                        "skipped": f"{vehicles // 2} controller processes, "
                        f"~{needed / 1024:.1f} GB by the measured {controller_mb:.0f} MB "
                        f"each (beyond --processes-up-to {args.processes_up_to})"
                    }
                elif needed > 0.8 * available_mb():
                    row = {
                        "skipped": f"needs ~{needed / 1024:.1f} GB, "
                        f"{available_mb() / 1024:.1f} GB free"
                    }
                else:
                    row = measure_graph(
                        vehicles,
                        args.steps,
                        container=False,
                        discovery_server=loop == "processes_ds",
                    )
                    controller_mb = row["controller_process_mb"] or controller_mb
        except (ParameterError, RuntimeError) as error:
            row = {"skipped": f"failed: {str(error).splitlines()[0]}"}
        row["vehicles"] = vehicles
        rows[loop].append(row)
        result = (
            f"{row['steps_per_s']:.1f} steps/s, {row['cpu_ms_per_step']:.2f} CPU ms/step"
            if "steps_per_s" in row
            else row["skipped"]
        )
        elapsed = time.perf_counter() - started
        print(
            f"[{index}/{len(points)}] {loop}, {vehicles} vehicles: {result} "
            f"({elapsed / 60:.1f} min so far)",
            file=sys.stderr,
            flush=True,
        )
        record(args.json, command, rows, kept)  # measured rows survive a later failure
    figure = scaling_figure(rows, Path(args.figure))
    replace_generated(
        Path(args.out),
        document(rows, command, figure, Path(args.out), kept),
        "Performance",
        name="scaling",
    )
    print(f"wrote {args.out}, {args.json}, {figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
