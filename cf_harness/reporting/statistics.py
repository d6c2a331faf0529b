"""Statistics over training seeds that hold: interquartile means with stratified bootstrap
confidence intervals, and the probability of improvement (rliable; Agarwal et al. 2021).

A suite's result for one row is a score matrix per figure: one row per training seed (a
classical model is one "run"), one column per task, a task being one test case and test
seed. The interquartile mean (IQM) pools the matrix (the mean for collisions, rare events a
trimmed mean would hide: ``AGGREGATES``); its 95 % interval comes from the stratified
bootstrap over runs within each task. ``P(A < B)``, the probability of
improvement, is the chance that a run of A has a lower (better) figure than a run of B on
the same task, averaged over tasks (ties count half); its interval is bootstrapped the same
way. Every figure here is lower-is-better; the headway error is |mean headway - target|.
A classical model is one deterministic run per test seed, so its interval has no width:
the bootstrap resamples runs (training seeds), not tasks.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from policies.figures import COLLISIONS, HEADWAY, JERK, LOWER, UNSAFE_TTC, WORST_PAIRWISE, Figure

REPS = 2000  # bootstrap replications (interval ends move by ~1e-3 at 2000)
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0  # the intervals are reproducible


def headway_error(summary: Mapping, target: float) -> float | None:
    headway = HEADWAY.value(summary)
    return None if headway is None else abs(headway - target)


def _registered(registered: Figure) -> tuple[str, str, Callable[[Mapping, float], float | None]]:
    """A lower-is-better figure of the registry (policies.figures) as a statistic."""
    assert registered.better == LOWER, registered.key
    return registered.key, registered.label, lambda summary, _target: registered.value(summary)


# (key, label, value of one summary); lower is better for every one: the headway as its
# distance to the target, the others as the registry defines them
FIGURES: tuple[tuple[str, str, Callable[[Mapping, float], float | None]], ...] = (
    ("headway_error_s", "headway error s", headway_error),
    *(_registered(f) for f in (JERK, UNSAFE_TTC, COLLISIONS, WORST_PAIRWISE)),
)

# label -> training seed (None: a classical model) -> its summaries over the suite's tasks
Runs = Mapping[str, Mapping[Any, Sequence[Mapping]]]


def score_matrix(
    groups: Mapping[Any, Sequence[Mapping]], figure: str, target: float
) -> np.ndarray | None:
    """(runs, tasks) of one figure; None when any run lacks it (e.g. no platoon)."""
    value = next(f for key, _, f in FIGURES if key == figure)
    rows = []
    for seed in sorted(groups, key=lambda s: -1 if s is None else s):
        row = [value(summary, target) for summary in groups[seed]]
        if any(v is None or not np.isfinite(v) for v in row):
            return None
        rows.append(row)
    if len({len(row) for row in rows}) != 1:
        raise ValueError(f"{figure}: the runs cover different numbers of tasks")
    return np.asarray(rows, dtype=float)


IQM_CUT = 0.25  # the share cut off at each end (rliable's aggregate_iqm)


def iqm(matrix: np.ndarray) -> float:
    """The interquartile mean of every run on every task.

    rliable's ``aggregate_iqm`` (scipy's ``trim_mean`` at 25 % over all entries) computed
    the way scipy computes it, the same partition and mean, so the same bits
    (tests/test_statistics.py), without scipy's argument handling on every call: that was
    97 % of a suite's bootstrap (2000 replications per row and figure)."""
    scores = np.asarray(matrix, dtype=float).ravel()
    low = int(IQM_CUT * scores.size)
    high = scores.size - low
    return float(np.mean(np.partition(scores, (low, high - 1))[low:high]))


def mean(matrix: np.ndarray) -> float:
    """The mean of every run on every task."""
    return float(np.mean(matrix))


# collisions are rare events whose count is itself a goal (zero): the IQM would trim them away
# (one collision in five episodes has an IQM of 0), so their aggregate is the mean
AGGREGATES: dict[str, Callable[[np.ndarray], float]] = {COLLISIONS.key: mean}


