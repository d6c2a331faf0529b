"""The paper's figures from episode traces: one PNG per kind, one panel per controller.

- ``ttc_distribution``: histogram of finite TTC of the controlled vehicles (paper Fig. 3)
- ``headway_over_time`` / ``accel_over_time``: per vehicle (Figs. 4 and 5)
- ``space_time``: positions over time, the leader in red (Fig. 6)
- ``string_stability``: amplification of the speed perturbation along the platoon
- ``speed_spread``: standard deviation of the controlled vehicles' speeds over time (waves)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from policies import metrics  # noqa: E402
from policies.figures import COLLISIONS, HEADWAY, JERK  # noqa: E402
from policies.trajectory import Trajectory  # noqa: E402

TTC_PLOT_MAX_S = 60.0
FIGURE_DPI = 100
MIN_WIDTH_IN = 12.5  # at FIGURE_DPI: every figure is at least 1250 px wide


def _panels(count: int, title: str):
    columns = min(count, 4)
    rows = math.ceil(count / columns)
    figure, axes = plt.subplots(
        rows,
        columns,
        figsize=(max(MIN_WIDTH_IN, 4.2 * columns), 3.6 * rows + 0.6),
        squeeze=False,
        sharex=True,
    )
    figure.suptitle(title, wrap=True)
    flat = axes.ravel()
    for unused in flat[count:]:
        unused.set_visible(False)
    return figure, flat


def save_figure(figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
    figure.savefig(path, dpi=FIGURE_DPI)
    plt.close(figure)
    return path


def _followers(trace: Trajectory) -> list[int]:
    return [i for i, v in enumerate(trace.vehicles) if v != "leader"]


def ttc_distribution(traces: Mapping[str, Trajectory], path: Path) -> Path:
    figure, axes = _panels(len(traces), "TTC of the controlled vehicles while closing in")
    for axis, (label, trace) in zip(axes, traces.items(), strict=False):  # spare panels hidden
        ttc = trace.array("ttc")[:, _followers(trace)].ravel()
        ttc = ttc[np.isfinite(ttc)]
        axis.hist(
            np.clip(ttc, 0.0, TTC_PLOT_MAX_S),
            bins=40,
            range=(0.0, TTC_PLOT_MAX_S),
            color="tab:blue",
        )
        axis.axvline(metrics.TTC_SAFETY_THRESHOLD_S, color="tab:red", linestyle="--")
        axis.set_title(label)
        axis.set_xlabel("TTC (s)")
    axes[0].set_ylabel("steps")
    return save_figure(figure, path)


def _over_time(
    traces: Mapping[str, Trajectory],
    field: str,
    title: str,
    unit: str,
    path: Path,
    reference: float | None = None,
) -> Path:
    figure, axes = _panels(len(traces), title)
    for axis, (label, trace) in zip(axes, traces.items(), strict=False):  # spare panels hidden
        values = trace.array(field)
        for index in _followers(trace):
            axis.plot(trace.time_s, values[:, index], linewidth=0.7, label=trace.vehicles[index])
        if reference is not None:
            axis.axhline(reference, color="black", linestyle=":", linewidth=0.8)
        axis.set_title(label)
        axis.set_xlabel("time (s)")
    axes[0].set_ylabel(unit)
    axes[0].legend(fontsize=7, ncol=2, loc="best")  # the same vehicles in every panel
    return save_figure(figure, path)


def headway_over_time(traces, path: Path, target: float) -> Path:
    return _over_time(
        traces, "headway", "Time headway of the controlled vehicles", "s", path, reference=target
    )


def accel_over_time(traces, path: Path) -> Path:
    return _over_time(traces, "applied_accel", "Applied acceleration", "m/s²", path)


def space_time(traces: Mapping[str, Trajectory], path: Path) -> Path:
    """Positions in a frame moving at the leader's mean speed, so oscillations show."""
    figure, axes = _panels(
        len(traces), "Space-time diagram, frame moving with the leader's mean speed (leader in red)"
    )
    for axis, (label, trace) in zip(axes, traces.items(), strict=False):  # spare panels hidden
        positions = trace.array("position")
        speeds = trace.array("speed")
        frame = np.nanmean(speeds[:, 0]) * trace.time_s
        for index, vehicle in enumerate(trace.vehicles):
            axis.plot(
                trace.time_s,
                positions[:, index] - frame,
                linewidth=0.6,
                color="tab:red" if vehicle == "leader" else "tab:blue",
            )
        axis.set_title(label)
        axis.set_xlabel("time (s)")
    axes[0].set_ylabel("relative position (m)")
    return save_figure(figure, path)


