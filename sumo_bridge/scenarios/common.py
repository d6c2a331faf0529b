"""What every scenario shares: common parameters, the built result, vehicle types, cache."""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

from cf_core.control_settings import ControlSettings
from cf_core.leader_profiles import LeaderProfile
from cf_core.parameters import ParameterError, as_dict, parameter
from cf_core.vehicle_types import HUMAN_TIME_HEADWAY_S, IDM_DEFAULTS, PHYSICAL_EMERGENCY_DECEL

CONTROLLED_TYPE = "controlled"
HUMAN_TYPE = "human"
LEADER_TYPE = "leader"


@dataclass(frozen=True)
class ScenarioParameters:
    """Parameters every scenario has: the road's traffic and the vehicles' physics.

    The controllers' settings (``target_headway``, the shield) are ``ControlSettings``; how
    SUMO runs (``backend``, ``gui``) is ``sumo_bridge.runtime.RuntimeSettings``.
    """

    seed: int = parameter(0, "random seed of SUMO and of any noise", minimum=0)
    steps: int = parameter(3600, "episode length in steps", minimum=1)
    dt: float = parameter(0.1, "step length (s)", minimum=0.01, maximum=1.0)
    num_controlled: int = parameter(5, "number of controllable vehicles", minimum=0)
    accel_min: float = parameter(
        -3.0, "actuator limit: strongest braking (m/s^2)", minimum=-20.0, maximum=0.0
    )
    accel_max: float = parameter(
        3.0, "actuator limit: strongest acceleration (m/s^2)", minimum=0.0, maximum=20.0
    )
    sensing_range: float = parameter(
        250.0,
        "how far ahead a vehicle senses its leader (m); beyond, no leader",
        minimum=1.0,
        maximum=10000.0,
    )
    human_headway: float = parameter(
        HUMAN_TIME_HEADWAY_S, "time headway of human IDM drivers (s)", minimum=0.1, maximum=5.0
    )
    human_max_accel: float = parameter(
        IDM_DEFAULTS.max_accel, "IDM a of the human drivers (m/s^2)", minimum=0.1, maximum=10.0
    )
    human_comfortable_decel: float = parameter(
        IDM_DEFAULTS.comfortable_decel,
        "IDM b of the human drivers (m/s^2)",
        minimum=0.1,
        maximum=10.0,
    )
    human_speed_deviation: float = parameter(
        0.0,
        "spread of the human drivers' desired speeds: SUMO's speedDev, the standard "
        "deviation of each one's speed factor, drawn per vehicle from the seed (0: all drive "
        "the speed limit)",
        minimum=0.0,
        maximum=0.5,
    )

    def validate(self) -> None:
        """Cross-field checks; raise ParameterError with a one-line reason."""
        if self.accel_min >= self.accel_max:
            raise ParameterError("accel_min must be below accel_max")


def check_settings(params: ScenarioParameters, control: ControlSettings) -> None:
    """Checks across the scenario and the control settings; ParameterError (one line)."""
    if control.emergency_decel < -params.accel_min:
        raise ParameterError("emergency_decel cannot be weaker than the actuator limit -accel_min")


@dataclass(frozen=True)
class Merge:
    """A merge whose minor-road vehicles controlled vehicles must see before they merge.

    A vehicle approaching ``out_edge`` from ``minor_edge`` that is nearer the merge than a
    controlled vehicle approaching from ``major_edge`` is that vehicle's leader (projected
    onto its lane), so controllers yield to merging traffic like a zipper.
    """

    out_edge: str
    major_edge: str
    minor_edge: str


@dataclass(frozen=True)
class BuiltScenario:
    """A scenario written to disk, ready for ``World``."""

    name: str
    parameters: ScenarioParameters
    control: ControlSettings
    directory: Path
    net_file: Path
    route_file: Path
    controllable_ids: tuple[str, ...]
    leader_id: str | None = None
    leader_profile: LeaderProfile | None = None
    human_noise: float = 0.0
    network_length: float = 0.0
    platoon_order: tuple[str, ...] = ()  # leader first, for string stability
    warmup_steps: int = 0  # steps before the perturbation starts
    merges: tuple[Merge, ...] = ()
    extra_args: tuple[str, ...] = field(default_factory=tuple)

    @property
    def steps(self) -> int:
        return self.parameters.steps

    @property
    def dt(self) -> float:
        return self.parameters.dt


def hardest_leader_braking(built: BuiltScenario) -> float:
    """The hardest braking (m/s^2) any leader in ``built`` can do: a SUMO-driven vehicle's
    physical emergency deceleration, a scripted leader's profile, or a controlled vehicle
    that the shield lets brake down to ``emergency_decel``."""
    hardest = max(PHYSICAL_EMERGENCY_DECEL, built.control.emergency_decel)
    if built.leader_profile is not None:
        hardest = max(hardest, built.leader_profile.max_decel())
    return hardest


