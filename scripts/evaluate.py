#!/usr/bin/env python3
"""Reproduce the paper's experiments: every controller on each suite, tables and figures.

  scripts/evaluate.py --suite {closed_loop,perturbation,perturbation_080,ring_waves,all}
      [--direct] [--seeds N] [--steps N] [--models idm,bcm,...] [--out results] [--jobs N]

Through the ROS graph by default (bags recorded), ``--direct`` in-process. Per suite, in
OUT/SUITE/: table.md and table.json (mean and spread over seeds), summaries/ (one JSON per
run), bags/ (graph) or traces/ (direct), and the figures (*.png).
"""
from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np

from cf_harness.experiment import make_experiment, new_trajectory, run_direct, split_values
from cf_harness.parallel import run_all
from policies.registry import CLASSICAL_MODELS
from policies.models.rl import LEARNED_MODELS, shipped_models
from cf_harness.reporting import figures
from cf_harness.reporting.tables import aggregate, markdown
from cf_harness.run_options import parse_assignments
from policies.trajectory import Trajectory
from cf_core.parameters import ParameterError

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Case:
    scenario: str
    values: dict
    label: str = ""


@dataclass(frozen=True)
class Suite:
    description: str
    cases: tuple[Case, ...]
    target_headway: float
    platoon: bool = False
    waves: bool = False
    extra: dict = field(default_factory=dict)


SUITES = {
    "closed_loop": Suite("ring_ramps closed loop (paper Table II, Figs. 3-5)",
                         (Case("ring_ramps", {"target_headway": 1.26}),), 1.26),
    "perturbation": Suite("bang-bang platoon, target headway 1.26 s (Table III, Fig. 6)",
                          (Case("platoon", {"target_headway": 1.26,
                                            "leader_profile": "bangbang"}),), 1.26, platoon=True),
    "perturbation_080": Suite("bang-bang platoon, target headway 0.8 s (Table IV)",
                              (Case("platoon", {"target_headway": 0.8,
                                                "leader_profile": "bangbang"}),), 0.8,
                              platoon=True),
    "ring_waves": Suite("ring stop-and-go benchmark with 1 and 4 controlled vehicles",
                        (Case("ring", {"num_controlled": 1}, "1 AV"),
                         Case("ring", {"num_controlled": 4}, "4 AVs")), 1.26, waves=True),
}


def models_for(headway: float, wanted: list[str] | None) -> list[str]:
    """The wanted models (default all), the learned ones only where a checkpoint exists."""
    available = shipped_models(headway)
    out = []
    for name in wanted or [*CLASSICAL_MODELS, *LEARNED_MODELS]:
        if name in LEARNED_MODELS and name not in available:
            print(f"evaluate.py: skipping {name}: no checkpoint for {headway} s",
                  file=sys.stderr)
            continue
        out.append(name)
    return out


def speed_spread_mean(trace: Trajectory) -> float:
    """Mean over the second half of the run of the speed std across all vehicles."""
    speeds = trace.array("speed")
    half = speeds[len(speeds) // 2:]
    return float(np.nanmean(np.nanstd(half, axis=1)))


def run_one(suite: Suite, case: Case, model: str, seed: int, args, folder: Path):
    values = {**case.values, **args.values, "seed": seed}
    if args.steps:
        values["steps"] = args.steps
    experiment = make_experiment(case.scenario, model, values)
    label = f"{model}" + (f" ({case.label})" if case.label else "")
    stem = f"{model}{('-' + case.label.replace(' ', '')) if case.label else ''}-seed{seed}"
    if args.direct:
        built = experiment.build()
        trace = new_trajectory(built)
        if suite.waves:
            trace = Trajectory((), built.dt)
        summary = run_direct(experiment, trajectory=trace)
        summary["trace"] = str(trace.save(folder / "traces" / f"{stem}.npz"))
    else:
        from cf_common.graph_runner import GraphOptions, run_graph
        from cf_harness.reporting.bags import trajectory_from_bag
        bag = folder / "bags" / stem
        if bag.exists():
            raise ParameterError(f"{bag} exists: use a fresh --out folder")
        bag.parent.mkdir(parents=True, exist_ok=True)
        summary = run_graph(experiment, split_values(values)[1], GraphOptions(bag=str(bag)))
        summary["bag"] = str(bag)
        trace = trajectory_from_bag(bag, all_vehicles=suite.waves)
    if suite.waves:
        summary["speed_spread_mean"] = speed_spread_mean(trace)
    path = folder / "summaries" / f"{stem}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2) + "\n")
    return label, summary, trace


def commit() -> str:
    result = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True)
    return result.stdout.strip() or "unknown"


