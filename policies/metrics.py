"""Safety, efficiency, comfort and stability measures (DESIGN.md section 6; paper eqs. 4-6, 13-15).

One definition of each: the recorder node, the direct runner, the evaluation and the
reward all call these.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import overload

import numpy as np
import numpy.typing as npt

from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S
from policies.figures import StringStability

TTC_SAFETY_THRESHOLD_S = 4.0  # eq. 13: TTC at or below this is penalised
HEADWAY_MIN_SPEED = 1.0  # headway is defined only from this speed (m/s)
PAPER_LOGNORMAL_MU = 0.4226  # eq. 14, mode about 1.26 s
PAPER_LOGNORMAL_SIGMA = 0.4365
PAPER_TARGET_HEADWAY_S = HUMAN_TIME_HEADWAY_S
JERK_COMFORT_SCALE = 3600.0  # eq. 15
CLOSING_SPEED_EPSILON = 1e-6  # m/s; below, equal speeds up to rounding are not "closing"


def time_to_collision(gap: float, speed: float, leader_speed: float) -> float:
    """TTC = gap / (v - v_leader) while closing in (eq. 4); ``math.inf`` otherwise.

    A closing speed below ``CLOSING_SPEED_EPSILON`` is floating-point noise between equal
    speeds, not an approach (it would give TTCs of 1e15 s).
    """
    closing = speed - leader_speed
    if closing <= CLOSING_SPEED_EPSILON:
        return math.inf
    return max(gap, 0.0) / closing


def time_headway(gap: float, leader_length: float, speed: float) -> float | None:
    """H = (gap + leader length) / v (eq. 5); None below ``HEADWAY_MIN_SPEED``."""
    if speed < HEADWAY_MIN_SPEED:
        return None
    return (gap + leader_length) / speed


@overload
def jerk(accel: float, previous_accel: float, dt: float) -> float: ...
@overload
def jerk(
    accel: npt.NDArray[np.float64], previous_accel: npt.NDArray[np.float64], dt: float
) -> npt.NDArray[np.float64]: ...
def jerk(
    accel: float | npt.NDArray[np.float64],
    previous_accel: float | npt.NDArray[np.float64],
    dt: float,
) -> float | npt.NDArray[np.float64]:
    """(a_t - a_{t-1}) / dt (eq. 6)."""
    return (accel - previous_accel) / dt


def safety_term(ttc: float) -> float:
    """f_safety = ln(TTC / 4) for 0 < TTC <= 4, else 0 (eq. 13). A TTC so small that TTC / 4
    underflows to 0 (a subnormal gap) takes the logarithm of the smallest normal float."""
    if 0.0 < ttc <= TTC_SAFETY_THRESHOLD_S:
        return math.log(max(ttc / TTC_SAFETY_THRESHOLD_S, sys.float_info.min))
    return 0.0


def lognormal_mu(target_headway: float) -> float:
    """mu of eq. 14 moved so the mode sits at ``target_headway`` (the paper's mu at 1.26 s)."""
    return PAPER_LOGNORMAL_MU + math.log(target_headway / PAPER_TARGET_HEADWAY_S)


def efficiency_mode(
    target_headway: float = PAPER_TARGET_HEADWAY_S, sigma: float = PAPER_LOGNORMAL_SIGMA
) -> float:
    """Where eq. 14's log-normal peaks: exp(mu - sigma^2) (1.261 s at the paper's mu)."""
    return math.exp(lognormal_mu(target_headway) - sigma**2)


def efficiency_term(
    headway: float | None,
    target_headway: float = PAPER_TARGET_HEADWAY_S,
    sigma: float = PAPER_LOGNORMAL_SIGMA,
) -> float:
    """f_eff = log-normal pdf of the headway (eq. 14); 0 where the headway is undefined."""
    if headway is None or headway <= 0.0:
        return 0.0
    mu = lognormal_mu(target_headway)
    return math.exp(-((math.log(headway) - mu) ** 2) / (2.0 * sigma**2)) / (
        math.sqrt(2.0 * math.pi) * headway * sigma
    )


@overload
def comfort_term(jerk_value: float) -> float: ...
@overload
def comfort_term(jerk_value: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
def comfort_term(jerk_value: float | npt.NDArray[np.float64]) -> float | npt.NDArray[np.float64]:
    """f_comfort = -jerk^2 / 3600 (eq. 15)."""
    return -(jerk_value**2) / JERK_COMFORT_SCALE


def perturbation_amplitude(speeds: Sequence[float]) -> float:
    """||v - mean(v)||_2 of one vehicle's speed series."""
    values = np.asarray(speeds, dtype=float)
    if values.size == 0:
        return 0.0
    return float(np.linalg.norm(values - values.mean()))


def string_stability(platoon_speeds: Sequence[Sequence[float]]) -> StringStability:
    """Amplification of the speed perturbation along a platoon (leader first).

    ``amplification[i]`` = ||v_i - mean||_2 / ||v_leader - mean||_2; ``head_to_tail`` is the
    last vehicle's value and ``worst_pairwise`` the largest ratio between consecutive
    vehicles. Below 1: the perturbation shrinks (string stable).
    """
    amplitudes = [perturbation_amplitude(s) for s in platoon_speeds]
    if len(amplitudes) < 2 or amplitudes[0] <= 0.0:
        # the keys are HEAD_TO_TAIL's and WORST_PAIRWISE's (StringStability, checked by mypy)
        return {"head_to_tail": None, "worst_pairwise": None, "amplification": []}
    ratios = [
        amplitudes[i] / amplitudes[i - 1] if amplitudes[i - 1] > 0.0 else math.inf
        for i in range(1, len(amplitudes))
    ]
    amplification = [a / amplitudes[0] for a in amplitudes[1:]]
    return {
        "head_to_tail": amplification[-1],
        "worst_pairwise": max(ratios),
        "amplification": amplification,
    }


def speed_spread_mean(speeds: npt.NDArray[np.float64]) -> float:
    """The ring's speed spread (``policies.figures.SPEED_SPREAD``): the mean over the second
    half of the run of the speed std across all vehicles (``speeds``: steps x vehicles, NaN
    where a vehicle is absent)."""
    half = speeds[len(speeds) // 2 :]
    return float(np.nanmean(np.nanstd(half, axis=1)))
