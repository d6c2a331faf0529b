"""The registry of an episode summary's figures: key, labels, unit, which way is better.

Every table, report, validation score and test names a figure by its key here and takes
its label, unit and digits from here, so a figure is spelt once. The figures themselves
are computed where they are defined: the pooled per-vehicle ones in
``policies.episode_metrics`` (typed as ``PooledFigures``), string stability in
``policies.metrics.string_stability``, the ring's speed spread in
``policies.metrics.speed_spread_mean``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NotRequired, TypedDict

LOWER = "lower"
HIGHER = "higher"
TARGET = "target"  # closest to the target headway is best

CONTROLLED = "controlled"  # summary["controlled"][key]: pooled over vehicles
SUMMARY = "summary"  # summary[key]
STRING_STABILITY = "string_stability"  # summary["string_stability"][key] (a platoon)

EVAL_PREFIX = "eval_"  # a training run's evaluation rows: eval_<key> (cf_harness.training)


@dataclass(frozen=True)
class Figure:
    """One figure of a summary."""

    key: str
    label: str  # the documents' column label, unit included
    short: str  # the terminal tables' label (at most 11 characters)
    unit: str
    better: str  # LOWER, HIGHER or TARGET
    source: str = CONTROLLED
    digits: int = 3  # decimals in the documents' tables

    def value(self, summary: Mapping[str, Any]) -> float | None:
        """The figure of one episode summary (None: not measured in it)."""
        if self.source == CONTROLLED:
            value = summary["controlled"].get(self.key)
        elif self.source == STRING_STABILITY:
            value = (summary.get(STRING_STABILITY) or {}).get(self.key)
        else:
            value = summary.get(self.key)
        return None if value is None else float(value)

    @property
    def eval_key(self) -> str:
        """The figure's column in a training run's evaluation rows (``eval_<key>``)."""
        return EVAL_PREFIX + self.key

    def cell(self, value: float | None) -> str:
        """The value as the documents print it."""
        return "-" if value is None else f"{value:.{self.digits}f}"


HEADWAY = Figure("headway_mean_s", "headway s", "headway s", "s", TARGET)
JERK = Figure("jerk_abs_mean", "mean abs jerk m/s³", "|jerk|", "m/s³", LOWER)
TTC_MIN = Figure("ttc_min_s", "TTC min s", "TTC min s", "s", HIGHER)
TTC_P5 = Figure("ttc_p5_s", "TTC p5 s", "TTC p5 s", "s", HIGHER)
TTC_MEDIAN = Figure("ttc_median_s", "TTC median s", "TTC med s", "s", HIGHER)
UNSAFE_TTC = Figure("unsafe_ttc_share", "share TTC<4 s", "TTC<4 share", "", LOWER, digits=4)
SAFETY = Figure("safety_mean", "mean f_safety", "safety", "", HIGHER)
SPEED = Figure("speed_mean", "speed m/s", "speed m/s", "m/s", HIGHER)
COLLISIONS = Figure("collisions", "collisions", "collisions", "", LOWER, SUMMARY)
HEAD_TO_TAIL = Figure("head_to_tail", "head-to-tail", "head-tail", "", LOWER, STRING_STABILITY)
WORST_PAIRWISE = Figure(
    "worst_pairwise", "worst pairwise", "worst pair", "", LOWER, STRING_STABILITY
)
SPEED_SPREAD = Figure("speed_spread_mean", "speed spread m/s", "spread m/s", "m/s", LOWER, SUMMARY)

_ALL = (
    HEADWAY,
    JERK,
    TTC_MIN,
    TTC_P5,
    TTC_MEDIAN,
    UNSAFE_TTC,
    SAFETY,
    SPEED,
    COLLISIONS,
    HEAD_TO_TAIL,
    WORST_PAIRWISE,
    SPEED_SPREAD,
)
FIGURES: dict[str, Figure] = {figure.key: figure for figure in _ALL}


def figure(key: str) -> Figure:
    """The registered figure ``key`` (a KeyError names the known ones)."""
    try:
        return FIGURES[key]
    except KeyError:
        raise KeyError(f"unknown figure '{key}' (known: {', '.join(FIGURES)})") from None


def figures(*keys: str) -> tuple[Figure, ...]:
    """The registered figures ``keys``, in that order."""
    return tuple(figure(key) for key in keys)


class PooledFigures(TypedDict):
    """``summary["controlled"]`` and each ``summary["vehicles"][id]``: the figures pooled
    over the steps of one or several vehicles (``policies.episode_metrics``)."""

    samples: int
    headway_mean_s: float | None
    jerk_abs_mean: float | None
    ttc_min_s: float | None
    ttc_p5_s: float | None
    ttc_median_s: float | None
    unsafe_ttc_share: float | None
    safety_mean: float | None
    speed_mean: float | None


class StringStability(TypedDict):
    """``summary["string_stability"]`` of a platoon (``policies.metrics.string_stability``):
    ``HEAD_TO_TAIL`` and ``WORST_PAIRWISE`` (None for a platoon with no perturbation), and
    each follower's amplification, leader first."""

    head_to_tail: float | None
    worst_pairwise: float | None
    amplification: list[float]


class EpisodeFigures(TypedDict):
    """What ``policies.episode_metrics.EpisodeMetrics.summary`` gives a run's summary: the
    pooled figures of the controlled vehicles and of each vehicle and, on a platoon, its
    string stability."""

    controlled: PooledFigures
    vehicles: dict[str, PooledFigures]
    string_stability: NotRequired[StringStability]
