#!/usr/bin/env python3
"""Run one scenario with every controller model; print a comparison.

  scripts/compare.py --scenario ring_ramps [--direct] [--container] [-p steps:=3600] [--out DIR]
      [--jobs N]

Through the ROS graph by default (bridge, a controller process per vehicle, recorder);
``--direct`` runs in-process. ``--out`` keeps each summary JSON (and, for the graph, the bag).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import ParameterError, parameter
from cf_harness.config_cli import parse_options
from cf_harness.experiment import make_experiment, run_direct, split_values
from cf_harness.overlay import ensure_overlay
from cf_harness.parallel import run_all
from cf_harness.run_options import parse_assignments
from policies.figures import COLLISIONS, HEADWAY, JERK, SPEED, TTC_MEDIAN, TTC_MIN, UNSAFE_TTC
from policies.models.rl import shipped_models
from policies.registry import CLASSICAL_MODELS, SUMO_MODEL

CLASSICAL = (*CLASSICAL_MODELS, SUMO_MODEL)


def available_models(target_headway: float) -> list[str]:
    """Every classical model, and each learned one with a shipped checkpoint for T."""
    return [*CLASSICAL, *shipped_models(target_headway)]


COLUMNS = (HEADWAY, JERK, TTC_MEDIAN, TTC_MIN, UNSAFE_TTC, SPEED)


def run_model(
    scenario: str, model: str, values: dict, direct: bool, container: bool, bag: Path | None
) -> dict:
    """One model's run, in-process or through the ROS graph; its summary."""
    experiment = make_experiment(scenario, model, values)
    if direct:
        return run_direct(experiment)
    from cf_common.graph_runner import GraphOptions, run_graph

    return run_graph(
        experiment,
        split_values(values)[1],
        GraphOptions(container=container, bag=str(bag) if bag else None),
    )


@dataclass(frozen=True)
class CompareOptions:
    """The command line."""

    direct: bool = parameter(False, "in-process over libsumo")
    container: bool = parameter(False, "ROS graph: all controller nodes in one process")
    scenario: str = parameter("ring_ramps", "the scenario every model drives")
    models: str | None = parameter(None, "comma-separated models (default: every available one)")
    params: list[str] = parameter(
        [], "scenario or MODEL.NAME parameter", flag="-p", metavar="NAME:=VALUE"
    )
    out: str | None = parameter(None, "folder for one summary JSON per model")
    jobs: int = parameter(
        1,
        "runs side by side, each in its own process (and ROS domain); the figures do not "
        "depend on it",
        minimum=1,
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_options(CompareOptions, argv, "compare.py", __doc__)
    if not args.direct:
        ensure_overlay("compare.py")
    try:
        if args.jobs < 1:
            raise ParameterError("--jobs must be at least 1")
        values = parse_assignments(args.params)
        base = make_experiment(args.scenario, "idm", values)
        models = (
            args.models.split(",") if args.models else available_models(base.control.target_headway)
        )
        experiments = [make_experiment(args.scenario, m, values) for m in models]
    except ParameterError as error:
        print(f"compare.py: error: {error}", file=sys.stderr)
        return 2
    header = (
        f"{'controller':<10}"
        + "".join(f"{f.short:>13}" for f in COLUMNS)
        + f"{COLLISIONS.short:>12}"
    )
    mode = "in-process" if args.direct else "ROS graph"
    print(
        f"{args.scenario} ({mode}): pooled over the controllable vehicles "
        f"(command: scripts/compare.py {' '.join(sys.argv[1:])})"
    )
    print(header)
    bags = [
        Path(args.out) / f"{args.scenario}-{e.controller_label}-bag"
        if args.out and not args.direct
        else None
        for e in experiments
    ]
    for bag in bags:
        if bag is not None and bag.exists():
            print(f"compare.py: error: {bag} already exists", file=sys.stderr)
            return 2
    calls = [
        (args.scenario, model, values, args.direct, args.container, bag)
        for model, bag in zip(models, bags, strict=True)
    ]
    for experiment, summary in zip(experiments, run_all(run_model, calls, args.jobs), strict=True):
        figures = summary["controlled"]
        cells = "".join(
            "{:>13}".format("-" if figures[f.key] is None else f"{figures[f.key]:.3f}")
            for f in COLUMNS
        )
        print(f"{experiment.controller_label:<10}{cells}{summary[COLLISIONS.key]:>12}", flush=True)
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            (Path(args.out) / f"{args.scenario}-{experiment.controller_label}.json").write_text(
                json.dumps(summary, indent=2) + "\n"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
