"""A trained actor for deployment: read without torch (``checkpoint_file``), run in numpy.

Inference in numpy keeps the controller fast and makes the direct path and the controller
node compute bit-identical commands from the same observation; reading the checkpoint with
an unpickler stricter than ``torch.load(weights_only=True)`` spares every controller process
the torch import.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cf_core.parameters import ParameterError
from policies.inference.action_head import ActionHead
from policies.inference.checkpoint_file import CheckpointError, read_state
from policies.inference.observation_vector import ObservationSpec

CHECKPOINT_FORMAT = "cf-stack-policy/1"


@dataclass(frozen=True)
class Layer:
    weight: np.ndarray
    bias: np.ndarray
    norm_weight: np.ndarray | None = None
    norm_bias: np.ndarray | None = None


class LoadedPolicy:
    """Actor MLP (Linear -> LayerNorm -> ReLU ..., Linear, tanh, action head) in numpy."""

    def __init__(self, layers: list[Layer], action_scale: float, metadata: dict[str, Any]) -> None:
        self.layers = layers
        self.action_scale = action_scale
        self.metadata = metadata
        self.spec = ObservationSpec.from_dict(metadata["observation"])
        self.agents = int(metadata["agents"])  # joint size (1 for DL)
        self.centralized = bool(metadata["agent"]["centralized"])
        self.head = ActionHead.from_dict(metadata.get("action"), action_scale)

    def act(self, vectors: np.ndarray) -> np.ndarray:
        """Actions for a batch of observation vectors (rows)."""
        return forward(self.layers, self.head, vectors)


def forward(layers: list[Layer], head: ActionHead, vectors: np.ndarray) -> np.ndarray:
    """The actor in numpy (float64): Linear -> LayerNorm -> ReLU ..., Linear, tanh, head."""
    inputs = np.asarray(vectors, dtype=np.float64)
    x = inputs
    for layer in layers[:-1]:
        x = x @ layer.weight.T + layer.bias
        centred = x - x.mean(axis=-1, keepdims=True)
        variance = (centred * centred).mean(axis=-1, keepdims=True)  # np.var's own steps
        x = centred / np.sqrt(variance + 1e-5) * layer.norm_weight + layer.norm_bias
        x = np.maximum(x, 0.0)
    last = layers[-1]
    accelerations: np.ndarray = head.accelerations(
        np.tanh(x @ last.weight.T + last.bias), inputs, np.clip, np.where
    )
    return accelerations


def metadata_path(checkpoint: Path) -> Path:
    return checkpoint.with_suffix(".json")


def policy_from_state(state: dict[str, Any], metadata: dict[str, Any]) -> LoadedPolicy:
    """Build the numpy policy from an actor state dict (tensors or arrays)."""
    layers = layers_from_state(state)
    return LoadedPolicy(layers, float(state_array(state, "action_scale")), metadata)


def state_array(state: dict[str, Any], name: str, copy: bool = True) -> np.ndarray:
    """One entry of an actor state dict as an array: a float64 copy, or (``copy`` False) a
    view of the tensor's own memory that follows its in-place updates."""
    value = state[name]
    if hasattr(value, "detach"):
        array: np.ndarray = value.detach().cpu().numpy()
        return array.astype(np.float64) if copy else array
    return np.asarray(value, dtype=np.float64)


def layers_from_state(state: dict[str, Any], copy: bool = True) -> list[Layer]:
    """The layers of an actor state dict (``body.K.weight`` / ``.bias``, LayerNorms between)."""

    def array(name: str) -> np.ndarray:
        return state_array(state, name, copy)

    indices = sorted({int(k.split(".")[1]) for k in state if k.startswith("body.")})
    layers: list[Layer] = []
    pending: Layer | None = None
    for index in indices:
        prefix = f"body.{index}"
        weight = array(f"{prefix}.weight")
        if weight.ndim == 2:
            if pending is not None:
                layers.append(pending)
            pending = Layer(weight, array(f"{prefix}.bias"))
        else:  # LayerNorm after the pending linear layer
            assert pending is not None, f"{prefix}: a LayerNorm before any linear layer"
            pending = Layer(pending.weight, pending.bias, weight, array(f"{prefix}.bias"))
    assert pending is not None, "no linear layer in the actor state"
    layers.append(pending)
    return layers


def _first_line(error: Exception) -> str:
    """An error's message for a one-line refusal: its first line, at most 120 characters."""
    text = str(error).strip()
    return text.splitlines()[0][:120] if text else ""


@functools.lru_cache(maxsize=32)
def _load(path: str, modified: float) -> LoadedPolicy:
    file = Path(path)
    try:
        state = read_state(file)  # a dict, or a CheckpointError
    except (CheckpointError, OSError) as error:  # a refused global, truncated, not a zip
        reason = _first_line(error) or type(error).__name__
        raise ParameterError(f"checkpoint {file} cannot be loaded safely: {reason}") from None
    if "body.0.weight" not in state or "action_scale" not in state:
        raise ParameterError(f"checkpoint {file} is not an actor checkpoint of this project")
    meta_file = metadata_path(file)
    try:
        metadata = json.loads(meta_file.read_text())
    except (OSError, ValueError):
        raise ParameterError(
            f"checkpoint {file} has no readable metadata {meta_file.name}"
        ) from None
    if not isinstance(metadata, dict) or metadata.get("format") != CHECKPOINT_FORMAT:
        raise ParameterError(f"checkpoint {file}: metadata format is not {CHECKPOINT_FORMAT}")
    try:
        return policy_from_state(state, metadata)
    except (ValueError, TypeError, KeyError, IndexError, AssertionError, AttributeError) as error:
        # layers that do not fit, a metadata field missing: the file is refused, whatever
        # its contents, in one line (a controller keeps its old model)
        reason = _first_line(error)
        raise ParameterError(
            f"checkpoint {file} is not an actor checkpoint of this project "
            f"({type(error).__name__}{': ' + reason if reason else ''})"
        ) from None


def load_policy(path: str | Path) -> LoadedPolicy:
    """Load and cache a policy checkpoint; ParameterError (one line) if it is not one."""
    file = Path(path)
    if not file.is_file():
        raise ParameterError(f"checkpoint {file} does not exist")
    return _load(str(file.resolve()), file.stat().st_mtime)
