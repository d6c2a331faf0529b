"""Tuning a classical model on the validation set, as an Optuna study, by selection's rule.

A trial is one set of the model's parameters (drawn from ``SEARCH_SPACES``; a model's own
time headway ``T`` is among them: it sets the bumper-to-bumper gap ``v T``, while the target
is front to front, eq. 5, so ``T`` = target holds one vehicle length too much). It drives
the recipe's validation cases (never a test suite) and is scored exactly as a learned
checkpoint of that recipe is selected (``cf_harness.validation.selection_key`` with the
recipe's rule, reward and reference model, read from the recipe's configuration of
``bcm_dlrl``, the method the baselines face): its value is the tier, then the score
(``selection_value``), so the study's best trial is the one the rule picks. A trial that
collides cannot be picked once a collision-free trial exists; it is pruned at the case it
collides on (an exact pruning: the result is the one a full evaluation of every trial
gives). The paper's parameters are the study's first trial, so the tuned model is never
worse on validation than the paper-default one.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna

from cf_harness.protocol import Case, TrainingDistribution
from cf_harness.training.cli import recipe_config
from cf_harness.training.evaluation import training_reward
from cf_harness.validation import (
    FIGURES,
    RewardSettings,
    classical_actor,
    selection_key,
    validation_score,
)
from policies.learning.agents import AGENTS
from policies.registry import make_controller

TUNED_MODELS = ("idm", "gipps", "bcm", "cfm")
# whose validation rule a baseline is tuned by: the bilateral policy it is compared with
RULE_AGENT = "bcm_dlrl"
# a tier is worth more than any score (scores are mean rewards per step, |score| < 200)
TIER_SPAN = 1000.0


@dataclass(frozen=True)
class Range:
    """A parameter's search interval (``log``: sampled on a log scale)."""

    low: float
    high: float
    log: bool = False


# a model's own time headway T (s): its bumper-to-bumper gap is v T (idm: s0 + v T), the
# target front to front (gap + L) / v, so the T that holds the target is below it
TIME_HEADWAY = Range(0.3, 2.5)
# plausible human-driver ranges around the paper's values (docs/reference/tuning.md)
SEARCH_SPACES: dict[str, dict[str, Range]] = {
    "idm": {
        "max_accel": Range(0.3, 3.0, log=True),
        "comfortable_decel": Range(0.5, 4.0),
        "min_gap": Range(0.5, 5.0),
        "delta": Range(1.0, 8.0),
        "time_headway": TIME_HEADWAY,
    },
    "gipps": {
        "max_accel": Range(0.3, 3.0, log=True),
        "decel": Range(1.0, 6.0),
        "leader_decel": Range(1.0, 6.0),
        "reaction_time": Range(0.3, 2.0),
        "min_gap": Range(0.5, 5.0),
    },
    "bcm": {"gap_gain": Range(0.01, 1.0, log=True), "speed_gain": Range(0.05, 2.0, log=True)},
    "cfm": {
        "gap_gain": Range(0.01, 1.0, log=True),
        "speed_gain": Range(0.05, 2.0, log=True),
        "time_headway": TIME_HEADWAY,
    },
}
# the grid sampler's points (cfm's and bcm's: the 5 x 5 grid the CFM was first tuned on); a
# parameter a grid has no points for stays the paper's (the paper recipe's cfm: T = target)
LINEAR_GRID: dict[str, tuple[float, ...]] = {
    "gap_gain": (0.05, 0.1, 0.2, 0.3, 0.5),
    "speed_gain": (0.2, 0.4, 0.6, 0.8, 1.2),
}
GRIDS: dict[str, dict[str, tuple[float, ...]]] = {
    "idm": {
        "max_accel": (0.5, 1.0, 3.0),
        "comfortable_decel": (1.0, 2.0, 3.0),
        "min_gap": (1.0, 2.0, 4.0),
        "delta": (2.0, 4.0, 6.0),
    },
    "gipps": {
        "max_accel": (0.5, 1.0, 3.0),
        "decel": (2.0, 3.0, 4.0),
        "leader_decel": (2.0, 3.0, 4.0),
        "reaction_time": (0.5, 1.0, 1.5),
        "min_gap": (2.0,),
    },
    "bcm": LINEAR_GRID,
    "cfm": LINEAR_GRID,
}


def grid_size(model: str) -> int:
    """How many points the model's grid has."""
    return int(np.prod([len(values) for values in GRIDS[model].values()]))


