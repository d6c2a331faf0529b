"""The learners' hyper-parameters (``LearnerConfig``), apart from the learners themselves.

Plain data without torch, so that what only configures or describes a run (the env
worker's module, code that reads a run's options) does not pay torch's import.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from cf_core.parameters import parameter


@dataclass(frozen=True)
class LearnerConfig:
    """Hyper-parameters shared by both learners (defaults: the authors' DDPG, see docs).

    A field declared with ``parameter`` is an option of scripts/train.py."""

    hidden: tuple[int, ...] = parameter((128, 128), "hidden layer widths")
    actor_lr: float = parameter(1e-4, "actor learning rate (lower it to fine-tune gently)")
    critic_lr: float = 1e-3
    critic_weight_decay: float = 1e-2
    gamma: float = 0.99
    tau: float = 0.005
    max_action: float = 3.0
    policy_noise: float = parameter(
        0.2,
        "TD3's target smoothing noise, fraction of the "
        "action bound (0.2: 0.6 m/s^2, TD3's published value for its action range)",
        flag="--target-noise",
    )  # fraction of max_action
    noise_clip: float = parameter(
        0.5, "its clip, fraction of the action bound", flag="--target-noise-clip"
    )
    policy_delay: int = 2  # TD3: critic updates per actor update
    temporal_smoothness: float = parameter(
        0.0,
        "CAPS weight of the action change between consecutive states in the actor "
        "loss (0: off, the paper's learner)",
    )  # CAPS λ_T: |π(s) − π(s')|
    spatial_smoothness: float = parameter(
        0.0, "CAPS weight of the action change under a small state perturbation (0: off)"
    )  # CAPS λ_S: |π(s) − π(s + ε)|
    smoothness_sigma: float = 0.05  # CAPS σ (ε ~ N(0, σ)), in normalised observation units
    normalise_q: bool = parameter(
        False,
        "beyond the paper: divide the actor's Q term by the batch's mean |Q| (not "
        "differentiated, TD3+BC's normalisation), so the smoothness and imitation weights "
        "act against a unit-scale value whatever the reward's scale",
    )
    jacobian_smoothness: float = parameter(
        0.0,
        "weight of the squared gradient of the action with respect to the "
        "normalised state (the policy's feedback gains; 0: off)",
    )  # λ_J: ‖∂π/∂s‖²
    free_road_gain: float = parameter(
        0.0,
        "beyond the paper: a vehicle that senses no leader is commanded the classical "
        "models' free-road law K (v_t - v) instead of the actor's output (0: the actor "
        "always drives)",
        metavar="K",
    )
    max_jerk: float = parameter(
        0.0,
        "beyond the paper: the actor outputs a jerk bounded by J m/s^3, integrated from "
        "the previous acceleration in its observation (0: it outputs the acceleration, "
        "the paper's)",
        metavar="J",
    )
    residual_bound: float = parameter(
        0.0,
        "beyond the paper: the actor outputs a correction of at most R m/s^2 added to "
        "the linear law of --residual-base (policies/inference/action_head.py; 0: off)",
        metavar="R",
    )
    # the residual head's linear law (k_d, k_v) and its own T (0: the target headway), set
    # from --residual-base (a tuned cfm's T is tuned too), not options
    residual_gains: tuple[float, float] = (0.0, 0.0)
    residual_time_headway: float = 0.0
    imitation_weight: float = parameter(
        0.0,
        "with --imitate: keep the actor near the demonstrator during RL (TD3+BC's term, "
        "W = 1/alpha; 0.4 is its published alpha 2.5; 0: clone, then plain RL)",
        metavar="W",
    )

    def to_dict(self) -> dict[str, Any]:
        return {
            **asdict(self),
            "hidden": list(self.hidden),
            "residual_gains": list(self.residual_gains),
        }
