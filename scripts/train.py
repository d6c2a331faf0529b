#!/usr/bin/env python3
"""Train a car-following policy of the paper and save it as a checkpoint.

  scripts/train.py --agent bcm_dlrl --algo td3 --scenario ring_ramps --target-headway 1.26 \\
      [--episodes 120] [--steps 3600] [--seed 0] [--out runs/bcm_dlrl] [--ship]

The budget is EPISODES x STEPS environment steps (the paper: 120 x 3600); an episode ends
at STEPS or at a collision, so a run may hold more, shorter episodes. Writes to --out:
log.csv (one row per episode: return, collisions, losses, evaluation figures), resume.pt +
replay.npz (resumable: rerun the same command to continue) and the final policy.pt +
policy.json. ``--ship`` also copies the evaluation-best policy (best_policy.pt, else the
final one) to policies/checkpoints/<agent>_h<T>.pt, where the registry finds it.
"""

from __future__ import annotations

import shlex
import shutil
import sys
import time
from pathlib import Path

from cf_harness.training.cli import configure, make_parser
from cf_harness.training.trainer import Trainer
from policies.figures import EVAL_PREFIX, JERK
from policies.models.rl import CHECKPOINT_DIR


def main(argv: list[str] | None = None) -> int:
    args = make_parser(__doc__).parse_args(argv)
    try:
        config = configure(args)
    except ValueError as error:
        print(f"train.py: error: {error}", file=sys.stderr)
        return 2
    out = config.out
    given = sys.argv[1:] if argv is None else argv
    command = "scripts/train.py " + " ".join(shlex.quote(a) for a in given)
    trainer = Trainer(config)
    trainer.command = command
    if trainer.load_resume():
        print(f"resuming {out} after episode {trainer.episode}", file=sys.stderr)
    elif config.init_from:
        try:
            trainer.initialise_from(config.init_from)
        except ValueError as error:
            print(f"train.py: error: {error}", file=sys.stderr)
            return 2
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        progress = tqdm(
            total=config.episodes * config.steps,
            initial=trainer.env_steps,
            unit="step",
            unit_scale=True,
            file=sys.stderr,
        )

    def report(row: dict) -> None:
        if progress is not None:
            progress.update(row["steps"])
            progress.set_postfix(
                episode=row["episode"],
                ret=f"{row['return']:.0f}",
                jerk=row.get(JERK.eval_key, "-"),
            )

    started = time.perf_counter()
    history = trainer.train(on_episode=report)
    if progress is not None:
        progress.close()
    evaluation = {k: v for k, v in history[-1].items() if k.startswith(EVAL_PREFIX)}
    if not evaluation:
        evaluation = trainer.evaluate()
    trainer.save_policy(Path(out) / "policy.pt", evaluation, command)
    # ship the evaluation-best actor (highest deterministic episode return), else the last
    best = Path(out) / "best_policy.pt"
    policy = best if best.exists() else Path(out) / "policy.pt"
    if config.selection_reference and not best.exists():
        print(
            f"train.py: no evaluation was collision-free and as safe as "
            f"{config.selection_reference}: nothing selected, nothing shipped",
            file=sys.stderr,
        )
        return 1
    wall = time.perf_counter() - started
    rate = trainer.env_steps / trainer.train_seconds if trainer.train_seconds else 0.0
    updates = trainer.learner.updates / trainer.train_seconds if trainer.train_seconds else 0.0
    print(
        f"trained {config.agent} ({config.algo}) for {trainer.episode} episodes, "
        f"{trainer.env_steps} environment steps, {trainer.learner.updates} updates in "
        f"{trainer.train_seconds:.1f} s ({rate:.0f} env steps/s, {updates:.0f} updates/s; "
        f"this invocation {wall:.1f} s)"
    )
    print(
        f"selected {policy.name} (episode {trainer.best_episode or trainer.episode}); "
        "final evaluation: "
        + ", ".join(
            f"{k[5:]}={v:.4g}" if isinstance(v, float) else f"{k[5:]}={v}"
            for k, v in evaluation.items()
        )
    )
    if args.ship:
        target = CHECKPOINT_DIR / f"{config.agent}_h{config.target_headway:.2f}.pt"
        shutil.copy2(policy, target)
        shutil.copy2(policy.with_suffix(".json"), target.with_suffix(".json"))
        print(f"shipped to {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