def evaluate_suite(name: str, args) -> Path:
    suite = SUITES[name]
    folder = Path(args.out) / name
    folder.mkdir(parents=True, exist_ok=True)
    models = models_for(suite.target_headway, args.models)
    runs: dict[str, list[dict]] = {}
    traces: dict[str, Trajectory] = {}
    calls = [(suite, case, model, seed, args, folder)
             for case in suite.cases for model in models for seed in range(args.seeds)]
    for done, ((_, _, _, seed, _, _), (label, summary, trace)) in enumerate(
            zip(calls, run_all(run_one, calls, args.jobs)), start=1):
        runs.setdefault(label, []).append(summary)
        if seed == 0:
            traces[label] = trace
        print(f"{name} [{done}/{len(calls)}]: {label} seed {seed}: collisions "
              f"{summary['collisions']}, headway {summary['controlled']['headway_mean_s']}",
              file=sys.stderr, flush=True)
    table = {label: aggregate(summaries) for label, summaries in runs.items()}
    command = "scripts/evaluate.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    header = (f"## {name}: {suite.description}\n\nProduced by `{command}` at commit "
              f"{commit()}; {'in-process' if args.direct else 'through the ROS graph'}, "
              f"{args.seeds} seed(s), mean ± std over seeds; pooled over the controlled "
              "vehicles. TTC statistics over the steps where a vehicle closes in.")
    (folder / "table.md").write_text(markdown(name, table, header))
    (folder / "table.json").write_text(json.dumps(
        {"suite": name, "command": command, "commit": commit(), "mode":
         "direct" if args.direct else "ros", "seeds": args.seeds, "table": table}, indent=2))
    if suite.waves:
        figures.speed_spread(traces, folder / "speed_spread.png")
    else:
        figures.ttc_distribution(traces, folder / "ttc_distribution.png")
        figures.headway_over_time(traces, folder / "headway_over_time.png",
                                  suite.target_headway)
        figures.accel_over_time(traces, folder / "accel_over_time.png")
    if suite.platoon:
        figures.space_time(traces, folder / "space_time.png")
        figures.string_stability({label: runs[label][0] for label in runs},
                                 folder / "string_stability.png")
    return folder


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", required=True, choices=[*SUITES, "all"])
    parser.add_argument("--direct", action="store_true")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--steps", type=int, default=None, help="override episode length")
    parser.add_argument("--models", default=None, help="comma-separated (default: all)")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        metavar="NAME:=VALUE", help="extra scenario parameter for every run")
    parser.add_argument("--out", default="results")
    parser.add_argument("--jobs", type=int, default=1,
                        help="runs side by side, each in its own process (and ROS domain); "
                        "the tables do not depend on it")
    args = parser.parse_args()
    try:
        args.values = parse_assignments(args.params)
        args.models = args.models.split(",") if args.models else None
        if args.seeds < 1:
            raise ParameterError("--seeds must be at least 1")
        if args.jobs < 1:
            raise ParameterError("--jobs must be at least 1")
        for suite in ([*SUITES] if args.suite == "all" else [args.suite]):
            folder = evaluate_suite(suite, args)
            print((folder / "table.md").read_text())
    except ParameterError as error:
        print(f"evaluate.py: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
