#!/usr/bin/env python3
"""What the safety shield costs and what it buys: every model with and without it.

  scripts/shield_cost.py [--steps 3600] [--doc docs/RELIABILITY.md]

In-process, seed 0, for idm, gipps, bcm, cfm and every learned model with a shipped
checkpoint for the headway, with ``safety_shield`` off and on (its defaults: the ego brakes
at emergency_decel 6 m/s^2, any leader is assumed to brake at up to leader_max_decel 9 m/s^2):
- the cost in normal driving, on the suites of ``scripts/evaluate.py``: ring_ramps at 1.26 s
  and the bang-bang platoon at 1.26 s and 0.8 s (mean headway and speed, interventions);
- what it buys: the platoon leader braking at 9 m/s^2 (the simulated vehicles' physical
  limit) from 30 m/s after 20 s, three followers, 350 steps (collisions), also with the
  shield assuming the leader brakes no harder than the ego's 6 m/s^2 (its old assumption).
With ``--doc`` the tables replace the ``shield`` generated block of that document.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S, PROTOCOL_HEADWAYS_S
from cf_harness.config_cli import parse_options
from cf_harness.experiment import make_experiment, run_direct
from cf_harness.reporting.documents import replace_generated
from policies.figures import COLLISIONS, HEADWAY, SPEED
from policies.models.rl import shipped_models
from policies.registry import CLASSICAL_MODELS

NORMAL: tuple[tuple[str, str, float, dict[str, Any]], ...]
NORMAL = (
    ("ring_ramps closed loop", "ring_ramps", HUMAN_TIME_HEADWAY_S, {}),
    *(
        ("bang-bang platoon", "platoon", headway, {"leader_profile": "bangbang"})
        for headway in PROTOCOL_HEADWAYS_S
    ),
)
HARD_BRAKING = {
    "steps": 350,
    "num_controlled": 3,
    "initial_speed": 30.0,
    "leader_profile": "brake",
    "leader_brake_time": 20.0,
    "leader_brake_decel": 9.0,
}


def pair(scenario: str, model: str, values: dict) -> tuple[dict, dict]:
    """The summaries without and with the shield."""
    off = run_direct(make_experiment(scenario, model, values))
    on = run_direct(make_experiment(scenario, model, {**values, "safety_shield": True}))
    return off, on


def cost_table(steps: int) -> list[str]:
    lines = [
        f"| case | target s | model | {HEADWAY.label} off → on | {SPEED.label} off → on | "
        f"interventions (share of commands) | {COLLISIONS.label} off → on |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, scenario, headway, extra in NORMAL:
        for model in (*CLASSICAL_MODELS, *shipped_models(headway)):
            off, on = pair(scenario, model, {"steps": steps, "target_headway": headway, **extra})
            a, b = off["controlled"], on["controlled"]
            commands = sum(f["samples"] for v, f in on["vehicles"].items()) or 1
            lines.append(
                f"| {label} | {headway} | {model} | {HEADWAY.cell(a[HEADWAY.key])} → "
                f"{HEADWAY.cell(b[HEADWAY.key])} | {SPEED.cell(a[SPEED.key])} → "
                f"{SPEED.cell(b[SPEED.key])} "
                f"| {on['shield_interventions']} ({on['shield_interventions'] / commands:.3f}) "
                f"| {off[COLLISIONS.key]} → {on[COLLISIONS.key]} |"
            )
    return lines


def braking_table() -> list[str]:
    lines = [
        f"| target s | model | {COLLISIONS.label} off | {COLLISIONS.label} on | interventions | "
        f"{HEADWAY.label} on | {COLLISIONS.label} on, leader assumed at 6 m/s² |",
        "|---|---|---|---|---|---|---|",
    ]
    for headway in PROTOCOL_HEADWAYS_S:
        for model in (*CLASSICAL_MODELS, *shipped_models(headway)):
            values = {**HARD_BRAKING, "target_headway": headway}
            off, on = pair("platoon", model, values)
            optimistic = run_direct(
                make_experiment(
                    "platoon", model, {**values, "safety_shield": True, "leader_max_decel": 6.0}
                )
            )
            lines.append(
                f"| {headway} | {model} | {off[COLLISIONS.key]} | {on[COLLISIONS.key]} | "
                f"{on['shield_interventions']} | "
                f"{HEADWAY.cell(on['controlled'][HEADWAY.key])} | "
                f"{optimistic[COLLISIONS.key]} |"
            )
    return lines


@dataclass(frozen=True)
class ShieldOptions:
    """The command line."""

    steps: int = parameter(3600, "steps of the normal cases", minimum=1)
    doc: str | None = parameter(None, "document whose 'shield' block to replace")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(ShieldOptions, argv, "shield_cost.py", __doc__)
    warnings.simplefilter("ignore", UserWarning)  # headway notes of named checkpoints
    command = f"scripts/shield_cost.py --steps {args.steps}" + (
        f" --doc {args.doc}" if args.doc else ""
    )
    text = "\n".join(
        [
            f"Produced by `{command}` (in-process, seed 0).",
            "",
            "**Cost in normal driving** (pooled over the controlled vehicles; an intervention is "
            "one command the shield replaced):",
            "",
            *cost_table(args.steps),
            "",
            "**What it buys**: the platoon leader brakes at 9 m/s² (the simulated vehicles' "
            "physical limit) from 30 m/s after 20 s; three followers, 350 steps:",
            "",
            *braking_table(),
        ]
    )
    print(text)
    if args.doc:
        replace_generated(Path(args.doc), text, "Reliability", name="shield")
    return 0


if __name__ == "__main__":
    sys.exit(main())
