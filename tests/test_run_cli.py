"""scripts/run.py: a summary with the documented schema; bad input -> one line, exit 2."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from in_process import call_main, load_script
from policies.figures import CONTROLLED, FIGURES as REGISTRY

ROOT = Path(__file__).resolve().parent.parent
RUN = [sys.executable, str(ROOT / "scripts" / "run.py")]

# every pooled figure of the registry (policies.figures)
FIGURES = {f.key for f in REGISTRY.values() if f.source == CONTROLLED}


def run(*args, cwd=None):
    return subprocess.run([*RUN, *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_direct_platoon_summary(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("leader_start_time: 5.0\nbcm:\n  gap_gain: 0.3\n")
    summary_path = tmp_path / "out" / "summary.json"
    result = run(
        "--direct",
        "--scenario",
        "platoon",
        "--controller",
        "bcm",
        "--steps",
        "300",
        "--seed",
        "3",
        "--params-file",
        str(params),
        "-p",
        "num_controlled:=4",
        "--summary",
        str(summary_path),
    )
    assert result.returncode == 0, result.stderr
    assert "all controlled" in result.stdout and "string stability" in result.stdout
    summary = json.loads(summary_path.read_text())
    for key in (
        "scenario",
        "controller",
        "mode",
        "steps",
        "dt",
        "seed",
        "params",
        "wall_s",
        "steps_per_s",
        "collisions",
        "fallback_steps",
        "clipped_commands",
        "rejected_commands",
        "controlled",
        "vehicles",
        "string_stability",
    ):
        assert key in summary
    assert (summary["scenario"], summary["controller"], summary["mode"]) == (
        "platoon",
        "bcm",
        "direct",
    )
    assert (summary["steps"], summary["seed"], summary["dt"]) == (300, 3, 0.1)
    assert summary["params"]["scenario"]["num_controlled"] == 4
    assert summary["params"]["scenario"]["leader_start_time"] == 5.0
    assert summary["params"]["controllers"]["bcm"]["gap_gain"] == 0.3
    assert sorted(summary["vehicles"]) == ["av_0", "av_1", "av_2", "av_3"]
    assert FIGURES <= set(summary["controlled"]) and FIGURES <= set(summary["vehicles"]["av_2"])
    assert set(summary["string_stability"]) >= {"head_to_tail", "worst_pairwise"}


def direct_figures(tmp_path, name, *args):
    """The figures of a --direct 4-vehicle bcm platoon of 300 steps, seed 3."""
    path = tmp_path / f"{name}.json"
    result = run(
        "--direct",
        "--scenario",
        "platoon",
        "--controller",
        "bcm",
        "--steps",
        "300",
        "--seed",
        "3",
        "-p",
        "num_controlled:=4",
        "--summary",
        str(path),
        *args,
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(path.read_text())
    return summary["controlled"], summary["vehicles"], summary["string_stability"]


def test_params_file_values_drive_the_run(tmp_path):
    """Not only echoed: each value of the file changes the run, as the same value given
    with -p does."""

    def params(text):
        path = tmp_path / f"params{len(list(tmp_path.glob('params*')))}.yaml"
        path.write_text(text)
        return str(path)

    both = direct_figures(
        tmp_path, "both", "--params-file", params("leader_start_time: 5.0\nbcm:\n  gap_gain: 0.3\n")
    )
    same_by_p = direct_figures(
        tmp_path, "by_p", "-p", "leader_start_time:=5.0", "-p", "bcm.gap_gain:=0.3"
    )
    default_gain = direct_figures(
        tmp_path, "gain", "--params-file", params("leader_start_time: 5.0\n")
    )
    default_start = direct_figures(
        tmp_path, "start", "--params-file", params("bcm:\n  gap_gain: 0.3\n")
    )
    assert both == same_by_p
    assert both[0] != default_gain[0]  # k_d 0.3 instead of 0.2 drives differently
    # the bang-bang leader starts at 5 s instead of 30 s (= the end of these 300 steps), so
    # only with it do the followers see a perturbation: their speeds vary
    assert both[2] != default_start[2] and both[0] != default_start[0]


@pytest.mark.graph  # a whole graph (run.py without --direct): the graph tier's reruns
def test_per_vehicle_controller_mapping(tmp_path):
    """av_0=bcm,av_1=gipps: av_1's recorded commands are Gipps's (the paper's eq. 7 written
    out in test_graph.gipps_by_hand) for the state it was sent, and not IDM's."""
    pytest.importorskip("rclpy")
    from test_graph import PATIENT_S, gipps_by_hand, idm_by_hand, read_bag

    bag, summary_path = tmp_path / "bag", tmp_path / "summary.json"
    result = run(
        "--scenario",
        "platoon",
        "--controller",
        "av_0=bcm,av_1=gipps",
        "-p",
        "num_controlled:=2",
        "--steps",
        "50",
        "--bag",
        str(bag),
        "--command-timeout",
        str(PATIENT_S),
        "--summary",
        str(summary_path),
    )
    assert result.returncode == 0, result.stderr
    assert "av_0=bcm,av_1=gipps" in result.stdout
    summary = json.loads(summary_path.read_text())
    assert summary["fallback_steps"] == 0, summary.get("fallback_events")
    topics = read_bag(bag)
    states = {m.step: m for m in topics["/vehicles/av_1/state"]}
    commands = topics["/vehicles/av_1/cmd_accel"]
    assert [c.step for c in commands] == list(range(50))
    assert {c.controller for c in commands} == {"gipps"}
    assert {c.controller for c in topics["/vehicles/av_0/cmd_accel"]} == {"bcm"}
    # step 0 by hand: gap 30 m, av_1 and its leader av_0 at 20 m/s, limit 30 m/s; Gipps's
    # defaults a = b = b^ = 3, tau = 1, s0 = 2: v_safe = -3 + sqrt(9 + 3 (2 (30 - 2) - 20
    # + 20^2 / 3)) = -3 + sqrt(517) = 19.7377; a = (19.7377 - 20) / 0.1 = -2.623
    first = states[0]
    assert (first.leader_gap, first.speed, first.leader_speed, first.speed_limit) == pytest.approx(
        (30.0, 20.0, 20.0, 30.0), abs=1e-9
    )
    assert commands[0].accel == pytest.approx((-3.0 + math.sqrt(517.0) - 20.0) / 0.1, abs=1e-9)
    for command in commands:
        state = states[command.step]
        assert command.accel == pytest.approx(gipps_by_hand(state), abs=1e-9)
    # IDM in the same state would have nearly held its speed: 3 (1 - (20/30)^4
    # - ((2 + 20 * 1.26) / 30)^2) = -0.059
    assert idm_by_hand(first, time_headway=1.26) == pytest.approx(-0.0587, abs=1e-3)
    assert abs(commands[0].accel - idm_by_hand(first, time_headway=1.26)) > 2.0


