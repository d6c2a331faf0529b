#!/usr/bin/env python3
"""What the markers cost: the ring of 200 vehicles (100 controlled, container) through the
ROS graph with markers off and on, in one run; writes its block of docs/PERFORMANCE.md.

  scripts/bench_markers.py [--steps 300] [--repeats 3] [--out docs/PERFORMANCE.md]

Each configuration runs ``--repeats`` times, interleaved, and its median steps/s is
reported, with the bridge's CPU per step (start-up excluded): markers at every step and
every 10th, without a bag (a live viewer) and with one (the recorder bags them). The target
(issue #28): with markers on, the ring stays within 10 % of its speed without them, at the
period the table shows.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_harness.config_cli import parse_options
from cf_harness.experiment import make_experiment
from cf_harness.overlay import ensure_overlay
from cf_harness.reporting.documents import replace_generated

VEHICLES = 200
CONFIGURATIONS = (  # label, markers, period, bag
    ("markers off", False, 1, False),
    ("markers every step", True, 1, False),
    ("markers every 10th step", True, 10, False),
    ("bag, markers off", False, 1, True),
    ("bag, markers every step", True, 1, True),
    ("bag, markers every 10th step", True, 10, True),
)
TOLERATED_SLOWDOWN = 0.10


@dataclass(frozen=True)
class BenchOptions:
    """The command line."""

    steps: int = parameter(300, "steps of each run", minimum=1)
    repeats: int = parameter(3, "runs of each configuration, interleaved", minimum=1)
    out: str = parameter("docs/PERFORMANCE.md", "the document whose block is rewritten")
    json: str = parameter("results/bench_markers.json", "the record of every run")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(BenchOptions, argv, "bench_markers.py", __doc__)
    ensure_overlay("bench_markers.py")
    from cf_common.graph_runner import GraphOptions, run_graph

    experiment = make_experiment(
        "ring",
        "idm",
        {
            "steps": args.steps,
            "num_vehicles": VEHICLES,
            "num_controlled": VEHICLES // 2,
            "ring_length": 12.0 * VEHICLES,
        },
    )
    rates: dict[str, list[float]] = {label: [] for label, *_ in CONFIGURATIONS}
    bridge_ms: dict[str, list[float]] = {label: [] for label, *_ in CONFIGURATIONS}
    with tempfile.TemporaryDirectory() as scratch:
        for repeat in range(args.repeats):
            for label, markers, period, bag in CONFIGURATIONS:
                options = GraphOptions(
                    container=True,
                    profile=True,
                    markers=markers,
                    marker_period_steps=period,
                    bag=str(Path(scratch) / f"{repeat}-{len(rates[label])}-{label}")
                    if bag
                    else None,
                )
                summary = run_graph(experiment, {}, options)
                stats = summary["graph_stats"]
                rates[label].append(summary["steps_per_s"])
                bridge_ms[label].append(
                    1e3 * stats["cpu_s_running"].get("bridge", 0.0) / args.steps
                )
                print(f"{label}: {summary['steps_per_s']:.1f} steps/s", file=sys.stderr)
    median = {label: statistics.median(values) for label, values in rates.items()}
    record = {
        "steps": args.steps,
        "repeats": args.repeats,
        "steps_per_s": rates,
        "bridge_cpu_ms_per_step": bridge_ms,
    }
    off, bag_off = median["markers off"], median["bag, markers off"]
    lines = [
        f"Markers (issue #28): `scripts/bench_markers.py --steps {args.steps} --repeats "
        f"{args.repeats}`, the ring of {VEHICLES} vehicles ({VEHICLES // 2} idm, container), "
        "median of the repeats, interleaved:",
        "",
        "| configuration | steps/s | vs markers off | bridge CPU ms/step |",
        "|---|---|---|---|",
    ]
    for label, _, _, bag in CONFIGURATIONS:
        base = bag_off if bag else off
        lines.append(
            f"| {label} | {median[label]:.1f} | {median[label] / base:.2f} | "
            f"{statistics.median(bridge_ms[label]):.2f} |"
        )
    met = {
        label: median[label] >= (1 - TOLERATED_SLOWDOWN) * (bag_off if bag else off)
        for label, markers, _, bag in CONFIGURATIONS
        if markers
    }
    record["within_10_percent"] = met
    lines += [
        "",
        "Within 10 % of the speed without markers: "
        + ", ".join(f"{label} {'yes' if ok else 'no'}" for label, ok in met.items())
        + ".",
    ]
    replace_generated(Path(args.out), "\n".join(lines), "Performance", name="markers")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(record, indent=2))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
