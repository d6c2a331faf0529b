"""A swap is all or nothing (issue #25): ``swap.py --all`` on a 10-controller graph beside a
CPU burner swaps all ten, every time (5 swaps; 10 under the soak profile); a vehicle it
cannot swap is named, exit 1."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from hypothesis_profiles import rounds  # noqa: E402
from in_process import call_main  # noqa: E402
from test_graph import wait_for_sim_time  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SWAPS = rounds(default=5, soak=10)


def swap(*arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "scripts/swap.py", *arguments],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.slow
def test_swap_all_swaps_every_controller_beside_a_cpu_burner(tmp_path):
    summary = tmp_path / "summary.json"
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    run = subprocess.Popen(
        [
            sys.executable,
            "scripts/run.py",
            "--scenario",
            "platoon",
            "--controller",
            "idm",
            "--steps",
            "3000",
            "--real-time-factor",
            "2",
            "--summary",
            str(summary),
            "--quiet",
            "--domain-id",
            os.environ["ROS_DOMAIN_ID"],
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        # the graph is up (the bridge steps) before the first swap: a bridge still loading
        # SUMO beside the burner is not there to name its vehicles, and swap.py says so
        wait_for_sim_time(1.0)
        outcomes = []
        for index in range(SWAPS):
            model = ("bcm", "gipps")[index % 2]
            done = swap("--all", "--model", model)
            outcomes.append((done.returncode, done.stdout.count("set model"), done.stderr))
        missing = swap("--vehicle", "av_42", "--model", "bcm", "--timeout", "5")
    finally:
        burner.kill()
        os.killpg(run.pid, signal.SIGINT)  # run.py stops every node it started
        try:
            run.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
        burner.wait()
    assert outcomes == [(0, 10, "")] * SWAPS, outcomes
    assert missing.returncode == 1
    assert "av_42: no controller node" in missing.stderr


def test_a_refused_value_is_its_range_error_before_any_node_is_asked():
    done = call_main(
        "swap", "--vehicle", "av_3", "--model", "gipps", "-p", "gipps.reaction_time:=-5"
    )
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "swap.py: error: parameter 'gipps.reaction_time': -5.0 is below the minimum 0.01"
    )