@pytest.mark.parametrize(
    "args, message",
    [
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
    ],
)
def test_bad_input_one_line_exit_2(args, message):
    result = call_main("run", "--direct", *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert message in lines[0]
    assert "Traceback" not in result.stderr


def test_malformed_yaml_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: [1, 2\n")
    result = call_main("run", "--direct", "--params-file", str(bad))
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "not valid YAML" in result.stderr


@pytest.mark.parametrize("scenario", ["ring_ramps", "ring", "platoon"])
def test_bringup_params_files_drive_the_direct_run(scenario, tmp_path):
    """Every shared value of the bring-up file is the run's effective value, and changing a
    model parameter in the file changes how the vehicles drive."""
    import yaml

    params = ROOT / "ros2_ws" / "src" / "cf_bringup" / "config" / f"{scenario}.yaml"
    shared = yaml.safe_load(params.read_text())["/**"]["ros__parameters"]
    summaries = []
    for name, text in (
        ("file", params.read_text()),
        ("changed", params.read_text().replace("max_accel: 3.0", "max_accel: 0.6")),
    ):
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        summary = tmp_path / f"{name}.json"
        result = run(
            "--direct", "--params-file", str(path), "--steps", "300", "--summary", str(summary)
        )
        assert result.returncode == 0, result.stderr
        assert result.stdout.startswith(f"{scenario} | controller idm")
        summaries.append(json.loads(summary.read_text()))
    effective = summaries[0]["params"]
    flat = {**effective["scenario"], **effective["control"]}
    for name, value in shared.items():
        if name in ("scenario", "model", "steps"):
            continue
        if isinstance(value, dict):  # a model's parameters
            for key, item in value.items():
                assert effective["controllers"][name][key] == item, (name, key)
        else:
            assert flat[name] == value, name
    assert summaries[1]["params"]["controllers"]["idm"]["max_accel"] == 0.6
    assert (
        summaries[1]["controlled"]["jerk_abs_mean"] != summaries[0]["controlled"]["jerk_abs_mean"]
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--max-jerk", "-1"], "--max-jerk must be in [0, 100] m/s^3"),
        (["--jerk-penalty", "20"], "--jerk-penalty must be in [0, 10]"),
        (["--init-replay"], "--init-replay needs --init-from RUN"),
        (["--imitate", "nope"], "unknown model 'nope'"),
        (["--imitate", "sumo"], "cannot imitate sumo: imitation needs a classical model"),
        (["--imitate", "cfm", "--imitate-param", "gap_gain:=-1"], "below the minimum"),
        (
            ["--imitate-param", "gap_gain:=1"],
            "--imitate-param, --imitation-weight and --clone-epochs need --imitate MODEL",
        ),
        (
            ["--clone-epochs", "100"],
            "--imitate-param, --imitation-weight and --clone-epochs need --imitate MODEL",
        ),
        (["--imitate", "cfm", "--clone-epochs", "0"], "--clone-epochs must be at least 1"),
        (["--jam-gap", "11"], "--jam-gap must be in [0, 10] m"),
    ],
)
def test_train_bad_input_one_line_exit_2(tmp_path, args, message):
    result = call_main("train", "--agent", "bcm_dlrl", "--out", str(tmp_path / "run"), *args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / "run").exists()


def test_episode_reward_refuses_a_model_without_commands():
    result = call_main("episode_reward", "--scenario", "ring", "--controller", "sumo")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs a model that commands each vehicle" in lines[0]


PROBED = "policies/checkpoints/seeds/learnable/bcm_dlrl_h1.26_s3.pt"


def test_probe_names_its_gap_at_a_slow_speed():
    # front to front, 1.26 s at 4 m/s leaves 0.04 m behind a 5 m leader: refused (below
    # the jam distance), not probed
    slow = call_main("probe_policy", "--checkpoint", PROBED, "--speed", "4")
    assert slow.returncode == 2 and slow.stdout == ""
    assert slow.stderr == (
        "probe_policy.py: error: at 4 m/s the target headway leaves 0.04 m, less than the "
        "jam distance 2 m; give --leader-gap\n"
    )
    bad = call_main("probe_policy", "--checkpoint", PROBED, "--leader-gap", "-1")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "positive" in bad.stderr
    cases = load_script("probe_policy").probes(4.0, 1.26, 2.0)
    assert cases["leader gap x4"].leader_gap == 8.0 and cases["no follower"].leader_gap == 2.0
    assert load_script("probe_policy").probes(20.0, 1.26)["leader +2 m/s"].leader_gap == 20.2
    probed = call_main("probe_policy", "--checkpoint", PROBED, "--speed", "4", "--leader-gap", "2")
    assert probed.returncode == 0, probed.stderr
    rows = probed.stdout.splitlines()
    assert rows[0].split() == ["probe", "bcm_dlrl_h1.26_s3"] and len(rows) == 11
    assert all(abs(float(row.split()[-1])) <= 3.0 for row in rows[1:])


def test_demonstrator_scan_bad_headway_one_line_exit_2():
    result = call_main("demonstrator_scan", "--target-headway", "9")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "target_headway" in lines[0]


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--guard", "10:x", "expected TAU:GAIN"),
        ("--guard", "-1:6", "must be >= 0"),
        ("--gap-gains", "0.1,a", "comma-separated numbers"),
        ("--speed-gains", "-0.2", "gains must be >= 0"),
    ],
)
def test_demonstrator_scan_bad_grid_one_line_exit_2(option, value, message):
    result = call_main("demonstrator_scan", f"{option}={value}")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines


