"""One training run's configuration, the single declaration of its command-line options.

A field declared with ``cf_core.parameters.parameter`` is an option of ``scripts/train.py``
(``cf_harness.config_cli``); the others are set in code only. Nested: the learner's
(``policies.learning.learner_config.LearnerConfig``) and the imitation warm start's
(``policies.learning.imitation.ImitationConfig``) options.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from cf_harness.protocol import PLATOON_SPEEDS
from cf_harness.validation import REFERENCE_RULE, SELECTION_RULES
from policies.learning.imitation import ImitationConfig
from policies.learning.learner_config import LearnerConfig
from policies.learning.reward import (
    FOLLOWER_FORMS,
    FRONT_FORMS,
    MISSING_FOLLOWER_FORMS,
    ComfortShaping,
    RewardForm,
)

# the linear laws a residual head can correct (--residual-base; none: no residual head)
RESIDUAL_BASES = ("none", "cfm", "cfm_tuned")


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    agent: str = parameter("bcm_dlrl", "the agent to train")
    algo: str = parameter("td3", "the learner")
    scenario: str = parameter("ring_ramps", "the training scenario")
    target_headway: float = parameter(HUMAN_TIME_HEADWAY_S, "the target time headway (s)")
    episodes: int = parameter(120, "the budget is EPISODES x STEPS environment steps")
    steps: int = parameter(3600, "episode length; a collision ends an episode early")
    seed: int = parameter(0, "seed of the run's random numbers")
    out: str = parameter("runs/train", "run folder")
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    batch_size: int = parameter(128, "transitions per gradient update")
    train_every: int = parameter(4, "environment steps per gradient update")
    warmup_steps: int = 1000  # environment steps before the first update
    replay_capacity: int = 1_000_000
    exploration: str = parameter(
        "gaussian",
        "exploration noise: gaussian (TD3's) or ou (Ornstein-Uhlenbeck, DDPG's)",
        choices=("gaussian", "ou"),
    )
    exploration_sigma: float = parameter(0.1, "noise scale, fraction of the action bound")
    collision_penalty: float = -100.0
    eval_every: int = parameter(10, "episodes between deterministic evaluations")
    validation_steps: int = parameter(1800, "length of each validation episode (--protocol)")
    save_every: int = 10  # episodes between resumable checkpoints
    scenario_values: dict = parameter({}, "scenario parameter", flag="-p")
    protocol: bool = parameter(
        False,
        "draw every episode from the learning protocol's randomized training "
        "distribution (cf_harness/protocol.py; --platoon-share of them sine platoons) and "
        "evaluate and select on its validation set, instead of --scenario on one seed",
    )
    init_from: str = parameter(
        "",
        "start from another run's networks (its folder or resume.pt; the actor is its "
        "evaluation-selected one); episodes and checkpoint selection start afresh",
        metavar="RUN",
    )
    init_replay: bool = parameter(
        False, "with --init-from: also start from that run's replay buffer"
    )
    platoon_share: float = parameter(
        0.0,
        "drive this share of the episodes on a platoon (10 followers; a centralized "
        "agent: as many as it controls in --scenario) behind a leader with a random "
        "sinusoidal speed profile (never the bang-bang test profile); 0: the paper's "
        "ring_ramps only",
        metavar="P",
    )
    comfort_weight: float = parameter(
        1.0,
        "weight of the reward's comfort term -jerk^2/3600 (eq. 15; 1: the paper's unit weights)",
    )
    jerk_penalty: float = parameter(
        0.0,
        "beyond the paper: also subtract this times |jerk| (m/s^3) from each step's "
        "reward (0: off). With --init-replay the source's stored rewards are reshaped to "
        "this run's comfort terms",
    )
    neighbour_flags: bool = parameter(
        False,
        "beyond the paper: the observation ends with has_leader (and has_follower) "
        "entries and a missing neighbour's entries are 0, instead of a neighbour at the "
        "sensing edge",
    )
    follower_dropout: float = parameter(
        0.0,
        "beyond the paper: hide the follower from this share of the vehicles, drawn "
        "per training episode (they observe and are rewarded as with no follower "
        "sensed); validation and tests always sense it",
        metavar="P",
    )
    per_vehicle_termination: bool = parameter(
        False,
        "beyond the paper: a collision is terminal for the vehicles involved only; "
        "the others' transitions bootstrap (a decentralized agent; the paper's form ends "
        "every vehicle's return)",
    )
    follower_reward: str = parameter(
        "paper",
        "eq. 17's follower efficiency term: paper (the log-normal, bistable) or "
        "one_sided (its peak whenever the follower is at or beyond the target)",
        choices=FOLLOWER_FORMS,
    )
    follower_weight: float = parameter(1.0, "weight of eq. 17's follower efficiency term")
    front_reward: str = parameter(
        "paper",
        "the front efficiency term: paper (eq. 14) or tail (keeps paying, as "
        "peak x mode / headway, for closing a large gap)",
        choices=FRONT_FORMS,
    )
    missing_follower: str = parameter(
        "zero",
        "what eq. 17's follower terms pay with no follower sensed: zero (the paper's) or "
        "beyond (as a follower far behind: the one_sided term's peak, so that the edge of "
        "the sensing range is no cliff to slow down for)",
        choices=MISSING_FOLLOWER_FORMS,
    )
    jam_gap: float = parameter(
        0.0,
        "beyond the paper: the least gap (m) the efficiency terms pay most for; eq. 5's "
        "front-to-front target leaves almost none at a slow speed (0: the paper's terms)",
        metavar="M",
    )
    platoon_speed_min: float = parameter(
        PLATOON_SPEEDS[0],
        "beyond the paper (--protocol): the lowest base speed (m/s) of a training sine "
        f"platoon, drawn from it up to {PLATOON_SPEEDS[1]:g} m/s (the paper's training never "
        "drives as slowly as a stop-and-go wave); the validation set keeps "
        f"{PLATOON_SPEEDS[0]:g}-{PLATOON_SPEEDS[1]:g} m/s",
        metavar="V",
    )
    validation_road: int = parameter(2, "ring_ramps episodes in the validation set (--protocol)")
    validation_platoons: int = parameter(
        2, "sine-platoon episodes in the validation set (--protocol)"
    )
    selection_rule: str = parameter(
        REFERENCE_RULE,
        "how --protocol selects: reference (tiers against the "
        "--select-safer-than model) or sane (absolute thresholds: no collision, a TTC < 4 s "
        "share at most 0.5 %, mean headway within 50 % of the target, mean speed at least "
        "90 % of the reference's; cf_harness/validation.py)",
        choices=SELECTION_RULES,
    )
    residual_base: str = parameter(
        "none",
        "beyond the paper, with --residual-bound: the linear law the actor corrects: cfm "
        "(eq. 11 with the paper's gains, T the target), cfm_tuned (eq. 11 with the gains "
        "and T tuned on the validation set, policies/tuned/learnable/cfm_hT.json), none "
        "(no residual head)",
        choices=RESIDUAL_BASES,
    )
    env_worker: bool = parameter(
        False,
        "step the environment in a worker process while the learner updates, so one run "
        "uses two cores (each update then samples the buffer before the step beside it; "
        "cf_harness/training/env_worker.py)",
    )
    imitation: ImitationConfig = field(default_factory=ImitationConfig)  # warm start (off)
    selection_reference: str = parameter(
        "",
        "select (best_policy.pt) only evaluations with no collision and a TTC < 4 s "
        "share no worse than this classical model's on the same evaluation episode "
        "(default: the highest return, whatever)",
        flag="--select-safer-than",
        metavar="MODEL",
    )

    @property
    def comfort(self) -> ComfortShaping:
        return ComfortShaping(self.comfort_weight, self.jerk_penalty)

    @property
    def reward_form(self) -> RewardForm:
        return RewardForm(
            self.follower_reward,
            self.follower_weight,
            self.front_reward,
            self.jam_gap,
            self.missing_follower,
        )

    def to_dict(self) -> dict:
        out = asdict(self)
        out["learner"] = self.learner.to_dict()
        return out
