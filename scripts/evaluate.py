#!/usr/bin/env python3
"""Reproduce the paper's experiments: every controller on each suite, tables and figures.

  scripts/evaluate.py --suite SUITE[,SUITE...]|all [--direct] [--seeds N] [--steps N]
      [--models idm,bcm,...] [--out results] [--jobs N]

The suites are the learning protocol's test suites (cf_harness/protocol.py: closed_loop,
closed_loop_080, perturbation, perturbation_080, ring_waves), each over the first N of its
test seeds (default all 5). Every classical model, each one tuned on the validation set
(``<model> (tuned)``, scripts/tune.py) and every learned agent drive it, a learned agent
once per training seed (policies/checkpoints/seeds/) where those exist. Through the ROS
graph by default (bags recorded), ``--direct`` in-process. Per suite, in OUT/SUITE/:
table.md and table.json (mean and spread over training and test seeds), summaries/ (one
JSON per run), bags/ (graph) or traces/ (direct), and the figures (*.png).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from cf_core.parameters import ParameterError, parameter
from cf_harness.config_cli import parse_options
from cf_harness.experiment import make_experiment, new_trajectory, run_direct, split_values
from cf_harness.overlay import ensure_overlay
from cf_harness.parallel import run_all
from cf_harness.protocol import TEST_SEEDS, TEST_SUITES, Case, Suite, evaluation_seeds
from cf_harness.reporting import figures
from cf_harness.reporting.tables import aggregate_over_training, markdown
from cf_harness.run_options import parse_assignments
from cf_harness.tuned import (
    PAPER_RECIPE,
    earlier_default,
    recipe_label,
    seed_checkpoints,
    tuned_label,
    tuned_values,
)
from policies.figures import COLLISIONS, HEADWAY, SPEED_SPREAD
from policies.learning.agents import ABLATION_CELLS, ABLATION_FACTORS
from policies.metrics import speed_spread_mean
from policies.models.rl import LEARNED_MODELS, shipped_models
from policies.registry import CLASSICAL_MODELS
from policies.trajectory import Trajectory

ROOT = Path(__file__).resolve().parent.parent


SUITES = TEST_SUITES
EARLIER = "(default, before the protocol)"
GRAPH_COMMAND_TIMEOUT_S = 30.0  # the bridge's wait for a command, through the graph (s)


@dataclass(frozen=True)
class Entry:
    """One row's controller: a registry model, its parameters, and (a learned agent's)
    training seed, whose checkpoint it drives."""

    label: str
    model: str
    values: dict = field(default_factory=dict)
    training_seed: int | None = None


def entries_for(
    headway: float, wanted: list[str] | None, recipe: str = PAPER_RECIPE
) -> list[Entry]:
    """The rows of a suite: the wanted models (default all); each classical model tuned by
    ``recipe``'s rule where ``scripts/tune.py`` has written its parameters; a learned agent
    once per training seed where seed checkpoints exist, else its shipped checkpoint, else
    skipped. A shipped checkpoint from before the protocol is labelled so, with or without
    seeds beside it."""
    available = shipped_models(headway)
    tuned = {tuned_label(model): model for model in CLASSICAL_MODELS}
    out = []
    for name in wanted or [*CLASSICAL_MODELS, *tuned, *LEARNED_MODELS]:
        if name in tuned:
            values = tuned_values(tuned[name], headway, recipe)
            if values is not None:
                out.append(
                    Entry(name, tuned[name], {f"{tuned[name]}.{k}": v for k, v in values.items()})
                )
            elif wanted:
                raise ParameterError(
                    f"no {name} for {headway} s: run scripts/tune.py "
                    f"--model {tuned[name]} --target-headway {headway}"
                )
            continue
        if name not in LEARNED_MODELS:
            out.append(Entry(name, name))
            continue
        seeds = seed_checkpoints(name, headway, recipe)
        label = recipe_label(name, recipe)
        if seeds:
            out += [
                Entry(label, name, {f"{name}.checkpoint": str(path)}, seed)
                for seed, path in seeds.items()
            ]
            if earlier_default(name, headway) is not None:
                out.append(Entry(f"{name} {EARLIER}", name))
        elif name in available:  # its shipped checkpoint, named for what it is
            out.append(Entry(f"{name} {EARLIER}" if earlier_default(name, headway) else name, name))
        else:
            print(f"evaluate.py: skipping {name}: no checkpoint for {headway} s", file=sys.stderr)
    return out


def run_one(suite: Suite, case: Case, entry: Entry, seed: int, args: EvaluateOptions, folder: Path):
    values = {**case.values, **args.values, **entry.values, "seed": seed}
    if args.steps:
        values["steps"] = args.steps
    experiment = make_experiment(case.scenario, entry.model, values)
    label = entry.label + (f" ({case.label})" if case.label else "")
    trained = "" if entry.training_seed is None else f"-train{entry.training_seed}"
    stem = (
        f"{file_name(entry.label)}{trained}"
        f"{('-' + case.label.replace(' ', '')) if case.label else ''}-seed{seed}"
    )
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
        # a reproduction of the in-process run: the command timeout is there for a dead
        # controller, not for a machine busy with the other jobs (1 s made a step fall back)
        summary = run_graph(
            experiment,
            split_values(values)[1],
            GraphOptions(bag=str(bag), command_timeout_s=GRAPH_COMMAND_TIMEOUT_S),
        )
        summary["bag"] = str(bag)
        trace = trajectory_from_bag(bag, all_vehicles=suite.waves)
    if suite.waves:
        summary[SPEED_SPREAD.key] = speed_spread_mean(trace.array("speed"))
    path = folder / "summaries" / f"{stem}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=2) + "\n")
    return label, summary, trace


def file_name(label: str) -> str:
    """A row label as a file name: 'cfm (tuned)' -> 'cfm_tuned'."""
    words = "".join(c if c.isalnum() or c == "_" else " " for c in label).split()
    return "_".join(words)


def suite_list(text: str) -> list[str]:
    """'closed_loop,perturbation' (or 'all') -> the suites, for argparse."""
    names = [*SUITES] if text == "all" else text.split(",")
    unknown = [name for name in names if name not in SUITES]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown suite {', '.join(unknown)} (known: {', '.join(SUITES)}, all)"
        )
    return names


def first_run(groups: dict[int | None, list[dict]]) -> dict:
    """The summary on the first test seed (of training seed 0, for a learned agent)."""
    return groups[min(groups, key=lambda seed: -1 if seed is None else seed)][0]


def commit() -> str:
    result = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    return result.stdout.strip() or "unknown"


def write_statistics(folder: Path, runs: dict, target: float, recipe: str, provenance: str) -> None:
    """statistics.json and .md beside the table: IQM with 95 % bootstrap intervals per row
    and figure, and the bilateral agent's probability of improvement over its unilateral
    ablation (and the 2 x 2 ablation's other cells, where trained) and over every tuned
    classical model."""
    from cf_harness.reporting import statistics

    focus = recipe_label("bcm_dlrl", recipe)
    # the 2 x 2 ablation's other cells: neither follower part, the inputs only, the reward only
    ablation = [
        ABLATION_CELLS[False, False],
        ABLATION_CELLS[True, False],
        ABLATION_CELLS[False, True],
    ]
    rivals = [
        *(recipe_label(agent, recipe) for agent in ablation),
        *(tuned_label(m) for m in CLASSICAL_MODELS),
    ]
    result = statistics.suite_statistics(runs, target, focus, rivals)
    text = statistics.markdown(result, focus)
    cells = {levels: recipe_label(agent, recipe) for levels, agent in ABLATION_CELLS.items()}
    contrasts = statistics.ablation_contrasts(cells, ABLATION_FACTORS)
    if effects := statistics.contrast_statistics(runs, target, contrasts):
        result["ablation"] = effects
        text += (
            "\nThe 2 × 2 ablation, one factor at a time (the rows that differ in it alone):\n\n"
            + statistics.contrast_markdown(effects, contrasts)
        )
    (folder / "statistics.json").write_text(json.dumps(result, indent=2) + "\n")
    (folder / "statistics.md").write_text(
        provenance + ". Interquartile mean (collisions: the mean) [95 % stratified "
        f"bootstrap CI, {statistics.REPS} replications] over runs (training seeds) × tasks "
        "(test seeds); lower is better for every figure (cf_harness/reporting/statistics.py)."
        "\n\n" + text
    )


def evaluate_suite(name: str, args: EvaluateOptions) -> Path:
    suite = SUITES[name]
    folder = Path(args.out) / name
    folder.mkdir(parents=True, exist_ok=True)
    entries = entries_for(suite.target_headway, args.model_names, args.recipe)
    seeds = evaluation_seeds(args.seeds)
    # label -> training seed (None: not learned) -> that controller's summaries over seeds
    runs: dict[str, dict[int | None, list[dict]]] = {}
    traces: dict[str, Trajectory] = {}
    calls = [
        (suite, case, entry, seed, args, folder)
        for case in suite.cases
        for entry in entries
        for seed in seeds
    ]
    for done, ((_, _, entry, seed, _, _), (label, summary, trace)) in enumerate(
        zip(calls, run_all(run_one, calls, args.jobs), strict=True), start=1
    ):
        runs.setdefault(label, {}).setdefault(entry.training_seed, []).append(summary)
        if seed == seeds[0] and entry.training_seed in (None, 0):
            traces[label] = trace
        trained = (
            "" if entry.training_seed is None else f" (trained with seed {entry.training_seed})"
        )
        print(
            f"{name} [{done}/{len(calls)}]: {label}{trained} seed {seed}: collisions "
            f"{summary[COLLISIONS.key]}, headway {summary['controlled'][HEADWAY.key]}",
            file=sys.stderr,
            flush=True,
        )
    table = {
        label: aggregate_over_training(list(groups.values())) for label, groups in runs.items()
    }
    command = "scripts/evaluate.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    provenance = (
        f"## {name}: {suite.description}\n\nProduced by `{command}` at commit "
        f"{commit()}; {'in-process' if args.direct else 'through the ROS graph'}, "
        f"test seeds {', '.join(map(str, seeds))}"
    )
    header = (
        provenance + "; pooled over the controlled vehicles. A cell is the mean, ± "
        "the std over training seeds (learned agents, "
        "one checkpoint per training seed) and in brackets the std over the test "
        "seeds (averaged over training seeds). TTC statistics over the steps where a "
        "vehicle closes in; string stability measured from the leader's first "
        "perturbation."
    )
    single = sorted(
        {e.label for e in entries if e.model in LEARNED_MODELS and e.training_seed is None}
    )
    if single:
        header += (
            f" {', '.join(single)}: one shipped checkpoint each, trained before the "
            "learning protocol (no training seeds; its selection saw the old "
            "deterministic ring_ramps episode), shown for context."
        )
    (folder / "table.md").write_text(markdown(name, table, header))
    write_statistics(folder, runs, suite.target_headway, args.recipe, provenance)
    (folder / "table.json").write_text(
        json.dumps(
            {
                "suite": name,
                "command": command,
                "commit": commit(),
                "mode": "direct" if args.direct else "ros",
                "seeds": list(seeds),
                "table": table,
            },
            indent=2,
        )
    )
    if suite.waves:
        figures.speed_spread(traces, folder / "speed_spread.png")
    else:
        figures.ttc_distribution(traces, folder / "ttc_distribution.png")
        figures.headway_over_time(traces, folder / "headway_over_time.png", suite.target_headway)
        figures.accel_over_time(traces, folder / "accel_over_time.png")
    if suite.platoon:
        figures.space_time(traces, folder / "space_time.png")
        figures.string_stability(
            {label: first_run(runs[label]) for label in runs}, folder / "string_stability.png"
        )
    return folder


@dataclass(frozen=True)
class EvaluateOptions:
    """The command line."""

    suite: list[str] = parameter([], f"comma-separated, of {', '.join(SUITES)}; or all")
    direct: bool = parameter(False, "in-process over libsumo instead of the ROS graph")
    seeds: int = parameter(
        len(TEST_SEEDS), f"how many of the test seeds {TEST_SEEDS} (default all)"
    )
    steps: int | None = parameter(None, "override episode length")
    models: str | None = parameter(None, "comma-separated (default: all)")
    params: list[str] = parameter(
        [], "extra scenario parameter for every run", flag="-p", metavar="NAME:=VALUE"
    )
    out: str = parameter("results", "folder of the tables and summaries")
    recipe: str = parameter(
        PAPER_RECIPE,
        "the learned agents' seed checkpoints of this training recipe "
        "(scripts/train_protocol.py --recipe; paper: the shipped ones)",
    )
    jobs: int = parameter(
        1,
        "runs side by side, each in its own process (and ROS domain); "
        "the tables do not depend on it",
    )

    @property
    def values(self) -> dict[str, str]:
        """The ``-p`` parameters (ParameterError for a malformed one)."""
        return parse_assignments(self.params)

    @property
    def model_names(self) -> list[str] | None:
        """``--models`` as a list (None: every model)."""
        return self.models.split(",") if self.models else None


def main(argv: list[str] | None = None) -> int:
    # --suite is a comma list checked against the suites
    overrides = {"suite": {"type": suite_list, "action": "store", "required": True}}
    args = parse_options(EvaluateOptions, argv, "evaluate.py", __doc__, overrides)
    if not args.direct:
        ensure_overlay("evaluate.py")
    try:
        parse_assignments(args.params)  # a malformed -p is refused here, before any run
        if not 1 <= args.seeds <= len(TEST_SEEDS):
            raise ParameterError(f"--seeds must be 1 to {len(TEST_SEEDS)}")
        if args.jobs < 1:
            raise ParameterError("--jobs must be at least 1")
        for suite in args.suite:
            folder = evaluate_suite(suite, args)
            print((folder / "table.md").read_text())
    except ParameterError as error:
        print(f"evaluate.py: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
