"""Name -> model registry: what the ``--controller`` option and the node's ``model`` select."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Mapping

from policies.models.gipps import GippsParameters, gipps_accel
from policies.models.idm import IDMParameters, idm_accel
from policies.models.linear import LinearParameters, bcm_accel, cfm_accel
from policies.observation import Observation
from sumo_bridge.parameters import ParameterError, from_values, specs

SUMO_MODEL = "sumo"


@dataclass(frozen=True)
class ModelSpec:
    """A registered model: its parameters and its acceleration law (None: SUMO drives)."""

    name: str
    description: str
    parameters: type | None
    accel: Callable[[Observation, Any], float] | None


MODELS: dict[str, ModelSpec] = {
    "idm": ModelSpec("idm", "Intelligent Driver Model (eqs. 8-9)", IDMParameters, idm_accel),
    "gipps": ModelSpec("gipps", "Gipps safe-speed model (eq. 7)", GippsParameters, gipps_accel),
    "bcm": ModelSpec("bcm", "Bilateral Control Model (eq. 10; eq. 11 without follower)",
                     LinearParameters, bcm_accel),
    "cfm": ModelSpec("cfm", "linear unilateral car-following model (eq. 11)",
                     LinearParameters, cfm_accel),
    SUMO_MODEL: ModelSpec(SUMO_MODEL, "no external command: SUMO's own model drives",
                          None, None),
}


def get_model(name: str) -> ModelSpec:
    """The model called ``name``; ParameterError naming the known ones otherwise."""
    if name not in MODELS:
        raise ParameterError(f"unknown model '{name}' (known: {', '.join(MODELS)})")
    return MODELS[name]


@dataclass(frozen=True)
class Controller:
    """A model bound to its parameters."""

    spec: ModelSpec
    parameters: Any

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def drives_itself(self) -> bool:
        """True for ``sumo``: no command is sent, SUMO's model drives."""
        return self.spec.accel is None

    def command(self, obs: Observation) -> float:
        """Acceleration (m/s^2) for ``obs``."""
        if self.spec.accel is None:
            raise RuntimeError("the sumo model sends no commands")
        return self.spec.accel(obs, self.parameters)


def make_controller(name: str, values: Mapping[str, Any] | None = None,
                    target_headway: float | None = None) -> Controller:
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
    return Controller(spec, from_values(spec.parameters, values, base=base))
