#!/usr/bin/env python3
"""Write the generated part of docs/RESULTS.md from an evaluate.py output folder.

  scripts/results_report.py [--results results] [--graph FOLDER] [--doc docs/RESULTS.md]

Copies each suite's table and figures (to docs/figures/SUITE/) between the
``<!-- generated:begin -->`` and ``<!-- generated:end -->`` markers; the hand-written
reading around them is kept as it is. ``--graph``: an evaluate.py folder of runs through
the ROS graph that repeat runs of ``--results`` (in-process); each is compared with its
in-process twin and the comparison is written too (``graph_check``).
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_harness.config_cli import parse_options
from cf_harness.protocol import TEST_SUITES
from cf_harness.reporting.documents import replace_generated
from cf_harness.reporting.tables import suite_records
from policies.figures import COLLISIONS, HEADWAY, JERK, SPEED, TTC_MIN, UNSAFE_TTC, WORST_PAIRWISE

SUITES = tuple(TEST_SUITES)
# the figures a graph run must repeat exactly (to 1e-9) from its in-process twin
COMPARED = tuple(f.key for f in (HEADWAY, JERK, TTC_MIN, UNSAFE_TTC, SPEED))
FIGURES = {
    "ttc_distribution": "TTC distribution (paper Fig. 3)",
    "headway_over_time": "Headway over time (Fig. 4)",
    "accel_over_time": "Acceleration over time (Fig. 5)",
    "space_time": "Space-time diagram (Fig. 6)",
    "string_stability": "String stability along the platoon",
    "speed_spread": "Speed spread across the ring (stop-and-go waves)",
}


def graph_check(graph: Path, direct: Path) -> tuple[str, int]:
    """A table of every graph run against the in-process run of the same name, and how
    many differ."""
    lines = [
        "### Runs repeated through the ROS graph",
        "",
        f"Every run under `{graph}` (through the ROS graph: bridge, one controller node "
        "per vehicle, recorder, bag) against the in-process run of the same suite, "
        f"controller and seeds under `{direct}`; equal means every figure of "
        f"{', '.join(COMPARED)} and the collision count agree to 1e-9.",
        "",
        "| suite | run | collisions | headway s | equal to in-process |",
        "|---|---|---|---|---|",
    ]
    differ = 0
    for path in sorted(graph.glob("*/summaries/*.json")):
        suite = path.parent.parent.name
        twin = direct / suite / "summaries" / path.name
        ran = json.loads(path.read_text())
        if not twin.exists():
            lines.append(
                f"| {suite} | {path.stem} | {ran[COLLISIONS.key]} | - | no in-process run |"
            )
            differ += 1
            continue
        other = json.loads(twin.read_text())
        same = ran[COLLISIONS.key] == other[COLLISIONS.key] and all(
            (ran["controlled"][k] is None and other["controlled"][k] is None)
            or (
                ran["controlled"][k] is not None
                and other["controlled"][k] is not None
                and abs(ran["controlled"][k] - other["controlled"][k]) <= 1e-9
            )
            for k in COMPARED
        )
        differ += not same
        headway = ran["controlled"][HEADWAY.key]
        lines.append(
            f"| {suite} | {path.stem} | {ran[COLLISIONS.key]} | "
            f"{headway:.3f} | {'yes' if same else 'NO'} |"
        )
    return "\n".join(lines) + "\n", differ


# the README's summary: these suites, these figures
README_SUITES = ("closed_loop", "perturbation", "closed_loop_080", "perturbation_080")
README_FIGURES = (HEADWAY, JERK, UNSAFE_TTC, COLLISIONS, WORST_PAIRWISE)


def readme_summary(results: Path) -> str:
    """One compact table per suite for the README, from the suites' table.json."""
    parts = []
    for suite, record in suite_records(results, README_SUITES):
        table = record["table"]
        used = [
            f for f in README_FIGURES if any(table[m][f.key]["mean"] is not None for m in table)
        ]
        parts += [
            f"**{TEST_SUITES[suite].description}** (test seeds "
            f"{', '.join(map(str, record['seeds']))}; `{record['command']}` at "
            f"{record['commit']}):",
            "",
            "| controller | " + " | ".join(f.label for f in used) + " |",
            "|---" * (len(used) + 1) + "|",
        ]
        for model, values in table.items():
            cells = []
            for column in used:
                cell = values[column.key]
                if cell["mean"] is None:
                    cells.append("-")
                    continue
                text = column.cell(cell["mean"])
                if cell.get("training_std") is not None:
                    text += f" ± {column.cell(cell['training_std'])}"
                cells.append(text)
            parts.append(f"| {model} | " + " | ".join(cells) + " |")
        parts.append("")
    return "\n".join(parts)


@dataclass(frozen=True)
class ReportOptions:
    """The command line."""

    results: str = parameter("results", "the results folder")
    doc: str = parameter("docs/RESULTS.md", "the document to write")
    graph: str | None = parameter(None, "graph runs to check against --results")
    readme: str | None = parameter(
        None,
        "also write the summary tables into this document's 'results' "
        "block (make reproduce: docs/STATUS.md)",
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_options(ReportOptions, argv, "results_report.py", __doc__)
    results, doc = Path(args.results), Path(args.doc)
    parts = []
    for suite in SUITES:
        folder = results / suite
        if not (folder / "table.md").exists():
            continue
        parts.append(folder.joinpath("table.md").read_text().replace("## ", "### ", 1))
        target = doc.parent / "figures" / suite
        target.mkdir(parents=True, exist_ok=True)
        for name, caption in FIGURES.items():
            figure = folder / f"{name}.png"
            if figure.exists():
                shutil.copy2(figure, target / figure.name)
                parts.append(f"![{caption}](figures/{suite}/{figure.name})\n")
    if not parts:
        print(f"results_report.py: error: no suite tables under {results}", file=sys.stderr)
        return 2
    differ = 0
    if args.graph:
        check, differ = graph_check(Path(args.graph), results)
        parts.append(check)
    replace_generated(doc, "\n".join(parts), "Results")
    print(f"wrote {doc}")
    if args.readme:
        replace_generated(Path(args.readme), readme_summary(results), "README", "results")
        print(f"wrote the results block of {args.readme}")
    if differ:
        print(
            f"results_report.py: {differ} graph run(s) differ from their in-process run",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
