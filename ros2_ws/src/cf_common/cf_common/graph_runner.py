"""Start the ROS graph of one experiment as separate processes, wait for it, stop it.

The bridge, one controller process per controllable vehicle (or one container process),
and the recorder, all from their ``<prefix>/lib/<package>/<executable>`` launchers with a
generated params file: the node plan of ``cf_common.node_plan``, the same one
``ros2 launch cf_bringup graph.launch.py`` starts. No rclpy import here: this is process
management only.

Isolation: every run gets a ROS domain of its own, allocated with ``domain_coordinator``
(a domain id no other run on this host holds; whatever ``ROS_DOMAIN_ID`` says), unless
``GraphOptions.domain_id`` names one, and a random episode id that every state carries and
every applied command must echo, so even runs sharing a domain cannot drive each other's
vehicles. The nodes die with the runner (``PR_SET_PDEATHSIG``), and a node that exits while
the episode runs is reported on the console and in the summary (``node_failures``).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cf_common import discovery
from cf_common.node_plan import PlannedNode, foxglove_parameters, graph_plan, new_episode_id
from cf_harness.experiment import Experiment

PR_SET_PDEATHSIG = 1  # linux/prctl.h
_LIBC = ctypes.CDLL(None, use_errno=True)


def executable(package: str, name: str) -> str:
    """The launcher ``ros2 run PACKAGE NAME`` would execute."""
    for prefix in [*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix]:
        if prefix:
            candidate = Path(prefix) / "lib" / package / name
            if candidate.exists():
                return str(candidate)
    raise FileNotFoundError(f"no executable lib/{package}/{name}: run `make setup`")


@dataclass
class GraphOptions:
    """How to run the graph."""

    container: bool = False
    swaps: list[str] = field(default_factory=list)
    bag: str | None = None
    trace: str | None = None  # keep the episode's trace here (the summary names it)
    command_timeout_s: float = 1.0
    # the bridge's wait at start for every controller and the recorder (None: its default);
    # a large graph on few cores needs longer for discovery (the recorder waits half of it)
    attach_timeout_s: float | None = None
    real_time_factor: float | None = None  # None: lockstep; else the bridge's realtime mode
    timeout_s: float = 3600.0
    log_dir: Path | None = None
    domain_id: int | None = None  # ROS_DOMAIN_ID for this graph (None: one allocated for it)
    profile: bool = False  # add "graph_stats": step timing, start-up, peak memory
    controller_parameters: dict[str, Any] = field(default_factory=dict)  # e.g. member_timeout_s
    episode_id: int | None = None  # None: a random one
    # command prefix per role ("bridge", "controller", "recorder"), e.g. ip netns exec NS
    wrap: dict[str, list[str]] = field(default_factory=dict)
    environment: dict[str, str] = field(default_factory=dict)  # extra variables for the nodes
    announce: bool = False  # print the domain and episode id at start (stderr)
    # a Fast DDS discovery server for the graph (cf_common.discovery): START_SERVER starts
    # one for the run and stops it after; "HOST:PORT" uses one that runs (checked first)
    discovery_server: str | None = None
    namespace: str | None = None  # every node, topic and service under it ("/run1")
    # the road and vehicles as markers (cf_bridge.markers), bagged with the bag; None: on
    # exactly when there is a bag
    markers: bool | None = None
    marker_period_steps: int = 1
    # serve the scene live over Foxglove's WebSocket (cf_recorder.scene_server) on
    # "PORT" or "HOST:PORT" (host 127.0.0.1 unless given); markers on unless said off
    foxglove: str | None = None

    @property
    def with_markers(self) -> bool:
        if self.markers is not None:
            return self.markers
        return self.bag is not None or self.foxglove is not None


START_SERVER = "start"


def params_document(
    experiment: Experiment, model_values: dict[str, dict[str, Any]], options: GraphOptions
) -> dict:
    """The ROS params file of the run: shared ``/**`` part and the bridge's own."""
    shared: dict[str, Any] = {"scenario": experiment.scenario_name, **experiment.settings.values()}
    for model, values in model_values.items():
        shared[model] = dict(values)
    shared.update(options.controller_parameters)  # the other nodes do not declare them
    if options.with_markers:  # the bridge and the recorder declare both
        shared.update(markers=True, marker_period_steps=options.marker_period_steps)
    bridge: dict[str, Any] = {"command_timeout_s": options.command_timeout_s}
    if options.swaps:
        bridge["swap_schedule"] = list(options.swaps)
    if options.real_time_factor is not None:
        bridge.update(mode="realtime", real_time_factor=options.real_time_factor)
    document = {"/**": {"ros__parameters": shared}, "sumo_bridge": {"ros__parameters": bridge}}
    if options.attach_timeout_s is not None:
        bridge["attach_timeout_s"] = options.attach_timeout_s
        document["recorder"] = {
            "ros__parameters": {"attach_timeout_s": options.attach_timeout_s / 2}
        }
    return document


def _peak_kb(pid: int) -> int:
    """VmHWM (peak resident memory) of a live process, in kB; 0 once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


CPU_SAMPLE_S = 0.05  # how often a profiled run keeps the nodes' CPU times


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a live process so far (s); 0 once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def running_cpu(
    total: dict[str, float], history: list[tuple[float, dict[str, float]]], since_unix: float | None
) -> dict[str, float]:
    """CPU time of each node after ``since_unix`` (the first snapshot): ``total`` less the
    last sample of ``history`` taken before then (start-up excluded, to within a sample)."""
    before = [sample for at, sample in history if since_unix is not None and at <= since_unix]
    start = before[-1] if before else {}
    return {label: cpu - start.get(label, 0.0) for label, cpu in total.items()}


def stop_process(process: subprocess.Popen, grace_s: float = 5.0) -> None:
    """SIGINT a process still running; SIGKILL it if it does not exit within ``grace_s``."""
    stop_processes([process], grace_s)


def stop_processes(processes: list[subprocess.Popen], grace_s: float = 5.0) -> None:
    """SIGINT every process still running, at once; SIGKILL those that have not exited
    ``grace_s`` later. All together: one after the other, a hundred controllers stuck in
    their teardown took 5 s each (docs/PERFORMANCE.md, scaling)."""
    running = [p for p in processes if p.poll() is None]
    for process in running:
        process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace_s
    for process in running:
        try:
            process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def status_text(code: int | None) -> str:
    """A child's exit status as a log reads it: ``-11 (SIGSEGV)`` for one a signal ended."""
    if code is None or code >= 0:
        return str(code)
    try:
        return f"{code} ({signal.Signals(-code).name})"
    except ValueError:
        return str(code)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the runner dies, even by SIGKILL."""
    _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)  # nothing that could take a lock
    if os.getppid() == 1:  # the runner died before prctl took effect
        os._exit(1)


class _RotatingDomains:
    """``domain_coordinator``'s selector, from a random start and carried on between runs.

    Its default starts at domain 1 every time, so runs one after the other got the same
    domain back within a second of the last one's processes exiting, beside their
    participants' shared-memory ports and leases; from here a process goes through all
    100 domains before it takes one again, and two processes start far apart.
    """

    def __init__(self) -> None:
        self._next = random.randrange(100)

    def __call__(self) -> int:
        domain = self._next % 100 + 1
        self._next += 1
        return domain


_DOMAINS = _RotatingDomains()


@contextlib.contextmanager
def held_domain() -> Iterator[int]:
    """A ROS domain (1-100) no other holder on this host has, held until the block ends."""
    from domain_coordinator import domain_id

    with domain_id(selector=_DOMAINS) as allocated:
        yield allocated


@contextlib.contextmanager
def graph_domain(requested: int | None) -> Iterator[int]:
    """The ROS domain of one run: ``requested``, else one held for this run alone."""
    if requested is not None:
        yield requested
        return
    with held_domain() as allocated:
        yield allocated


def run_graph(
    experiment: Experiment, model_values: dict[str, dict[str, Any]], options: GraphOptions
) -> dict[str, Any]:
    """Run the experiment through the ROS graph; return the recorder's summary."""
    with graph_domain(options.domain_id) as domain, graph_discovery(options, domain) as server:
        summary = _run_graph(experiment, model_values, options, domain, server)
    summary["discovery_server"] = server
    return summary


@contextlib.contextmanager
def graph_discovery(options: GraphOptions, domain: int) -> Iterator[str | None]:
    """The discovery server address of one run (None: simple discovery): one started for
    the run (stopped after it), or the one ``options`` names once it answers; a
    ``discovery.DiscoveryServerError`` (one line) when it cannot be had."""
    if options.discovery_server is None:
        yield None
        return
    if options.discovery_server != START_SERVER:
        discovery.probe(options.discovery_server, options.wrap.get("controller"))
        yield options.discovery_server
        return
    server, address = discovery.start_server(
        wrap=options.wrap.get("discovery_server"), domain=domain
    )
    try:
        yield address
    finally:
        discovery.stop_server(server)


def _run_graph(
    experiment: Experiment,
    model_values: dict[str, dict[str, Any]],
    options: GraphOptions,
    domain: int,
    server: str | None,
) -> dict[str, Any]:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.update(options.environment)
    env["ROS_DOMAIN_ID"] = str(domain)
    episode_id = options.episode_id or new_episode_id()
    if options.announce:
        print(f"graph: ROS_DOMAIN_ID={domain}, episode {episode_id}", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="cf-graph-") as temporary:
        folder = Path(temporary)
        logs = options.log_dir or folder
        logs.mkdir(parents=True, exist_ok=True)
        params = folder / "params.yaml"
        params.write_text(yaml.safe_dump(params_document(experiment, model_values, options)))
        summary_path = folder / "summary.json"
        stats_path = folder / "bridge_stats.json"
        started_unix = time.time()
        processes: list[tuple[str, subprocess.Popen]] = []
        failures: list[dict[str, Any]] = []

        def start(node: PlannedNode) -> subprocess.Popen:
            log = open(logs / f"{node.label}.log", "w")
            command = [
                *options.wrap.get(node.role, []),
                executable(node.package, node.executable),
                "--ros-args",
                *node.ros_arguments(str(params)),
            ]
            node_env = (
                env if server is None else {**env, **discovery.node_environment(node.role, server)}
            )
            process = subprocess.Popen(
                command,
                env=node_env,
                stdout=log,
                stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent,
            )
            processes.append((node.label, process))
            return process

        def note_failures() -> None:
            """Report a node that exited while the episode runs (once each).

            The bridge ends the episode, the recorder exits 0 once it has recorded it and
            the controllers exit 0 once the bridge has ended it: exit status 0 is never one.
            """
            for label, process in processes:
                code = process.poll()
                if (
                    code is None
                    or code == 0
                    or label == "bridge"
                    or any(f["node"] == label for f in failures)
                ):
                    continue
                failures.append(
                    {
                        "node": label,
                        "exit_code": code,
                        "after_s": round(time.time() - started_unix, 3),
                    }
                )
                print(
                    f"graph: {label} exited with status {status_text(code)} while the episode ran",
                    file=sys.stderr,
                    flush=True,
                )

        plan = graph_plan(
            {v: c.name for v, c in experiment.controllers.items()},
            episode_id,
            container=options.container,
            bridge={"stats_path": str(stats_path)} if options.profile else {},
            recorder={
                "summary_path": str(summary_path),
                **({"bag_path": options.bag} if options.bag else {}),
                **(
                    {"trace_path": str(Path(options.trace).resolve())}
                    if options.trace
                    else {"write_trace": "false"}
                ),
            },
            namespace=options.namespace,
            scene_server=None
            if options.foxglove is None
            else foxglove_parameters(options.foxglove),
        )
        try:
            started = {node.role: start(node) for node in plan}  # one bridge, one recorder
            recorder, bridge = started["recorder"], started["bridge"]
            deadline = time.monotonic() + options.timeout_s
            peak_kb: dict[str, int] = {}
            cpu_s: dict[str, float] = {}
            cpu_history: list[tuple[float, dict[str, float]]] = []  # (unix time, cpu_s)
            while bridge.poll() is None and time.monotonic() < deadline:
                if options.profile:
                    for label, process in processes:
                        peak_kb[label] = max(peak_kb.get(label, 0), _peak_kb(process.pid))
                        cpu_s[label] = max(cpu_s.get(label, 0.0), cpu_seconds(process.pid))
                    if not cpu_history or time.time() - cpu_history[-1][0] >= CPU_SAMPLE_S:
                        cpu_history.append((time.time(), dict(cpu_s)))
                note_failures()
                time.sleep(0.02)
            if bridge.poll() is None:
                stop_process(bridge)
            try:
                recorder.wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                stop_process(recorder)
            failed = [
                (label, p.returncode)
                for label, p in processes[:1] + processes[-1:]
                if p.returncode not in (0, None)
            ]
        finally:
            stop_processes([process for _, process in reversed(processes)])
        if failed or not summary_path.exists():
            tails = []
            for label, _ in failed or processes[-1:]:
                lines = (logs / f"{label}.log").read_text().strip().splitlines()
                tails.append(f"{label}: {lines[-1] if lines else 'no output'}")
            codes = ", ".join(
                f"{label} exited {status_text(p.returncode)}" for label, p in processes
            )
            raise RuntimeError("the ROS graph failed: " + "; ".join(tails) + f" ({codes})")
        summary = json.loads(summary_path.read_text())
        summary["ros_domain_id"] = domain
        summary["namespace"] = options.namespace or "/"
        summary["node_failures"] = failures
        if options.profile:
            first = summary.get("first_snapshot_unix")
            summary["graph_stats"] = {
                "startup_s": (first - started_unix) if first else None,
                "peak_rss_mb": {k: v / 1024 for k, v in peak_kb.items()},
                "cpu_s": cpu_s,  # CPU time of each node, start-up included
                # ... and from the last sample before the first snapshot: the episode's own
                "cpu_s_running": running_cpu(cpu_s, cpu_history, first),
                **(json.loads(stats_path.read_text()) if stats_path.exists() else {}),
            }
        return summary
