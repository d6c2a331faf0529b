"""train.py's command line: its options (from ``TrainConfig``), their checks, and a
recipe's configuration, so every script that needs a run's settings reads them one way."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from typing import Any

from cf_core.parameters import ParameterError, parameter
from cf_harness.config_cli import add_options, from_options, options_parser
from cf_harness.protocol import PLATOON_SPEED_FLOOR, PLATOON_SPEEDS
from cf_harness.recipes import RESIDUAL_RECIPE, recipe_options, validation_recipe
from cf_harness.run_options import OneLineParser
from cf_harness.settings import run_settings
from cf_harness.training.config import TrainConfig
from cf_harness.tuned import tuned_values
from cf_harness.validation import SANE_RULE
from policies.learning.agents import AGENTS
from policies.learning.algorithms import LEARNERS
from policies.learning.imitation import ImitationConfig, make_demonstrator
from policies.models.linear import LinearParameters
from policies.registry import make_controller
from sumo_bridge.scenarios import SCENARIOS

# where the command line differs from TrainConfig's fields: registries' choices, defaults
# computed from other options
OVERRIDES: dict[str, dict[str, Any]] = {
    "agent": {"required": True, "choices": sorted(AGENTS)},
    "algo": {"choices": sorted(LEARNERS)},
    "scenario": {"choices": sorted(SCENARIOS)},
    "out": {"default": None, "help": "run folder (default runs/AGENT_ALGO_hT)"},
    "exploration": {
        "default": None,
        "help": "exploration noise (default: ou for ddpg, gaussian for td3)",
    },
    "exploration_sigma": {
        "default": None,
        "help": "noise scale, fraction of the action bound (default 0.1, ou 0.05)",
    },
}


@dataclass(frozen=True)
class ScriptFlags:
    """train.py's options beside the run's configuration: what to do after it, how loudly."""

    ship: bool = parameter(
        False, "copy the evaluation-best policy (else the final one) to policies/checkpoints/"
    )
    quiet: bool = parameter(False, "no line per episode")


def make_parser(description: str | None = None) -> OneLineParser:
    """train.py's parser (``description``: its help text)."""
    parser = options_parser("train.py", description)
    add_options(parser, TrainConfig, OVERRIDES)
    add_options(parser, ScriptFlags)
    return parser


def configure(args: argparse.Namespace) -> TrainConfig:
    """The run's TrainConfig from the options; ParameterError (one line) for a bad one."""
    exploration = args.exploration or ("ou" if args.algo == "ddpg" else "gaussian")
    sigma = (
        args.exploration_sigma
        if args.exploration_sigma is not None
        else (0.05 if exploration == "ou" else 0.1)
    )
    out = args.out or f"runs/{args.agent}_{args.algo}_h{args.target_headway:.2f}"
    config = from_options(
        TrainConfig, args, exploration=exploration, exploration_sigma=sigma, out=out
    )
    learner, imitation = config.learner, config.imitation
    run_settings(
        config.scenario,
        {**config.scenario_values, "steps": config.steps, "target_headway": config.target_headway},
    )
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
    config = with_residual_law(config)
    if imitation.enabled:
        if config.init_from:
            raise ParameterError(
                "--imitate starts a run afresh: it cannot be combined with --init-from"
            )
        if imitation.episodes < 1 or imitation.epochs < 1 or imitation.critic_updates < 0:
            raise ParameterError(
                "--imitate-episodes and --clone-epochs must be at least 1 "
                "and --critic-warmup non-negative"
            )
        make_demonstrator(
            imitation.model, imitation.parameters, config.target_headway
        )  # refuses others
    elif (
        imitation.parameters
        or learner.imitation_weight
        or (imitation.epochs != ImitationConfig.epochs)
    ):
        raise ParameterError(
            "--imitate-param, --imitation-weight and --clone-epochs need --imitate MODEL"
        )
    else:  # without --imitate, its other options are ignored
        config = dataclasses.replace(config, imitation=ImitationConfig())
    if not 0.0 <= learner.imitation_weight <= 100.0:
        raise ParameterError("--imitation-weight must be in [0, 100]")
    if config.selection_reference:
        reference = make_controller(config.selection_reference, None, config.target_headway)
        if reference.policy is not None:
            raise ParameterError(
                f"--select-safer-than needs a classical model, not {config.selection_reference}"
            )
    if config.episodes < 1:
        raise ParameterError("--episodes must be at least 1")
    if (
        config.validation_road < 0
        or config.validation_platoons < 0
        or (config.validation_road + config.validation_platoons < 1)
    ):
        raise ParameterError(
            "--validation-road and --validation-platoons must be "
            "non-negative and hold at least one case together"
        )
    if config.selection_rule == SANE_RULE and not config.protocol:
        raise ParameterError("--selection-rule sane needs --protocol (its validation set)")
    if config.per_vehicle_termination and AGENTS[config.agent].centralized:
        raise ParameterError(
            "--per-vehicle-termination is for a decentralized agent: a "
            "centralized one's joint transition has one end"
        )
    if not (0.0 <= learner.policy_noise <= 1.0 and 0.0 <= learner.noise_clip <= 1.0):
        raise ParameterError("--target-noise and --target-noise-clip must be in [0, 1]")
    if not 0.0 <= config.follower_dropout < 1.0:
        raise ParameterError("--follower-dropout must be in [0, 1)")
    kind = AGENTS[config.agent]
    if config.follower_dropout > 0.0 and (kind.centralized or not kind.follower_in_task):
        raise ParameterError(
            "--follower-dropout is for a decentralized agent that observes "
            f"or is rewarded for its follower, not {config.agent}"
        )
    if not 0.0 <= config.follower_weight <= 10.0:
        raise ParameterError("--follower-weight must be in [0, 10]")
    if not 0.0 <= config.jam_gap <= 10.0:
        raise ParameterError("--jam-gap must be in [0, 10] m")
    if not PLATOON_SPEED_FLOOR <= config.platoon_speed_min <= PLATOON_SPEEDS[1]:
        raise ParameterError(
            f"--platoon-speed-min must be in [{PLATOON_SPEED_FLOOR:g}, {PLATOON_SPEEDS[1]:g}] m/s"
        )
    if (
        min(learner.temporal_smoothness, learner.spatial_smoothness, learner.jacobian_smoothness)
        < 0
    ):
        raise ParameterError("smoothness weights must be non-negative")
    return config


