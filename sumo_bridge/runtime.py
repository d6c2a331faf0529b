"""How the World runs SUMO: in this process (libsumo) or over a socket (TraCI, optionally
sumo-gui to watch). Changes nothing of the traffic, so it is not a scenario parameter and
not part of the generated files' cache key."""

from __future__ import annotations

from dataclasses import dataclass

from cf_core.parameters import parameter


@dataclass(frozen=True)
class RuntimeSettings:
    """The SUMO backend of a World."""

    backend: str = parameter(
        "libsumo",
        "how the World drives SUMO: in-process libsumo or TraCI over a socket",
        choices=("libsumo", "traci"),
    )
    gui: bool = parameter(False, "with backend traci: run sumo-gui to watch (needs a display)")