def search_space(model: str, grid: bool = False) -> dict[str, Range]:
    """The parameters a study of ``model`` searches (``grid``: only those the grid has)."""
    return {n: r for n, r in SEARCH_SPACES[model].items() if not grid or n in GRIDS[model]}


def paper_parameters(model: str, headway: float, grid: bool = False) -> dict[str, float]:
    """The paper's values of the searched parameters at target ``headway``: the model as
    ``make_controller`` binds it (the declared defaults, ``T`` = the target)."""
    parameters = make_controller(model, target_headway=headway).parameters
    return {name: float(getattr(parameters, name)) for name in search_space(model, grid)}


def selection_value(tier: int, score: float) -> float:
    """The study's objective: the tier first, then the score (as ``selection_key`` orders)."""
    if not abs(score) < TIER_SPAN / 2:
        raise ValueError(f"a validation score of {score} is out of the tiers' span")
    return tier * TIER_SPAN + score


@dataclass
class TuningTask:
    """What a study tunes and how: the model, its target headway, the recipe's validation
    cases, reward and rule, and the reference model's result on the same cases."""

    model: str
    target_headway: float
    recipe: str
    cases: Sequence[Case]
    reward: RewardSettings
    rule: str
    reference_model: str
    reference: dict[str, Any]
    space: dict[str, Range]

    @property
    def study_name(self) -> str:
        return study_name(self.recipe, self.model, self.target_headway)


def study_name(recipe: str, model: str, headway: float) -> str:
    """One study per recipe, model and target headway."""
    return f"{recipe}-{model}-h{headway:.2f}"


def tuning_task(
    model: str,
    headway: float,
    recipe: str,
    cases: int | None = None,
    steps: int | None = None,
    grid: bool = False,
) -> TuningTask:
    """The task of tuning ``model`` at ``headway`` by ``recipe``'s selection rule
    (``cases``/``steps``: only the first cases, shorter; for a quick look or a test;
    ``grid``: searching only the grid's parameters)."""
    if model not in TUNED_MODELS:
        raise ValueError(f"cannot tune '{model}' (tunable: {', '.join(TUNED_MODELS)})")
    config = recipe_config(recipe, RULE_AGENT, headway)
    distribution = TrainingDistribution(headway)
    chosen = distribution.validation_cases(
        config.validation_road, config.validation_platoons, steps=steps or config.validation_steps
    )
    if cases is not None:
        chosen = chosen[:cases]
    reward = training_reward(AGENTS[RULE_AGENT], config)
    reference_model = config.selection_reference or "idm"
    reference = validation_score(chosen, classical_actor(reference_model), reward)
    return TuningTask(
        model,
        headway,
        recipe,
        chosen,
        reward,
        config.selection_rule,
        reference_model,
        reference,
        search_space(model, grid),
    )


def suggest(trial: optuna.Trial, space: dict[str, Range]) -> dict[str, float]:
    """The trial's parameters from the study's search space."""
    return {name: trial.suggest_float(name, r.low, r.high, log=r.log) for name, r in space.items()}


def collision_free_exists(study: optuna.Study) -> bool:
    """Whether a finished trial of the study reached tier 1 or 2."""
    return any(
        t.user_attrs.get("tier", 0) >= 1
        for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    )


def objective(task: TuningTask) -> Callable[[optuna.Trial], float]:
    """The study's objective: the trial's selection value on the validation cases."""

    def evaluate(trial: optuna.Trial) -> float:
        values = suggest(trial, task.space)

        def after_case(index: int, parts: list[dict[str, Any]]) -> None:
            collisions = sum(p["collisions"] for p in parts)
            trial.report(float(np.mean([p["score"] for p in parts])), index)
            if collisions and collision_free_exists(trial.study):
                trial.set_user_attr("tier", 0)
                trial.set_user_attr("collisions", collisions)
                raise optuna.TrialPruned(f"collided on case {index}")

        result = validation_score(
            task.cases, classical_actor(task.model, values), task.reward, after_case
        )
        tier, score = selection_key(result, task.reference, task.rule, task.target_headway)
        trial.set_user_attr("tier", tier)
        for name in ("score", "collisions", *FIGURES):
            trial.set_user_attr(name, result[name])
        return selection_value(tier, score)

    return evaluate


