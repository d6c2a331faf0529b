"""Small geometry helpers for writing edge shapes."""

from __future__ import annotations

import math


def arc(
    center: tuple[float, float], radius: float, start_deg: float, end_deg: float, points: int = 24
) -> list[tuple[float, float]]:
    """Points on a circular arc from ``start_deg`` to ``end_deg`` (counter-clockwise if
    end > start)."""
    cx, cy = center
    out = []
    for i in range(points + 1):
        angle = math.radians(start_deg + (end_deg - start_deg) * i / points)
        out.append((cx + radius * math.cos(angle), cy + radius * math.sin(angle)))
    return out


def shape_attribute(points: list[tuple[float, float]]) -> str:
    """SUMO ``shape`` attribute text."""
    return " ".join(f"{x:.3f},{y:.3f}" for x, y in points)
