"""The trainer's parts on their own: options from config dataclasses, the run log, resume."""

from __future__ import annotations

import ast
import csv
import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch

from cf_core.parameters import ParameterError, parameter
from cf_harness.config_cli import add_options, from_options
from cf_harness.recipes import run_recipe
from cf_harness.run_options import OneLineParser
from cf_harness.training import checkpoints
from cf_harness.training.cli import configure, make_parser, recipe_config
from cf_harness.training.run_log import RunLog
from cf_harness.training.trainer import TrainConfig, Trainer
from cf_harness.tuned import recipe_label, seed_checkpoint, tuned_path
from policies.learning.agents import ABLATION_CELLS, AGENTS
from policies.learning.learner_config import LearnerConfig
from policies.learning.reward import RewardForm

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Inner:
    rate: float = parameter(0.5, "a rate", minimum=0.0, maximum=1.0, metavar="R")
    widths: tuple[int, ...] = parameter((4, 4), "widths")
    hidden_knob: int = 7  # not declared: not an option


@dataclass(frozen=True)
class Outer:
    name: str = parameter("a", "a name", choices=("a", "b"))
    count: int = parameter(3, "a count")
    switch: bool = parameter(False, "a switch")
    values: dict = parameter({}, "a value", flag="-v")
    inner: Inner = field(default_factory=Inner)


def parser(**overrides) -> OneLineParser:
    parser = OneLineParser(prog="prog")
    add_options(parser, Outer, overrides)
    return parser


def test_options_come_from_the_fields_nested_ones_too():
    args = parser().parse_args([])
    assert from_options(Outer, args) == Outer()
    args = parser().parse_args(
        [
            "--name",
            "b",
            "--count",
            "5",
            "--switch",
            "-v",
            "x:=1",
            "-v",
            "y:=2",
            "--rate",
            "0.25",
            "--widths",
            "8,16",
        ]
    )
    assert from_options(Outer, args) == Outer(
        name="b",
        count=5,
        switch=True,
        values={"x": "1", "y": "2"},
        inner=Inner(rate=0.25, widths=(8, 16)),
    )
    assert from_options(Outer, args, count=9).count == 9  # a value the caller computed
    help_text = parser().format_help()
    assert "--rate R" in help_text and "--count COUNT" in help_text
    assert "hidden" not in help_text  # a field without help is config only
    assert parser(count={"default": None}).parse_args([]).count is None


@pytest.mark.parametrize(
    "argv",
    [
        ["--count", "x"],
        ["--widths", "4,a"],
        ["-v", "novalue"],
        ["--name", "c"],
        ["--rate", "fast"],
        ["--rate", "1.5"],  # above the spec's maximum
    ],
)
def test_a_bad_value_is_one_line_and_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as stopped:
        parser().parse_args(argv)
    assert stopped.value.code == 2
    error = capsys.readouterr().err
    assert error.startswith("prog: error: argument ") and error.count("\n") == 1


def test_train_options_default_to_the_config():
    config = configure(make_parser().parse_args(["--agent", "bcm_dlrl"]))
    assert config == TrainConfig(agent="bcm_dlrl", out="runs/bcm_dlrl_td3_h1.26")
    config = configure(
        make_parser().parse_args(
            [
                "--agent",
                "cfm_clrl",
                "--algo",
                "ddpg",
                "--hidden",
                "32,32",
                "--actor-lr",
                "3e-5",
                "--imitate",
                "cfm",
                "--critic-warmup",
                "7",
                "-p",
                "steps:=50",
            ]
        )
    )
    assert (config.exploration, config.exploration_sigma) == ("ou", 0.05)
    assert config.learner == LearnerConfig(hidden=(32, 32), actor_lr=3e-5)
    assert (config.imitation.model, config.imitation.critic_updates) == ("cfm", 7)
    assert config.scenario_values == {"steps": "50"}


