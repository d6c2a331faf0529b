"""evaluate.py on a shortened suite and plot.py on a bag recorded here."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run(script, *args, timeout=600):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("direct", [True, False])
def test_evaluate_writes_tables_json_and_figures(tmp_path, direct):
    # the graph's four runs two at a time: each in its own process and ROS domain
    result = run("evaluate.py", "--suite", "perturbation", "--steps", "400", "--seeds", "2",
                 "--models", "idm,bcm", "--out", str(tmp_path),
                 *(["--direct"] if direct else ["--jobs", "2"]))
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "perturbation"
    table = json.loads((folder / "table.json").read_text())
    assert set(table["table"]) == {"idm", "bcm"}
    assert table["table"]["idm"]["headway_mean_s"]["n"] == 2
    assert table["mode"] == ("direct" if direct else "ros")
    text = (folder / "table.md").read_text()
    assert "| idm |" in text and "| bcm |" in text and "Produced by `scripts/evaluate.py" in text
    assert "The paper's figures" in text
    for name in ("ttc_distribution", "headway_over_time", "accel_over_time", "space_time",
                 "string_stability"):
        assert (folder / f"{name}.png").stat().st_size > 5000
    assert len(list((folder / "summaries").glob("*.json"))) == 4
    if not direct:
        assert len(list((folder / "bags").glob("*/metadata.yaml"))) == 4


def test_runs_side_by_side_give_the_same_table_in_the_same_order(tmp_path):
    tables = []
    for jobs in ("1", "3"):
        result = run("evaluate.py", "--suite", "perturbation_080", "--direct", "--steps", "300",
                     "--models", "bcm,idm,cfm", "--seeds", "1", "--jobs", jobs, "--out", str(tmp_path / jobs))
        assert result.returncode == 0, result.stderr
        tables.append(json.loads((tmp_path / jobs / "perturbation_080" / "table.json")
                                 .read_text())["table"])
        assert [line.split("]")[0] for line in result.stderr.splitlines() if "[" in line] == [
            "perturbation_080 [1/3", "perturbation_080 [2/3", "perturbation_080 [3/3"]
    assert list(tables[0]) == list(tables[1]) == ["bcm", "idm", "cfm"]
    assert tables[0] == tables[1]
    bad = run("evaluate.py", "--suite", "perturbation", "--jobs", "0")
    assert bad.returncode == 2 and bad.stderr.strip() == "evaluate.py: error: --jobs must be at least 1"


def test_ring_waves_suite_direct(tmp_path):
    result = run("evaluate.py", "--suite", "ring_waves", "--direct", "--steps", "300",
                 "--models", "idm", "--seeds", "1", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    table = json.loads((tmp_path / "ring_waves" / "table.json").read_text())["table"]
    assert set(table) == {"idm (1 AV)", "idm (4 AVs)"}
    assert table["idm (1 AV)"]["speed_spread_mean"]["mean"] > 0.0
    assert (tmp_path / "ring_waves" / "speed_spread.png").stat().st_size > 5000


def test_plot_draws_from_a_bag_recorded_here(tmp_path):
    bag, summary = tmp_path / "bag", tmp_path / "summary.json"
    recorded = subprocess.run([sys.executable, str(ROOT / "scripts" / "run.py"), "--scenario",
                               "platoon", "-p", "num_controlled:=3", "--steps", "300",
                               "--bag", str(bag), "--summary", str(summary)],
                              capture_output=True, text=True, timeout=300)
    assert recorded.returncode == 0, recorded.stderr
    result = run("plot.py", str(bag), "--out", str(tmp_path / "plots"))
    assert result.returncode == 0, result.stderr
    for name in ("ttc_distribution", "headway_over_time", "accel_over_time", "space_time"):
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 5000
    bad = run("plot.py", str(tmp_path / "missing"))
    assert bad.returncode == 2 and "does not exist" in bad.stderr
