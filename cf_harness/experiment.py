"""One experiment in-process: a scenario, a controller per vehicle, the metrics summary.

This is the ``--direct`` path of ``scripts/run.py``; the ROS graph computes the same summary
from the same pure parts (World, models, EpisodeMetrics).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from cf_core.control_settings import ControlSettings
from cf_core.parameters import ParameterError, as_dict
from cf_harness.run_options import vehicle_assignment
from cf_harness.settings import RunSettings, run_settings, shield_assumption_warning
from policies.episode_metrics import EpisodeMetrics
from policies.figures import (
    COLLISIONS,
    HEAD_TO_TAIL,
    HEADWAY,
    JERK,
    SAFETY,
    SPEED,
    TTC_MEDIAN,
    TTC_MIN,
    TTC_P5,
    UNSAFE_TTC,
    WORST_PAIRWISE,
)
from policies.observation import Observation
from policies.registry import Controller, compute_commands, make_controller, model_parameter
from policies.safety import shield, shield_parameters
from policies.trajectory import Trajectory, vehicles_of_interest
from sumo_bridge.runtime import RuntimeSettings
from sumo_bridge.scenarios import build_scenario
from sumo_bridge.scenarios.common import BuiltScenario, ScenarioParameters

# 2: the effective parameters are grouped scenario / control / runtime / controllers
SUMMARY_SCHEMA_VERSION = 2


@dataclass(frozen=True)
class Experiment:
    """A fully validated experiment: the run's settings and one controller per vehicle."""

    scenario_name: str
    scenario: ScenarioParameters
    control: ControlSettings
    runtime: RuntimeSettings
    controllers: dict[str, Controller]
    controller_label: str

    @property
    def settings(self) -> RunSettings:
        """The run's settings without the controllers."""
        return RunSettings(self.scenario_name, self.scenario, self.control, self.runtime)

    def build(self) -> BuiltScenario:
        """The scenario's SUMO files (generated once, then from the cache)."""
        return build_scenario(self.scenario_name, self.scenario, self.control)