def test_train_help_formats_every_option():
    # a help text with a literal % once made `train.py --help` raise inside argparse
    help_text = make_parser("train.py").format_help()
    assert "--selection-rule" in help_text and "0.5 %," in help_text


def test_a_recipe_config_is_its_command_line():
    config = recipe_config("learnable", "bcm_dlrl", 1.26)
    assert (config.selection_rule, config.validation_road, config.validation_platoons) == (
        "sane",
        4,
        4,
    )
    assert config.per_vehicle_termination and config.neighbour_flags
    assert config.reward_form.follower == "one_sided" and config.reward_form.jam_gap == 0.0
    jammed = configure(make_parser().parse_args(["--agent", "bcm_dlrl", "--jam-gap", "2"]))
    assert jammed.reward_form == RewardForm(jam_gap=2.0) and jammed.to_dict()["jam_gap"] == 2.0
    centralized = recipe_config("learnable", "bcm_clrl", 1.26)
    assert not centralized.per_vehicle_termination  # a decentralized-only option
    assert recipe_config("paper", "bcm_dlrl", 0.8).selection_rule == "reference"


def test_the_dropout_recipe_shares_every_run_but_the_bilateral_agents():
    dropout = recipe_config("dropout", "bcm_dlrl", 1.26)
    assert dropout.follower_dropout == 0.3
    assert dataclasses.replace(dropout, follower_dropout=0.0) == recipe_config(
        "learnable", "bcm_dlrl", 1.26
    )
    assert recipe_config("dropout", "cfm_dlrl", 1.26) == recipe_config(
        "learnable", "cfm_dlrl", 1.26
    )
    # so cfm_dlrl's dropout run is the learnable one: stored, labelled and found there
    assert run_recipe("dropout", AGENTS["cfm_dlrl"]) == "learnable"
    assert run_recipe("dropout", AGENTS["bcm_dlrl"]) == "dropout"
    assert recipe_label("cfm_dlrl", "dropout") == "cfm_dlrl (learnable)"
    assert seed_checkpoint("cfm_dlrl", 1.26, 2, "dropout") == seed_checkpoint(
        "cfm_dlrl", 1.26, 2, "learnable"
    )
    assert tuned_path("idm", 1.26, "dropout") == tuned_path("idm", 1.26, "learnable")
    with pytest.raises(ParameterError, match="follower-dropout is for"):
        configure(make_parser().parse_args(["--agent", "cfm_dlrl", "--follower-dropout", "0.3"]))


def test_the_refined_recipe_is_the_learnable_one_with_the_audits_fixes():
    refined = recipe_config("refined", "bcm_dlrl", 1.26)
    assert refined.reward_form.jam_gap == 2.0 and refined.platoon_speed_min == 2.0
    assert refined.reward_form.missing_follower == "beyond"
    learnable = dataclasses.replace(
        refined, jam_gap=0.0, platoon_speed_min=10.0, missing_follower="zero"
    )
    assert learnable == recipe_config("learnable", "bcm_dlrl", 1.26)
    # its reward differs from the learnable one's, so every run and tuned baseline is its own
    assert run_recipe("refined", AGENTS["cfm_dlrl"]) == "refined"
    assert tuned_path("idm", 0.8, "refined") != tuned_path("idm", 0.8, "learnable")


def test_each_recipe_names_the_test_suites_of_its_tables():
    from cf_harness.protocol import TEST_SUITES
    from cf_harness.recipes import PAPER_RECIPE, RECIPE_SUITES, RECIPES, recipe_suites

    assert set(RECIPE_SUITES) == set(RECIPES) - {PAPER_RECIPE}
    for suites in RECIPE_SUITES.values():
        assert set(suites) <= set(TEST_SUITES) and len(set(suites)) == len(suites)
    # the learnable and refined recipes are judged on every suite of the goals, both headways
    assert set(RECIPE_SUITES["learnable"]) == set(RECIPE_SUITES["refined"]) == set(TEST_SUITES)
    assert recipe_suites("dropout") == "closed_loop,perturbation"
    with pytest.raises(KeyError):
        recipe_suites(PAPER_RECIPE)