def string_stability(summaries: Mapping[str, dict], path: Path) -> Path:
    figure, axis = plt.subplots(figsize=(MIN_WIDTH_IN, 5.0))
    for label, summary in summaries.items():
        amplification = (summary.get("string_stability") or {}).get("amplification") or []
        if amplification:
            axis.plot(range(1, len(amplification) + 1), amplification, marker="o", label=label)
    axis.axhline(1.0, color="black", linestyle=":", linewidth=0.8)
    axis.set_xlabel("follower position in the platoon")
    axis.set_ylabel("speed perturbation / leader's")
    axis.set_title("String stability (below 1: perturbation damped)")
    axis.legend(fontsize=8)
    return save_figure(figure, path)


def speed_spread(traces: Mapping[str, Trajectory], path: Path) -> Path:
    figure, axis = plt.subplots(figsize=(MIN_WIDTH_IN, 5.0))
    for label, trace in traces.items():
        speeds = trace.array("speed")[:, _followers(trace)]
        axis.plot(
            trace.time_s,
            np.nanstd(speeds, axis=1) if speeds.shape[1] > 1 else speeds[:, 0],
            linewidth=0.8,
            label=label,
        )
    axis.set_xlabel("time (s)")
    axis.set_ylabel("speed std across vehicles (m/s)")
    axis.set_title("Stop-and-go waves: spread of speeds")
    axis.legend(fontsize=8)
    return save_figure(figure, path)


LEARNING_PANELS = (
    ("eval_return", "validation score (reward per vehicle-step)"),
    (HEADWAY.eval_key, "validation headway (s)"),
    (JERK.eval_key, "validation mean |jerk| (m/s³)"),
    (COLLISIONS.eval_key, "validation collisions"),
)


def learning_curves(
    runs: Mapping[str, list[dict]], path: Path, target_headway: float | None = None
) -> Path:
    """Each run's validation figures over environment steps (its log.csv rows that hold an
    evaluation), one panel per figure; the selected evaluation marked with a circle."""
    figure, axes = plt.subplots(2, 2, figsize=(MIN_WIDTH_IN, 8.0), sharex=True)
    for (key, title), axis in zip(LEARNING_PANELS, axes.ravel(), strict=True):
        for label, rows in runs.items():
            points = [
                (float(r["env_steps"]), float(r[key])) for r in rows if r.get(key) not in (None, "")
            ]
            if not points:
                continue
            steps, values = zip(*points, strict=True)
            (line,) = axis.plot(steps, values, linewidth=1.0, marker=".", label=label)
            selected = [
                (float(r["env_steps"]), float(r[key]))
                for r in rows
                if r.get("selected") and r.get(key) not in (None, "")
            ]
            if selected:
                axis.plot(
                    *zip(*selected, strict=True),
                    "o",
                    color=line.get_color(),
                    markersize=8,
                    fillstyle="none",
                )
        if key == HEADWAY.eval_key and target_headway is not None:
            axis.axhline(target_headway, color="black", linestyle=":", linewidth=0.8)
        axis.set_title(title)
        axis.set_xlabel("environment steps")
    axes[0, 0].legend(fontsize=8)
    figure.suptitle(
        "Learning curves on the validation set (circle: the selected checkpoint)", wrap=True
    )
    return save_figure(figure, path)
