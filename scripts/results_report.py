#!/usr/bin/env python3
"""Write the generated part of docs/RESULTS.md from an evaluate.py output folder.

  scripts/results_report.py [--results results] [--doc docs/RESULTS.md]

Copies each suite's table and figures (to docs/figures/SUITE/) between the
``<!-- generated:begin -->`` and ``<!-- generated:end -->`` markers; the hand-written
reading around them is kept as it is.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cf_harness.reporting.documents import replace_generated

SUITES = ("closed_loop", "perturbation", "perturbation_080", "ring_waves")
FIGURES = {"ttc_distribution": "TTC distribution (paper Fig. 3)",
           "headway_over_time": "Headway over time (Fig. 4)",
           "accel_over_time": "Acceleration over time (Fig. 5)",
           "space_time": "Space-time diagram (Fig. 6)",
           "string_stability": "String stability along the platoon",
           "speed_spread": "Speed spread across the ring (stop-and-go waves)"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", default="results")
    parser.add_argument("--doc", default="docs/RESULTS.md")
    args = parser.parse_args()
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
    replace_generated(doc, "\n".join(parts), "Results")
    print(f"wrote {doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
