"""Tuning studies (scripts/tune.py, cf_harness/tuning.py): several workers share one study and
its budget, a dead worker's trial is failed and retried, a storage serves another host, and
the result is the trial that checkpoint selection's rule picks."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest

from cf_harness.protocol import TrainingDistribution
from cf_harness.studies import GRACE_PERIOD_S
from cf_harness.training.cli import recipe_config
from cf_harness.tuned import TUNED_DIR
from cf_harness.tuning import (
    TIER_SPAN,
    best_trial,
    paper_parameters,
    search_space,
    selection_value,
    study_name,
)
from child_process import default_sigint, exit_codes_after_sigint

ROOT = Path(__file__).resolve().parent.parent
TUNE = [sys.executable, str(ROOT / "scripts" / "tune.py")]
# one short validation case: a trial takes about a second
QUICK = [
    "--model",
    "cfm",
    "--target-headway",
    "1.26",
    "--recipe",
    "learnable",
    "--cases",
    "1",
    "--steps",
    "100",
]
QUICK_STUDY = study_name("learnable", "cfm", 1.26) + "-cases1-steps100"
FINISHED = {"COMPLETE", "PRUNED"}


def load(path: Path, name: str = QUICK_STUDY) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=f"sqlite:///{path}")


def by_rule(study: optuna.Study) -> optuna.trial.FrozenTrial:
    """The complete trial with the highest (tier, score), computed here from the attrs."""
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    return max(complete, key=lambda t: (t.user_attrs["tier"], t.user_attrs["score"]))


def test_the_objective_orders_trials_as_selection_does():
    assert selection_value(2, -50.0) > selection_value(1, 1.5) > selection_value(0, 2.0)
    assert selection_value(1, 0.25) == TIER_SPAN + 0.25
    with pytest.raises(ValueError, match="span"):
        selection_value(2, -600.0)
    study = optuna.create_study(direction="maximize")
    for tier, score in ((1, 0.9), (2, 0.4), (2, 0.6), (0, 3.0)):
        study.add_trial(
            optuna.trial.create_trial(
                params={},
                distributions={},
                value=selection_value(tier, score),
                user_attrs={"tier": tier, "score": score},
            )
        )
    assert best_trial(study).number == study.best_trial.number == 2
    # the paper's values, and the model's own T the target (as make_controller sets it)
    assert paper_parameters("idm", 0.8) == {
        "max_accel": 3.0,
        "comfortable_decel": 2.0,
        "min_gap": 2.0,
        "delta": 4.0,
        "time_headway": 0.8,
    }
    # the grid has no points for T: a grid study keeps it the target's
    assert paper_parameters("cfm", 1.26, grid=True) == {"gap_gain": 0.2, "speed_gain": 0.8}


def test_two_workers_share_one_study_and_its_budget(tmp_path):
    db = tmp_path / "studies.db"
    workers = [
        subprocess.Popen(
            [
                *TUNE,
                *QUICK,
                "--trials",
                "8",
                "--storage",
                str(db),
                "--seed",
                str(seed),
                "--out",
                str(tmp_path / f"w{seed}.json"),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for seed in (1, 2)
    ]
    outputs = [worker.communicate(timeout=240)[0] for worker in workers]
    assert [worker.returncode for worker in workers] == [0, 0], outputs
    study = load(db)
    trials = study.trials
    assert [t.number for t in trials] == list(range(len(trials)))  # none lost
    assert {t.state.name for t in trials} <= FINISHED
    assert 8 <= len(trials) <= 9  # the budget, plus at most one per extra worker
    params = [tuple(sorted(t.params.items())) for t in trials]
    assert len(set(params)) == len(params)  # none evaluated twice
    assert params.count(tuple(sorted(paper_parameters("cfm", 1.26).items()))) == 1
    # both workers ran trials
    assert all("trial " in output for output in outputs)
    # a rerun after the budget evaluates nothing and writes the rule's pick
    out = tmp_path / "result.json"
    rerun = subprocess.run(
        [*TUNE, *QUICK, "--trials", "8", "--storage", str(db), "--seed", "3", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rerun.returncode == 0, rerun.stderr
    assert len(load(db).trials) == len(trials)
    record = json.loads(out.read_text())
    chosen = by_rule(study)
    assert record["chosen"]["number"] == chosen.number
    assert record["parameters"] == chosen.params
    assert len(record["trials"]) == len(trials) and record["recipe"] == "learnable"
    assert record["command"].startswith("scripts/tune.py --model cfm")


@pytest.mark.slow
def has_heartbeat(db: Path, trial: optuna.trial.FrozenTrial) -> bool:
    """Whether the running trial's worker has recorded its first heartbeat. Optuna never
    fails a running trial without one (RDBStorage._get_stale_trial_ids skips it): a worker
    killed between making its trial and its heartbeat thread's first beat leaves the trial
    running for good, so the test kills the worker after that beat (and after the trial has
    drawn its parameters: a trial killed before has none, and its retry draws new ones).
    Read from Optuna's own table, which its public API does not show."""
    with sqlite3.connect(db, timeout=10) as connection:
        (count,) = connection.execute(
            "SELECT COUNT(*) FROM trial_heartbeats WHERE trial_id = ?", (trial._trial_id,)
        ).fetchone()
    return bool(count)


