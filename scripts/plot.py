#!/usr/bin/env python3
"""Draw the evaluation figures from recorded runs: bag folders or summary JSON files.

  scripts/plot.py out/platoon-bag out/ring_ramps-idm.json ... [--out plots] [--target-headway 1.26]

A summary is drawn from the bag (``bag``) or trace (``trace``) it names. Writes
ttc_distribution.png, headway_over_time.png, accel_over_time.png, and, when a run has a
scripted leader, space_time.png (and string_stability.png from summaries that have it).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from cf_harness.config_cli import parse_options
from cf_harness.reporting import figures
from cf_harness.reporting.bags import trajectory_from_bag
from policies.trajectory import Trajectory


def load(source: Path) -> tuple[str, Trajectory, dict | None]:
    if source.is_dir():
        return source.name, trajectory_from_bag(source), None
    summary = json.loads(source.read_text())
    label = summary.get("controller", source.stem)
    if summary.get("bag"):
        return label, trajectory_from_bag(summary["bag"]), summary
    if summary.get("trace"):
        return label, Trajectory.load(summary["trace"]), summary
    raise ValueError(f"{source} names neither a bag nor a trace to draw from")


@dataclass(frozen=True)
class PlotOptions:
    """The command line."""

    sources: list[str] = parameter([], "bag folders or summary JSON files", flag="sources")
    out: str = parameter("plots", "folder of the figures")
    target_headway: float = parameter(HUMAN_TIME_HEADWAY_S, "the target time headway (s)")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(PlotOptions, argv, "plot.py", __doc__)
    traces, summaries = {}, {}
    try:
        for source in map(Path, args.sources):
            if not source.exists():
                raise ValueError(f"{source} does not exist")
            label, trace, summary = load(source)
            while label in traces:
                label += "'"
            traces[label] = trace
            if summary is not None:
                summaries[label] = summary
    except (ValueError, OSError, KeyError) as error:
        print(f"plot.py: error: {error}", file=sys.stderr)
        return 2
    out = Path(args.out)
    written = [
        figures.ttc_distribution(traces, out / "ttc_distribution.png"),
        figures.headway_over_time(traces, out / "headway_over_time.png", args.target_headway),
        figures.accel_over_time(traces, out / "accel_over_time.png"),
    ]
    if any("leader" in t.vehicles for t in traces.values()):
        written.append(figures.space_time(traces, out / "space_time.png"))
    if any((s.get("string_stability") or {}).get("amplification") for s in summaries.values()):
        written.append(figures.string_stability(summaries, out / "string_stability.png"))
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
