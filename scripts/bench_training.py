#!/usr/bin/env python3
"""What an env worker buys one training run: the learnable recipe's learner (TD3, one
update per environment step) on ring_ramps, with the env stepped in the run's own process
and in a worker process beside the updates (``--env-worker``); writes its block of
docs/PERFORMANCE.md.

  scripts/bench_training.py [--steps 3000] [--repeats 3] [--out docs/PERFORMANCE.md]

Each configuration runs ``--repeats`` times, interleaved, and its median is reported:
environment steps (transitions per vehicle) and gradient updates per second, and where the
wall time goes. On 2 idle cores the worker can at best hide the env step behind the update.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from cf_harness.config_cli import parse_options
from cf_harness.recipes import LEARNABLE_RECIPE
from cf_harness.reporting.documents import replace_generated
from cf_harness.training.cli import recipe_config
from cf_harness.training.throughput import training_rate

CONFIGURATIONS = (("env in the run's process", False), ("env in a worker process", True))


@dataclass(frozen=True)
class BenchOptions:
    """The command line."""

    steps: int = parameter(3000, "steps of each run (200 of them warm-up)", minimum=500)
    repeats: int = parameter(3, "runs of each configuration, interleaved", minimum=1)
    out: str = parameter("docs/PERFORMANCE.md", "the document whose block is rewritten")
    json: str = parameter("results/bench_training.json", "the record of every run")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(BenchOptions, argv, "bench_training.py", __doc__)
    recipe = recipe_config(LEARNABLE_RECIPE, "bcm_dlrl", HUMAN_TIME_HEADWAY_S)
    base = dataclasses.replace(
        recipe,
        protocol=False,
        scenario="ring_ramps",
        episodes=1,
        steps=args.steps,
        warmup_steps=200,
        eval_every=0,
        save_every=0,
    )
    runs: dict[str, list[dict]] = {label: [] for label, _ in CONFIGURATIONS}
    for _ in range(args.repeats):
        for label, worker in CONFIGURATIONS:
            figures = training_rate(dataclasses.replace(base, env_worker=worker))
            runs[label].append(figures)
            print(f"{label}: {figures['env_steps_per_s']:.0f} steps/s", file=sys.stderr)

    def median(label: str, key: str, share: str = "") -> float:
        return statistics.median(r["share"][share] if share else r[key] for r in runs[label])

    sequential = median(CONFIGURATIONS[0][0], "env_steps_per_s")
    lines = [
        f"Training with an env worker (issue #24): `scripts/bench_training.py --steps "
        f"{args.steps} --repeats {args.repeats}`, bcm_dlrl with the learnable recipe's "
        f"learner (TD3 {'-'.join(map(str, base.learner.hidden))}, batch {base.batch_size}, "
        f"one update per environment step) on ring_ramps, median of the repeats, "
        "interleaved:",
        "",
        "| configuration | environment steps/s | gradient updates/s | vs in-process | share "
        "of the time: updates / waiting for the env / acting |",
        "|---|---|---|---|---|",
    ]
    for label, _ in CONFIGURATIONS:
        rate = median(label, "env_steps_per_s")
        lines.append(
            f"| {label} | {rate:.0f} | {median(label, 'updates_per_s'):.0f} | "
            f"{rate / sequential:.2f} | {median(label, '', 'update'):.0%} / "
            f"{median(label, '', 'env'):.0%} / {median(label, '', 'act'):.0%} |"
        )
    replace_generated(Path(args.out), "\n".join(lines), "Performance", name="training_worker")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"steps": args.steps, "runs": runs}, indent=2))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