def test_a_killed_worker_leaves_the_study_usable(tmp_path):
    db = tmp_path / "studies.db"
    long_trials = [*QUICK[:-1], "1800"]  # a trial of several seconds, to be killed in
    worker = subprocess.Popen(
        [*TUNE, *long_trials, "--trials", "3", "--storage", str(db), "--seed", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    name = study_name("learnable", "cfm", 1.26) + "-cases1-steps1800"
    deadline = time.monotonic() + 120
    running = None
    # killed mid-trial: all its parameters drawn (the retry repeats them), its heartbeat on
    searched = set(search_space("cfm"))
    while not (running and set(running.params) == searched and has_heartbeat(db, running)) and (
        time.monotonic() < deadline
    ):
        time.sleep(0.2)
        try:
            running = next((t for t in load(db, name).trials if t.state.name == "RUNNING"), None)
        except (KeyError, Exception):  # the study is not made yet
            running = None
    worker.send_signal(signal.SIGKILL)
    worker.wait(timeout=30)
    assert running is not None
    time.sleep(GRACE_PERIOD_S + 1)  # its heartbeat goes stale
    out = tmp_path / "result.json"
    second = subprocess.run(
        [
            *TUNE,
            *long_trials,
            "--trials",
            "3",
            "--storage",
            str(db),
            "--seed",
            "2",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert second.returncode == 0, second.stderr
    trials = load(db, name).trials
    killed = trials[running.number]
    assert killed.state.name == "FAIL"  # never a result
    retried = [t for t in trials if t.params == killed.params and t.number != killed.number]
    assert [t.state.name for t in retried] == ["COMPLETE"]  # tried again, once
    assert sum(t.state.name in FINISHED for t in trials) == 3  # the budget holds
    record = json.loads(out.read_text())
    assert record["chosen"]["number"] != killed.number
    assert record["chosen"]["number"] == by_rule(load(db, name)).number


def test_a_worker_on_another_host_joins_a_served_storage(two_hosts_unicast, tmp_path):
    host_a, host_b = (["ip", "netns", "exec", host] for host in two_hosts_unicast)
    db = tmp_path / "studies.db"
    server = subprocess.Popen(
        [*host_a, *TUNE, "--serve", "10.231.7.1:13013", "--storage", str(db)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    try:
        out = tmp_path / "result.json"
        for _ in range(3):  # the server imports Optuna first: the worker waits 5 s for it
            worker = subprocess.run(
                [
                    *host_b,
                    *TUNE,
                    *QUICK,
                    "--trials",
                    "3",
                    "--storage",
                    "grpc://10.231.7.1:13013",
                    "--seed",
                    "1",
                    "--out",
                    str(out),
                ],
                capture_output=True,
                text=True,
                timeout=180,
            )
            if "no storage proxy answers" not in worker.stderr:
                break
        assert worker.returncode == 0, worker.stderr
    finally:  # Ctrl-C; still running after 30 s: its stacks (SIGUSR1), then SIGKILL
        (code,) = exit_codes_after_sigint([server])
    if code == "hung":
        stacks = server.communicate()[1][-6000:]
        pytest.fail(f"the storage proxy did not stop on SIGINT within 30 s:\n{stacks}")
    study = load(db)  # the trials are in host A's file
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 3
    assert json.loads(out.read_text())["chosen"]["number"] == by_rule(study).number


def test_an_unreachable_storage_is_one_line_and_exit_2(capsys):
    from in_process import load_script

    module = load_script("tune")
    assert module.main([*QUICK, "--storage", "grpc://127.0.0.1:9"]) == 2
    error = capsys.readouterr().err
    assert error == "tune.py: error: no storage proxy answers at grpc://127.0.0.1:9 within 5 s\n"
    assert module.main([*QUICK, "--storage", "ftp://x"]) == 2
    assert capsys.readouterr().err.startswith("tune.py: error: unknown storage 'ftp://x'")


def test_a_study_of_another_search_space_is_refused(tmp_path, capsys):
    """A study made before T was searched cannot go on over the new space (its pick would
    lack T): one line, exit 2, nothing written."""
    from in_process import load_script

    db = tmp_path / "studies.db"
    old = optuna.create_study(
        study_name=QUICK_STUDY, storage=f"sqlite:///{db}", direction="maximize"
    )
    distribution = optuna.distributions.FloatDistribution(0.01, 1.0)
    old.add_trial(
        optuna.trial.create_trial(
            params={"gap_gain": 0.2, "speed_gain": 0.8},
            distributions={"gap_gain": distribution, "speed_gain": distribution},
            value=1.0,
        )
    )
    out = tmp_path / "cfm.json"
    module = load_script("tune")
    assert module.main([*QUICK, "--storage", str(db), "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"tune.py: error: study '{QUICK_STUDY}' searched gap_gain, speed_gain, not gap_gain, "
        "speed_gain, time_headway: give another --storage\n"
    )
    assert not out.exists()


@pytest.mark.parametrize(
    "path", sorted(TUNED_DIR.rglob("*.json")), ids=lambda p: str(p.relative_to(TUNED_DIR))
)
def test_a_committed_tuned_model_is_its_study_s_pick_by_the_rule(path):
    record = json.loads(path.read_text())
    complete = [t for t in record["trials"] if t["state"] == "COMPLETE"]
    chosen = max(complete, key=lambda t: (t["tier"], t["score"]))
    assert record["chosen"]["number"] == chosen["number"]
    assert record["parameters"] == chosen["params"]
    grid = record["sampler"] == "grid"
    assert set(record["parameters"]) == set(search_space(record["model"], grid))
    assert record["command"].startswith(f"scripts/tune.py --model {record['model']} ")
    config = recipe_config(record["recipe"], "bcm_dlrl", record["target_headway"])
    cases = TrainingDistribution(record["target_headway"]).validation_cases(
        config.validation_road, config.validation_platoons, steps=config.validation_steps
    )
    assert [c["values"] for c in record["validation_cases"]] == [c.values for c in cases]
    assert record["selection_rule"] == config.selection_rule
