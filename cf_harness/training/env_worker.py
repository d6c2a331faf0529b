"""A training run's environment in a process of its own, stepping while the learner updates.

One run on 2 cores: the main process computes an action, hands it to the worker and runs
its gradient update while SUMO steps there (``TrainConfig.env_worker``). The worker builds
the same envs the run would (``cf_harness.training.envs``: the training scenario's, the
platoon, or a protocol episode's ``Case``) from picklable descriptions, so nothing of SUMO
crosses the pipe: actions go one way, observations, rewards and the step's outcome the
other. The order is fixed (act, start the step, update, take the step's result, store), so
a run is as deterministic as the sequential one; it differs from it only in that each
update samples the buffer before, not after, the step that runs beside it.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from cf_harness.env import CarFollowingEnv
from cf_harness.protocol import Case
from cf_harness.training.config import TrainConfig
from cf_harness.training.envs import episode_env, make_env, make_platoon
from policies.learning.agents import AgentKind

MAIN, PLATOON = "main", "platoon"  # the run's two standing envs; else a protocol Case
STOP_WAIT_S = 10.0  # how long closing waits for the worker to end before killing it


class EnvWorkerError(RuntimeError):
    """The worker failed or died; its message says why."""


@dataclass(frozen=True)
class StepResult:
    """What ``CarFollowingEnv.step`` returned, less what training does not read."""

    observation: np.ndarray
    terminated: bool
    truncated: bool
    agent_rewards: np.ndarray
    agent_terminated: np.ndarray
    collisions: list


def step_result(env: CarFollowingEnv, action: np.ndarray) -> StepResult:
    """Step ``env`` with ``action``: what training keeps of it (here or in the worker)."""
    observation, _, terminated, truncated, info = env.step(action)
    return StepResult(
        observation,
        terminated,
        truncated,
        info["agent_rewards"],
        info["agent_terminated"],
        info["collisions"],
    )


def _serve(connection: Connection, config: TrainConfig, kind: AgentKind, agents: int) -> None:
    """The worker's loop: build, reset and step envs as told until "close"."""
    standing: dict[str, CarFollowingEnv | None] = {}
    env: CarFollowingEnv | None = None
    episode_own = False
    try:
        while True:
            command, argument = connection.recv()
            if command == "reset":
                which, seed, options = argument
                if env is not None and episode_own:
                    env.close()
                if isinstance(which, Case):
                    env, episode_own = episode_env(config, kind, which), True
                else:
                    if which not in standing:
                        standing[which] = (
                            make_env(config, kind)
                            if which == MAIN
                            else make_platoon(config, kind, agents)
                        )
                    env, episode_own = standing[which], False
                assert env is not None, f"no {which} env in this run"
                observation, _ = env.reset(seed=seed, options=options)
                connection.send(("ok", (observation, env.built.name)))
            elif command == "step":
                assert env is not None, "a step before any reset"
                connection.send(("ok", step_result(env, argument)))
            elif command == "close":
                break
    except EOFError:  # the run went away
        pass
    except Exception as error:  # reported to the run, which raises it
        connection.send(("error", f"{type(error).__name__}: {error}"))
    finally:
        if env is not None and episode_own:
            env.close()
        for standing_env in standing.values():
            if standing_env is not None:
                standing_env.close()


class EnvWorker:
    """The run's side of the worker: ``reset`` an env, then ``begin`` and ``finish`` each
    step (the update runs between the two)."""

    def __init__(self, config: TrainConfig, kind: AgentKind, agents: int) -> None:
        context = multiprocessing.get_context("spawn")  # a fresh libsumo, no forked SUMO
        self._connection, theirs = context.Pipe()
        self._process = context.Process(
            target=_serve, args=(theirs, config, kind, agents), daemon=True
        )
        self._process.start()
        theirs.close()
        self._pending = False

    def _died(self) -> EnvWorkerError:
        self._process.join(STOP_WAIT_S)
        return EnvWorkerError(f"the env worker died (exit code {self._process.exitcode})")

    def _send(self, message: tuple) -> None:
        try:
            self._connection.send(message)
        except (BrokenPipeError, ConnectionResetError):
            raise self._died() from None

    def _answer(self) -> Any:
        try:
            status, value = self._connection.recv()
        except (EOFError, ConnectionResetError):
            raise self._died() from None
        if status == "error":
            raise EnvWorkerError(f"the env worker failed: {value}")
        return value

    def reset(
        self, which: str | Case, seed: int | None, options: dict | None
    ) -> tuple[np.ndarray, str]:
        """Start an episode on ``which`` env; its first observation and scenario name."""
        self._send(("reset", (which, seed, options)))
        return self._answer()

    def begin(self, action: np.ndarray) -> None:
        """Start a step with ``action``; the worker steps while the caller works."""
        self._send(("step", action))
        self._pending = True

    def finish(self) -> StepResult:
        """The step ``begin`` started, once it is done."""
        assert self._pending, "finish without begin"
        self._pending = False
        return self._answer()

    def close(self) -> None:
        """End the worker (its envs close with it)."""
        if self._process.is_alive():
            try:
                self._connection.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
            self._process.join(STOP_WAIT_S)
            if self._process.is_alive():
                self._process.kill()
                self._process.join()
        self._connection.close()
