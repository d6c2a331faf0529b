"""Statistics over training seeds (cf_harness/reporting/statistics.py), on hand-made runs."""

from __future__ import annotations

import numpy as np
import pytest

from cf_harness.reporting.statistics import (
    ablation_contrasts,
    contrast_markdown,
    contrast_statistics,
    interval,
    iqm,
    markdown,
    probability_lower,
    score_matrix,
    suite_statistics,
)
from policies.figures import COLLISIONS, HEAD_TO_TAIL, HEADWAY, JERK, UNSAFE_TTC, WORST_PAIRWISE


def summary(
    headway: float, jerk: float, collisions: int = 0, pairwise: float | None = None
) -> dict:
    stability = {} if pairwise is None else {WORST_PAIRWISE.key: pairwise, HEAD_TO_TAIL.key: 0.5}
    return {
        COLLISIONS.key: collisions,
        "string_stability": stability,
        "controlled": {HEADWAY.key: headway, JERK.key: jerk, UNSAFE_TTC.key: 0.0},
    }


def test_the_interquartile_mean_drops_the_outer_quarters():
    # 8 values: the middle 4 are 3, 4, 5, 6
    assert iqm(np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 100.0]])) == pytest.approx(4.5)


def test_the_probability_of_improvement_counts_lower_runs_and_ties_half():
    x = np.array([[1.0], [3.0]])  # two runs, one task
    y = np.array([[2.0], [3.0]])
    # pairs (x, y): 1<2 yes, 1<3 yes, 3<2 no, 3=3 half -> 2.5 / 4
    assert probability_lower(x, y) == pytest.approx(0.625)
    assert probability_lower(y, x) == pytest.approx(0.375)


def random_matrices(count: int, seed: int = 0):
    """Runs x tasks matrices of every small shape, half with ties (a figure like collisions
    takes few values)."""
    rng = np.random.default_rng(seed)
    for index in range(count):
        shape = (int(rng.integers(1, 7)), int(rng.integers(1, 12)))
        if index % 2:
            yield rng.choice([0.0, 0.1, 0.25, 1.0, 3.0], size=shape)
        else:
            yield rng.normal(size=shape)


def test_iqm_and_the_probability_have_the_bits_of_rliable():
    """The own loops give exactly rliable's numbers (not approximately: the same floats)."""
    from rliable import metrics

    matrices = list(random_matrices(600))
    for matrix in matrices:
        assert iqm(matrix) == float(metrics.aggregate_iqm(matrix))
    for x, y in zip(matrices[::2], matrices[1::2], strict=True):
        tasks = min(x.shape[1], y.shape[1])  # the same tasks, any numbers of runs
        x, y = x[:, :tasks], y[:, :tasks]
        assert probability_lower(x, y) == float(metrics.probability_of_improvement(-x, -y))
    x, y = np.array([[0.0, 1.0], [2.0, 1.0]]), np.array([[0.0, 1.0], [2.0, 1.0]])
    assert probability_lower(x, y) == 0.5 == float(metrics.probability_of_improvement(-x, -y))


def test_an_interval_is_the_same_whatever_the_global_generator_holds():
    """rliable resamples with NumPy's global generator: interval() seeds it, and puts the
    caller's state back."""
    runs = {"a": next(random_matrices(1, seed=3)), "b": next(random_matrices(1, seed=4))}
    np.random.seed(1)
    first = interval(runs, iqm, reps=200)
    after = np.random.random()
    np.random.seed(2)
    assert interval(runs, iqm, reps=200) == first
    np.random.seed(1)
    assert np.random.random() == after  # the caller's stream goes on as if not called
    assert first["a"][1] < first["a"][0] < first["a"][2]


def test_a_score_matrix_is_runs_by_tasks_and_absent_figures_are_none():
    groups = {1: [summary(1.3, 0.2), summary(1.5, 0.3)], 0: [summary(1.2, 0.1), summary(1.26, 0.4)]}
    matrix = score_matrix(groups, "headway_error_s", 1.26)
    np.testing.assert_allclose(matrix, [[0.06, 0.0], [0.04, 0.24]], atol=1e-12)  # seed 0 first
    assert score_matrix(groups, WORST_PAIRWISE.key, 1.26) is None
    with pytest.raises(ValueError, match="different numbers of tasks"):
        score_matrix({0: [summary(1, 1)], 1: [summary(1, 1)] * 2}, JERK.key, 1.26)


