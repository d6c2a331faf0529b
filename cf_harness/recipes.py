"""The protocol's training recipes: one set of ``scripts/train.py`` options per recipe.

Every run of a recipe trains with the same options (``scripts/train_protocol.py``), and
every choice made for a recipe on the validation set (checkpoint selection, the tuned
classical baselines of ``scripts/tune.py``) reads the recipe's validation set, reward and
selection rule from the same options (``cf_harness.training.cli.recipe_config``).
"""

from __future__ import annotations

from policies.learning.agents import AgentKind

PAPER_RECIPE = "paper"
LEARNABLE_RECIPE = "learnable"
DROPOUT_RECIPE = "dropout"
RESIDUAL_RECIPE = "residual"
REFINED_RECIPE = "refined"

# the paper's recipe, the shipped seed checkpoints': TD3 from scratch on the paper's
# reward, eq. 16/17 with unit weights, CAPS smoothness terms on the actor, selection on the
# validation set against idm; the budget is EPISODES x 3600 environment steps
PAPER = (
    "--protocol",
    "--algo",
    "td3",
    "--episodes",
    "75",
    "--steps",
    "3600",
    "--train-every",
    "4",
    "--eval-every",
    "10",
    "--temporal-smoothness",
    "1",
    "--spatial-smoothness",
    "0.5",
    "--platoon-share",
    "0.3",
    "--free-road-gain",
    "0.8",
    "--select-safer-than",
    "idm",
    "--quiet",
)
# the task made learnable (docs/reference/learning.md, "The learnable task"): neighbour
# flags, per-vehicle termination, a one-sided follower term and a front term with a tail,
# smoothness weights against a unit-scale Q, TD3 target noise for the +-1 m/s^2 the
# policies use, the paper's 432k updates (one per environment step), a larger validation
# set and the absolute selection rule. Its seed checkpoints go to
# policies/checkpoints/seeds/learnable/ (evaluate.py --recipe learnable), never over the
# paper recipe's.
LEARNABLE = (
    "--protocol",
    "--algo",
    "td3",
    "--episodes",
    "120",
    "--steps",
    "3600",
    "--train-every",
    "1",
    "--eval-every",
    "10",
    "--temporal-smoothness",
    "0.02",
    "--spatial-smoothness",
    "0.01",
    "--normalise-q",
    "--target-noise",
    "0.1",
    "--target-noise-clip",
    "0.25",
    "--platoon-share",
    "0.3",
    "--free-road-gain",
    "0.8",
    "--neighbour-flags",
    "--follower-reward",
    "one_sided",
    "--front-reward",
    "tail",
    "--validation-road",
    "4",
    "--validation-platoons",
    "4",
    "--selection-rule",
    "sane",
    "--select-safer-than",
    "idm",
    "--quiet",
)
# the dropout recipe with a residual head (issue #24's residual agent, docs/reference/
# learning.md): the actor corrects the tuned cfm's command by at most 1 m/s^2, about what
# the learned policies use
RESIDUAL = LEARNABLE + ("--residual-base", "cfm_tuned", "--residual-bound", "1.0")
# the learnable recipe with what the audits of its seeds found (docs/reference/learning.md,
# "The refined recipe"): the efficiency terms peak at a 2 m gap at least (IDM's s0) and
# training platoons drive from 2 m/s, where its seeds collide on the ring (~4 m/s); a
# missing follower pays as one far behind, where it paid nothing (its seeds brake with no
# follower sensed). Its reward differs, so its baselines are tuned on their own
REFINED = LEARNABLE + (
    "--jam-gap",
    "2.0",
    "--platoon-speed-min",
    "2.0",
    "--missing-follower",
    "beyond",
)
# the learnable recipe with follower dropout (docs/reference/learning.md): a decentralized
# agent's vehicles each miss their follower in 30 % of the training episodes (unseen and
# unrewarded), so the policy learns to drive without one; for an agent whose task has no
# follower in it (cfm_dlrl, the centralized ones) the run is the learnable one
RECIPES = {
    PAPER_RECIPE: PAPER,
    LEARNABLE_RECIPE: LEARNABLE,
    DROPOUT_RECIPE: LEARNABLE,
    RESIDUAL_RECIPE: RESIDUAL,
    REFINED_RECIPE: REFINED,
}
# options of a recipe that only a decentralized agent takes
DECENTRALIZED_ONLY = {
    recipe: ("--per-vehicle-termination",)
    for recipe in (LEARNABLE_RECIPE, DROPOUT_RECIPE, RESIDUAL_RECIPE, REFINED_RECIPE)
}
# options of a recipe that only a decentralized agent with a follower in its task (its
# inputs or its reward, AgentKind.follower_in_task) takes
FOLLOWER_ONLY = {
    recipe: ("--follower-dropout", "0.3") for recipe in (DROPOUT_RECIPE, RESIDUAL_RECIPE)
}
# the recipe whose validation-set choices (the tuned classical baselines) another one reads:
# they share validation set, reward and selection rule, and differ in training only
VALIDATION_RECIPE = {DROPOUT_RECIPE: LEARNABLE_RECIPE, RESIDUAL_RECIPE: LEARNABLE_RECIPE}


# the test suites (cf_harness.protocol.TEST_SUITES) of a recipe's tables (make recipes):
# the learnable and refined recipes, trained at both protocol headways, on every suite
# their goals name (docs/QUALITY.md); the others at 1.26 s, where their training seeds are
GOAL_SUITES = ("closed_loop", "perturbation", "ring_waves", "closed_loop_080", "perturbation_080")
RECIPE_SUITES = {
    LEARNABLE_RECIPE: GOAL_SUITES,
    REFINED_RECIPE: GOAL_SUITES,
    DROPOUT_RECIPE: ("closed_loop", "perturbation"),
    RESIDUAL_RECIPE: ("closed_loop", "perturbation"),
}


def recipe_suites(recipe: str) -> str:
    """``recipe``'s test suites, comma-separated as ``scripts/evaluate.py --suite`` takes
    them (KeyError: the paper recipe's are ``make reproduce``'s, every suite)."""
    return ",".join(RECIPE_SUITES[recipe])


def recipe_options(recipe: str, agent: AgentKind) -> tuple[str, ...]:
    """The train.py options of ``recipe`` for ``agent``."""
    if recipe not in RECIPES:
        raise ValueError(f"unknown recipe '{recipe}' (known: {', '.join(sorted(RECIPES))})")
    if agent.centralized:
        return RECIPES[recipe]
    options = RECIPES[recipe] + DECENTRALIZED_ONLY.get(recipe, ())
    if agent.follower_in_task:
        options += FOLLOWER_ONLY.get(recipe, ())
    return options


def run_recipe(recipe: str, agent: AgentKind) -> str:
    """The recipe whose runs of ``agent`` are ``recipe``'s: the first recipe with the very
    same options for it (``cfm_dlrl`` under ``dropout`` is the ``learnable`` run), so one
    run is never trained, stored or labelled twice."""
    options = recipe_options(recipe, agent)
    return next(name for name in RECIPES if recipe_options(name, agent) == options)


def validation_recipe(recipe: str) -> str:
    """The recipe whose tuned classical baselines ``recipe``'s tables compare against."""
    return VALIDATION_RECIPE.get(recipe, recipe)
