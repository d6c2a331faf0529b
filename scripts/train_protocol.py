#!/usr/bin/env python3
"""Train the protocol's policies: every agent, target headway and training seed, one recipe.

  scripts/train_protocol.py [--plan main|bilateral|headline|ablation2x2|all|...] [--seeds 0,1,2]
      [--agents A,B] [--jobs 2] [--runs runs/protocol]
      [--recipe paper|learnable|dropout|residual|refined]
      [--until-flat MAX_EPISODES] [--ship] [--ray-address HOST:PORT]

Each run is ``scripts/train.py --protocol`` with the same recipe (``cf_harness.recipes``:
TD3 from
scratch on the paper's reward, eq. 16/17 with unit weights, CAPS smoothness terms on the
actor, selection on the validation set against idm), in its own process, ``--jobs`` at a
time on this machine; with ``--ray-address`` each run is a task of one CPU on that Ray
cluster, retried from its checkpoint when its node dies (``cf_harness.grid``; the run
folders must then be on storage every node sees at the same path). The plans:

- ``main``: ``bcm_dlrl`` at 1.26 s and 0.8 s; ``bilateral``: ``bcm_dlrl`` at 1.26 s;
- ``ablations`` (1.26 s): ``unilateral``, ``cfm_dlrl`` (the same recipe without the
  follower's inputs and reward terms), and ``centralized``, ``bcm_clrl`` (over 5 vehicles;
  the same environment steps and gradient updates);
- ``headline``: ``bcm_dlrl`` and ``cfm_dlrl`` at 1.26 s;
- ``ablation2x2`` (1.26 s): follower inputs x follower reward, ``bcm_dlrl``,
  ``bcm_dlrl_eq16`` (inputs only), ``cfm_dlrl_eq17`` (reward only), ``cfm_dlrl``; a cell
  whose run another recipe's is (``cfm_dlrl`` under ``dropout``) is trained there.

A finished run's selected policy is copied to
``policies/checkpoints/seeds/<agent>_h<T>_s<seed>.pt`` (and .json), where
``scripts/evaluate.py`` finds one checkpoint per training seed. ``--ship`` also makes the
training seed with the best validation selection the default ``<agent>_h<T>.pt`` of
``bcm_dlrl`` (``--ship-only``: without training). A run folder that exists is resumed
(``train.py`` continues it); with ``--until-flat`` a finished run whose validation curve
has not flattened is continued, 30 episodes at a time, up to that many episodes
(``cf_harness.grid.until_flat``). Every run commands the free-road law when no leader is sensed
(``--free-road-gain``, docs/reference/learning.md).
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S, PROTOCOL_HEADWAYS_S
from cf_harness.config_cli import parse_options
from cf_harness.grid import (
    CONNECT_TIMEOUT_S,
    CONTINUE_EPISODES,
    ClusterError,
    Job,
    run_grid,
    split_address,
    until_flat,
)
from cf_harness.recipes import PAPER_RECIPE, RECIPES, recipe_options as options_of, run_recipe
from cf_harness.tuned import seed_checkpoint, seed_checkpoints
from policies.learning.agents import ABLATION_CELLS, AGENTS
from policies.models.rl import default_checkpoint_path

PLANS = {
    "main": tuple(("bcm_dlrl", headway) for headway in PROTOCOL_HEADWAYS_S),
    "bilateral": (("bcm_dlrl", HUMAN_TIME_HEADWAY_S),),
    "unilateral": (("cfm_dlrl", HUMAN_TIME_HEADWAY_S),),
    "centralized": (("bcm_clrl", HUMAN_TIME_HEADWAY_S),),
}
PLANS["ablations"] = PLANS["unilateral"] + PLANS["centralized"]
# the headline comparison: the bilateral policy against its unilateral ablation
PLANS["headline"] = (("bcm_dlrl", HUMAN_TIME_HEADWAY_S), ("cfm_dlrl", HUMAN_TIME_HEADWAY_S))
PLANS["all"] = PLANS["main"] + PLANS["ablations"]
# the 2 x 2 ablation at 1.26 s: follower inputs x follower reward (AGENTS' ABLATION_CELLS)
PLANS["ablation2x2"] = tuple((agent, HUMAN_TIME_HEADWAY_S) for agent in ABLATION_CELLS.values())


def run_folder(runs: Path, agent: str, headway: float, seed: int) -> Path:
    return runs / f"{agent}_h{headway:.2f}_s{seed}"


def recipe_options(recipe: str, agent: str) -> tuple[str, ...]:
    """The train.py options of ``recipe`` for ``agent``."""
    return options_of(recipe, AGENTS[agent])


def train_job(agent: str, headway: float, seed: int, runs: Path, recipe: str) -> Job:
    """One run of the grid (``cf_harness.grid.train`` runs it, resumed if its folder
    exists; its log is the folder's train.log)."""
    return Job(
        agent, headway, seed, run_folder(runs, agent, headway, seed), recipe_options(recipe, agent)
    )


def plan_cells(plan: str, recipe: str, agents: str | None = None) -> list[tuple[str, float]]:
    """The (agent, headway) cells of ``plan`` this recipe trains: those of ``agents``
    (comma-separated; all when None), less those another recipe's runs are (said on
    stdout). ValueError names an agent the plan does not have."""
    planned = PLANS[plan]
    names = sorted({agent for agent, _ in planned})
    chosen = set(names) if agents is None else set(agents.split(","))
    if unknown := sorted(chosen - set(names)):
        raise ValueError(
            f"--agents: {', '.join(unknown)} not in the plan {plan} ({', '.join(names)})"
        )
    cells = []
    for agent, headway in planned:
        if agent not in chosen:
            continue
        shared = run_recipe(recipe, AGENTS[agent])
        if shared != recipe:  # the same options: that recipe's runs are this one's
            print(
                f"{agent} {headway:.2f} s: the {recipe} recipe trains it as the "
                f"{shared} recipe does; its seeds are that recipe's (train them there)"
            )
        else:
            cells.append((agent, headway))
    return cells


def copy_policy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(source, target)
    shutil.copy2(source.with_suffix(".json"), target.with_suffix(".json"))


def selection(path: Path) -> tuple[int, float]:
    """A checkpoint's validation selection key (tier, score) from its metadata."""
    evaluation = json.loads(path.with_suffix(".json").read_text())["evaluation"]
    return int(evaluation.get("eval_tier", 0)), float(evaluation["eval_return"])


@dataclass(frozen=True)
class ProtocolOptions:
    """The command line."""

    plan: str = parameter("all", "which runs", choices=tuple(sorted(PLANS)))
    seeds: str = parameter("0,1,2", "comma-separated training seeds")
    agents: str | None = parameter(
        None,
        "comma-separated: only these of the plan's agents (e.g. the cells of a plan not "
        "trained yet)",
    )
    jobs: int = parameter(2, "runs at a time on this machine (not with Ray)")
    runs: str | None = parameter(
        None,
        "run folders' parent (default runs/protocol, for --recipe learnable runs/learnable)",
    )
    recipe: str = parameter(
        PAPER_RECIPE,
        "paper: the recipe of the shipped seed checkpoints; learnable: "
        "the task made learnable (its seeds go to "
        "policies/checkpoints/seeds/learnable/); dropout: learnable with "
        "follower dropout for the agents with a follower in their task; residual: "
        "dropout with a residual head on the tuned cfm; refined: learnable with a 2 m "
        "jam distance in the reward, training platoons from 2 m/s and a missing follower "
        "paid as one far behind",
        choices=tuple(sorted(RECIPES)),
    )
    ship: bool = parameter(False, "make each headway's best bcm_dlrl seed the default checkpoint")
    ship_only: bool = parameter(
        False, "train nothing: only --ship from the seeds' checkpoints there are"
    )
    until_flat: int | None = parameter(
        None,
        f"continue each run whose validation curve has not flattened "
        f"(cf_harness.training.curves) by {CONTINUE_EPISODES} episodes at a time, until it "
        "has or its budget is MAX_EPISODES episodes",
        metavar="MAX_EPISODES",
    )
    ray_address: str | None = parameter(
        None,
        "hand the runs to the running Ray cluster at HOST:PORT (auto: the one on this "
        "machine) instead of the local pool, one CPU and one task each, retried from its "
        "checkpoint when its node dies; --runs must then be on storage every node sees at "
        "the same path (NFS). Run it on a node of the cluster",
        metavar="ADDRESS",
    )
    ray_timeout: float = parameter(
        CONNECT_TIMEOUT_S,
        "with --ray-address: how long to wait for the cluster to answer before giving up",
        metavar="SECONDS",
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_options(ProtocolOptions, argv, "train_protocol.py", __doc__)
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        print(
            f"train_protocol.py: error: --seeds wants numbers like 0,1,2, got '{args.seeds}'",
            file=sys.stderr,
        )
        return 2
    if args.jobs < 1:
        print("train_protocol.py: error: --jobs must be at least 1", file=sys.stderr)
        return 2
    if args.until_flat is not None and args.until_flat < 1:
        print("train_protocol.py: error: --until-flat must be at least 1", file=sys.stderr)
        return 2
    if args.recipe != PAPER_RECIPE and (args.ship or args.ship_only):
        print(
            "train_protocol.py: error: --ship ships the paper recipe's seeds only", file=sys.stderr
        )
        return 2
    if not args.ray_timeout > 0:
        print("train_protocol.py: error: --ray-timeout must be above 0", file=sys.stderr)
        return 2
    if args.ray_address is not None and args.ray_address != "auto":
        try:
            split_address(args.ray_address)
        except ValueError as error:
            print(f"train_protocol.py: error: {error}", file=sys.stderr)
            return 2
    runs = Path(
        args.runs or ("runs/protocol" if args.recipe == PAPER_RECIPE else f"runs/{args.recipe}")
    )
    if args.ray_address is not None:  # the same path on every node, wherever its checkout is
        runs = runs.absolute()
    try:
        cells = plan_cells(args.plan, args.recipe, args.agents)
    except ValueError as error:
        print(f"train_protocol.py: error: {error}", file=sys.stderr)
        return 2
    jobs = (
        []
        if args.ship_only
        else [
            train_job(agent, headway, seed, runs, args.recipe)
            for seed in seeds
            for agent, headway in cells
        ]
    )  # seed-major: cells abreast
    try:
        if not jobs:
            results = []
        elif args.until_flat is None:
            results = list(run_grid(jobs, args.jobs, args.ray_address, args.ray_timeout))
        else:
            results = until_flat(
                jobs,
                lambda some: run_grid(some, args.jobs, args.ray_address, args.ray_timeout),
                args.until_flat,
            )
    except ClusterError as error:
        print(f"train_protocol.py: error: {error}", file=sys.stderr)
        return 2
    failed = 0
    for job, result in zip(jobs, results, strict=True):
        best = job.folder / "best_policy.pt"
        if result.code != 0 or not best.exists():
            why = result.error or f"exit {result.code}; see its train.log"
            print(f"{result.name}: failed ({why})", file=sys.stderr)
            failed += 1
            continue
        copy_policy(best, seed_checkpoint(job.agent, job.headway, job.seed, args.recipe))
        tier, score = selection(best)
        print(
            f"{result.name}: {result.wall_s / 60:.1f} min, validation tier {tier}, "
            f"score {score:.4f}",
            flush=True,
        )
    if args.ship or args.ship_only:
        for agent, headway in PLANS[args.plan]:
            if agent != "bcm_dlrl":
                continue
            trained = list(seed_checkpoints(agent, headway).values())
            if trained:
                best = max(trained, key=selection)
                target = default_checkpoint_path(agent, headway)
                copy_policy(best, target)
                print(f"shipped {best.name} as {target.name}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