# scripts that must refuse bad input in one line, exit 2, and write nothing: (script, the
# option naming what it would write, that path's name, bad arguments, the message)
REFUSING_SCRIPTS = [
    (
        "train_protocol.py",
        "--runs",
        "runs",
        ["--seeds", "0,x"],
        "--seeds wants numbers like 0,1,2, got '0,x'",
    ),
    ("train_protocol.py", "--runs", "runs", ["--jobs", "0"], "--jobs must be at least 1"),
    (
        "train_protocol.py",
        "--runs",
        "runs",
        ["--plan", "ablation2x2", "--agents", "bcm_dlrl_eq16,bcm_clrl"],
        "--agents: bcm_clrl not in the plan ablation2x2 "
        "(bcm_dlrl, bcm_dlrl_eq16, cfm_dlrl, cfm_dlrl_eq17)",
    ),
    (
        "scaling.py",
        "--out",
        "PERFORMANCE.md",
        ["--vehicles", "10,x"],
        "--vehicles wants numbers like 10,50, got '10,x'",
    ),
    (
        "scaling.py",
        "--out",
        "PERFORMANCE.md",
        ["--vehicles", "1"],
        "--vehicles takes 2 to 2000 vehicles per point, got '1'",
    ),
    (
        "scaling.py",
        "--out",
        "PERFORMANCE.md",
        ["--loops", "direct,gpu"],
        "--loops takes direct, container, processes, processes_ds, got 'direct,gpu'",
    ),
    (
        "scaling.py",
        "--out",
        "PERFORMANCE.md",
        ["--steps", "3"],
        "--steps must be at least 10, got 3",
    ),
    (
        "discovery_limit.py",
        "--json",
        "limit.json",
        ["--processes", "99,x"],
        "--processes wants numbers like 99,102, got '99,x'",
    ),
    (
        "discovery_limit.py",
        "--json",
        "limit.json",
        ["--profile", "client,fast"],
        "--profile takes default, client, got 'client,fast'",
    ),
]