def vehicle_types_xml(params: ScenarioParameters, control: ControlSettings) -> str:
    """SUMO vTypes: controlled and human IDM drivers, and a scripted leader.

    Controlled vehicles use the ``idm`` controller's defaults; their SUMO accel/decel bounds
    are the actuator limits so SUMO's fallback respects the same vehicle limits.
    """
    idm = IDM_DEFAULTS

    def idm_type(accel: float, decel: float, speed_deviation: float = 0.0) -> str:
        return (
            f'carFollowModel="IDM" accel="{accel}" decel="{decel}" '
            f'minGap="{idm.min_gap}" delta="{idm.delta}" length="{idm.vehicle_length}" '
            f'speedFactor="1" speedDev="{speed_deviation:g}" sigma="0" maxSpeed="60" '
        )

    controlled = idm_type(idm.max_accel, idm.comfortable_decel)
    human = idm_type(
        params.human_max_accel, params.human_comfortable_decel, params.human_speed_deviation
    )
    brake = -params.accel_min
    return "\n".join(
        [
            f'  <vType id="{CONTROLLED_TYPE}" {controlled}tau="{control.target_headway}" '
            f'emergencyDecel="{max(brake, idm.comfortable_decel)}" color="1,0,0"/>',
            f'  <vType id="{HUMAN_TYPE}" {human}tau="{params.human_headway}" '
            f'emergencyDecel="{PHYSICAL_EMERGENCY_DECEL:g}" color="0.6,0.6,0.6"/>',
            f'  <vType id="{LEADER_TYPE}" {controlled}tau="{params.human_headway}" '
            f'emergencyDecel="{PHYSICAL_EMERGENCY_DECEL:g}" color="0,0,1"/>',
        ]
    )


def cache_root() -> Path:
    """Where generated networks live (``CF_SCENARIO_CACHE`` overrides)."""
    env = os.environ.get("CF_SCENARIO_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cf_stack" / "scenarios"


def netconvert_binary() -> str:
    """The netconvert that ships with eclipse-sumo (or on PATH)."""
    try:
        import sumo  # eclipse-sumo wheel

        candidate = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
        if candidate.exists():
            return str(candidate)
    except ImportError:
        pass
    found = shutil.which("netconvert")
    if found is None:
        raise RuntimeError("netconvert not found: install eclipse-sumo==1.28.0")
    return found


def cached_directory(name: str, key: dict, write: Callable[[Path], None]) -> Path:
    """Return the cache folder for ``key``, generating it with ``write`` once (atomically)."""
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    target = cache_root() / f"{name}-{digest}"
    if (target / "complete").exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=target.parent))
    write(staging)
    (staging / "key.json").write_text(json.dumps(key, indent=2, sort_keys=True))
    (staging / "complete").write_text("")
    try:
        staging.rename(target)
    except OSError:  # another process finished first
        shutil.rmtree(staging, ignore_errors=True)
    return target


def run_netconvert(directory: Path, nodes_xml: str, edges_xml: str, extra: list[str]) -> None:
    """Write plain nodes/edges and build ``net.net.xml`` with netconvert."""
    (directory / "net.nod.xml").write_text(f"<nodes>\n{nodes_xml}\n</nodes>\n")
    (directory / "net.edg.xml").write_text(f"<edges>\n{edges_xml}\n</edges>\n")
    command = [
        netconvert_binary(),
        "--node-files",
        "net.nod.xml",
        "--edge-files",
        "net.edg.xml",
        "--output-file",
        "net.net.xml",
        "--no-turnarounds",
        "true",
        "--offset.disable-normalization",
        "true",
        "--no-warnings",
        "true",
        *extra,
    ]
    result = subprocess.run(command, cwd=directory, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"netconvert failed: {result.stderr.strip().splitlines()[-1:]}")


def cached_network(name: str, layout: dict, nodes_xml: str, edges_xml: str) -> Path:
    """The ``net.net.xml`` of a road layout, built once for every run with that ``layout``
    (the parameters the road depends on): runs that differ only in their traffic share it."""
    key = {**layout, "type": name, "generator": generator_digest()}
    directory = cached_directory(
        f"{name}-net", key, lambda d: run_netconvert(d, nodes_xml, edges_xml, [])
    )
    return directory / "net.net.xml"


def routes_document(params: ScenarioParameters, control: ControlSettings, body: str) -> str:
    """A complete routes file with the vehicle types and ``body``."""
    return f"<routes>\n{vehicle_types_xml(params, control)}\n{body}\n</routes>\n"


def vehicle_xml(
    vehicle_id: str, vtype: str, route_edges: list[str], depart_pos: float, depart_speed: float
) -> str:
    """One vehicle present from t=0 at a fixed place and speed (no insertion checks)."""
    return (
        f'  <vehicle id={quoteattr(vehicle_id)} type="{vtype}" depart="0" '
        f'departPos="{depart_pos:.3f}" departSpeed="{depart_speed:.3f}" departLane="0" '
        f'insertionChecks="none">\n'
        f'    <route edges="{" ".join(route_edges)}"/>\n  </vehicle>'
    )


@functools.lru_cache(maxsize=1)
def generator_digest() -> str:
    """Digest of the code that writes scenario files, so a code change regenerates them."""
    digest = hashlib.sha256()
    folder = Path(__file__).resolve().parent
    core = folder.parent.parent / "cf_core"
    for path in [*sorted(folder.glob("*.py")), core / "vehicle_types.py"]:
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def parameters_key(params: ScenarioParameters, control: ControlSettings) -> dict:
    """What the generated files depend on: every parameter but the seed, the controlled
    vehicles' headway (their SUMO type's tau) and the code."""
    key = as_dict(params)
    key.pop("seed", None)
    key["target_headway"] = control.target_headway
    key["type"] = type(params).__name__
    key["generator"] = generator_digest()
    return key
