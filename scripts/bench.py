#!/usr/bin/env python3
"""Measure the stack against its anchors in one run; write docs/PERFORMANCE.md and a JSON record.

  scripts/bench.py [--steps 2000] [--out docs/PERFORMANCE.md] [--json results/bench.json]

Measures, on this machine and in this run: steps/s of the in-process loop over libsumo and
over TraCI (the peers' way), of the lockstep ROS graph on ring_ramps with 5 controller
processes + the recorder and with all controllers in one container process; the same
graph on long rings of 50 and 200 vehicles (half controllable, container); per-step latency
(median, p99) and the bridge's wait for commands; controller inference time per model;
graph start-up time and peak memory per node; training throughput.
Runs vary by about ±40 % on a 2-core machine: compare figures of one run only.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cf_core.parameters import ParameterError, parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from cf_harness.config_cli import parse_options
from cf_harness.experiment import make_experiment, run_direct
from cf_harness.overlay import ensure_overlay
from cf_harness.reporting.documents import replace_generated
from cf_harness.reporting.scaling import graph_bound
from policies.observation import Observation
from policies.registry import MODELS, make_controller


def inference_us(name: str, repeats: int = 3000) -> float | None:
    try:
        controller = make_controller(name, target_headway=HUMAN_TIME_HEADWAY_S)
    except ParameterError:
        return None
    rng = np.random.default_rng(0)
    observations = [
        Observation(
            speed=float(v),
            leader_gap=float(g),
            leader_relative_speed=float(d),
            follower_gap=float(g) + 3.0,
            follower_relative_speed=float(-d),
            target_speed=28.0,
            previous_accel=0.0,
            dt=0.1,
        )
        for v, g, d in zip(
            rng.uniform(0, 30, repeats),
            rng.uniform(5, 100, repeats),
            rng.uniform(-5, 5, repeats),
            strict=True,
        )
    ]
    if controller.joint:
        from cf_core.vehicle_state import VehicleState

        states = {
            f"av_{i}": VehicleState(
                f"av_{i}",
                0,
                0.0,
                0.0,
                20.0,
                0.0,
                5.0,
                28.0,
                True,
                "x",
                30.0,
                19.0,
                5.0,
                True,
                "y",
                30.0,
                20.0,
            )
            for i in range(5)
        }
        members = list(states)
        started = time.perf_counter()
        for _ in range(repeats // 5):
            controller.command_group(members, states, 0.1)
        return (time.perf_counter() - started) / (repeats // 5) / 5 * 1e6
    started = time.perf_counter()
    for obs in observations:
        controller.command(obs)
    return (time.perf_counter() - started) / repeats * 1e6


TRAINING_SETUPS: dict[str, tuple[str, dict[str, Any]]] = {
    # the configuration of every earlier bench run, kept so figures compare across runs
    "bench": ("one update per 2 environment steps, no smoothing terms", {"train_every": 2}),
    # what scripts/train_protocol.py trains with (its RECIPE's learner settings)
    "recipe": (
        "one update per 4 environment steps, CAPS 1 / 0.5, free-road rule 0.8",
        {
            "train_every": 4,
            "learner": {
                "temporal_smoothness": 1.0,
                "spatial_smoothness": 0.5,
                "free_road_gain": 0.8,
            },
        },
    ),
}


def training_rate(setup: str, steps: int = 3000) -> dict:
    """Environment steps and gradient updates per second of one bcm_dlrl TD3 run (128-128,
    batch 128) on ring_ramps, its set-up excluded."""
    from cf_harness.training.throughput import training_rate as measure
    from cf_harness.training.trainer import TrainConfig
    from policies.learning.learner_config import LearnerConfig

    note, values = TRAINING_SETUPS[setup]
    values = dict(values)
    learner = LearnerConfig(**values.pop("learner", {}))
    config = TrainConfig(
        agent="bcm_dlrl",
        algo="td3",
        episodes=1,
        steps=steps,
        warmup_steps=200,
        eval_every=0,
        save_every=0,
        learner=learner,
        **values,
    )
    return {**measure(config), "note": note}


def progress(message: str) -> None:
    """One line per stage on stderr, with the time so far."""
    print(
        f"bench: {message} ({time.perf_counter() - STARTED:.0f} s so far)",
        file=sys.stderr,
        flush=True,
    )


STARTED = time.perf_counter()
# the training throughput the scale issue started from: the bench setup's figure in
# docs/PERFORMANCE.md as make bench wrote it before the learner was made faster (b00b441)
TRAINING_BEFORE: dict[str, Any] = {
    "env_steps_per_s": 407.0,
    "measured": "make bench, docs/PERFORMANCE.md at b00b441",
}


@dataclass(frozen=True)
class BenchOptions:
    """The command line."""

    steps: int = parameter(2000, "steps of the in-process and the small graph runs", minimum=1)
    ring_steps: int = parameter(150, "steps of the 50- and 200-vehicle ring graphs", minimum=1)
    out: str = parameter("docs/PERFORMANCE.md", "the document to write")
    json: str = parameter("results/bench.json", "the record of every figure")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(BenchOptions, argv, "bench.py", __doc__)
    ensure_overlay("bench.py")
    from cf_common.graph_runner import GraphOptions, run_graph

    record: dict = {
        "machine": {"python": platform.python_version(), "cpus": __import__("os").cpu_count()},
        "steps": args.steps,
    }
    base = {"steps": args.steps}
    ring_ramps = make_experiment("ring_ramps", "idm", base)
    record["direct_libsumo"] = run_direct(ring_ramps)["steps_per_s"]
    progress("in-process loop over libsumo")
    traci_steps = min(args.steps, 1000)
    record["direct_traci"] = run_direct(
        make_experiment("ring_ramps", "idm", {"steps": traci_steps, "backend": "traci"})
    )["steps_per_s"]
    progress("in-process loop over TraCI")
    graphs = {}
    for label, container in (("ros_processes", False), ("ros_container", True)):
        summary = run_graph(ring_ramps, {}, GraphOptions(container=container, profile=True))
        graphs[label] = {
            "steps_per_s": summary["steps_per_s"],
            "container": container,
            "controlled": len(ring_ramps.controllers),
            **summary["graph_stats"],
        }
        progress(f"graph {label}")
    record["direct_rings"] = {}
    for vehicles in (50, 200):
        experiment = make_experiment(
            "ring",
            "idm",
            {
                "steps": args.ring_steps,
                "num_vehicles": vehicles,
                "num_controlled": vehicles // 2,
                "ring_length": 12.0 * vehicles,
            },
        )
        record["direct_rings"][vehicles] = run_direct(experiment)["steps_per_s"]
        summary = run_graph(experiment, {}, GraphOptions(container=True, profile=True))
        graphs[f"ring_{vehicles}_container"] = {
            "steps_per_s": summary["steps_per_s"],
            "real_time_factor": summary["steps_per_s"] * 0.1,
            "container": True,
            "controlled": vehicles // 2,
            **summary["graph_stats"],
        }
        progress(f"ring of {vehicles}, in-process and container")
    record["graphs"] = graphs
    record["inference_us"] = {name: inference_us(name) for name in MODELS if name != "sumo"}
    progress("inference")
    record["training"] = {}
    for setup in TRAINING_SETUPS:
        record["training"][setup] = training_rate(setup)
        progress(f"training, {setup} setup")
    direct, traci_rate = record["direct_libsumo"], record["direct_traci"]
    ros = graphs["ros_processes"]["steps_per_s"]
    lines = [
        "# Performance",
        "",
        f"Produced by `scripts/bench.py --steps {args.steps} --ring-steps "
        f"{args.ring_steps}` on a {record['machine']['cpus']}-core "
        "machine, all figures from one run (runs vary by about ±40 %: compare within a "
        "run).",
        "",
        "| loop | steps/s | vs direct libsumo | vs direct TraCI |",
        "|---|---|---|---|",
        f"| direct, libsumo (ring_ramps, 5 idm) | {direct:.0f} | 1 | {direct / traci_rate:.1f} |",
        f"| direct, TraCI (the peers' way) | {traci_rate:.0f} | {traci_rate / direct:.3f} | 1 |",
    ]
    for vehicles, rate in record["direct_rings"].items():
        lines.append(
            f"| direct, libsumo, ring of {vehicles} ({vehicles // 2} idm) | {rate:.0f} | "
            f"{rate / direct:.3f} | {rate / traci_rate:.2f} |"
        )
    for label, figures in graphs.items():
        rate = figures["steps_per_s"]
        lines.append(f"| {label} | {rate:.0f} | {rate / direct:.3f} | {rate / traci_rate:.2f} |")
    lines += [
        "",
        "| graph | step median ms | step p99 ms | bridge wait median ms | start-up s | "
        "peak memory MB (bridge / one controller / recorder) |",
        "|---|---|---|---|---|---|",
    ]
    for label, f in graphs.items():
        peak = f.get("peak_rss_mb", {})
        controller = next((v for k, v in peak.items() if k.startswith("controller")), 0.0)
        lines.append(
            f"| {label} | {f['step']['median_ms']:.2f} | {f['step']['p99_ms']:.2f} | "
            f"{f['wait_for_commands']['median_ms']:.2f} | {f['startup_s']:.2f} | "
            f"{peak.get('bridge', 0):.0f} / {controller:.0f} / "
            f"{peak.get('recorder', 0):.0f} |"
        )
    lines += [
        "",
        "CPU time per simulated step of each node (ms; whole run, start-up included, "
        "summed over the controller processes), against the wall time per step:",
        "",
        "| graph | wall ms/step | bridge | controllers | recorder |",
        "|---|---|---|---|---|",
    ]
    for label, f in graphs.items():
        cpu = f.get("cpu_s", {})
        steps = f.get("steps") or 1
        controllers = sum(v for k, v in cpu.items() if k.startswith("controller"))
        lines.append(
            f"| {label} | {1e3 / f['steps_per_s']:.2f} | "
            f"{1e3 * cpu.get('bridge', 0.0) / steps:.2f} | "
            f"{1e3 * controllers / steps:.2f} | "
            f"{1e3 * cpu.get('recorder', 0.0) / steps:.2f} |"
        )
    lines += ["", "| model | inference µs per vehicle and step |", "|---|---|"]
    for name, value in record["inference_us"].items():
        lines.append(f"| {name} | {'-' if value is None else f'{value:.1f}'} |")
    lines += [
        "",
        "Training (bcm_dlrl TD3, 128-128, batch 128, on ring_ramps; start-up excluded):",
        "",
        "| setup | environment steps/s | gradient updates/s | share of the time: updates / "
        "env step / acting |",
        "|---|---|---|---|",
    ]
    for figures in record["training"].values():
        share = figures["share"]
        lines.append(
            f"| {figures['note']} | {figures['env_steps_per_s']:.0f} | "
            f"{figures['updates_per_s']:.0f} | {share['update']:.0%} / "
            f"{share['env']:.0%} / {share['act']:.0%} |"
        )
    lines.append("")
    ring_200 = graphs["ring_200_container"]
    container = graphs["ros_container"]["steps_per_s"]
    startup = max(f["startup_s"] or 0.0 for f in graphs.values())
    training = record["training"]["bench"]["env_steps_per_s"]
    cores = record["machine"]["cpus"]

    def bound(label: str) -> str:
        f = graphs[label]
        return graph_bound(
            f["cpu_s_running"],
            f["steps"],
            f["steps_per_s"],
            "container" if f["container"] else "processes",
            f["controlled"],
            cores,
        )

    bench_training = record["training"]["bench"]
    share = bench_training["share"]
    training_bound = (
        f"updates {share['update']:.0%} of the time "
        f"({1e3 * share['update'] / bench_training['updates_per_s']:.2f} ms "
        f"each), env step {share['env']:.0%}, acting {share['act']:.0%}"
    )
    targets = [
        (
            "graph (5 processes + recorder) ≥ 1/8 of direct libsumo",
            ros >= direct / 8,
            f"{ros:.0f} vs {direct / 8:.0f} steps/s",
            bound("ros_processes"),
        ),
        (
            "graph ≥ 2× direct TraCI",
            ros >= 2 * traci_rate,
            f"{ros:.0f} vs {2 * traci_rate:.0f} steps/s",
            bound("ros_processes"),
        ),
        (
            "container ≥ 1/5 of direct libsumo",
            container >= direct / 5,
            f"{container:.0f} vs {direct / 5:.0f} steps/s",
            bound("ros_container"),
        ),
        (
            "200 vehicles (100 controlled), container, ≥ 20× real time",
            ring_200["real_time_factor"] >= 20,
            f"{ring_200['real_time_factor']:.1f}× real time",
            bound("ring_200_container"),
        ),
        ("graph start-up < 5 s", startup < 5.0, f"slowest {startup:.2f} s", "-"),
        (
            f"training ≥ 2× the {TRAINING_BEFORE['env_steps_per_s']:.0f} environment steps/s "
            f"before ({TRAINING_BEFORE['measured']})",
            training >= 2 * TRAINING_BEFORE["env_steps_per_s"],
            f"{training:.0f} steps/s (bench setup)",
            training_bound,
        ),
    ]
    record["targets"] = [
        {"target": t, "met": bool(ok), "measured": m, "bound_by": b} for t, ok, m, b in targets
    ]
    lines += [
        "What bounds each figure: the busiest process's CPU per step against the wall "
        "time of a step (a process at ~100 % of a core is the bound), all processes' CPU "
        "against the cores, and the CPU per DDS message (writes and takes of the step, "
        "`cf_harness.reporting.scaling.messages_per_step`), all over the episode, "
        "start-up excluded; for training, where a step's time goes.",
        "",
        "| target | measured | met | bound by |",
        "|---|---|---|---|",
    ]
    lines += [f"| {t} | {m} | {'yes' if ok else 'no'} | {b} |" for t, ok, m, b in targets]
    lines.append("")
    replace_generated(Path(args.out), "\n".join(lines[2:]), "Performance")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(record, indent=2))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
