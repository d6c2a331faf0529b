"""Name -> model registry: what the ``--controller`` option and the node's ``model`` select."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from cf_core.parameters import ParameterError, coerce, from_values, specs
from cf_core.vehicle_state import VehicleState
from policies.models.gipps import GippsParameters, gipps_accel
from policies.models.idm import IDMParameters, idm_accel
from policies.models.linear import LinearParameters, bcm_accel, cfm_accel
from policies.models.rl import (
    RLParameters,
    centralized_accels,
    decentralized_accel,
    group_members,
    resolve_policy,
)
from policies.observation import Observation

SUMO_MODEL = "sumo"
# the paper's classical car-following models (the learned ones: policies.models.rl.LEARNED_MODELS)
CLASSICAL_MODELS = ("idm", "gipps", "bcm", "cfm")


@dataclass(frozen=True)
class ModelSpec:
    """A registered model: its parameters and its acceleration law (None: SUMO drives)."""

    name: str
    description: str
    parameters: type | None
    accel: Callable[[Observation, Any], float] | None
    learned: bool = False  # a trained policy, loaded from a checkpoint


MODELS: dict[str, ModelSpec] = {
    "idm": ModelSpec("idm", "Intelligent Driver Model (eqs. 8-9)", IDMParameters, idm_accel),
    "gipps": ModelSpec("gipps", "Gipps safe-speed model (eq. 7)", GippsParameters, gipps_accel),
    "bcm": ModelSpec(
        "bcm",
        "Bilateral Control Model (eq. 10; eq. 11 without follower)",
        LinearParameters,
        bcm_accel,
    ),
    "cfm": ModelSpec(
        "cfm", "linear unilateral car-following model (eq. 11)", LinearParameters, cfm_accel
    ),
    SUMO_MODEL: ModelSpec(SUMO_MODEL, "no external command: SUMO's own model drives", None, None),
    "cfm_clrl": ModelSpec(
        "cfm_clrl",
        "unilateral deep-RL, centralized training (eq. 16)",
        RLParameters,
        None,
        learned=True,
    ),
    "bcm_clrl": ModelSpec(
        "bcm_clrl",
        "bilateral deep-RL, centralized training (eq. 17)",
        RLParameters,
        None,
        learned=True,
    ),
    "bcm_dlrl": ModelSpec(
        "bcm_dlrl",
        "bilateral deep-RL, decentralized shared policy (eq. 17; the paper's method)",
        RLParameters,
        None,
        learned=True,
    ),
    "cfm_dlrl": ModelSpec(
        "cfm_dlrl",
        "unilateral deep-RL, decentralized shared policy "
        "(eq. 16; bcm_dlrl's ablation without the follower)",
        RLParameters,
        None,
        learned=True,
    ),
    "bcm_dlrl_eq16": ModelSpec(
        "bcm_dlrl_eq16",
        "bilateral deep-RL, decentralized shared policy on the unilateral reward "
        "(eq. 16; the ablation's follower inputs without the follower's terms)",
        RLParameters,
        None,
        learned=True,
    ),
    "cfm_dlrl_eq17": ModelSpec(
        "cfm_dlrl_eq17",
        "unilateral deep-RL, decentralized shared policy on the bilateral reward "
        "(eq. 17; the ablation's follower terms without the follower inputs)",
        RLParameters,
        None,
        learned=True,
    ),
}


def get_model(name: str) -> ModelSpec:
    """The model called ``name``; ParameterError naming the known ones otherwise."""
    if name not in MODELS:
        raise ParameterError(f"unknown model '{name}' (known: {', '.join(MODELS)})")
    return MODELS[name]


def model_parameter(model: str, name: str, value: Any) -> Any:
    """``value`` (text from ``-p``, or a YAML value) as model ``model``'s parameter ``name``
    in its declared type: "3" for a float parameter is 3.0; "0.5" for an integer one, an
    unknown name or a value out of range is a ParameterError with the reason. Every path
    (in-process, graph, launch, swap) sends the nodes the same typed value."""
    spec = get_model(model)
    if spec.parameters is None:
        raise ParameterError(f"model '{model}' has no parameters (got '{model}.{name}')")
    declared = specs(spec.parameters)
    if name not in declared:
        raise ParameterError(
            f"unknown parameter '{name}' of model '{model}' (known: {', '.join(sorted(declared))})"
        )
    kind, _, parameter_spec = declared[name]
    return coerce(f"{model}.{name}", value, kind, parameter_spec)


@dataclass(frozen=True)
class Controller:
    """A model bound to its parameters."""

    spec: ModelSpec
    parameters: Any
    policy: Any = None  # the loaded network of a learned model

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def drives_itself(self) -> bool:
        """True for ``sumo``: no command is sent, SUMO's model drives."""
        return self.spec.accel is None and self.policy is None

    @property
    def joint(self) -> bool:
        """True for a centralized policy: it needs its group's states (``command_group``)."""
        return self.policy is not None and self.policy.centralized

    def command(self, obs: Observation) -> float:
        """Acceleration (m/s^2) for ``obs`` (not for centralized policies)."""
        if self.policy is not None:
            if self.policy.centralized:
                raise RuntimeError(f"{self.name} is centralized: use command_group")
            return decentralized_accel(self.policy, obs)
        if self.spec.accel is None:
            raise RuntimeError("the sumo model sends no commands")
        return self.spec.accel(obs, self.parameters)

    def command_group(
        self, members: list[str], states: Mapping[str, VehicleState], dt: float
    ) -> dict[str, float]:
        """Accelerations of a centralized policy's vehicles from all their states."""
        return centralized_accels(self.policy, members, states, dt)


def compute_commands(
    controllers: Mapping[str, Controller], states: Mapping[str, VehicleState], dt: float
) -> dict[str, float]:
    """Every externally driven vehicle's command from the states of this step.

    A centralized policy answers for each index block of vehicles (``group_members``) at
    once, from the states of the block's members still in the network.
    """
    commands: dict[str, float] = {}
    for vehicle_id, controller in controllers.items():
        if controller.drives_itself or vehicle_id not in states or vehicle_id in commands:
            continue
        if controller.joint:
            members = group_members(vehicle_id, controller.policy.agents, len(controllers))
            accels = controller.command_group(members, states, dt)
            commands.update({v: a for v, a in accels.items() if controllers.get(v) is controller})
        else:
            commands[vehicle_id] = controller.command(
                Observation.from_state(states[vehicle_id], dt)
            )
    return commands


def rl_controller(name: str, policy: Any) -> Controller:
    """A learned model bound to an in-memory policy (used to evaluate during training)."""
    return Controller(get_model(name), RLParameters(), policy)


def make_controller(
    name: str, values: Mapping[str, Any] | None = None, target_headway: float | None = None
) -> Controller:
    """Bind model ``name`` to its defaults, the scenario's target headway, then ``values``."""
    spec = get_model(name)
    values = dict(values or {})
    if spec.parameters is None:
        if values:
            raise ParameterError(f"model '{name}' has no parameters (got {', '.join(values)})")
        return Controller(spec, None)
    base = spec.parameters()
    if target_headway is not None and "time_headway" in specs(spec.parameters):
        base = dataclasses.replace(base, time_headway=target_headway)
    parameters = from_values(spec.parameters, values, base=base)
    if spec.learned:
        return Controller(spec, parameters, resolve_policy(name, parameters))
    return Controller(spec, parameters)
