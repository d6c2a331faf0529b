"""scripts/run.py: a summary with the documented schema; bad input -> one line, exit 2."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
RUN = [sys.executable, str(ROOT / "scripts" / "run.py")]

FIGURES = {"headway_mean_s", "jerk_abs_mean", "ttc_min_s", "ttc_p5_s", "ttc_median_s",
           "unsafe_ttc_share", "safety_mean", "speed_mean"}


def run(*args, cwd=None):
    return subprocess.run([*RUN, *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_direct_platoon_summary(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("leader_start_time: 5.0\nbcm:\n  gap_gain: 0.3\n")
    summary_path = tmp_path / "out" / "summary.json"
    result = run("--direct", "--scenario", "platoon", "--controller", "bcm", "--steps", "300",
                 "--seed", "3", "--params-file", str(params), "-p", "num_controlled:=4",
                 "--summary", str(summary_path))
    assert result.returncode == 0, result.stderr
    assert "all controlled" in result.stdout and "string stability" in result.stdout
    summary = json.loads(summary_path.read_text())
    for key in ("scenario", "controller", "mode", "steps", "dt", "seed", "params", "wall_s",
                "steps_per_s", "collisions", "fallback_steps", "clipped_commands",
                "rejected_commands", "controlled", "vehicles", "string_stability"):
        assert key in summary
    assert (summary["scenario"], summary["controller"], summary["mode"]) == (
        "platoon", "bcm", "direct")
    assert (summary["steps"], summary["seed"], summary["dt"]) == (300, 3, 0.1)
    assert summary["params"]["scenario"]["num_controlled"] == 4
    assert summary["params"]["scenario"]["leader_start_time"] == 5.0
    assert summary["params"]["controllers"]["bcm"]["gap_gain"] == 0.3
    assert sorted(summary["vehicles"]) == ["av_0", "av_1", "av_2", "av_3"]
    assert FIGURES <= set(summary["controlled"]) and FIGURES <= set(summary["vehicles"]["av_2"])
    assert set(summary["string_stability"]) >= {"head_to_tail", "worst_pairwise"}


def test_per_vehicle_controller_mapping(tmp_path):
    result = run("--direct", "--scenario", "platoon", "--controller", "av_0=bcm,av_1=gipps",
                 "-p", "num_controlled:=2", "--steps", "50")
    assert result.returncode == 0, result.stderr
    assert "av_0=bcm,av_1=gipps" in result.stdout


@pytest.mark.parametrize("args, message", [
    (["--scenario", "highway"], "unknown scenario 'highway'"),
    (["--controller", "pid"], "unknown model 'pid'"),
    (["-p", "inflow:=3"], "unknown parameter 'inflow'"),
    (["-p", "steps:=ten"], "parameter 'steps': expected an integer"),
    (["-p", "bend_radius:=-5"], "below the minimum"),
    (["-p", "steps"], "malformed parameter 'steps'"),
    (["-p", "idm.speed:=3"], "unknown parameter 'speed'"),
    (["--controller", "av_9=idm"], "no controllable vehicle av_9"),
    (["--scenario", "ring", "-p", "num_vehicles:=200"], "need at least"),
    (["--steps", "abc"], "invalid int value"),
    (["--params-file", "/nonexistent.yaml"], "cannot read params file"),
    (["--real-time-factor", "5"], "need the ROS graph"),
])
def test_bad_input_one_line_exit_2(args, message):
    result = run("--direct", *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stderr


def test_malformed_yaml_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: [1, 2\n")
    result = run("--direct", "--params-file", str(bad))
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "not valid YAML" in result.stderr


@pytest.mark.parametrize("scenario", ["ring_ramps", "ring", "platoon"])
def test_bringup_params_files_drive_the_direct_run(scenario):
    params = ROOT / "ros2_ws" / "src" / "cf_bringup" / "config" / f"{scenario}.yaml"
    result = run("--direct", "--params-file", str(params), "--steps", "60")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"{scenario} | controller idm")


@pytest.mark.parametrize("args, message", [
    (["--max-jerk", "-1"], "--max-jerk must be in [0, 100] m/s^3"),
    (["--jerk-penalty", "20"], "--jerk-penalty must be in [0, 10]"),
    (["--init-replay"], "--init-replay needs --init-from RUN"),
    (["--imitate", "nope"], "unknown model 'nope'"),
    (["--imitate", "sumo"], "cannot imitate sumo: imitation needs a classical model"),
    (["--imitate", "cfm", "--imitate-param", "gap_gain:=-1"], "below the minimum"),
    (["--imitate-param", "gap_gain:=1"],
     "--imitate-param, --imitation-weight and --clone-epochs need --imitate MODEL"),
    (["--clone-epochs", "100"], "--imitate-param, --imitation-weight and --clone-epochs need --imitate MODEL"),
    (["--imitate", "cfm", "--clone-epochs", "0"], "--clone-epochs must be at least 1"),
])
def test_train_bad_input_one_line_exit_2(tmp_path, args, message):
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), "--agent",
                             "bcm_dlrl", "--out", str(tmp_path / "run"), *args],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / "run").exists()


def test_episode_reward_refuses_a_model_without_commands():
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "episode_reward.py"),
                             "--scenario", "ring", "--controller", "sumo"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs a model that commands each vehicle" in lines[0]


def test_demonstrator_scan_bad_headway_one_line_exit_2():
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "demonstrator_scan.py"),
                             "--target-headway", "9"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "target_headway" in lines[0]


@pytest.mark.parametrize("option, value, message", [
    ("--guard", "10:x", "expected TAU:GAIN"),
    ("--guard", "-1:6", "must be >= 0"),
    ("--gap-gains", "0.1,a", "comma-separated numbers"),
    ("--speed-gains", "-0.2", "gains must be >= 0"),
])
def test_demonstrator_scan_bad_grid_one_line_exit_2(option, value, message):
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "demonstrator_scan.py"),
                             f"{option}={value}"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