@pytest.mark.parametrize("script, option, output, args, message", REFUSING_SCRIPTS)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, script, option, output, args, message):
    result = call_main(script.removesuffix(".py"), option, str(tmp_path / output), *args)
    assert result.returncode == 2
    assert result.stderr.strip() == f"{script}: error: {message}"
    assert not (tmp_path / output).exists()


def test_compare_drives_every_model_asked_and_keeps_each_summary(tmp_path):
    result = call_main(
        "compare",
        "--direct",
        "--scenario",
        "platoon",
        "-p",
        "steps:=40",
        "--models",
        "idm,cfm",
        "--out",
        str(tmp_path),
    )
    assert result.returncode == 0, result.stderr
    for model in ("idm", "cfm"):
        summary = json.loads((tmp_path / f"platoon-{model}.json").read_text())
        assert summary["steps"] == 40 and summary["controller"] == model
        assert any(line.startswith(model + " ") for line in result.stdout.splitlines())
    refused = call_main("compare", "--direct", "--jobs", "0")
    assert refused.returncode == 2
    assert refused.stderr == "compare.py: error: argument --jobs: 0 is below the minimum 1\n"


@pytest.mark.parametrize(
    "script, argv, error",
    [
        ("bench", ["--ring-steps", "0"], "argument --ring-steps: 0 is below the minimum 1"),
        ("bench_markers", ["--repeats", "0"], "argument --repeats: 0 is below the minimum 1"),
        ("bench_training", ["--steps", "100"], "argument --steps: 100 is below the minimum 500"),
    ],
)
def test_a_bench_refuses_a_bad_option_in_one_line(script, argv, error):
    result = call_main(script, *argv)
    assert result.returncode == 2 and result.stderr == f"{script}.py: error: {error}\n"


def test_agents_picks_the_plan_cells_to_train_and_shared_cells_stay_out(capsys):
    plan_cells = load_script("train_protocol").plan_cells
    both_new = plan_cells("ablation2x2", "dropout", "bcm_dlrl_eq16,cfm_dlrl_eq17")
    assert both_new == [("bcm_dlrl_eq16", 1.26), ("cfm_dlrl_eq17", 1.26)]
    # cfm_dlrl has no follower to drop: under dropout it is the learnable recipe's run
    assert plan_cells("ablation2x2", "dropout") == [
        ("bcm_dlrl", 1.26),
        ("bcm_dlrl_eq16", 1.26),
        ("cfm_dlrl_eq17", 1.26),
    ]
    assert "cfm_dlrl 1.26 s: the dropout recipe trains it as the learnable recipe does" in (
        capsys.readouterr().out
    )
    assert plan_cells("main", "paper", "bcm_dlrl") == [("bcm_dlrl", 1.26), ("bcm_dlrl", 0.8)]
    with pytest.raises(ValueError, match="--agents: cfm_dlrl not in the plan main"):
        plan_cells("main", "paper", "cfm_dlrl")


def test_discovery_limit_counts_the_datagrams_sent_and_dropped_in_a_window():
    """scripts/discovery_limit.py's traffic trace: 300 datagrams sent in a 0.5 s window to a
    socket that never reads, its receive buffer at the kernel's minimum, all show as sent
    and some as dropped for a full buffer (the host's counters: other traffic only adds)."""
    import socket
    import threading

    limit = load_script("discovery_limit")
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1)
    receiver.bind(("127.0.0.1", 0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def flood() -> None:
        for _ in range(300):
            sender.sendto(b"x" * 1000, receiver.getsockname())

    timer = threading.Timer(0.1, flood)
    timer.start()
    try:
        windows = limit.traffic(0.5)
    finally:
        timer.join()
        sender.close()
        receiver.close()
    assert len(windows) == 1
    assert windows[0]["datagrams_per_s"] * 0.5 >= 300 * 0.95  # the window is ~0.5 s long
    assert windows[0]["drops_per_s"] > 0
    assert 0.0 <= windows[0]["cpu_busy"] <= 1.0
