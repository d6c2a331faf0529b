"""Namespaced runs (``--namespace``): two graphs forced onto one ROS domain, with the same
vehicle ids and topic names but different namespaces, run at once and never see each
other: no fallback step, each equal to its in-process twin, each bag under its namespace."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import pytest
from rosbags.rosbag2 import Reader

from cf_common.graph_runner import GraphOptions, run_graph
from cf_common.node_plan import graph_plan
from cf_core.ros_names import run_namespace
from cf_harness.experiment import make_experiment, run_direct
from cf_harness.reporting.bags import trajectory_from_bag
from test_graph import PATIENT_S, assert_same_figures


def test_a_namespace_is_checked_and_made_absolute():
    assert run_namespace("fleet/run1") == run_namespace("/fleet/run1/") == "/fleet/run1"
    for bad in ("", "/", "1run", "fleet//run", "run-1"):
        with pytest.raises(ValueError, match="is not a ROS namespace"):
            run_namespace(bad)
    plan = graph_plan({"av_0": "idm"}, 7, namespace="/fleet/a")
    assert all(["-r", "__ns:=/fleet/a"] == node.ros_arguments()[2:4] for node in plan)


def test_two_runs_on_one_domain_in_two_namespaces_never_see_each_other(tmp_path):
    domain = int(os.environ["ROS_DOMAIN_ID"])
    runs = {
        "/fleet/a": make_experiment("platoon", "bcm", {"steps": 300, "num_controlled": 3}),
        "/fleet/b": make_experiment(
            "platoon", "idm", {"steps": 300, "num_controlled": 3, "seed": 5}
        ),
    }

    def run(namespace: str) -> dict:
        name = namespace.rsplit("/", 1)[-1]
        return run_graph(
            runs[namespace],
            {},
            GraphOptions(
                domain_id=domain,
                namespace=namespace,
                bag=str(tmp_path / f"bag-{name}"),
                log_dir=tmp_path / f"logs-{name}",
                command_timeout_s=PATIENT_S,
            ),
        )

    with ThreadPoolExecutor(2) as pool:
        summaries = dict(zip(runs, pool.map(run, runs), strict=True))
    for namespace, summary in summaries.items():
        assert summary["ros_domain_id"] == domain and summary["namespace"] == namespace
        assert summary["fallback_steps"] == 0 and summary["node_failures"] == [], summary.get(
            "fallback_events"
        )
        assert summary["foreign_commands"] == 0
        assert_same_figures(summary, run_direct(runs[namespace]))
        bag = tmp_path / f"bag-{namespace.rsplit('/', 1)[-1]}"
        with Reader(bag) as reader:
            topics = {c.topic for c in reader.connections}
        assert topics and all(t.startswith(namespace + "/") for t in topics), topics
        assert f"{namespace}/vehicles/av_2/state" in topics
        assert len(trajectory_from_bag(bag).steps) == 300


def test_run_py_puts_its_graph_under_the_namespace_it_is_given(tmp_path):
    """``run.py --namespace fleet/c`` (made absolute) runs the graph under /fleet/c: its bag's
    topics are there, and it drives as the direct run does."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    summary_path, bag = tmp_path / "summary.json", tmp_path / "bag"
    common = ["--scenario", "platoon", "--controller", "idm", "--steps", "60", "--quiet"]
    done = subprocess.run(
        [
            sys.executable,
            "scripts/run.py",
            *common,
            "--namespace",
            "fleet/c",
            "--command-timeout",
            str(PATIENT_S),
            "--bag",
            str(bag),
            "--summary",
            str(summary_path),
        ],
        cwd=Path(__file__).resolve().parents[1],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(summary_path.read_text())
    assert summary["namespace"] == "/fleet/c"
    assert summary["fallback_steps"] == 0, summary.get("fallback_events")
    with Reader(bag) as reader:
        topics = {c.topic for c in reader.connections}
    assert "/fleet/c/vehicles/av_0/state" in topics
    assert all(t.startswith("/fleet/c/") for t in topics), topics
    experiment = make_experiment("platoon", "idm", {"steps": 60})
    assert_same_figures(summary, run_direct(experiment))
