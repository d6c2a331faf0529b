#!/usr/bin/env python3
"""Train a car-following policy of the paper and save it as a checkpoint.

  scripts/train.py --agent bcm_dlrl --algo td3 --scenario ring_ramps --target-headway 1.26 \\
      [--episodes 120] [--steps 3600] [--seed 0] [--out runs/bcm_dlrl] [--ship]

The budget is EPISODES x STEPS environment steps (the paper: 120 x 3600); an episode ends
at STEPS or at a collision, so a run may hold more, shorter episodes. Writes to --out: log.csv (one row per episode: return, collisions, losses, evaluation
figures), resume.pt + replay.npz (resumable: rerun the same command to continue) and the
final policy.pt + policy.json. ``--ship`` also copies the policy to
policies/checkpoints/<agent>_h<T>.pt, where the registry finds it.
"""
from __future__ import annotations

import argparse
import shlex
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from policies.learning.agents import AGENTS
from policies.learning.algorithms import LEARNERS, LearnerConfig
from policies.learning.imitation import ImitationConfig, make_demonstrator
from cf_harness.training.trainer import TrainConfig, Trainer
from policies.models.rl import CHECKPOINT_DIR
from policies.registry import make_controller
from cf_harness.run_options import OneLineParser, parse_assignments
from cf_core.parameters import ParameterError
from cf_harness.settings import run_settings
from sumo_bridge.scenarios import SCENARIOS



