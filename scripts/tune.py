#!/usr/bin/env python3
"""Tune a classical model (idm, gipps, bcm, cfm) on the validation set, as an Optuna study.

  scripts/tune.py --model cfm --target-headway 1.26 [--recipe paper|learnable]
      [--trials 40] [--sampler tpe|grid] [--storage URL] [--seed N] [--out FILE]
  scripts/tune.py --serve HOST:PORT [--storage URL]     # serve a storage to other machines

Every trial drives the recipe's validation cases (cf_harness/protocol.py; never a test
suite) and is scored by the recipe's checkpoint-selection rule (cf_harness/tuning.py): the
study's best trial is the one that rule picks. ``--trials`` is the study's budget of
finished trials, shared by every worker on the study: run the same command on several
machines with one ``--storage`` (a database URL, or ``grpc://HOST:PORT`` of a
``--serve``d storage) and they split the budget; each worker needs its own ``--seed``.
A rerun after the budget is spent evaluates nothing and writes the result again.

Writes the chosen parameters, the rule, the paper's parameters and every trial to
policies/tuned/[RECIPE/]MODEL_hT.json, which scripts/evaluate.py drives as the row
"MODEL (tuned)". Look at a study with ``optuna-dashboard sqlite:///runs/tuning/studies.db``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cf_core.network import host_port
from cf_core.parameters import ParameterError
from cf_core.vehicle_types import PROTOCOL_HEADWAYS_S
from cf_harness.recipes import PAPER_RECIPE, RECIPES
from cf_harness.run_options import OneLineParser
from cf_harness.studies import StorageError, open_storage, serve
from cf_harness.tuned import tuned_path

SAMPLERS = ("tpe", "grid")
DEFAULT_TRIALS = 40


def make_parser() -> OneLineParser:
    parser = OneLineParser(
        prog="tune.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", choices=("idm", "gipps", "bcm", "cfm"))
    parser.add_argument("--target-headway", type=float, choices=PROTOCOL_HEADWAYS_S)
    parser.add_argument(
        "--recipe",
        choices=sorted(RECIPES),
        default=PAPER_RECIPE,
        help="whose validation set, reward and selection rule (default paper)",
    )
    parser.add_argument(
        "--trials",
        type=int,
        default=DEFAULT_TRIALS,
        help="the study's budget of finished trials, over all its workers "
        f"(default {DEFAULT_TRIALS}; 0: only write the result)",
    )
    parser.add_argument(
        "--sampler",
        choices=SAMPLERS,
        default="tpe",
        help="tpe (default) or grid (cf_harness/tuning.py GRIDS)",
    )
    parser.add_argument(
        "--storage",
        default=None,
        help="a file (default runs/tuning/studies.db; *.journal: a journal "
        "file), sqlite:///, postgresql://, mysql:// or grpc://HOST:PORT",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="the sampler's seed (default: from the process id); give each "
        "worker of a study its own",
    )
    parser.add_argument("--out", default=None, help="default policies/tuned/[RECIPE/]MODEL_hT.json")
    parser.add_argument(
        "--cases",
        type=int,
        default=None,
        help="only the first N validation cases (a quick look; the study is then named for it)",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="validation episodes this long (a quick look, like --cases)",
    )
    parser.add_argument(
        "--serve",
        metavar="HOST:PORT",
        default=None,
        help="serve --storage to workers on other machines (grpc://HOST:PORT)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    if args.serve:
        return serve_storage(args)
    if args.model is None or args.target_headway is None:
        parser.error("--model and --target-headway are required (or --serve HOST:PORT)")
    if args.trials < 0:
        parser.error("--trials must be non-negative")
    for name in ("cases", "steps"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1")
    import optuna

    from cf_harness import tuning

    try:
        storage = open_storage(args.storage)
        task = tuning.tuning_task(
            args.model, args.target_headway, args.recipe, args.cases, args.steps
        )
    except (StorageError, ParameterError, ValueError) as error:
        print(f"tune.py: error: {error}", file=sys.stderr)
        return 2
    name = (
        task.study_name
        + (f"-cases{args.cases}" if args.cases else "")
        + (f"-steps{args.steps}" if args.steps else "")
    )
    seed = args.seed if args.seed is not None else os.getpid()
    sampler = (
        optuna.samplers.GridSampler(tuning.GRIDS[args.model], seed=seed)
        if args.sampler == "grid"
        else optuna.samplers.TPESampler(seed=seed)
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study, created = tuning.open_study(name, storage, sampler)
    budget = args.trials
    if args.sampler == "grid":  # the grid's points only (the paper's values are among them)
        budget = min(budget, tuning.grid_size(args.model))
    elif created:  # the paper's parameters are the first trial (once, by its creator)
        study.enqueue_trial(tuning.paper_parameters(args.model))
    tuning.run_budget(study, tuning.objective(task), budget, report=report)
    try:
        record = tuning.record(study, task, args.sampler, budget, command_line(argv))
    except ValueError as error:
        print(f"tune.py: error: {error}", file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else tuned_path(args.model, args.target_headway, args.recipe)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    chosen = record["chosen"]
    print(
        f"{args.model} (tuned) at {args.target_headway} s by the {args.recipe} rule: "
        + ", ".join(f"{k} {v:.4g}" for k, v in record["parameters"].items())
        + f" (trial {chosen['number']}, tier {chosen['tier']}, validation score "
        f"{chosen['score']:.4f}; {len(record['trials'])} trials); wrote {out}"
    )
    return 0


def report(trial) -> None:
    """One line per finished trial, on stderr."""
    attrs = trial.user_attrs
    print(
        f"trial {trial.number} {trial.state.name.lower()}: tier {attrs.get('tier', '-')}, "
        f"score {attrs.get('score', float('nan')):.4f}, collisions "
        f"{attrs.get('collisions', '-')}",
        file=sys.stderr,
        flush=True,
    )


def command_line(argv: list[str] | None) -> str:
    words = sys.argv[1:] if argv is None else argv
    return "scripts/tune.py " + " ".join(shlex.quote(a) for a in words)


def serve_storage(args: argparse.Namespace) -> int:
    """--serve: the gRPC storage proxy, until interrupted."""
    try:
        host_port(args.serve, "127.0.0.1")
        storage = open_storage(args.storage)
    except (StorageError, ValueError) as error:
        print(f"tune.py: error: {error}", file=sys.stderr)
        return 2
    print(
        f"serving {args.storage or 'runs/tuning/studies.db'} at grpc://{args.serve}",
        file=sys.stderr,
        flush=True,
    )
    try:
        serve(storage, args.serve)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