def test_the_ablation_cells_split_the_follower_inputs_from_its_reward():
    from policies.inference.observation_vector import BILATERAL, UNILATERAL
    from policies.models.rl import LEARNED_MODELS
    from policies.registry import MODELS

    assert sorted(ABLATION_CELLS) == [(False, False), (False, True), (True, False), (True, True)]
    for (inputs, follower_reward), agent in ABLATION_CELLS.items():
        kind = AGENTS[agent]
        assert kind.observation == (BILATERAL if inputs else UNILATERAL), agent
        assert kind.bilateral_reward is follower_reward, agent
        assert not kind.centralized and kind.follower_in_task is (inputs or follower_reward)
    assert ABLATION_CELLS[True, True] == "bcm_dlrl" and ABLATION_CELLS[False, False] == "cfm_dlrl"
    # every agent is a registered learned controller, and only those are
    assert sorted(LEARNED_MODELS) == sorted(AGENTS)
    assert sorted(n for n, spec in MODELS.items() if spec.learned) == sorted(AGENTS)
    # under dropout a cell with the follower in its inputs or its reward hides it; the cell
    # with neither is the learnable run
    for agent in ("bcm_dlrl_eq16", "cfm_dlrl_eq17"):
        dropout = recipe_config("dropout", agent, 1.26)
        assert dropout.follower_dropout == 0.3, agent
        assert dataclasses.replace(dropout, follower_dropout=0.0) == recipe_config(
            "learnable", agent, 1.26
        )
        assert run_recipe("dropout", AGENTS[agent]) == "dropout"
        assert recipe_label(agent, "dropout") == f"{agent} (dropout)"
    assert recipe_config("dropout", "cfm_dlrl_eq17", 1.26).per_vehicle_termination


