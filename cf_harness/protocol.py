"""The learning protocol's three disjoint sets: training, validation and test.

- **Training** episodes are drawn at random, one per episode, from ``TrainingDistribution``:
  ``ring_ramps`` with random inflow, human drivers' parameters and speed spread, initial
  gaps and speeds and number of controlled vehicles; a share of them a platoon behind a
  random sinusoidal leader. Their SUMO seeds are ``TRAINING_SEED_BASE`` and above.
- **Validation** (``validation_cases``): a fixed handful of episodes drawn from the same
  distribution with its own random stream and seeds (``VALIDATION_SEEDS``). Checkpoint
  selection and every tuning (the tuned CFM baseline, any demonstrator) use these only.
- **Test** (``TEST_SUITES``): the paper's tables, reported over ``TEST_SEEDS``: stochastic
  ``ring_ramps`` (Poisson ramp arrivals, human speed spread) and the bang-bang platoon,
  which no training or validation episode drives. Nothing is selected or tuned on them;
  ``tests/test_protocol.py`` checks that no validation seed or setting is a test one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cf_core.vehicle_types import PROTOCOL_HEADWAYS_S

TEST_SEEDS = (0, 1, 2, 3, 4)
VALIDATION_SEEDS = tuple(range(1001, 1065))  # the i-th validation case has seed 1001 + i
TRAINING_SEED_BASE = 1_000_000  # training episode seeds are at or above this
VALIDATION_STREAM = 20_231  # seed of the random stream that draws the validation cases

# the stochastic traffic of the test suites' ring_ramps (the paper's setup otherwise)
STOCHASTIC_RING_RAMPS = {"inflow_random": True, "human_speed_deviation": 0.1}
# the range of a sine platoon's base speed (m/s) in training and validation episodes; a run
# may start training platoons slower (--platoon-speed-min), the validation set never does
PLATOON_SPEEDS = (10.0, 25.0)
# a platoon's speed amplitude is drawn from 1 m/s up to its base speed less 1 m/s, so no
# base speed below this
PLATOON_SPEED_FLOOR = 2.0
# the platoon holds its initial speed this long before the leader perturbs it, so every
# controller has settled from the common initial gap into its own equilibrium first
PLATOON_SETTLE_S = 60.0


@dataclass(frozen=True)
class Case:
    """One episode: a scenario and its flat setting values (seed and steps included)."""

    scenario: str
    values: dict[str, Any]
    label: str = ""


@dataclass(frozen=True)
class Suite:
    """A table of the paper: its cases, evaluated over ``TEST_SEEDS``."""

    description: str
    cases: tuple[Case, ...]
    target_headway: float
    platoon: bool = False
    waves: bool = False


def _closed_loop(headway: float) -> tuple[Case, ...]:
    return (Case("ring_ramps", {"target_headway": headway, **STOCHASTIC_RING_RAMPS}),)


def _perturbation(headway: float) -> tuple[Case, ...]:
    return (
        Case(
            "platoon",
            {
                "target_headway": headway,
                "leader_profile": "bangbang",
                "leader_start_time": PLATOON_SETTLE_S,
                "steps": 3600 + round(PLATOON_SETTLE_S * 10),
            },
        ),
    )


_LONG, _SHORT = PROTOCOL_HEADWAYS_S
TEST_SUITES: dict[str, Suite] = {
    "closed_loop": Suite(
        f"ring_ramps closed loop, target headway {_LONG:g} s (paper Table II, Figs. 3-5)",
        _closed_loop(_LONG),
        _LONG,
    ),
    "closed_loop_080": Suite(
        f"ring_ramps closed loop, target headway {_SHORT:g} s", _closed_loop(_SHORT), _SHORT
    ),
    "perturbation": Suite(
        f"bang-bang platoon, target headway {_LONG:g} s (Table III, Fig. 6)",
        _perturbation(_LONG),
        _LONG,
        platoon=True,
    ),
    "perturbation_080": Suite(
        f"bang-bang platoon, target headway {_SHORT:g} s (Table IV)",
        _perturbation(_SHORT),
        _SHORT,
        platoon=True,
    ),
    "ring_waves": Suite(
        "ring stop-and-go benchmark with 1 and 4 controlled vehicles",
        (Case("ring", {"num_controlled": 1}, "1 AV"), Case("ring", {"num_controlled": 4}, "4 AVs")),
        _LONG,
        waves=True,
    ),
}


@dataclass(frozen=True)
class TrainingDistribution:
    """Where training episodes come from (and validation cases, with their own stream).

    ``fixed_vehicles``: a centralized agent's joint observation is sized for exactly that
    many controlled vehicles; 0 lets the decentralized policy drive 3 to 7 on the road and
    5 to 10 in a platoon. ``extra``: values every episode takes over (e.g. ``dt``).
    ``platoon_speed_min``: a training platoon's base speed is drawn from it up to
    ``PLATOON_SPEEDS[1]``; the validation set always draws from ``PLATOON_SPEEDS``.
    """

    target_headway: float
    platoon_share: float = 0.3
    steps: int = 3600
    fixed_vehicles: int = 0
    extra: dict[str, Any] = field(default_factory=dict)
    platoon_speed_min: float = PLATOON_SPEEDS[0]

    MOST_VEHICLES = 10  # the largest number of controlled vehicles an episode can have

    def sample(self, rng: np.random.Generator, seed: int) -> Case:
        """One episode's case, drawn with ``rng``, with SUMO seed ``seed``."""
        common = {
            "target_headway": self.target_headway,
            "steps": self.steps,
            "seed": seed,
            "human_headway": round(float(rng.uniform(1.0, 2.0)), 3),
            "human_max_accel": round(float(rng.uniform(0.7, 1.5)), 3),
            "human_comfortable_decel": round(float(rng.uniform(1.0, 2.5)), 3),
            **self.extra,
        }
        if rng.random() < self.platoon_share:
            vehicles = self.fixed_vehicles or int(rng.integers(5, 11))
            speed = round(float(rng.uniform(self.platoon_speed_min, PLATOON_SPEEDS[1])), 2)
            period = round(float(rng.uniform(5.0, 30.0)), 2)
            amplitude = round(float(rng.uniform(1.0, min(5.0, speed - 1.0))), 2)
            values = {
                **common,
                "num_controlled": vehicles,
                "initial_speed": speed,
                "initial_gap": round(float(rng.uniform(10.0, 40.0)), 2),
                "leader_profile": "sine",
                "leader_period": period,
                "leader_amplitude": amplitude,
                "leader_start_time": round(float(rng.uniform(5.0, 30.0)), 2),
            }
            return Case("platoon", values, "sine platoon")
        vehicles = self.fixed_vehicles or int(rng.integers(3, 8))
        values = {
            **common,
            "num_controlled": vehicles,
            "inflow_vph": round(float(rng.uniform(60.0, 400.0)), 1),
            "inflow_random": True,
            "human_speed_deviation": round(float(rng.uniform(0.0, 0.2)), 3),
            "initial_gap": round(float(rng.uniform(5.0, 25.0)), 2),
            "initial_speed": round(float(rng.uniform(5.0, 15.0)), 2),
            "extra_humans": int(rng.integers(0, 6)),
        }
        return Case("ring_ramps", values, "ring_ramps")

    def training_case(self, run_seed: int, episode: int, rng: np.random.Generator) -> Case:
        """The case of training episode ``episode`` of the run seeded ``run_seed``."""
        return self.sample(rng, TRAINING_SEED_BASE + run_seed * 100_003 + episode)

    def validation_cases(
        self, road: int = 2, platoons: int = 2, steps: int = 1800
    ) -> tuple[Case, ...]:
        """The fixed validation set: ``road`` ring_ramps and ``platoons`` sine platoon
        episodes, each ``steps`` long, drawn from a stream of their own."""
        if road + platoons > len(VALIDATION_SEEDS):
            raise ValueError(
                f"the validation set has at most {len(VALIDATION_SEEDS)} cases, "
                f"not {road + platoons}"
            )
        rng = np.random.default_rng(VALIDATION_STREAM)
        fixed = dataclasses.replace(self, steps=steps, platoon_speed_min=PLATOON_SPEEDS[0])
        road_only = dataclasses.replace(fixed, platoon_share=0.0)
        platoon_only = dataclasses.replace(fixed, platoon_share=1.0)
        seeds = iter(VALIDATION_SEEDS)
        cases = [road_only.sample(rng, next(seeds)) for _ in range(road)]
        cases += [platoon_only.sample(rng, next(seeds)) for _ in range(platoons)]
        return tuple(cases)


def evaluation_seeds(count: int) -> tuple[int, ...]:
    """The first ``count`` test seeds (at least 1, at most all of ``TEST_SEEDS``)."""
    if not 1 <= count <= len(TEST_SEEDS):
        raise ValueError(f"the test suites have {len(TEST_SEEDS)} seeds, not {count}")
    return TEST_SEEDS[:count]