def split_values(values: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Separate the run's settings (``name``) from model parameters (``model.name``), the
    latter in their declared types (``policies.registry.model_parameter``)."""
    scenario_values: dict[str, Any] = {}
    model_values: dict[str, dict[str, Any]] = {}
    for key, value in values.items():
        if "." in key:
            model, name = key.split(".", 1)
            model_values.setdefault(model, {})[name] = model_parameter(model, name, value)
        else:
            scenario_values[key] = value
    return scenario_values, model_values


def mapping_label(assignment: Mapping[str, str]) -> str:
    """The label of a per-vehicle assignment: ``av_0=bcm,av_1=idm``."""
    return ",".join(f"{v}={m}" for v, m in assignment.items())


def make_experiment(
    scenario_name: str, controller: str | Mapping[str, str], values: Mapping[str, Any]
) -> Experiment:
    """Validate everything up front; ParameterError (one line) on any problem."""
    scenario_values, model_values = split_values(values)
    settings = run_settings(scenario_name, scenario_values)
    scenario, control = settings.scenario, settings.control
    ids = [f"av_{i}" for i in range(scenario.num_controlled)]
    if isinstance(controller, str):
        assignment = {v: controller for v in ids}
        label = controller
    else:
        assignment = vehicle_assignment(controller, ids, scenario_name)
        label = mapping_label(assignment)
    for model in model_values:
        if model not in assignment.values():
            raise ParameterError(f"parameters given for model '{model}' which drives no vehicle")
    built = {}
    for model in sorted(set(assignment.values())):
        built[model] = make_controller(
            model, model_values.get(model), target_headway=control.target_headway
        )
    return Experiment(
        scenario_name,
        scenario,
        control,
        settings.runtime,
        {v: built[m] for v, m in assignment.items()},
        label,
    )


def effective_parameters(experiment: Experiment) -> dict[str, Any]:
    """Every effective setting and controller parameter, for the summary."""
    controllers = {}
    for controller in experiment.controllers.values():
        if controller.parameters is not None:
            controllers[controller.name] = as_dict(controller.parameters)
    return {
        "scenario": as_dict(experiment.scenario),
        "control": as_dict(experiment.control),
        "runtime": as_dict(experiment.runtime),
        "controllers": controllers,
    }


def new_trajectory(built: BuiltScenario) -> Trajectory:
    """An empty trace of the scenario's leader (if scripted) and controllable vehicles."""
    return Trajectory(vehicles_of_interest(built.controllable_ids, built.leader_id), built.dt)


def new_metrics(built: BuiltScenario) -> EpisodeMetrics:
    """The metrics accumulator for a built scenario."""
    return EpisodeMetrics(built.dt, built.controllable_ids, built.platoon_order, built.warmup_steps)


def run_direct(
    experiment: Experiment,
    on_step: Callable[[int], object] | None = None,
    trajectory: Trajectory | None = None,
) -> dict[str, Any]:
    """Run the experiment in-process over libsumo and return its summary.

    ``trajectory`` (see ``new_trajectory``) is filled step by step when given.
    """
    from sumo_bridge.world import World

    built = experiment.build()
    caution = shield_assumption_warning(built, experiment.control)
    if caution is not None:
        warnings.warn(caution, stacklevel=2)
    world = World(built, experiment.runtime)
    metrics = new_metrics(built)
    names = {v: c.name for v, c in experiment.controllers.items()}
    sumo_driven = [v for v, c in experiment.controllers.items() if c.drives_itself]
    dt = built.dt
    interventions = 0
    started = time.perf_counter()
    try:
        states = world.reset()
        while not world.done:
            commands = compute_commands(experiment.controllers, states, dt)
            shielded = (
                shield_commands(commands, states, experiment.scenario, experiment.control)
                if experiment.control.safety_shield
                else set()
            )
            interventions += len(shielded)
            step = world.step_index
            outcome = world.step(commands, sumo_driven, shielded)
            metrics.add_step(step, states, outcome.applied)
            if trajectory is not None:
                trajectory.add(
                    step,
                    states,
                    outcome.applied,
                    {v: ("sumo" if v in outcome.fallback else n) for v, n in names.items()},
                )
            states = world.states()
            if on_step is not None:
                on_step(step)
        wall = time.perf_counter() - started
        counters = world.counters
    finally:
        world.close()
    return build_summary(
        experiment,
        "direct",
        wall,
        counters.fallback_steps,
        counters.clipped_commands,
        counters.rejected_commands,
        counters.collisions,
        metrics,
        interventions,
    )


def shield_commands(
    commands: dict[str, float],
    states: Mapping[str, Any],
    scenario: ScenarioParameters,
    control: ControlSettings,
) -> set[str]:
    """Filter ``commands`` in place through the shield; return the vehicles it overrode."""
    p = shield_parameters(control, scenario.accel_min)
    overridden = set()
    for vehicle_id, accel in commands.items():
        obs = Observation.from_state(states[vehicle_id], scenario.dt)
        safe, active = shield(obs, accel, p)
        if active:
            commands[vehicle_id] = safe
            overridden.add(vehicle_id)
    return overridden


def build_summary(
    experiment: Experiment,
    mode: str,
    wall_s: float,
    fallback_steps: int,
    clipped: int,
    rejected: int,
    collisions: int,
    metrics: EpisodeMetrics,
    shield_interventions: int = 0,
) -> dict[str, Any]:
    """The summary record shared by the direct and the ROS path."""
    scenario = experiment.scenario
    summary: dict[str, Any] = {
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "scenario": experiment.scenario_name,
        "controller": experiment.controller_label,
        "mode": mode,
        "steps": scenario.steps,
        "dt": scenario.dt,
        "seed": scenario.seed,
        "params": effective_parameters(experiment),
        "wall_s": wall_s,
        "steps_per_s": scenario.steps / wall_s if wall_s > 0 else None,
        "collisions": collisions,
        "fallback_steps": fallback_steps,
        "clipped_commands": clipped,
        "rejected_commands": rejected,
        "shield_interventions": shield_interventions,
    }
    summary.update(metrics.summary())
    return summary


# the per-vehicle table's figures (policies.figures)
TABLE_FIGURES = (HEADWAY, JERK, TTC_MIN, TTC_P5, TTC_MEDIAN, UNSAFE_TTC, SAFETY, SPEED)


def _cell(value: Any) -> str:
    return "-" if value is None else f"{value:.3f}"


def format_table(summary: Mapping[str, Any]) -> str:
    """A readable table of one summary: every controlled vehicle and the pooled figures."""
    names = [f.short for f in TABLE_FIGURES]
    rows = [(vehicle, figures) for vehicle, figures in summary["vehicles"].items()]
    rows.append(("all controlled", summary["controlled"]))
    width = max(len(r[0]) for r in rows)
    lines = [
        f"{summary['scenario']} | controller {summary['controller']} | mode "
        f"{summary['mode']} | {summary['steps']} steps x {summary['dt']} s | seed "
        f"{summary['seed']}",
        f"{'vehicle':<{width}}  " + "  ".join(f"{n:>11}" for n in names),
    ]
    for vehicle, values in rows:
        lines.append(
            f"{vehicle:<{width}}  "
            + "  ".join(f"{_cell(values[f.key]):>11}" for f in TABLE_FIGURES)
        )
    lines.append(
        f"{COLLISIONS.label} {summary[COLLISIONS.key]}  fallback steps "
        f"{summary['fallback_steps']}  clipped {summary['clipped_commands']}  "
        f"rejected {summary['rejected_commands']}  wall {summary['wall_s']:.2f} s  "
        f"({_cell(summary['steps_per_s'])} steps/s)"
        + (
            f"  shield interventions {summary['shield_interventions']}"
            if summary.get("shield_interventions")
            else ""
        )
    )
    dropped = summary.get("malformed_messages") or {}
    if any(dropped.values()) or summary.get("model_errors"):
        lines.append(
            "malformed messages dropped: "
            + ", ".join(f"{role} {count}" for role, count in dropped.items())
            + f"  model errors {summary.get('model_errors', 0)}"
        )
    tail = HEAD_TO_TAIL.value(summary)
    if tail is not None:
        lines.append(
            f"string stability: {HEAD_TO_TAIL.label} {HEAD_TO_TAIL.cell(tail)}, "
            f"{WORST_PAIRWISE.label} {WORST_PAIRWISE.cell(WORST_PAIRWISE.value(summary))} "
            "(<1 is stable)"
        )
    return "\n".join(lines)