def test_the_reward_only_cell_observes_like_cfm_dlrl_and_is_paid_like_bcm_dlrl():
    """On one platoon episode with the same actions, cfm_dlrl_eq17's env reads the 5-entry
    (plus flags) unilateral observation of cfm_dlrl and pays bcm_dlrl's eq. 17 rewards;
    bcm_dlrl_eq16's reads bcm_dlrl's observation and pays cfm_dlrl's eq. 16 rewards."""
    from cf_harness.training.envs import make_env

    def episode(agent: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
        config = dataclasses.replace(
            recipe_config("learnable", agent, 1.26),
            scenario="platoon",
            scenario_values={"num_controlled": 3},
            steps=30,
        )
        env = make_env(config, AGENTS[agent])
        try:
            observation, _ = env.reset(seed=3)
            observations, rewards = [observation], []
            for step in range(30):
                action = np.full(3, 0.8 if step < 15 else -1.2)
                observation, _, terminated, truncated, info = env.step(action)
                observations.append(observation)
                rewards.append(info["agent_rewards"])
                if terminated or truncated:
                    break
            return observations, rewards
        finally:
            env.close()

    runs = {agent: episode(agent) for agent in ABLATION_CELLS.values()}
    for agent, observer, payer in (
        ("cfm_dlrl_eq17", "cfm_dlrl", "bcm_dlrl"),
        ("bcm_dlrl_eq16", "bcm_dlrl", "cfm_dlrl"),
    ):
        observations, rewards = runs[agent]
        assert len(rewards) == 30
        np.testing.assert_array_equal(np.stack(observations), np.stack(runs[observer][0]))
        np.testing.assert_array_equal(np.stack(rewards), np.stack(runs[payer][1]))
    # and the two rewards differ on this episode, so the comparison could fail
    assert not np.array_equal(np.stack(runs["bcm_dlrl"][1]), np.stack(runs["cfm_dlrl"][1]))
    assert runs["bcm_dlrl"][0][0].shape[1] > runs["cfm_dlrl"][0][0].shape[1]


def test_run_log_keeps_every_column(tmp_path):
    log = RunLog(tmp_path)
    history = [{"episode": 1, "return": 1.0}]
    log.write(history, 10)
    history.append({"episode": 2, "return": 2.0, "eval_return": 0.5})
    log.write(history, 20)
    log.close()
    with (tmp_path / "log.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert rows == [
        {"episode": "1", "return": "1.0", "eval_return": ""},
        {"episode": "2", "return": "2.0", "eval_return": "0.5"},
    ]


def test_resume_restores_what_the_next_episode_depends_on(tmp_path):
    config = TrainConfig(
        agent="bcm_dlrl",
        scenario="platoon",
        steps=20,
        out=str(tmp_path),
        learner=LearnerConfig(hidden=(8,)),
        exploration="ou",
        scenario_values={"num_controlled": 2},
    )
    saved = Trainer(config)
    saved.episode, saved.env_steps, saved.best_episode, saved.best_return = 3, 60, 2, -1.5
    saved.history = [{"episode": 1}]
    saved.rng.standard_normal(5)
    saved.exploration.noise.sample(saved.rng)
    observation, _ = saved.env.reset(seed=1)
    saved.store(
        observation,
        saved.act(observation, explore=True),
        np.ones(len(observation)),
        observation,
        False,
    )
    checkpoints.save_resume(saved)
    metadata = checkpoints.metadata(saved, {"eval_return": 1.0}, "cmd")
    checkpoints.save_policy(saved, tmp_path / "policy.pt", {"eval_return": 1.0}, "cmd")
    assert json.loads((tmp_path / "policy.json").read_text()) == metadata
    loaded = Trainer(config)
    assert loaded.load_resume()
    assert (loaded.episode, loaded.env_steps, loaded.best_episode, loaded.best_return) == (
        3,
        60,
        2,
        -1.5,
    )
    assert loaded.history == saved.history and loaded.buffer.size == saved.buffer.size
    assert np.array_equal(loaded.exploration.noise.state, saved.exploration.noise.state)
    assert loaded.rng.standard_normal() == saved.rng.standard_normal()
    for name, module in saved.learner.modules().items():
        if isinstance(module, torch.nn.Module):
            other = loaded.learner.modules()[name].state_dict()
            assert all(torch.equal(v, other[k]) for k, v in module.state_dict().items())
    for trainer in (saved, loaded):
        trainer.env.close()


def test_the_learning_logs_settings_table_states_the_codes_defaults():
    """Every "(`--option VALUE`, the default" in docs/LEARNING_LOG.md's settings table is
    what train.py runs with when the option is not given."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "LEARNING_LOG.md").read_text()
    table = text.split("## Learners", 1)[1].split("\n\n**", 1)[0]
    claims = re.findall(r"\(`(--[a-z-]+) ([^`]+)`, the default", table)
    assert len(claims) >= 4, claims
    parser = make_parser()
    agent = ["--agent", "bcm_dlrl"]
    default = configure(parser.parse_args(agent))
    for flag, value in claims:
        assert configure(parser.parse_args([*agent, flag, value])) == default, (flag, value)


@dataclass(frozen=True)
class Optional_:
    limit: int | None = parameter(None, "a limit", minimum=1)
    mode: bool | None = parameter(None, "on, off or not said")
    tags: list[str] = parameter([], "a tag (repeatable)", flag="--tag")


def test_optional_repeatable_and_three_way_options():
    parser = OneLineParser(prog="prog")
    add_options(parser, Optional_)
    assert from_options(Optional_, parser.parse_args([])) == Optional_()
    given = from_options(
        Optional_, parser.parse_args(["--limit", "3", "--no-mode", "--tag", "a", "--tag", "b"])
    )
    assert given == Optional_(limit=3, mode=False, tags=["a", "b"])
    assert from_options(Optional_, parser.parse_args(["--mode"])).mode is True
    assert Optional_().tags is not Optional_().tags  # a list default is copied


def test_a_value_outside_its_declared_range_is_refused_in_one_line(capsys):
    parser = OneLineParser(prog="prog")
    add_options(parser, Optional_)
    with pytest.raises(SystemExit) as stopped:
        parser.parse_args(["--limit", "0"])
    assert stopped.value.code == 2
    assert capsys.readouterr().err == ("prog: error: argument --limit: 0 is below the minimum 1\n")


def test_no_script_declares_an_option_by_hand():
    """Every script's command line comes from a dataclass of parameter() fields
    (config_cli.parse_options): a new option is a new field, with its help and range."""
    by_hand = [
        path.name
        for path in sorted((ROOT / "scripts").glob("*.py"))
        if "add_argument(" in path.read_text() or "ArgumentParser(" in path.read_text()
    ]
    assert by_hand == []


def test_every_script_usage_keeps_its_lines():
    """A usage line that continues in the shell (ends with a backslash) keeps its backslash
    and its line break in ``--help``: a lone backslash in a docstring joins the lines."""
    joined = []
    for path in sorted((ROOT / "scripts").glob("*.py")):
        module = ast.parse(path.read_text())
        doc = ast.get_docstring(module, clean=False) or ""
        joined += [f"{path.name}: {line[:60]}" for line in doc.splitlines() if len(line) > 100]
    assert joined == []


def test_no_script_edits_sys_path():
    """Scripts import the project's packages through the editable install (make setup) and
    the ROS packages through the sourced overlay, never by putting the checkout on sys.path
    (issue #26): a script that needs a sibling's code gets it from a package."""
    editing = [
        path.name
        for path in sorted((ROOT / "scripts").glob("*.py"))
        if re.search(r"\bsys\.path\b", path.read_text())
    ]
    assert editing == []


def curve(scores: list[float]) -> list[dict]:
    """log.csv's evaluated rows with these validation scores."""
    return [{"eval_return": str(s)} for s in scores]


def test_a_curve_is_flat_when_its_last_third_stays_within_the_middle_thirds_spread():
    from cf_harness.training.curves import flattened

    # middle third 1, 3 (mean 2, spread 1); last third 2.5, 3.5 (mean 3): change +1, flat
    assert flattened(curve([0, 0, 1, 3, 2.5, 3.5])) == (True, 1.0, 1.0)
    # still rising: last third mean 5 against the middle third's 2 +- 1
    assert flattened(curve([0, 0, 1, 3, 4, 6])) == (False, 3.0, 1.0)
    # falling counts as well: the curve has not settled
    assert flattened(curve([0, 0, 1, 3, -1, -1])) == (False, -3.0, 1.0)


def test_until_flat_continues_each_unflat_run_by_its_step_to_the_cap():
    """Hand verdicts: a flat run is left, a failed one too; an unflat one goes on 30 episodes
    at a time until flat, another until the cap; a run already past its options' budget
    goes on from where it is; wall times add up over the rounds."""
    from cf_harness.grid import Job, Result, until_flat
    from cf_harness.training.curves import Flatness

    def job(name: str, episodes: int = 120) -> Job:
        return Job(
            "bcm_dlrl", 1.26, 0, Path(name), ("--steps", "3600", "--episodes", str(episodes))
        )

    # each folder's verdicts, round by round: (flat, episodes trained)
    verdicts = {
        "flat": [(True, 120)],
        "slow": [(False, 120), (False, 150), (True, 180)],
        "never": [(False, 120), (False, 150), (False, 170)],
        "failed": [],
        "ahead": [(False, 150), (True, 180)],  # an earlier call took it to 150
    }
    rounds: list[list[tuple[str, int]]] = []

    def run(jobs):
        rounds.append([(str(j.folder), j.option("--episodes", 0)) for j in jobs])
        return [Result(j.name, 1 if str(j.folder) == "failed" else 0, 10.0, "", 0) for j in jobs]

    def flatness(folder: Path) -> Flatness:
        flat, episodes = verdicts[str(folder)].pop(0)
        return Flatness(flat, 0.5, 0.1, episodes * 3600 + 17, episodes * 3600)

    said: list[str] = []
    results = until_flat(
        [job("flat"), job("slow"), job("never"), job("failed"), job("ahead")],
        run,
        max_episodes=170,
        flatness=flatness,
        say=said.append,
    )
    assert rounds == [
        [("flat", 120), ("slow", 120), ("never", 120), ("failed", 120), ("ahead", 120)],
        [("slow", 150), ("never", 150), ("ahead", 170)],
        [("slow", 170), ("never", 170)],
    ]
    assert [r.code for r in results] == [0, 0, 0, 1, 0]
    assert [r.wall_s for r in results] == [10.0, 30.0, 30.0, 10.0, 20.0]
    assert said[0] == (
        "bcm_dlrl 1.26 s seed 0: 432000 updates, 432017 environment steps; "
        "last third +0.500 against spread 0.100: flat"
    )
    assert sum("not flat at the cap of 170 episodes" in line for line in said) == 1
    assert all(not verdict for verdict in verdicts.values())  # every verdict was asked for


def test_a_job_with_a_new_budget_keeps_its_other_options():
    from cf_harness.grid import Job

    job = Job("cfm_dlrl", 0.8, 3, Path("r"), ("--episodes", "120", "--quiet", "--episodes", "9"))
    assert job.option("--episodes", 1) == 9 and job.option("--steps", 3600) == 3600
    longer = job.with_episodes(150)
    assert longer.options == ("--quiet", "--episodes", "150")
    assert longer.command()[-4:] == ["r", "--quiet", "--episodes", "150"]


def test_until_flat_resumes_a_real_train_py_run_from_its_end(tmp_path, capsys):
    """train.py in this process, three episodes, then continued one episode at a time to
    five (the verdict read from the run's own log.csv, its 'flat' overridden): each
    continuation resumes from the end of the last (the trainer saves its resumable state
    there), so the run is the same, row for row, as five episodes in one go."""
    from cf_harness.grid import Job, Result, until_flat
    from cf_harness.training.curves import run_flatness
    from in_process import load_script

    train_main = load_script("train").main
    options = (
        *("--scenario", "platoon", "--steps", "100", "--eval-every", "1"),
        *("--hidden", "16,16", "--batch-size", "32", "--train-every", "4", "--quiet"),
    )

    def run(jobs):
        return [Result(j.name, int(train_main(j.command()[2:])), 0.0, "", 0) for j in jobs]

    def never_flat(folder: Path):
        verdict = run_flatness(folder)
        assert verdict is not None
        return dataclasses.replace(verdict, flat=False)

    continued = Job("bcm_dlrl", 1.26, 4, tmp_path / "continued", (*options, "--episodes", "3"))
    straight = Job("bcm_dlrl", 1.26, 4, tmp_path / "straight", (*options, "--episodes", "5"))
    said: list[str] = []
    results = until_flat([continued], run, 5, flatness=never_flat, step_episodes=1, say=said.append)
    assert [r.code for r in results] == [0]
    assert [line.rsplit(": ", 1)[1] for line in said] == [
        "not flat, continued to 4 episodes",
        "not flat, continued to 5 episodes",
        "not flat at the cap of 5 episodes",
    ]
    assert capsys.readouterr().err.count("resuming") == 2
    assert run([straight])[0].code == 0

    def rows(folder: Path) -> list[dict]:
        with open(folder / "log.csv") as handle:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(handle)]

    assert [r["episode"] for r in rows(continued.folder)] == ["1", "2", "3", "4", "5"]
    assert rows(continued.folder) == rows(straight.folder)
