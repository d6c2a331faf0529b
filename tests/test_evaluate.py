"""evaluate.py on a shortened suite and plot.py on a bag recorded here."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from in_process import call_main
from policies.figures import (
    COLLISIONS,
    HEAD_TO_TAIL,
    HEADWAY,
    JERK,
    SPEED_SPREAD,
    UNSAFE_TTC,
    WORST_PAIRWISE,
)

ROOT = Path(__file__).resolve().parent.parent


def run(script, *args, timeout=600):
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.slow
@pytest.mark.parametrize("direct", [True, False])
def test_evaluate_writes_tables_json_and_figures(tmp_path, direct):
    # two seeds in process; one through the graph, its two runs at once (--jobs 2), each in
    # its own process and ROS domain
    seeds = 2 if direct else 1
    result = run(
        "evaluate.py",
        "--suite",
        "perturbation",
        "--steps",
        "400",
        "--seeds",
        str(seeds),
        "--models",
        "idm,bcm",
        "--out",
        str(tmp_path),
        *(["--direct"] if direct else ["--jobs", "2"]),
    )
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "perturbation"
    table = json.loads((folder / "table.json").read_text())
    assert set(table["table"]) == {"idm", "bcm"}
    assert table["table"]["idm"][HEADWAY.key]["n"] == seeds
    assert table["mode"] == ("direct" if direct else "ros")
    text = (folder / "table.md").read_text()
    assert "| idm |" in text and "| bcm |" in text and "Produced by `scripts/evaluate.py" in text
    assert "The paper's figures" in text
    for name in (
        "ttc_distribution",
        "headway_over_time",
        "accel_over_time",
        "space_time",
        "string_stability",
    ):
        assert (folder / f"{name}.png").stat().st_size > 5000
    assert len(list((folder / "summaries").glob("*.json"))) == 2 * seeds
    if not direct:
        assert len(list((folder / "bags").glob("*/metadata.yaml"))) == 2


@pytest.mark.slow
def test_runs_side_by_side_give_the_same_table_in_the_same_order(tmp_path):
    tables = []
    for jobs in ("1", "3"):
        result = run(
            "evaluate.py",
            "--suite",
            "perturbation_080",
            "--direct",
            "--steps",
            "300",
            "--models",
            "bcm,idm,cfm",
            "--seeds",
            "1",
            "--jobs",
            jobs,
            "--out",
            str(tmp_path / jobs),
        )
        assert result.returncode == 0, result.stderr
        tables.append(
            json.loads((tmp_path / jobs / "perturbation_080" / "table.json").read_text())["table"]
        )
        assert [line.split("]")[0] for line in result.stderr.splitlines() if "[" in line] == [
            "perturbation_080 [1/3",
            "perturbation_080 [2/3",
            "perturbation_080 [3/3",
        ]
    assert list(tables[0]) == list(tables[1]) == ["bcm", "idm", "cfm"]
    assert tables[0] == tables[1]
    bad = call_main("evaluate", "--suite", "perturbation", "--jobs", "0")
    assert bad.returncode == 2
    assert bad.stderr.strip() == "evaluate.py: error: --jobs must be at least 1"


def test_ring_waves_suite_direct(tmp_path):
    result = run(
        "evaluate.py",
        "--suite",
        "ring_waves",
        "--direct",
        "--steps",
        "300",
        "--models",
        "idm",
        "--seeds",
        "1",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    table = json.loads((tmp_path / "ring_waves" / "table.json").read_text())["table"]
    assert set(table) == {"idm (1 AV)", "idm (4 AVs)"}
    assert table["idm (1 AV)"][SPEED_SPREAD.key]["mean"] > 0.0
    assert (tmp_path / "ring_waves" / "speed_spread.png").stat().st_size > 5000


def test_plot_draws_from_a_bag_recorded_here(tmp_path):
    bag, summary = tmp_path / "bag", tmp_path / "summary.json"
    recorded = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "run.py"),
            "--scenario",
            "platoon",
            "-p",
            "num_controlled:=3",
            "--steps",
            "300",
            "--bag",
            str(bag),
            "--summary",
            str(summary),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert recorded.returncode == 0, recorded.stderr
    result = run("plot.py", str(bag), "--out", str(tmp_path / "plots"))
    assert result.returncode == 0, result.stderr
    for name in ("ttc_distribution", "headway_over_time", "accel_over_time", "space_time"):
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 5000
    bad = call_main("plot", str(tmp_path / "missing"))
    assert bad.returncode == 2 and "does not exist" in bad.stderr


@pytest.mark.slow
def test_learned_rows_span_their_training_seeds_and_the_tuned_cfm_is_a_row(tmp_path):
    from cf_harness.tuned import seed_checkpoints

    trained = seed_checkpoints("bcm_dlrl", 1.26)
    assert len(trained) >= 3  # the protocol's training seeds are committed
    result = run(
        "evaluate.py",
        "--suite",
        "closed_loop",
        "--direct",
        "--steps",
        "300",
        "--seeds",
        "1",
        "--models",
        "cfm (tuned),bcm_dlrl",
        "--jobs",
        "2",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    table = json.loads((tmp_path / "closed_loop" / "table.json").read_text())
    assert table["seeds"] == [0]
    learned = table["table"]["bcm_dlrl"][HEADWAY.key]
    assert learned["training_seeds"] == len(trained) and learned["n"] == len(trained)
    assert len(learned["training_means"]) == len(trained)
    summaries = sorted(p.name for p in (tmp_path / "closed_loop" / "summaries").glob("*.json"))
    learned_runs = [name for name in summaries if name.startswith("bcm_dlrl-train")]
    assert len(learned_runs) == len(trained), summaries
    assert all(name.endswith("-seed0.json") for name in learned_runs), summaries
    tuned = json.loads(
        (tmp_path / "closed_loop" / "summaries" / "cfm_tuned-seed0.json").read_text()
    )
    gains = json.loads((ROOT / "policies" / "tuned" / "cfm_h1.26.json").read_text())
    assert tuned["params"]["controllers"]["cfm"]["gap_gain"] == gains["parameters"]["gap_gain"]
    assert table["table"]["cfm (tuned)"][HEADWAY.key]["training_std"] is None


def test_quality_check_gives_a_verdict_per_training_seed(tmp_path):
    def cell(*means):
        return {
            "mean": sum(means) / len(means),
            "std": 0.0,
            "n": len(means),
            "training_std": None,
            "training_seeds": len(means),
            "training_means": list(means),
        }

    classical = {
        HEADWAY.key: cell(2.0),
        JERK.key: cell(0.30),
        UNSAFE_TTC.key: cell(0.001),
        COLLISIONS.key: cell(0.0),
        WORST_PAIRWISE.key: cell(0.9),
        HEAD_TO_TAIL.key: cell(0.1),
    }
    table = {
        "idm": classical,
        "gipps": classical,
        "bcm": classical,
        "cfm": classical,
        # seed 0 meets every goal; seed 1 is too slow and jerkier than the classical
        "bcm_dlrl": {
            HEADWAY.key: cell(1.30, 1.60),
            JERK.key: cell(0.2, 0.4),
            UNSAFE_TTC.key: cell(0.0, 0.0),
            COLLISIONS.key: cell(0.0, 0.0),
            WORST_PAIRWISE.key: cell(0.8, 0.95),
            HEAD_TO_TAIL.key: cell(0.1, 0.2),
        },
    }
    folder = tmp_path / "perturbation"
    folder.mkdir()
    (folder / "table.json").write_text(
        json.dumps({"table": table, "seeds": [0, 1, 2, 3, 4], "mode": "direct", "commit": "abc"})
    )
    result = run("quality_check.py", "--results", str(tmp_path))
    assert result.returncode == 0, result.stderr
    rows = {
        line.split(" | ")[0].lstrip("| "): line.split(" | ")[1:3]
        for line in result.stdout.splitlines()
        if line.startswith("| ") and "|---" not in line
    }
    assert rows["zero collisions"] == ["PASS", "✓ ✓"]
    assert rows["headway within 10 % of 1.26 s (1.134-1.386)"] == ["MISS", "✓ ✗"]
    assert rows["mean abs jerk below every classical model's (best: idm 0.300)"] == ["MISS", "✓ ✗"]
    assert rows["worst pairwise amplification below 1"] == ["PASS", "✓ ✓"]
    assert rows["TTC < 4 s share no larger than idm's (0.0010)"] == ["PASS", "✓ ✓"]
    missing = call_main("quality_check", "--results", str(tmp_path / "nothing"))
    assert missing.returncode == 2 and "no test table" in missing.stderr


def test_quality_check_leaves_another_recipes_run_to_that_recipe():
    """cfm_dlrl has no follower to drop: its row in the dropout tables is the learnable run,
    judged in the learnable block, not again in the dropout one."""
    shared, own = (
        call_main(
            "quality_check",
            *("--results", str(ROOT / "results" / "dropout"), "--agents", "cfm_dlrl"),
            *("--recipe", recipe),
        )
        for recipe in ("dropout", "learnable")
    )
    assert shared.returncode == 2 and "no test table" in shared.stderr
    assert own.returncode == 0, own.stderr
    assert "### cfm_dlrl (learnable), closed_loop:" in own.stdout


def test_scaling_figures_by_hand(tmp_path):
    """The scaling curve's message count and linear fit against values worked by hand."""
    from cf_harness.reporting.scaling import (
        graph_bound,
        linear_cost,
        messages_per_step,
        scaling_figure,
    )

    # 5 controlled: 5 states + 5 commands + snapshot written, 5 + 5 + 1 taken (no /clock)
    assert messages_per_step("container", 5) == 22
    assert messages_per_step("processes", 100) == 402
    assert messages_per_step("direct", 100) == 0
    # 2 s of bridge CPU over 1000 steps at 400 steps/s: 2 of each 2.5 ms; 4.4 ms of CPU in
    # all over 22 messages: 200 µs each
    assert graph_bound(
        {"bridge": 2.0, "controller_container": 1.6, "recorder": 0.8},
        1000,
        400.0,
        "container",
        5,
        2,
    ) == (
        "bridge: 2.00 CPU ms per 2.50 ms step (80% of a core); all 3 processes: 4.40 CPU ms "
        "per step (1.8 of 2 cores); 22 DDS messages per step, 200 µs of CPU each"
    )
    fixed, per_vehicle = linear_cost([10, 20, 40], [3.0, 5.0, 9.0])  # 1 + 0.2 n exactly
    assert fixed == pytest.approx(1.0) and per_vehicle == pytest.approx(0.2)
    assert all(math.isnan(v) for v in linear_cost([10], [3.0]))
    rows = {
        "direct": [
            {"vehicles": 10, "steps_per_s": 100.0, "cpu_ms_per_step": 10.0},
            {"vehicles": 50, "steps_per_s": 20.0, "cpu_ms_per_step": 50.0},
        ],
        "processes": [{"vehicles": 10, "skipped": "does not fit"}],
    }
    assert scaling_figure(rows, tmp_path / "scaling.png").stat().st_size > 0