def aggregate(figure: str) -> Callable[[np.ndarray], float]:
    """How ``figure``'s scores are pooled: ``iqm`` unless ``AGGREGATES`` says otherwise."""
    return AGGREGATES.get(figure, iqm)


def interval(
    matrices: Mapping[str, Any], func: Callable[..., float], reps: int = REPS
) -> dict[str, tuple]:
    """Point estimate and 95 % stratified bootstrap interval of ``func`` per key.

    rliable's ``StratifiedBootstrap`` draws its resamples from NumPy's global generator
    (``np.random.choice``), not from the ``random_state`` it is given, so the global one is
    seeded with ``BOOTSTRAP_SEED`` for the call (and put back after): the same runs give
    the same interval in every process (before, each process drew its own)."""
    from rliable import library

    state = np.random.get_state()
    np.random.seed(BOOTSTRAP_SEED)
    try:
        with warnings.catch_warnings():  # arch's note on RandomState, which rliable passes
            warnings.simplefilter("ignore", FutureWarning)
            points, intervals = library.get_interval_estimates(
                dict(matrices),
                lambda *m: np.array([func(*m)]),
                reps=reps,
                confidence_interval_size=CONFIDENCE,
                random_state=np.random.RandomState(BOOTSTRAP_SEED),
            )
    finally:
        np.random.set_state(state)
    return {
        key: (float(points[key][0]), float(intervals[key][0, 0]), float(intervals[key][1, 0]))
        for key in matrices
    }


def probability_lower(x: np.ndarray, y: np.ndarray) -> float:
    """P(a run of x has a lower figure than a run of y on the same task), ties half.

    rliable's ``probability_of_improvement(-x, -y)``: per task the Mann-Whitney U of x
    below y over the number of pairs (0.5 where the columns are equal), averaged over the
    tasks. U is counted pair by pair here, where scipy sums ranks: both are exact
    half-integers, so the result has the same bits (tests/test_statistics.py)."""
    probabilities = []
    for task in range(x.shape[1]):
        a, b = x[:, task], y[:, task]
        if np.array_equal(a, b):
            probabilities.append(0.5)
            continue
        below, tied = a[:, None] < b[None, :], a[:, None] == b[None, :]
        u = float(below.sum()) + 0.5 * float(tied.sum())
        probabilities.append(u / (len(a) * len(b)))
    return float(np.mean(probabilities))


def suite_statistics(
    runs: Runs, target: float, focus: str, rivals: Sequence[str], reps: int = REPS
) -> dict[str, Any]:
    """Per figure: every row's IQM (or mean) with its interval, and ``focus``'s probability of
    improvement over each of ``rivals`` that the suite has (``reps`` replications)."""
    out: dict[str, Any] = {"reps": reps, "confidence": CONFIDENCE, "figures": {}}
    for figure, label, _ in FIGURES:
        matrices = {
            name: m
            for name, groups in runs.items()
            if (m := score_matrix(groups, figure, target)) is not None
        }
        if not matrices:
            continue
        entry: dict[str, Any] = {
            "label": label,
            "aggregate": aggregate(figure).__name__,
            "rows": {},
            "improvement": {},
        }
        for name, (point, low, high) in interval(matrices, aggregate(figure), reps).items():
            entry["rows"][name] = {
                "value": point,
                "low": low,
                "high": high,
                "runs": int(matrices[name].shape[0]),
                "tasks": int(matrices[name].shape[1]),
            }
        if focus in matrices:
            pairs = {
                rival: (matrices[focus], matrices[rival])
                for rival in rivals
                if rival in matrices and rival != focus
            }
            if pairs:
                for rival, (point, low, high) in interval(pairs, probability_lower, reps).items():
                    entry["improvement"][rival] = {"p": point, "low": low, "high": high}
        out["figures"][figure] = entry
    return out


def interval_cell(cell: Mapping[str, float] | None, point: str, digits: int) -> str:
    """'0.316 [0.288, 0.349]': a point estimate and its interval ('-' when absent)."""
    if cell is None:
        return "-"
    return f"{cell[point]:.{digits}f} [{cell['low']:.{digits}f}, {cell['high']:.{digits}f}]"


