#!/usr/bin/env python3
"""Train the protocol's policies: every agent, target headway and training seed, one recipe.

  scripts/train_protocol.py [--plan main|ablations|all] [--seeds 0,1,2] [--jobs 2]
      [--runs runs/protocol] [--recipe paper|learnable] [--ship]

Each run is ``scripts/train.py --protocol`` with the same recipe (``RECIPE``: TD3 from
scratch on the paper's reward, eq. 16/17 with unit weights, CAPS smoothness terms on the
actor, selection on the validation set against idm), in its own process, ``--jobs`` at a
time. The plans:

- ``main``: ``bcm_dlrl`` at 1.26 s and 0.8 s;
- ``ablations`` (1.26 s): ``unilateral``, ``cfm_dlrl`` (the same recipe without the
  follower's inputs and reward terms), and ``centralized``, ``bcm_clrl`` (over 5 vehicles;
  the same environment steps and gradient updates).

A finished run's selected policy is copied to
``policies/checkpoints/seeds/<agent>_h<T>_s<seed>.pt`` (and .json), where
``scripts/evaluate.py`` finds one checkpoint per training seed. ``--ship`` also makes the
training seed with the best validation selection the default ``<agent>_h<T>.pt`` of
``bcm_dlrl`` (``--ship-only``: without training). A run folder that exists is resumed
(``train.py`` continues it). Every run commands the free-road law when no leader is sensed
(``--free-road-gain``, docs/reference/learning.md).
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cf_harness.tuned import PAPER_RECIPE, seed_checkpoint, seed_checkpoints
from policies.learning.agents import AGENTS
from policies.models.rl import default_checkpoint_path

# one recipe for every agent: the budget is EPISODES x 3600 environment steps
RECIPE = ("--protocol", "--algo", "td3", "--episodes", "75", "--steps", "3600",
          "--train-every", "4", "--eval-every", "10", "--temporal-smoothness", "1",
          "--spatial-smoothness", "0.5", "--platoon-share", "0.3",
          "--free-road-gain", "0.8", "--select-safer-than", "idm", "--quiet")
# the task made learnable (docs/reference/learning.md, "The learnable task"): neighbour
# flags, per-vehicle termination, a one-sided follower term and a front term with a tail,
# smoothness weights against a unit-scale Q, TD3 target noise for the +-1 m/s^2 the
# policies use, the paper's 432k updates (one per environment step), a larger validation
# set and the absolute selection rule. Its seed checkpoints go to
# policies/checkpoints/seeds/learnable/ (evaluate.py --recipe learnable), never over the
# paper recipe's.
LEARNABLE = ("--protocol", "--algo", "td3", "--episodes", "120", "--steps", "3600",
             "--train-every", "1", "--eval-every", "10", "--temporal-smoothness", "0.02",
             "--spatial-smoothness", "0.01", "--normalise-q", "--target-noise", "0.1",
             "--target-noise-clip", "0.25", "--platoon-share", "0.3",
             "--free-road-gain", "0.8", "--neighbour-flags", "--follower-reward",
             "one_sided", "--front-reward", "tail", "--validation-road", "4",
             "--validation-platoons", "4", "--selection-rule", "sane",
             "--select-safer-than", "idm", "--quiet")
RECIPES = {PAPER_RECIPE: RECIPE, "learnable": LEARNABLE}
# options of a recipe that only a decentralized agent takes
DECENTRALIZED_ONLY = {"learnable": ("--per-vehicle-termination",)}
PLANS = {
    "main": (("bcm_dlrl", 1.26), ("bcm_dlrl", 0.8)),
    "unilateral": (("cfm_dlrl", 1.26),),
    "centralized": (("bcm_clrl", 1.26),),
}
PLANS["ablations"] = PLANS["unilateral"] + PLANS["centralized"]
# the headline comparison: the bilateral policy against its unilateral ablation
PLANS["headline"] = (("bcm_dlrl", 1.26), ("cfm_dlrl", 1.26))
PLANS["all"] = PLANS["main"] + PLANS["ablations"]


def run_folder(runs: Path, agent: str, headway: float, seed: int) -> Path:
    return runs / f"{agent}_h{headway:.2f}_s{seed}"


def recipe_options(recipe: str, agent: str) -> tuple[str, ...]:
    """The train.py options of ``recipe`` for ``agent``."""
    if AGENTS[agent].centralized:
        return RECIPES[recipe]
    return RECIPES[recipe] + DECENTRALIZED_ONLY.get(recipe, ())


def train(job: tuple[str, float, int, Path, str]) -> tuple[str, int, float]:
    """One run (resumed if its folder exists); its log is the folder's train.log."""
    agent, headway, seed, runs, recipe = job
    folder = run_folder(runs, agent, headway, seed)
    folder.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, str(ROOT / "scripts" / "train.py"), "--agent", agent,
               "--target-headway", str(headway), "--seed", str(seed), "--out", str(folder),
               *recipe_options(recipe, agent)]
    started = time.perf_counter()
    with open(folder / "train.log", "a") as log:
        code = subprocess.run(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
    return f"{agent} {headway:.2f} s seed {seed}", code, time.perf_counter() - started


def copy_policy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(source, target)
    shutil.copy2(source.with_suffix(".json"), target.with_suffix(".json"))


def selection(path: Path) -> tuple[int, float]:
    """A checkpoint's validation selection key (tier, score) from its metadata."""
    evaluation = json.loads(path.with_suffix(".json").read_text())["evaluation"]
    return int(evaluation.get("eval_tier", 0)), float(evaluation["eval_return"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plan", choices=sorted(PLANS), default="all")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--runs", default=None,
                        help="run folders' parent (default runs/protocol, for --recipe "
                        "learnable runs/learnable)")
    parser.add_argument("--recipe", choices=sorted(RECIPES), default=PAPER_RECIPE,
                        help="paper: the recipe of the shipped seed checkpoints; learnable: "
                        "the task made learnable (its seeds go to "
                        "policies/checkpoints/seeds/learnable/)")
    parser.add_argument("--ship", action="store_true",
                        help="make each headway's best bcm_dlrl seed the default checkpoint")
    parser.add_argument("--ship-only", action="store_true",
                        help="train nothing: only --ship from the seeds' checkpoints there are")
    args = parser.parse_args()
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        print(f"train_protocol.py: error: --seeds wants numbers like 0,1,2, got '{args.seeds}'",
              file=sys.stderr)
        return 2
    if args.jobs < 1:
        print("train_protocol.py: error: --jobs must be at least 1", file=sys.stderr)
        return 2
    if args.recipe != PAPER_RECIPE and (args.ship or args.ship_only):
        print("train_protocol.py: error: --ship ships the paper recipe's seeds only",
              file=sys.stderr)
        return 2
    runs = Path(args.runs or ("runs/protocol" if args.recipe == PAPER_RECIPE
                              else f"runs/{args.recipe}"))
    jobs = [] if args.ship_only else [
        (agent, headway, seed, runs, args.recipe)
        for seed in seeds for agent, headway in PLANS[args.plan]]  # seed-major: cells abreast
    failed = 0
    with ThreadPoolExecutor(args.jobs) as pool:
        for (agent, headway, seed, *_), (name, code, wall) in zip(jobs, pool.map(train, jobs)):
            best = run_folder(runs, agent, headway, seed) / "best_policy.pt"
            if code != 0 or not best.exists():
                print(f"{name}: failed (exit {code}; see its train.log)", file=sys.stderr)
                failed += 1
                continue
            copy_policy(best, seed_checkpoint(agent, headway, seed, args.recipe))
            tier, score = selection(best)
            print(f"{name}: {wall / 60:.1f} min, validation tier {tier}, score {score:.4f}",
                  flush=True)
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
