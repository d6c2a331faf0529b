"""Checkpoints of a run: the deployable policy with its metadata, and the resumable state.

A policy checkpoint is the actor's state dict (``.pt``) beside a JSON record (``.json``):
what ``policies.inference.policy`` needs to rebuild the controller (agent, observation,
action head) and how it was made (config, seed, budget used, git commit, command,
warm starts, evaluation). The resumable state (``resume.pt``, ``replay.npz``,
``history.json``, ``demonstrations.npz``) holds everything the next episode depends on:
networks, optimisers, counters, exploration noise and both random generators, so a resumed
run continues exactly as an uninterrupted one would.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from policies.inference.policy import CHECKPOINT_FORMAT, LoadedPolicy, policy_from_state

if TYPE_CHECKING:
    from cf_harness.training.trainer import Trainer

ROOT = Path(__file__).resolve().parents[2]


def git_commit() -> str:
    try:
        return (
            subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=5
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def metadata(trainer: Trainer, evaluation: dict | None, command: str) -> dict:
    """The JSON record of the trainer's current actor."""
    config = trainer.config
    return {
        "format": CHECKPOINT_FORMAT,
        "agent": trainer.kind.to_dict(),
        "algorithm": config.algo,
        "agents": trainer.blocks,
        "vehicle_ids": list(trainer.env.ids),
        "observation": trainer.env.spec_.to_dict(),
        "action": {
            "low": -config.learner.max_action,
            "high": config.learner.max_action,
            "unit": "m/s^2",
            **trainer.head.to_dict(),
        },
        "target_headway": config.target_headway,
        "training": config.to_dict(),
        "seed": config.seed,
        "episodes_trained": trainer.episode,
        "selected_at_episode": trainer.best_episode or trainer.episode,
        "env_steps": trainer.env_steps,
        "gradient_updates": trainer.learner.updates,
        "training_wall_s": trainer.train_seconds,
        "git_commit": git_commit(),
        "command": command,
        "initialised_from": trainer.initialised_from,
        "imitation": trainer.imitation_record,
        "selection_reference": trainer.reference,
        "evaluation": evaluation or {},
    }


def current_policy(trainer: Trainer) -> LoadedPolicy:
    """The actor in its deployed form (float64 NumPy), as the controllers run it."""
    return policy_from_state(trainer.learner.actor.state_dict(), metadata(trainer, None, ""))


def save_policy(trainer: Trainer, path: Path, evaluation: dict | None, command: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().clone() for k, v in trainer.learner.actor.state_dict().items()}
    torch.save(state, path)
    path.with_suffix(".json").write_text(
        json.dumps(metadata(trainer, evaluation, command), indent=2) + "\n"
    )


def load_modules(trainer: Trainer, state: dict) -> None:
    """Networks and optimisers from a ``resume.pt``'s state."""
    for name, module in trainer.learner.modules().items():
        module.load_state_dict(state["modules"][name])


def load_replay(trainer: Trainer, path: Path) -> None:
    with np.load(path) as replay:
        trainer.buffer.load({k: replay[k] for k in replay.files})


def save_resume(trainer: Trainer) -> None:
    out = trainer.out
    out.mkdir(parents=True, exist_ok=True)
    state = {f"{name}": module.state_dict() for name, module in trainer.learner.modules().items()}
    torch.save(
        {
            "modules": state,
            "episode": trainer.episode,
            "env_steps": trainer.env_steps,
            "updates": trainer.learner.updates,
            "train_seconds": trainer.train_seconds,
            "noise": torch.as_tensor(trainer.exploration.noise.state),
            "best_return": trainer.best_return,
            "best_episode": trainer.best_episode,
            "best_tier": trainer.best_tier,
            "rng": json.dumps(trainer.rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            "imitation": json.dumps(trainer.imitation_record),
        },
        out / "resume.pt",
    )
    # numpy's stub lets mypy match the **arrays to allow_pickle
    np.savez(out / "replay.npz", **trainer.buffer.state())  # type: ignore[arg-type]
    kept = out / "demonstrations.npz"
    if trainer.demonstrations is not None and not kept.exists():  # they never change
        np.savez(kept, observations=trainer.demonstrations[0], commands=trainer.demonstrations[1])
    (out / "history.json").write_text(json.dumps(trainer.history))


def load_resume(trainer: Trainer) -> bool:
    """Continue the run in ``trainer.out`` where its last ``save_resume`` left it, if any."""
    out = trainer.out
    path = out / "resume.pt"
    if not path.exists():
        return False
    state = torch.load(path, map_location="cpu", weights_only=True)
    load_modules(trainer, state)
    trainer.episode = int(state["episode"])
    trainer.env_steps = int(state["env_steps"])
    trainer.learner.updates = int(state["updates"])
    trainer.train_seconds = float(state["train_seconds"])
    trainer.best_return = float(state.get("best_return", -float("inf")))
    trainer.best_episode = int(state.get("best_episode", 0))
    trainer.best_tier = int(state.get("best_tier", -1))
    trainer.exploration.noise.state = state["noise"].numpy()
    trainer.rng.bit_generator.state = json.loads(state["rng"])
    torch.set_rng_state(state["torch_rng"])
    trainer.imitation_record = json.loads(state.get("imitation", "null"))
    load_replay(trainer, out / "replay.npz")
    trainer.history = json.loads((out / "history.json").read_text())
    if (out / "demonstrations.npz").exists():
        with np.load(out / "demonstrations.npz") as kept:
            trainer.demonstrations = (kept["observations"], kept["commands"])
    return True
