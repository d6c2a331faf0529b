#!/usr/bin/env python3
"""Write the viewers' ready layouts: Foxglove's and RViz2's, from the topics' one spelling.

  scripts/viewer_layouts.py           # writes docs/viz/foxglove_layout.json, docs/viz/traffic.rviz
  scripts/viewer_layouts.py --check   # exit 1 if the files in the repo are not what it writes

Foxglove (foxglove-sdk's layout classes): a 3D panel on the road and vehicle markers in
the ``map`` frame, plot panels of the recorder's running headway, jerk and TTC
(``/recorder/figures``, served live by the scene server), a raw-message panel on the
snapshot. RViz2: the two MarkerArray displays (the road's with transient local durability)
in the fixed frame ``map``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from cf_core.parameters import parameter
from cf_core.ros_names import (
    FIGURES_TOPIC,
    MARKER_FRAME,
    MARKERS_TOPIC,
    ROAD_TOPIC,
    SNAPSHOT_TOPIC,
)
from cf_harness.config_cli import parse_options
from policies.figures import HEADWAY, JERK, TTC_MIN

ROOT = Path(__file__).resolve().parent.parent
FOXGLOVE_LAYOUT = ROOT / "docs" / "viz" / "foxglove_layout.json"
RVIZ_CONFIG = ROOT / "docs" / "viz" / "traffic.rviz"
PLOTTED = (HEADWAY, JERK, TTC_MIN)


def foxglove_layout() -> str:
    from foxglove import layouts as fx

    scene = fx.ThreeDeePanel(
        title="traffic",
        config=fx.ThreeDeeConfig(
            fixed_frame=MARKER_FRAME,
            follow_tf=MARKER_FRAME,
            topics={
                ROAD_TOPIC: fx.BaseRendererSceneUpdateTopicSettings(visible=True),
                MARKERS_TOPIC: fx.BaseRendererSceneUpdateTopicSettings(visible=True),
            },
        ),
    )
    plots = [
        fx.PlotPanel(
            title=plotted.label,
            config=fx.PlotConfig(
                paths=[
                    fx.PlotSeries(
                        value=f"{FIGURES_TOPIC}.{plotted.key}",
                        label=plotted.label,
                        enabled=True,
                        timestamp_method="receiveTime",
                    )
                ],
                show_legend=False,
            ),
        )
        for plotted in PLOTTED
    ]
    raw = fx.RawMessagesPanel(
        title="snapshot", config=fx.RawMessagesConfig(topic_path=SNAPSHOT_TOPIC)
    )
    content = fx.SplitContainer(
        direction="row",
        items=[
            fx.SplitItem(proportion=2, content=scene),
            fx.SplitItem(
                proportion=1,
                content=fx.SplitContainer(
                    direction="column",
                    items=[fx.SplitItem(content=plot) for plot in plots]
                    + [fx.SplitItem(content=raw)],
                ),
            ),
        ],
    )
    return fx.Layout(content=content).to_json() + "\n"


def marker_display(name: str, topic: str, durability: str) -> dict:
    return {
        "Class": "rviz_default_plugins/MarkerArray",
        "Enabled": True,
        "Name": name,
        "Namespaces": {},
        "Topic": {
            "Depth": 100,
            "Durability Policy": durability,
            "History Policy": "Keep Last",
            "Reliability Policy": "Reliable",
            "Value": topic,
        },
        "Value": True,
    }


def rviz_config() -> str:
    config = {
        "Panels": [
            {"Class": "rviz_common/Displays", "Name": "Displays"},
            {"Class": "rviz_common/Views", "Name": "Views"},
        ],
        "Visualization Manager": {
            "Class": "",
            "Displays": [
                {
                    "Class": "rviz_default_plugins/Grid",
                    "Enabled": True,
                    "Name": "Grid",
                    "Cell Size": 10,
                    "Plane Cell Count": 100,
                    "Reference Frame": "<Fixed Frame>",
                    "Value": True,
                },
                marker_display("road", ROAD_TOPIC, "Transient Local"),
                marker_display("vehicles", MARKERS_TOPIC, "Volatile"),
            ],
            "Enabled": True,
            "Global Options": {
                "Background Color": "48; 48; 48",
                "Fixed Frame": MARKER_FRAME,
                "Frame Rate": 30,
            },
            "Name": "root",
            "Tools": [
                {"Class": "rviz_default_plugins/Interact"},
                {"Class": "rviz_default_plugins/MoveCamera"},
                {"Class": "rviz_default_plugins/Select"},
            ],
            "Value": True,
            "Views": {
                "Current": {
                    "Class": "rviz_default_plugins/TopDownOrtho",
                    "Name": "Current View",
                    "Scale": 2.0,
                    "Target Frame": "<Fixed Frame>",
                    "Value": "TopDownOrtho (rviz_default_plugins)",
                }
            },
        },
        "Window Geometry": {"Height": 900, "Width": 1400},
    }
    where = RVIZ_CONFIG.relative_to(ROOT)
    header = f"# RViz2 config written by scripts/viewer_layouts.py: rviz2 -d {where}\n"
    return header + yaml.safe_dump(config, sort_keys=False)


@dataclass(frozen=True)
class LayoutOptions:
    """The command line."""

    check: bool = parameter(False, "only check the files are current")


def main(argv: list[str] | None = None) -> int:
    args = parse_options(LayoutOptions, argv, "viewer_layouts.py", __doc__)
    stale = []
    for path, text in ((FOXGLOVE_LAYOUT, foxglove_layout()), (RVIZ_CONFIG, rviz_config())):
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(str(path.relative_to(ROOT)))
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            print(path.relative_to(ROOT))
    if stale:
        print(
            f"viewer_layouts.py: not current (run scripts/viewer_layouts.py): {', '.join(stale)}",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