def test_suite_statistics_give_intervals_that_hold_the_point_and_a_comparison():
    rng = np.random.default_rng(3)
    agent = {
        seed: [summary(1.26 + 0.01 * rng.standard_normal(), 0.1 + 0.01 * seed) for _ in range(4)]
        for seed in range(5)
    }
    rival = {None: [summary(1.5, 0.3) for _ in range(4)]}
    result = suite_statistics({"agent": agent, "rival": rival}, 1.26, "agent", ["rival"], reps=200)
    jerk = result["figures"][JERK.key]
    cell = jerk["rows"]["agent"]
    assert cell["low"] <= cell["value"] <= cell["high"] and cell["low"] < cell["high"]
    assert (cell["runs"], cell["tasks"]) == (5, 4)
    assert jerk["rows"]["rival"]["low"] == jerk["rows"]["rival"]["high"] == pytest.approx(0.3)
    assert jerk["improvement"]["rival"]["p"] == 1.0  # every agent run is smoother
    assert result["figures"][COLLISIONS.key]["improvement"]["rival"]["p"] == 0.5  # all tie
    text = markdown(result, "agent")
    assert "| agent | 5 × 4 |" in text and "P(agent lower than the row)" in text
    assert (
        "| collisions (mean) |" in text and result["figures"][COLLISIONS.key]["aggregate"] == "mean"
    )


def test_one_collision_in_five_episodes_is_a_mean_of_0_2_not_an_iqm_of_0():
    runs = {"model": {None: [summary(1.26, 0.1, collisions=c) for c in (0, 0, 1, 0, 0)]}}
    result = suite_statistics(runs, 1.26, "model", [], reps=50)
    assert result["figures"][COLLISIONS.key]["rows"]["model"]["value"] == pytest.approx(0.2)
    assert result["figures"][JERK.key]["aggregate"] == "iqm"
    matrix = score_matrix(runs["model"], COLLISIONS.key, 1.26)
    assert iqm(matrix) == 0.0  # what the table showed before


CELLS = {
    (True, True): "both",
    (True, False): "inputs",
    (False, True): "reward",
    (False, False): "neither",
}


def test_the_ablation_isolates_one_factor_per_contrast():
    contrasts = ablation_contrasts(CELLS, ("inputs", "reward"))
    assert contrasts == [
        ("inputs", "reward off", "inputs", "neither"),
        ("inputs", "reward on", "both", "reward"),
        ("reward", "inputs off", "reward", "neither"),
        ("reward", "inputs on", "both", "inputs"),
    ]
    # headway errors 0.5 / 0.1 / 0.3 / 0.2 and jerks 0.1 / 0.3 / 0.2 / 0.4: the inputs help
    # the headway without the reward and hurt it with it; both parts smooth every pairing
    values = {
        "both": (1.76, 0.1),
        "inputs": (1.36, 0.3),
        "reward": (1.56, 0.2),
        "neither": (1.46, 0.4),
    }
    runs = {name: {seed: [summary(*values[name])] * 3 for seed in range(3)} for name in values}
    effects = contrast_statistics(runs, 1.26, contrasts, reps=50)
    headway = {key: cell["p"] for key, cell in effects["headway_error_s"]["contrasts"].items()}
    assert headway == {
        "inputs | reward off | inputs | neither": 1.0,
        "inputs | reward on | both | reward": 0.0,
        "reward | inputs off | reward | neither": 0.0,
        "reward | inputs on | both | inputs": 0.0,
    }
    assert {c["p"] for c in effects[JERK.key]["contrasts"].values()} == {1.0}
    assert WORST_PAIRWISE.key not in effects  # no platoon in these runs
    text = contrast_markdown(effects, contrasts)
    assert "| inputs | reward on | both | reward | 0.00 [0.00, 0.00] | 1.00 [1.00, 1.00] |" in text
    # a cell not trained drops the two contrasts it is in, and nothing else
    del runs["reward"]
    left = contrast_statistics(runs, 1.26, contrasts, reps=50)[JERK.key]["contrasts"]
    assert sorted(left) == [
        "inputs | reward off | inputs | neither",
        "reward | inputs on | both | inputs",
    ]
    assert contrast_statistics({"both": runs["both"]}, 1.26, contrasts, reps=50) == {}
