"""How fast one training run goes: environment steps and gradient updates per second, and
where a step's time goes (``scripts/bench.py``, ``scripts/bench_training.py``)."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable
from typing import Any

from cf_harness.training.config import TrainConfig


def timed(function: Callable, spent: dict[str, float], name: str) -> Callable:
    """``function``, adding its wall time to ``spent[name]``."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        started = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            spent[name] += time.perf_counter() - started

    return wrapper


def training_rate(config: TrainConfig) -> dict[str, Any]:
    """Environment steps and gradient updates per second of one run of ``config`` (its
    set-up excluded, its folder a scratch one), and the share of the wall time in updates,
    in the env step and in acting. With ``env_worker`` the env's share is the time the run
    waits for the worker's step beyond the update that ran beside it."""
    from cf_harness.training.trainer import Trainer

    with tempfile.TemporaryDirectory() as folder:
        trainer = Trainer(dataclasses.replace(config, out=folder))
        spent = {"update": 0.0, "env": 0.0, "act": 0.0}
        env_owner, env_method = (
            (trainer.worker, "finish") if trainer.worker is not None else (trainer.env, "step")
        )
        for name, owner, method in (
            ("update", trainer.learner, "update"),
            ("env", env_owner, env_method),
            ("act", trainer, "act"),
        ):
            setattr(owner, method, timed(getattr(owner, method), spent, name))
        started = time.perf_counter()
        trainer.train()
        wall = time.perf_counter() - started
    return {
        "env_steps_per_s": trainer.env_steps / wall,
        "updates_per_s": trainer.learner.updates / wall,
        # the rest is replay storage and bookkeeping
        "share": {k: v / wall for k, v in spent.items()},
    }
