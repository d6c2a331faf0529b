#!/usr/bin/env python3
"""Draw one step of a bag's markers as a 3D view (what RViz or Foxglove shows), as a PNG.

  scripts/plot_scene.py BAG [--step 300] [--around av_0 --radius 80] [--out scene.png]

The bag must hold the markers (recorded with --bag; markers are on with it). ``--around``
centres the view on a vehicle (``--radius`` metres around it); without it the whole road.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.parameters import parameter
from cf_harness.config_cli import parse_options
from cf_harness.reporting.scene_view import CUBE, TEXT, draw_scene, scene_at


@dataclass(frozen=True)
class SceneOptions:
    """The command line."""

    bag: Path = parameter(Path(), "a bag folder recorded with markers", flag="bag")
    step: int = parameter(0, "the step to draw", minimum=0)
    around: str | None = parameter(None, "centre on it", metavar="VEHICLE")
    radius: float = parameter(80.0, "with --around (m)", minimum=0.0)
    out: Path = parameter(Path("scene.png"), "PNG to write")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(SceneOptions, argv, "plot_scene.py", __doc__)
    try:
        road, vehicles = scene_at(args.bag, args.step)
    except (ValueError, OSError) as error:
        print(f"plot_scene.py: error: {str(error).splitlines()[0]}", file=sys.stderr)
        return 2
    window = None
    if args.around is not None:
        labels = {m.id: m.text.split()[0] for m in vehicles if m.type == TEXT}
        boxes = [m for m in vehicles if m.type == CUBE and labels.get(m.id) == args.around]
        if not boxes:
            print(
                f"plot_scene.py: error: no vehicle {args.around} at step {args.step}",
                file=sys.stderr,
            )
            return 2
        window = (boxes[0].pose.position.x, boxes[0].pose.position.y, args.radius)
    title = f"{args.bag}, step {args.step}" + (f", around {args.around}" if window else "")
    draw_scene(road, vehicles, args.out, title=title, window=window)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