def best_trial(study: optuna.Study) -> optuna.trial.FrozenTrial:
    """The complete trial the rule picks: the highest (tier, score)."""
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if not complete:
        raise ValueError(f"study '{study.study_name}' has no complete trial")
    return max(complete, key=lambda t: (t.user_attrs["tier"], t.user_attrs["score"]))


def open_study(
    name: str, storage: optuna.storages.BaseStorage, sampler: optuna.samplers.BaseSampler
) -> tuple[optuna.Study, bool]:
    """The study ``name`` (made if new) and whether this call made it: the database's
    unique study name makes exactly one of the workers that start at once its creator."""
    try:
        return optuna.create_study(
            study_name=name, storage=storage, sampler=sampler, direction="maximize"
        ), True
    except optuna.exceptions.DuplicatedStudyError:
        return optuna.load_study(study_name=name, storage=storage, sampler=sampler), False


def other_space(study: optuna.Study, space: dict[str, Range]) -> str | None:
    """Why ``study`` cannot go on over ``space`` (its trials searched other parameters, e.g.
    a study made before T was searched), or None."""
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    # a running trial of another worker may not have drawn every parameter yet
    for trial in study.get_trials(deepcopy=False, states=finished):
        if trial.params and set(trial.params) != set(space):
            return (
                f"study '{study.study_name}' searched {', '.join(sorted(trial.params))}, "
                f"not {', '.join(sorted(space))}: give another --storage"
            )
    return None


def run_budget(
    study: optuna.Study,
    evaluate: Callable[[optuna.Trial], float],
    budget: int,
    report: Callable[[optuna.trial.FrozenTrial], None] | None = None,
) -> None:
    """Run trials until the study holds ``budget`` finished or running ones, whichever
    worker ran them (workers that start at the same instant may add one more each)."""
    callbacks = [lambda _study, trial: report(trial)] if report else []
    states = (
        optuna.trial.TrialState.COMPLETE,
        optuna.trial.TrialState.PRUNED,
        optuna.trial.TrialState.RUNNING,
    )
    with warnings.catch_warnings():  # "experimental" in Optuna 5
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)  # a dead worker's trial: failed, retried
    while len(study.get_trials(deepcopy=False, states=states)) < budget:
        study.optimize(evaluate, n_trials=1, catch=(), callbacks=callbacks)
        if study._stop_flag:  # a grid sampler with every point tried
            return


def rule_text(task: TuningTask) -> str:
    """The selection rule a study scored its trials by, in words."""
    if task.rule == "sane":
        from cf_harness.validation import (
            SANE_HEADWAY_TOLERANCE,
            SANE_SPEED_SHARE,
            SANE_UNSAFE_TTC_SHARE,
        )

        eligible = (
            f"no collision, a TTC < 4 s share at most {SANE_UNSAFE_TTC_SHARE:g}, a "
            f"mean headway within {SANE_HEADWAY_TOLERANCE:.0%} of the target and a "
            f"mean speed at least {SANE_SPEED_SHARE:.0%} of {task.reference_model}'s"
        )
    else:
        eligible = f"no collision and a TTC < 4 s share no larger than {task.reference_model}'s"
    return (
        f"highest validation score (mean reward per vehicle and step in {RULE_AGENT}'s "
        f"reward of the {task.recipe} recipe) among the trials with {eligible} on the "
        "same validation cases (tier 2); if none, among the collision-free ones (tier 1)"
    )


def record(
    study: optuna.Study, task: TuningTask, sampler: str, budget: int, command: str
) -> dict[str, Any]:
    """What scripts/tune.py writes: the chosen parameters, how, and every trial."""
    best = best_trial(study)
    trials = [
        {"number": t.number, "state": t.state.name, "params": t.params, **t.user_attrs}
        for t in study.get_trials(deepcopy=False)
    ]
    reference = {name: task.reference[name] for name in ("score", "collisions", *FIGURES)}
    return {
        "model": task.model,
        "target_headway": task.target_headway,
        "recipe": task.recipe,
        "study": study.study_name,
        "command": command,
        "sampler": sampler,
        "budget": budget,
        "parameters": dict(best.params),
        "paper_parameters": paper_parameters(
            task.model, task.target_headway, grid=sampler == "grid"
        ),
        "rule": rule_text(task),
        "selection_rule": task.rule,
        "reference": {"model": task.reference_model, **reference},
        "validation_cases": [{"scenario": c.scenario, "values": c.values} for c in task.cases],
        "chosen": {"number": best.number, **best.user_attrs},
        "trials": trials,
    }