def residual_law(base: str, target_headway: float) -> tuple[float, float, float]:
    """(k_d, k_v, T) of the linear law ``base`` (--residual-base) at ``target_headway``: the
    paper's cfm (T the target), or the cfm that scripts/tune.py tuned on the learnable
    recipe's validation set (the residual recipe's validation recipe,
    cf_harness.recipes.validation_recipe; T the target if the study did not search it)."""
    defaults = LinearParameters()
    if base == "cfm":
        return defaults.gap_gain, defaults.speed_gain, target_headway
    tuning = validation_recipe(RESIDUAL_RECIPE)
    values = tuned_values("cfm", target_headway, tuning)
    if values is None:
        raise ParameterError(
            f"--residual-base cfm_tuned: no tuned cfm for {target_headway:.2f} s; run "
            f"scripts/tune.py --model cfm --target-headway {target_headway} "
            f"--recipe {tuning}"
        )
    return (
        float(values.get("gap_gain", defaults.gap_gain)),
        float(values.get("speed_gain", defaults.speed_gain)),
        float(values.get("time_headway", target_headway)),
    )


def with_residual_law(config: TrainConfig) -> TrainConfig:
    """``config`` with its residual head's law (gains and time headway) set from
    --residual-base (checked: the bound and the base go together, the bound within the
    action's, no jerk head)."""
    learner = config.learner
    wanted = config.residual_base != "none"
    if wanted != (learner.residual_bound > 0.0):
        raise ParameterError("--residual-bound R (> 0) and --residual-base go together")
    if not wanted:
        return config
    if learner.residual_bound > learner.max_action:
        raise ParameterError(
            f"--residual-bound must be at most the action bound {learner.max_action} m/s^2"
        )
    if learner.max_jerk > 0.0:
        raise ParameterError("--residual-bound and --max-jerk are two action heads: pick one")
    gap_gain, speed_gain, time_headway = residual_law(config.residual_base, config.target_headway)
    law = dataclasses.replace(
        learner, residual_gains=(gap_gain, speed_gain), residual_time_headway=time_headway
    )
    return dataclasses.replace(config, learner=law)


def recipe_config(recipe: str, agent: str, target_headway: float) -> TrainConfig:
    """The configuration a run of ``recipe`` trains ``agent`` at ``target_headway`` with
    (``scripts/train_protocol.py``'s command line, parsed and checked as train.py does)."""
    options = recipe_options(recipe, AGENTS[agent])
    args = make_parser().parse_args(
        ["--agent", agent, "--target-headway", str(target_headway), *options]
    )
    return configure(args)
