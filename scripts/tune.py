#!/usr/bin/env python3
"""Tune a classical model (idm, gipps, bcm, cfm) on the validation set, as an Optuna study.

  scripts/tune.py --model cfm --target-headway 1.26 [--recipe paper|learnable|refined|...]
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

import faulthandler
import json
import os
import shlex
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.network import host_port
from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_types import PROTOCOL_HEADWAYS_S
from cf_harness.config_cli import parse_options
from cf_harness.recipes import PAPER_RECIPE, RECIPES
from cf_harness.run_options import refuse
from cf_harness.studies import StorageError, open_storage, serve
from cf_harness.tuned import tuned_path

SAMPLERS = ("tpe", "grid")
DEFAULT_TRIALS = 40


@dataclass(frozen=True)
class TuneOptions:
    """The command line."""

    model: str | None = parameter(None, "the model to tune", choices=("idm", "gipps", "bcm", "cfm"))
    target_headway: float | None = parameter(None, "the target time headway (s)")
    recipe: str = parameter(
        PAPER_RECIPE,
        "whose validation set, reward and selection rule (default paper)",
        choices=tuple(sorted(RECIPES)),
    )
    trials: int = parameter(
        DEFAULT_TRIALS,
        "the study's budget of finished trials, over all its workers "
        f"(default {DEFAULT_TRIALS}; 0: only write the result)",
    )
    sampler: str = parameter(
        "tpe", "tpe (default) or grid (cf_harness/tuning.py GRIDS)", choices=SAMPLERS
    )
    storage: str | None = parameter(
        None,
        "a file (default runs/tuning/studies.db; *.journal: a journal "
        "file), sqlite:///, postgresql://, mysql:// or grpc://HOST:PORT",
    )
    seed: int | None = parameter(
        None,
        "the sampler's seed (default: from the process id); give each worker of a study its own",
    )
    out: str | None = parameter(None, "default policies/tuned/[RECIPE/]MODEL_hT.json")
    cases: int | None = parameter(
        None,
        "only the first N validation cases (a quick look; the study is then named for it)",
    )
    steps: int | None = parameter(
        None, "validation episodes this long (a quick look, like --cases)"
    )
    serve: str | None = parameter(
        None,
        "serve --storage to workers on other machines (grpc://HOST:PORT)",
        metavar="HOST:PORT",
    )


# the protocol's headways are the only ones tuned (floats: not a Spec's text choices)
OVERRIDES = {"target_headway": {"choices": PROTOCOL_HEADWAYS_S}}


def main(argv: list[str] | None = None) -> int:
    args = parse_options(TuneOptions, argv, "tune.py", __doc__, OVERRIDES)
    if args.serve:
        return serve_storage(args)
    if args.model is None or args.target_headway is None:
        refuse("tune.py", "--model and --target-headway are required (or --serve HOST:PORT)")
    if args.trials < 0:
        refuse("tune.py", "--trials must be non-negative")
    for name in ("cases", "steps"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            refuse("tune.py", f"--{name} must be at least 1")
    import optuna

    from cf_harness import tuning

    try:
        storage = open_storage(args.storage)
        task = tuning.tuning_task(
            args.model,
            args.target_headway,
            args.recipe,
            args.cases,
            args.steps,
            grid=args.sampler == "grid",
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
    mismatch = None if created else tuning.other_space(study, task.space)
    if mismatch:
        print(f"tune.py: error: {mismatch}", file=sys.stderr)
        return 2
    budget = args.trials
    if args.sampler == "grid":  # the grid's points only (the paper's values are among them)
        budget = min(budget, tuning.grid_size(args.model))
    elif created:  # the paper's parameters are the first trial (once, by its creator)
        study.enqueue_trial(tuning.paper_parameters(args.model, args.target_headway))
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


def serve_storage(args: TuneOptions) -> int:
    """--serve: the gRPC storage proxy, until interrupted."""
    assert args.serve is not None  # main calls it for --serve only
    try:
        host_port(args.serve, "127.0.0.1")
        storage = open_storage(args.storage)
    except (StorageError, ValueError) as error:
        print(f"tune.py: error: {error}", file=sys.stderr)
        return 2
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # `kill -USR1`: its stacks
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
