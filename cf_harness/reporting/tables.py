"""Suite tables: mean and spread over seeds per controller, next to the paper's figures."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from policies.figures import (
    COLLISIONS,
    HEAD_TO_TAIL,
    HEADWAY,
    JERK,
    SAFETY,
    SPEED,
    SPEED_SPREAD,
    TTC_MEDIAN,
    TTC_MIN,
    UNSAFE_TTC,
    WORST_PAIRWISE,
)

# Published figures of the paper (Tables II-IV), for side-by-side reading only.
PAPER: dict[str, dict[str, Any]] = {
    "closed_loop": {
        "columns": ("headway", "jerk", "TTC"),
        "rows": {
            "cfm_clrl": (1.259, 0.215, 21.037),
            "bcm": (2.175, 0.341, 28.970),
            "gipps": (1.755, 1.400, 19.714),
            "idm": (2.669, 0.229, 23.181),
            "bcm_clrl": (1.732, 0.173, 22.372),
            "bcm_dlrl": (1.285, 0.163, 31.176),
        },
    },
    "perturbation": {
        "columns": ("headway", "jerk", "safety"),
        "rows": {
            "cfm_clrl": (1.340, 0.352, 0.586),
            "bcm": (1.361, 0.300, 0.422),
            "cfm": (0.994, 0.289, 0.579),
            "gipps": (1.587, 1.610, 0.560),
            "idm": (1.675, 0.236, 0.491),
            "bcm_clrl": (1.368, 0.650, 0.668),
            "bcm_dlrl": (1.180, 0.057, 0.827),
        },
    },
    "perturbation_080": {
        "columns": ("headway", "jerk", "safety"),
        "rows": {
            "cfm_clrl": (0.992, 0.278, -1.661),
            "bcm": (1.361, 0.300, 0.422),
            "cfm": (0.994, 0.289, 0.579),
            "gipps": (1.587, 1.610, 0.560),
            "idm": (1.158, 0.368, -1.301),
            "bcm_clrl": (1.012, 0.392, 0.491),
            "bcm_dlrl": (0.830, 0.345, 0.581),
        },
    },
}

# the suites' table columns (policies.figures)
COLUMNS = (
    HEADWAY,
    JERK,
    TTC_MEDIAN,
    TTC_MIN,
    UNSAFE_TTC,
    SAFETY,
    SPEED,
    COLLISIONS,
    HEAD_TO_TAIL,
    WORST_PAIRWISE,
    SPEED_SPREAD,
)


def row_figures(summary: Mapping) -> dict[str, float | None]:
    """The table's figures of one summary."""
    return {f.key: f.value(summary) for f in COLUMNS}


def aggregate(summaries: Sequence[Mapping]) -> dict[str, dict[str, Any]]:
    """Mean and standard deviation over seeds of every figure."""
    rows = [row_figures(s) for s in summaries]
    out = {}
    for key in (f.key for f in COLUMNS):
        values = [v for r in rows if (v := r.get(key)) is not None and math.isfinite(float(v))]
        out[key] = {
            "mean": float(np.mean(values)) if values else None,
            "std": float(np.std(values)) if len(values) > 1 else 0.0 if values else None,
            "n": len(values),
        }
    return out


def aggregate_over_training(groups: Sequence[Sequence[Mapping]]) -> dict[str, dict]:
    """Per figure: the mean over training seeds of each one's mean over test seeds, the std
    of those means (``training_std``; None with one training seed), and the mean over
    training seeds of the std over test seeds (``std``). ``groups``: one list of summaries
    (over test seeds) per training seed; a controller that is not learned is one group."""
    per_seed = [aggregate(group) for group in groups]
    out: dict[str, dict[str, Any]] = {}
    for key in (f.key for f in COLUMNS):
        figures = [f[key] for f in per_seed if f[key]["mean"] is not None]
        if not figures:
            out[key] = {
                "mean": None,
                "std": None,
                "n": 0,
                "training_std": None,
                "training_seeds": 0,
            }
            continue
        means = [f["mean"] for f in figures]
        out[key] = {
            "mean": float(np.mean(means)),
            "std": float(np.mean([f["std"] for f in figures])),
            "n": sum(f["n"] for f in figures),
            "training_std": float(np.std(means)) if len(figures) > 1 else None,
            "training_seeds": len(figures),
            "training_means": means,
        }
    return out


def _cell(figure: Mapping) -> str:
    if figure["mean"] is None:
        return "-"
    text = f"{figure['mean']:.3f}"
    if figure.get("training_std") is not None:
        text += f" ± {figure['training_std']:.3f}"
    if figure["n"] > figure.get("training_seeds", 1):
        text += f" [{figure['std']:.3f}]"
    return text


def markdown(suite: str, table: Mapping[str, Mapping], header: str) -> str:
    """Our table, then the paper's for the same suite."""
    used = [f for f in COLUMNS if any(table[m][f.key]["mean"] is not None for m in table)]
    lines = [
        header,
        "",
        "| controller | " + " | ".join(f.label for f in used) + " |",
        "|---" * (len(used) + 1) + "|",
    ]
    for model, cells in table.items():
        lines.append(f"| {model} | " + " | ".join(_cell(cells[f.key]) for f in used) + " |")
    paper = PAPER.get(suite)
    if paper:
        lines += [
            "",
            "The paper's figures for this experiment:",
            "",
            "| controller | " + " | ".join(paper["columns"]) + " |",
            "|---" * (len(paper["columns"]) + 1) + "|",
        ]
        for model, values in paper["rows"].items():
            lines.append(f"| {model} | " + " | ".join(f"{v:.3f}" for v in values) + " |")
    return "\n".join(lines) + "\n"


def suite_records(results: Path, suites: Iterable[str]) -> Iterator[tuple[str, dict]]:
    """(suite, its table.json record) for each of ``suites`` that ``scripts/evaluate.py``
    has written under ``results``, in the given order."""
    for suite in suites:
        path = results / suite / "table.json"
        if path.exists():
            yield suite, json.loads(path.read_text())
