#!/usr/bin/env python3
"""Measure the shipped learned policies against the classical models, in one run.

  scripts/quality_check.py [--out docs/QUALITY.md] [--steps 3600] [--checkpoint PATH ...]

Runs (in-process, seed 0) ring_ramps at 1.26 s and the bang-bang platoon at 1.26 s and
0.8 s with idm, gipps, bcm, cfm and every learned model that has a shipped checkpoint for
the headway, then checks the quality bar of the learning issue and prints/writes a table
with PASS/MISS per criterion. Nothing is tuned here: the figures are what the runs give.
``--checkpoint PATH`` measures a trained policy (e.g. ``runs/X/best_policy.pt``; any of
cfm_clrl, bcm_clrl, bcm_dlrl, as its metadata says) in place of the shipped one of its agent
for its own target headway. The speed column is not part of the
bar; it shows when good-looking figures come from a crawl (docs/LEARNING_LOG.md). Nor is the
worst pairwise amplification (the bar's string stability is head-to-tail): it shows how
much a perturbation grows between neighbours before it dies out down the platoon. In the
platoon the mean |jerk| is split into the first follower's (av_0, behind the bang-bang
leader) and the other followers' (pooled): most of it is the first follower's, so the bar's
jerk comparisons mostly measure how fast the rest of the platoon damps the leader's steps.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cf_harness.experiment import make_experiment, run_direct
from policies.inference.policy import load_policy
from policies.registry import CLASSICAL_MODELS
from policies.models.rl import LEARNED_MODELS, shipped_models
from cf_core.parameters import ParameterError

CASES = (("ring_ramps", 1.26, {}), ("platoon", 1.26, {"leader_profile": "bangbang"}),
         ("platoon", 0.8, {"leader_profile": "bangbang"}))


def figures(summary: dict) -> dict:
    c = summary["controlled"]
    stability = summary.get("string_stability") or {}
    vehicles = summary["vehicles"]
    first = vehicles["av_0"] if stability else None  # a platoon: av_0 follows the leader
    rest = [f for v, f in vehicles.items() if v.startswith("av_") and v != "av_0"] if first else []
    rest_samples = sum(f["samples"] for f in rest)
    return {"first_jerk": first["jerk_abs_mean"] if first else None,
            "rest_jerk": (sum(f["jerk_abs_mean"] * f["samples"] for f in rest) / rest_samples
                          if rest_samples else None),
            "headway": c["headway_mean_s"], "jerk": c["jerk_abs_mean"],
            "unsafe": c["unsafe_ttc_share"], "safety": c["safety_mean"],
            "collisions": summary["collisions"], "head_to_tail": stability.get("head_to_tail"),
            "worst_pairwise": stability.get("worst_pairwise"), "speed": c["speed_mean"]}


def fmt(value) -> str:
    return "-" if value is None else (f"{value:.3f}" if isinstance(value, float) else str(value))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3600)
    parser.add_argument("--out", default=None, help="also write the Markdown here")
    parser.add_argument("--checkpoint", action="append", default=[], metavar="PATH",
                        help="a trained policy to measure instead of the shipped one of its "
                        "agent for its target headway (repeatable)")
    args = parser.parse_args()
    try:
        candidates = {}  # (agent, target headway) -> checkpoint path
        for path in args.checkpoint:
            metadata = load_policy(path).metadata
            agent = metadata["agent"]["name"]
            if agent not in LEARNED_MODELS:
                raise ParameterError(f"checkpoint {path}: unknown agent '{agent}'")
            candidates[(agent, metadata["target_headway"])] = path
    except ParameterError as error:
        print(f"quality_check.py: error: {error}", file=sys.stderr)
        return 2
    command = " ".join(["scripts/quality_check.py", f"--steps {args.steps}",
                        *(f"--checkpoint {path}" for path in args.checkpoint)])
    lines = [f"Produced by `{command}` (in-process, seed 0).", ""]
    checks: list[tuple[str, bool]] = []
    for scenario, headway, extra in CASES:
        values = {"steps": args.steps, "target_headway": headway, **extra}
        results = {}
        learned = sorted({*shipped_models(headway), *(a for a, h in candidates if h == headway)},
                         key=LEARNED_MODELS.index)
        for model in (*CLASSICAL_MODELS, *learned):
            own = ({f"{model}.checkpoint": candidates[(model, headway)]}
                   if (model, headway) in candidates else {})
            results[model] = figures(run_direct(make_experiment(scenario, model,
                                                                {**values, **own})))
        lines += [f"### {scenario}, target headway {headway} s", "",
                  "| model | headway s | mean abs jerk | first follower's jerk | the others' "
                  "jerk | TTC<4 share | safety | collisions | head-to-tail | worst pairwise | "
                  "speed m/s |",
                  "|---" * 11 + "|"]
        for model, f in results.items():
            lines.append(f"| {model} | {fmt(f['headway'])} | {fmt(f['jerk'])} | "
                         f"{fmt(f['first_jerk'])} | {fmt(f['rest_jerk'])} | "
                         f"{f['unsafe']:.4f} | {fmt(f['safety'])} | {f['collisions']} | "
                         f"{fmt(f['head_to_tail'])} | {fmt(f['worst_pairwise'])} | "
                         f"{fmt(f['speed'])} |")
        lines.append("")
        dl = results.get("bcm_dlrl")
        if dl is None:
            continue
        tag = f"{scenario} {headway}"
        checks.append((f"{tag}: bcm_dlrl has zero collisions", dl["collisions"] == 0))
        best_jerk = min(results[m]["jerk"] for m in CLASSICAL_MODELS)
        checks.append((f"{tag}: bcm_dlrl jerk {fmt(dl['jerk'])} below every classical "
                       f"(best {fmt(best_jerk)})", dl["jerk"] < best_jerk))
        if scenario == "ring_ramps":
            for model in ("idm", "gipps", "bcm"):
                other = results[model]["headway"]
                checks.append((f"{tag}: bcm_dlrl headway {fmt(dl['headway'])} closer to "
                               f"{headway} than {model} ({fmt(other)})",
                               abs(dl["headway"] - headway) < abs(other - headway)))
            checks.append((f"{tag}: bcm_dlrl TTC<4 share {dl['unsafe']:.4f} no worse than "
                           f"idm ({results['idm']['unsafe']:.4f})",
                           dl["unsafe"] <= results["idm"]["unsafe"]))
        else:
            checks.append((f"{tag}: bcm_dlrl string stable (head-to-tail "
                           f"{fmt(dl['head_to_tail'])} < 1)",
                           dl["head_to_tail"] is not None and dl["head_to_tail"] < 1.0))
            checks.append((f"{tag}: bcm_dlrl headway {fmt(dl['headway'])} below idm "
                           f"({fmt(results['idm']['headway'])})",
                           dl["headway"] < results["idm"]["headway"]))
            cfm_rl = results.get("cfm_clrl")
            if headway == 0.8 and cfm_rl is not None:
                checks.append((f"{tag}: bcm_dlrl beats cfm_clrl on jerk",
                               dl["jerk"] < cfm_rl["jerk"]))
                checks.append((f"{tag}: bcm_dlrl beats cfm_clrl on safety",
                               dl["safety"] > cfm_rl["safety"]))
    lines += ["### Quality bar", ""] + [f"- {'PASS' if ok else 'MISS'}: {text}"
                                         for text, ok in checks]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text("# Learned policies against the classical models\n\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