def main() -> int:
    parser = OneLineParser(prog="train.py", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agent", required=True, choices=sorted(AGENTS))
    parser.add_argument("--algo", default="td3", choices=sorted(LEARNERS))
    parser.add_argument("--scenario", default="ring_ramps", choices=sorted(SCENARIOS))
    parser.add_argument("--target-headway", type=float, default=1.26)
    parser.add_argument("--episodes", type=int, default=120)
    parser.add_argument("--steps", type=int, default=3600)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="run folder (default runs/AGENT_ALGO_hT)")
    parser.add_argument("--hidden", default="128,128", help="hidden layer widths")
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--actor-lr", type=float, default=LearnerConfig.actor_lr,
                        help="actor learning rate (lower it to fine-tune gently)")
    parser.add_argument("--train-every", type=int, default=4,
                        help="environment steps per gradient update")
    parser.add_argument("--eval-every", type=int, default=10)
    parser.add_argument("--exploration", choices=("gaussian", "ou"), default=None,
                        help="exploration noise (default: ou for ddpg, gaussian for td3)")
    parser.add_argument("--exploration-sigma", type=float, default=None,
                        help="noise scale, fraction of the action bound (default 0.1, ou 0.05)")
    parser.add_argument("--temporal-smoothness", type=float, default=0.0,
                        help="CAPS weight of the action change between consecutive states "
                        "in the actor loss (0: off, the paper's learner)")
    parser.add_argument("--spatial-smoothness", type=float, default=0.0,
                        help="CAPS weight of the action change under a small state "
                        "perturbation (0: off)")
    parser.add_argument("--jacobian-smoothness", type=float, default=0.0,
                        help="weight of the squared gradient of the action with respect to "
                        "the normalised state (the policy's feedback gains; 0: off)")
    parser.add_argument("--init-from", default="", metavar="RUN",
                        help="start from another run's networks (its folder or resume.pt; "
                        "the actor is its evaluation-selected one); episodes and checkpoint "
                        "selection start afresh")
    parser.add_argument("--init-replay", action="store_true",
                        help="with --init-from: also start from that run's replay buffer")
    parser.add_argument("--platoon-share", type=float, default=0.0, metavar="P",
                        help="drive this share of the episodes on a platoon (10 followers; "
                        "a centralized agent: as many as it controls in --scenario) behind a "
                        "leader with a random sinusoidal speed profile (never the bang-bang "
                        "test profile); 0: the paper's ring_ramps only")
    parser.add_argument("--comfort-weight", type=float, default=1.0,
                        help="weight of the reward's comfort term -jerk^2/3600 (eq. 15; 1: "
                             "the paper's unit weights)")
    parser.add_argument("--jerk-penalty", type=float, default=0.0,
                        help="beyond the paper: also subtract this times |jerk| (m/s^3) from "
                             "each step's reward (0: off). With --init-replay the source's "
                             "stored rewards are reshaped to this run's comfort terms")
    parser.add_argument("--max-jerk", type=float, default=0.0, metavar="J",
                        help="beyond the paper: the actor outputs a jerk bounded by J m/s^3, "
                             "integrated from the previous acceleration in its observation "
                             "(0: it outputs the acceleration, the paper's)")
    parser.add_argument("--imitate", default="", metavar="MODEL",
                        help="beyond the paper: before RL, clone this classical model (e.g. "
                             "cfm) into the actor from demonstration episodes, which also "
                             "seed the replay buffer and fit the critics (off: from scratch)")
    parser.add_argument("--imitate-param", dest="imitate_params", action="append", default=[],
                        metavar="NAME:=VALUE", help="a parameter of the --imitate model "
                        "(e.g. gap_gain:=0.05); its time_headway defaults to the target")
    parser.add_argument("--imitate-episodes", type=int, default=ImitationConfig.episodes,
                        help="demonstration episodes (each --steps long; they count toward "
                             "the budget)")
    parser.add_argument("--critic-warmup", type=int, default=ImitationConfig.critic_updates,
                        metavar="N", help="critic-only updates on the demonstrations "
                        "after cloning")
    parser.add_argument("--clone-epochs", type=int, default=ImitationConfig.epochs,
                        metavar="N", help="passes of the behaviour-cloning fit over the "
                        "demonstrations (a centralized agent has one joint sample per step, "
                        "so it gets fewer gradient steps per pass)")
    parser.add_argument("--imitation-weight", type=float, default=0.0, metavar="W",
                        help="with --imitate: keep the actor near the demonstrator during RL "
                             "(TD3+BC's term, W = 1/alpha; 0.4 is its published alpha 2.5; 0: "
                             "clone, then plain RL)")
    parser.add_argument("--select-safer-than", default="", metavar="MODEL",
                        help="select (best_policy.pt) only evaluations with no collision and a "
                             "TTC < 4 s share no worse than this classical model's on the same "
                             "evaluation episode (default: the highest return, whatever)")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        metavar="NAME:=VALUE", help="scenario parameter")
    parser.add_argument("--ship", action="store_true",
                        help="copy the final policy to policies/checkpoints/")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args()
    try:
        hidden = tuple(int(x) for x in args.hidden.split(","))
        values = parse_assignments(args.params)
        run_settings(args.scenario, {**values, "steps": args.steps,
                                     "target_headway": args.target_headway})
        if not 0 < args.actor_lr < 1:
            raise ParameterError("--actor-lr must be in (0, 1)")
        if not 0.0 <= args.platoon_share <= 1.0:
            raise ParameterError("--platoon-share must be in [0, 1]")
        if args.init_replay and not args.init_from:
            raise ParameterError("--init-replay needs --init-from RUN")
        if not 0.0 <= args.comfort_weight <= 1e5:
            raise ParameterError("--comfort-weight must be in [0, 100000]")
        if not 0.0 <= args.jerk_penalty <= 10.0:
            raise ParameterError("--jerk-penalty must be in [0, 10]")
        if not 0.0 <= args.max_jerk <= 100.0:
            raise ParameterError("--max-jerk must be in [0, 100] m/s^3")
        imitation = ImitationConfig()
        if args.imitate:
            if args.init_from:
                raise ParameterError("--imitate starts a run afresh: it cannot be combined "
                                     "with --init-from")
            if args.imitate_episodes < 1 or args.clone_epochs < 1 or args.critic_warmup < 0:
                raise ParameterError("--imitate-episodes and --clone-epochs must be at least 1 "
                                     "and --critic-warmup non-negative")
            imitated = parse_assignments(args.imitate_params)
            make_demonstrator(args.imitate, imitated, args.target_headway)  # refuses others
            imitation = ImitationConfig(model=args.imitate, parameters=imitated,
                                        episodes=args.imitate_episodes,
                                        epochs=args.clone_epochs,
                                        critic_updates=args.critic_warmup)
        elif args.imitate_params or args.imitation_weight or (
                args.clone_epochs != ImitationConfig.epochs):
            raise ParameterError("--imitate-param, --imitation-weight and --clone-epochs need "
                                 "--imitate MODEL")
        if not 0.0 <= args.imitation_weight <= 100.0:
            raise ParameterError("--imitation-weight must be in [0, 100]")
        if args.select_safer_than:
            reference = make_controller(args.select_safer_than, None, args.target_headway)
            if reference.policy is not None:
                raise ParameterError("--select-safer-than needs a classical model, not "
                                     f"{args.select_safer_than}")
        if args.episodes < 1:
            raise ParameterError("--episodes must be at least 1")
        if min(args.temporal_smoothness, args.spatial_smoothness,
               args.jacobian_smoothness) < 0:
            raise ParameterError("smoothness weights must be non-negative")
    except ValueError as error:
        print(f"train.py: error: {error}", file=sys.stderr)
        return 2
    exploration = args.exploration or ("ou" if args.algo == "ddpg" else "gaussian")
    sigma = args.exploration_sigma if args.exploration_sigma is not None else (
        0.05 if exploration == "ou" else 0.1)
    out = args.out or f"runs/{args.agent}_{args.algo}_h{args.target_headway:.2f}"
    config = TrainConfig(agent=args.agent, algo=args.algo, scenario=args.scenario,
                         target_headway=args.target_headway, episodes=args.episodes,
                         steps=args.steps, seed=args.seed, out=out,
                         learner=LearnerConfig(hidden=hidden, actor_lr=args.actor_lr,
                                               temporal_smoothness=args.temporal_smoothness,
                                               spatial_smoothness=args.spatial_smoothness,
                                               jacobian_smoothness=args.jacobian_smoothness,
                                               max_jerk=args.max_jerk,
                                               imitation_weight=args.imitation_weight),
                         batch_size=args.batch_size,
                         train_every=args.train_every, eval_every=args.eval_every,
                         exploration=exploration, exploration_sigma=sigma,
                         scenario_values=values, init_from=args.init_from,
                         init_replay=args.init_replay, platoon_share=args.platoon_share,
                         comfort_weight=args.comfort_weight, jerk_penalty=args.jerk_penalty,
                         imitation=imitation, selection_reference=args.select_safer_than)
    command = "scripts/train.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    trainer = Trainer(config)
    trainer.command = command
    if trainer.load_resume():
        print(f"resuming {out} after episode {trainer.episode}", file=sys.stderr)
    elif args.init_from:
        try:
            trainer.initialise_from(args.init_from)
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
