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

import argparse
import dataclasses
import shlex
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cf_core.parameters import ParameterError
from cf_harness.config_cli import add_options, from_options
from cf_harness.run_options import OneLineParser
from cf_harness.training.trainer import TrainConfig, Trainer
from policies.learning.agents import AGENTS
from policies.learning.algorithms import LEARNERS
from policies.learning.imitation import ImitationConfig, make_demonstrator
from policies.models.rl import CHECKPOINT_DIR
from policies.registry import make_controller
from cf_harness.settings import run_settings
from cf_harness.validation import SANE_RULE
from sumo_bridge.scenarios import SCENARIOS

# where the command line differs from TrainConfig's fields: registries' choices, defaults
# computed from other options
OVERRIDES = {
    "agent": {"required": True, "choices": sorted(AGENTS)},
    "algo": {"choices": sorted(LEARNERS)},
    "scenario": {"choices": sorted(SCENARIOS)},
    "out": {"default": None, "help": "run folder (default runs/AGENT_ALGO_hT)"},
    "exploration": {"default": None,
                    "help": "exploration noise (default: ou for ddpg, gaussian for td3)"},
    "exploration_sigma": {"default": None, "help": "noise scale, fraction of the action "
                          "bound (default 0.1, ou 0.05)"},
}


def make_parser() -> OneLineParser:
    parser = OneLineParser(prog="train.py", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    add_options(parser, TrainConfig, OVERRIDES)
    parser.add_argument("--ship", action="store_true",
                        help="copy the evaluation-best policy (else the final one) to "
                        "policies/checkpoints/")
    parser.add_argument("--quiet", action="store_true")
    return parser


def configure(args: argparse.Namespace) -> TrainConfig:
    """The run's TrainConfig from the options; ParameterError (one line) for a bad one."""
    exploration = args.exploration or ("ou" if args.algo == "ddpg" else "gaussian")
    sigma = args.exploration_sigma if args.exploration_sigma is not None else (
        0.05 if exploration == "ou" else 0.1)
    out = args.out or f"runs/{args.agent}_{args.algo}_h{args.target_headway:.2f}"
    config = from_options(TrainConfig, args, exploration=exploration,
                          exploration_sigma=sigma, out=out)
    learner, imitation = config.learner, config.imitation
    run_settings(config.scenario, {**config.scenario_values, "steps": config.steps,
                                   "target_headway": config.target_headway})
    if not 0 < learner.actor_lr < 1:
        raise ParameterError("--actor-lr must be in (0, 1)")
    if not 0.0 <= config.platoon_share <= 1.0:
        raise ParameterError("--platoon-share must be in [0, 1]")
    if config.init_replay and not config.init_from:
        raise ParameterError("--init-replay needs --init-from RUN")
    if not 0.0 <= config.comfort_weight <= 1e5:
        raise ParameterError("--comfort-weight must be in [0, 100000]")
    if not 0.0 <= config.jerk_penalty <= 10.0:
        raise ParameterError("--jerk-penalty must be in [0, 10]")
    if not 0.0 <= learner.free_road_gain <= 10.0:
        raise ParameterError("--free-road-gain must be in [0, 10] 1/s")
    if not 0.0 <= learner.max_jerk <= 100.0:
        raise ParameterError("--max-jerk must be in [0, 100] m/s^3")
    if imitation.enabled:
        if config.init_from:
            raise ParameterError("--imitate starts a run afresh: it cannot be combined "
                                 "with --init-from")
        if imitation.episodes < 1 or imitation.epochs < 1 or imitation.critic_updates < 0:
            raise ParameterError("--imitate-episodes and --clone-epochs must be at least 1 "
                                 "and --critic-warmup non-negative")
        make_demonstrator(imitation.model, imitation.parameters,
                          config.target_headway)  # refuses others
    elif imitation.parameters or learner.imitation_weight or (
            imitation.epochs != ImitationConfig.epochs):
        raise ParameterError("--imitate-param, --imitation-weight and --clone-epochs need "
                             "--imitate MODEL")
    else:  # without --imitate, its other options are ignored
        config = dataclasses.replace(config, imitation=ImitationConfig())
    if not 0.0 <= learner.imitation_weight <= 100.0:
        raise ParameterError("--imitation-weight must be in [0, 100]")
    if config.selection_reference:
        reference = make_controller(config.selection_reference, None, config.target_headway)
        if reference.policy is not None:
            raise ParameterError("--select-safer-than needs a classical model, not "
                                 f"{config.selection_reference}")
    if config.episodes < 1:
        raise ParameterError("--episodes must be at least 1")
    if config.validation_road < 0 or config.validation_platoons < 0 or (
            config.validation_road + config.validation_platoons < 1):
        raise ParameterError("--validation-road and --validation-platoons must be "
                             "non-negative and hold at least one case together")
    if config.selection_rule == SANE_RULE and not config.protocol:
        raise ParameterError("--selection-rule sane needs --protocol (its validation set)")
    if config.per_vehicle_termination and AGENTS[config.agent].centralized:
        raise ParameterError("--per-vehicle-termination is for a decentralized agent: a "
                             "centralized one's joint transition has one end")
    if not (0.0 <= learner.policy_noise <= 1.0 and 0.0 <= learner.noise_clip <= 1.0):
        raise ParameterError("--target-noise and --target-noise-clip must be in [0, 1]")
    if not 0.0 <= config.follower_weight <= 10.0:
        raise ParameterError("--follower-weight must be in [0, 10]")
    if min(learner.temporal_smoothness, learner.spatial_smoothness,
           learner.jacobian_smoothness) < 0:
        raise ParameterError("smoothness weights must be non-negative")
    return config


def main() -> int:
    args = make_parser().parse_args()
    try:
        config = configure(args)
    except ValueError as error:
        print(f"train.py: error: {error}", file=sys.stderr)
        return 2
    out = config.out
    command = "scripts/train.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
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
        progress = tqdm(total=config.episodes * config.steps, initial=trainer.env_steps,
                        unit="step", unit_scale=True, file=sys.stderr)

    def report(row: dict) -> None:
        if progress is not None:
            progress.update(row["steps"])
            progress.set_postfix(episode=row["episode"], ret=f"{row['return']:.0f}",
                                 jerk=row.get("eval_jerk_abs_mean", "-"))
    started = time.perf_counter()
    history = trainer.train(on_episode=report)
    if progress is not None:
        progress.close()
    evaluation = {k: v for k, v in history[-1].items() if k.startswith("eval_")}
    if not evaluation:
        evaluation = trainer.evaluate()
    trainer.save_policy(Path(out) / "policy.pt", evaluation, command)
    # ship the evaluation-best actor (highest deterministic episode return), else the last
    best = Path(out) / "best_policy.pt"
    policy = best if best.exists() else Path(out) / "policy.pt"
    if config.selection_reference and not best.exists():
        print(f"train.py: no evaluation was collision-free and as safe as "
              f"{config.selection_reference}: nothing selected, nothing shipped", file=sys.stderr)
        return 1
    wall = time.perf_counter() - started
    rate = trainer.env_steps / trainer.train_seconds if trainer.train_seconds else 0.0
    updates = trainer.learner.updates / trainer.train_seconds if trainer.train_seconds else 0.0
    print(f"trained {config.agent} ({config.algo}) for {trainer.episode} episodes, "
          f"{trainer.env_steps} environment steps, {trainer.learner.updates} updates in "
          f"{trainer.train_seconds:.1f} s ({rate:.0f} env steps/s, {updates:.0f} updates/s; "
          f"this invocation {wall:.1f} s)")
    print(f"selected {policy.name} (episode {trainer.best_episode or trainer.episode}); "
          "final evaluation: " + ", ".join(f"{k[5:]}={v:.4g}" if isinstance(v, float)
                                           else f"{k[5:]}={v}" for k, v in evaluation.items()))
    if args.ship:
        target = CHECKPOINT_DIR / f"{config.agent}_h{config.target_headway:.2f}.pt"
        shutil.copy2(policy, target)
        shutil.copy2(policy.with_suffix(".json"), target.with_suffix(".json"))
        print(f"shipped to {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