def markdown(statistics: Mapping[str, Any], focus: str) -> str:
    """The statistics as tables: IQM (or mean) [95 % CI] per row and figure, then
    P(improve)."""
    figures = statistics["figures"]
    names = sorted({n for f in figures.values() for n in f["rows"]})
    heads = [
        f["label"] + (f" ({f['aggregate']})" if f["aggregate"] != "iqm" else "")
        for f in figures.values()
    ]
    lines = [
        "| row | runs × tasks | " + " | ".join(heads) + " |",
        "|---|---|" + "---|" * len(figures),
    ]
    for name in names:
        shape = next(
            (
                f"{f['rows'][name]['runs']} × {f['rows'][name]['tasks']}"
                for f in figures.values()
                if name in f["rows"]
            ),
            "-",
        )
        cells = [interval_cell(f["rows"].get(name), "value", 3) for f in figures.values()]
        lines.append(f"| {name} | {shape} | " + " | ".join(cells) + " |")
    rivals = sorted({r for f in figures.values() for r in f["improvement"]})
    if rivals:
        lines += [
            "",
            f"P({focus} lower than the row) [95 % CI], per figure:",
            "",
            "| rival | " + " | ".join(f["label"] for f in figures.values()) + " |",
            "|---|" + "---|" * len(figures),
        ]
        for rival in rivals:
            cells = [interval_cell(f["improvement"].get(rival), "p", 2) for f in figures.values()]
            lines.append(f"| {rival} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# one factor of a 2 x 2 ablation switched on against off, the other held: (factor, the
# level held, the row with the factor, the row without it)
Contrast = tuple[str, str, str, str]


def ablation_contrasts(
    cells: Mapping[tuple[bool, bool], str], factors: tuple[str, str]
) -> list[Contrast]:
    """The four single-factor contrasts of a 2 x 2 ablation, ``cells`` mapping (first
    factor on, second factor on) to a row's label: each factor on against off, once with
    the other factor off and once with it on. Only these pairs isolate one factor; the
    diagonal (both against neither) does not."""
    contrasts = []
    for index, factor in enumerate(factors):
        other = factors[1 - index]
        for held in (False, True):
            on, off = ((True, held), (False, held)) if index == 0 else ((held, True), (held, False))
            contrasts.append((factor, f"{other} {'on' if held else 'off'}", cells[on], cells[off]))
    return contrasts


def contrast_statistics(
    runs: Runs, target: float, contrasts: Sequence[Contrast], reps: int = REPS
) -> dict[str, Any]:
    """Per figure, each contrast whose two rows ``runs`` has: P(the row with the factor
    lower than the row without it) with its interval; empty when no contrast has both."""
    out: dict[str, Any] = {}
    for figure, label, _ in FIGURES:
        pairs = {}
        for contrast in contrasts:
            _, _, with_, without = contrast
            if with_ in runs and without in runs:
                x = score_matrix(runs[with_], figure, target)
                y = score_matrix(runs[without], figure, target)
                if x is not None and y is not None:
                    pairs[" | ".join(contrast)] = (x, y)
        if pairs:
            estimates = interval(pairs, probability_lower, reps)
            out[figure] = {
                "label": label,
                "contrasts": {
                    key: dict(zip(("p", "low", "high"), estimates[key], strict=True))
                    for key in pairs
                },
            }
    return out


def contrast_markdown(statistics: Mapping[str, Any], contrasts: Sequence[Contrast]) -> str:
    """The ablation's contrasts as one table: a row per contrast, a column per figure."""
    figures = list(statistics.values())
    lines = [
        "P(the row with the factor lower than the row without it) [95 % CI]; above 0.5 "
        "the factor helps on that figure:",
        "",
        "| factor | held | with | without | " + " | ".join(f["label"] for f in figures) + " |",
        "|---|---|---|---|" + "---|" * len(figures),
    ]
    for contrast in contrasts:
        key = " | ".join(contrast)
        if any(key in f["contrasts"] for f in figures):
            cells = [interval_cell(f["contrasts"].get(key), "p", 2) for f in figures]
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
