#!/usr/bin/env python3
"""Choose the demonstrator of ``train.py --imitate cfm``: scan the linear CFM's gains.

  scripts/demonstrator_scan.py --target-headway 1.26 [--out docs/demonstrator_h1.26.md]
      [--gap-gains 0.05,0.1 --speed-gains 0.2,0.4 --guard 10:6 --guard 0:0]

For each (gap gain k_d, speed gain k_v, TTC guard tau:k_g) of a grid, the CFM (eq. 11,
desired gap v T with T the target headway; the guard of policies/models/linear.py, 0:0 is
off) drives the training scenario ``ring_ramps`` and the platoon behind the
fixed sine leader of checkpoint selection (period 12 s, amplitude 3 m/s, from 10 s), seed 0.
The rule, fixed before any test figure is looked at: among the gains with no collision and
a TTC < 4 s share no worse than idm's on ring_ramps, the smoothest (mean of the two
scenarios' mean |jerk|). The bang-bang test platoon is never driven here.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from cf_harness.config_cli import parse_options
from cf_harness.experiment import make_experiment, run_direct
from policies.figures import COLLISIONS, HEADWAY, JERK, UNSAFE_TTC

GAP_GAINS = "0.05,0.08,0.1,0.15,0.2"
SPEED_GAINS = "0.3,0.4,0.5,0.6,0.8"
SINE = {
    "leader_profile": "sine",
    "leader_period": 12.0,
    "leader_amplitude": 3.0,
    "leader_start_time": 10.0,
}


def figures(scenario: str, model: str, values: dict) -> dict:
    summary = run_direct(make_experiment(scenario, model, values))
    controlled = summary["controlled"]
    return {
        "collisions": summary[COLLISIONS.key],
        "jerk": controlled[JERK.key],
        "unsafe": controlled[UNSAFE_TTC.key],
        "headway": controlled[HEADWAY.key],
    }


def number_list(text: str) -> list[float]:
    """'0.05,0.1' -> [0.05, 0.1], for argparse."""
    try:
        values = [float(item) for item in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got '{text}'"
        ) from None
    if any(value < 0.0 for value in values):
        raise argparse.ArgumentTypeError(f"gains must be >= 0, got '{text}'")
    return values


def guard_setting(text: str) -> tuple[float, float]:
    """'10:6' -> (tau 10 s, k_g 6 1/s), for argparse."""
    try:
        tau, gain = (float(item) for item in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected TAU:GAIN such as 10:6, got '{text}'") from None
    if tau < 0.0 or gain < 0.0:
        raise argparse.ArgumentTypeError(f"TAU and GAIN must be >= 0, got '{text}'")
    return tau, gain


@dataclass(frozen=True)
class ScanOptions:
    """The command line."""

    target_headway: float = parameter(HUMAN_TIME_HEADWAY_S, "the target time headway (s)")
    steps: int = parameter(3600, "steps of each episode", minimum=1)
    gap_gains: list[float] = parameter([], f"k_d values (default {GAP_GAINS})")
    speed_gains: list[float] = parameter([], f"k_v values (default {SPEED_GAINS})")
    guard: list[tuple[float, float]] | None = parameter(
        None, "a TTC guard setting; repeat for several (default 0:0, off)", metavar="TAU:GAIN"
    )
    out: str | None = parameter(None, "also write the Markdown here")


def main(argv: list[str] | None = None) -> int:
    overrides = {
        "gap_gains": {"type": number_list, "action": "store", "default": GAP_GAINS},
        "speed_gains": {"type": number_list, "action": "store", "default": SPEED_GAINS},
        "guard": {"type": guard_setting, "action": "append"},
    }
    args = parse_options(ScanOptions, argv, "demonstrator_scan.py", __doc__, overrides)
    guards = args.guard or [(0.0, 0.0)]
    base = {"steps": args.steps, "target_headway": args.target_headway}
    try:
        idm = figures("ring_ramps", "idm", base)
    except ParameterError as error:
        print(f"demonstrator_scan.py: error: {error}", file=sys.stderr)
        return 2
    eligible: list[tuple[float, int, dict[str, float]]]
    rows, eligible = [], []
    for gap_gain, speed_gain, (tau, guard_gain) in itertools.product(
        args.gap_gains, args.speed_gains, guards
    ):
        gains = {
            "cfm.gap_gain": gap_gain,
            "cfm.speed_gain": speed_gain,
            "cfm.ttc_guard": tau,
            "cfm.guard_gain": guard_gain,
        }
        road = figures("ring_ramps", "cfm", {**base, **gains})
        sine = figures("platoon", "cfm", {**base, **SINE, **gains})
        smoothness = (road["jerk"] + sine["jerk"]) / 2.0
        ok = road["collisions"] == 0 and road["unsafe"] <= idm["unsafe"]
        rows.append((gains, road, sine, smoothness, ok))
        if ok:
            eligible.append((smoothness, len(eligible), gains))
    command = (
        f"scripts/demonstrator_scan.py --target-headway {args.target_headway} --steps {args.steps}"
    )
    if args.gap_gains != number_list(GAP_GAINS):
        command += " --gap-gains " + ",".join(str(value) for value in args.gap_gains)
    if args.speed_gains != number_list(SPEED_GAINS):
        command += " --speed-gains " + ",".join(str(value) for value in args.speed_gains)
    command += "".join(f" --guard {tau:g}:{gain:g}" for tau, gain in args.guard or [])
    lines = [
        f"Produced by `{command}` (in-process, seed 0). idm on ring_ramps: TTC<4 share "
        f"{idm['unsafe']:.4f}.",
        "",
        "| k_d | k_v | guard tau s | guard k_g | ring_ramps collisions | "
        "ring_ramps TTC<4 share | ring_ramps jerk | ring_ramps headway s | "
        "sine platoon jerk | mean jerk | eligible |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for gains, road, sine, smoothness, ok in rows:
        lines.append(
            f"| {gains['cfm.gap_gain']} | {gains['cfm.speed_gain']} | "
            f"{gains['cfm.ttc_guard']} | {gains['cfm.guard_gain']} | "
            f"{road['collisions']} | "
            f"{road['unsafe']:.4f} | {road['jerk']:.3f} | {road['headway']:.3f} | "
            f"{sine['jerk']:.3f} | {smoothness:.3f} | {'yes' if ok else 'no'} |"
        )
    if eligible:
        _, _, gains = min(eligible)
        chosen = {name.split(".", 1)[1]: value for name, value in gains.items()}
        if not (chosen["ttc_guard"] and chosen["guard_gain"]):  # the guard is off
            del chosen["ttc_guard"], chosen["guard_gain"]
        described = ", ".join(f"{name} = {value}" for name, value in chosen.items())
        flags = " ".join(f"--imitate-param {name}:={value}" for name, value in chosen.items())
        lines += ["", f"Chosen: {described} (`--imitate cfm {flags}`)."]
    else:
        lines += ["", "No gains are eligible."]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
