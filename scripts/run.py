#!/usr/bin/env python3
"""Run one car-following experiment and print its metrics table.

  scripts/run.py --direct --scenario ring_ramps --controller idm -p steps:=600

Without ``--direct`` the ROS graph runs: the bridge, one controller process per vehicle
(``--container``: all in one process) and the recorder, over DDS in lockstep. ``--direct``
runs the same experiment in-process over libsumo; both give the same summary.
Parameters: scenario ones by name (``-p inflow_vph:=120``), model ones as
``MODEL.NAME`` (``-p idm.max_accel:=2.0``); a params file gives the same names.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

from cf_core.network import host_port
from cf_core.parameters import ParameterError, parameter
from cf_core.ros_names import run_namespace
from cf_harness.config_cli import parse_options
from cf_harness.experiment import (
    format_table,
    make_experiment,
    new_trajectory,
    run_direct,
    split_values,
)
from cf_harness.overlay import ensure_overlay
from cf_harness.run_options import (
    load_params_file,
    parse_assignments,
    parse_controller_assignment,
)
from policies.swaps import parse_swap
from policies.trajectory import trace_beside


@dataclass(frozen=True)
class RunOptions:
    """run.py's command line (``cf_harness.config_cli``: one option per field)."""

    direct: bool = parameter(False, "run in-process over libsumo instead of the ROS graph")
    scenario: str | None = parameter(None, "ring_ramps, ring or platoon")
    controller: str | None = parameter(
        None,
        "model for every vehicle (idm, gipps, bcm, cfm, sumo) or a "
        "per-vehicle mapping av_0=bcm,av_1=idm",
    )
    params: list[str] = parameter(
        [], "scenario or MODEL.NAME parameter", flag="-p", metavar="NAME:=VALUE"
    )
    params_file: str | None = parameter(None, "YAML of parameters")
    steps: int | None = parameter(None, "episode length in steps")
    seed: int | None = parameter(None, "random seed")
    summary: str | None = parameter(None, "write the summary JSON here")
    quiet: bool = parameter(False, "no progress bar")
    container: bool = parameter(False, "ROS graph: all controller nodes in one process")
    swaps: list[str] = parameter(
        [],
        "ROS graph: change model at sim time T",
        flag="--swap-at",
        metavar="T:[VEHICLE=]MODEL",
    )
    bag: str | None = parameter(None, "ROS graph: record a rosbag2 (MCAP) here")
    markers: bool | None = parameter(
        None,
        "ROS graph: publish the road and every vehicle as visualization_msgs markers "
        "(/traffic/road, /traffic/markers), bagged with --bag (default: on with --bag)",
    )
    foxglove: str | None = parameter(
        None,
        "ROS graph: serve the scene live to Foxglove over WebSocket on PORT "
        "(127.0.0.1 unless HOST is given); turns --markers on",
        metavar="[HOST:]PORT",
    )
    marker_period: int = parameter(
        1, "ROS graph: with markers, publish the vehicles every STEPS steps", metavar="STEPS"
    )
    command_timeout: float = parameter(1.0, "ROS graph: wall-clock wait for each command (s)")
    domain_id: int | None = parameter(
        None,
        "ROS graph: run on ROS_DOMAIN_ID N (to watch it with ros2 "
        "topic/param); default: a domain allocated for this run alone",
        metavar="N",
    )
    real_time_factor: float | None = parameter(
        None,
        "ROS graph: step at X simulated seconds per wall second "
        "(the bridge's realtime mode) instead of lockstep",
        metavar="X",
    )
    namespace: str | None = parameter(
        None,
        "ROS graph: every node, topic and service of the run under "
        "/NAME (runs that share a domain never see each other's)",
        metavar="NAME",
    )
    discovery_server: str | None = parameter(
        None,
        "ROS graph: discovery through a Fast DDS discovery server, one "
        "started for the run (no value) or the one at HOST:PORT",
        metavar="HOST:PORT",
    )


# where the command line is more than a field: a flag that may come without its value
OVERRIDES = {"discovery_server": {"nargs": "?", "const": "start"}}


def arguments(argv: list[str] | None = None) -> RunOptions:
    return parse_options(RunOptions, argv, "run.py", __doc__, OVERRIDES)


def collect_values(args: RunOptions) -> tuple[str, str, dict]:
    """Scenario name, controller text and parameter values from file, -p and flags."""
    values: dict = load_params_file(args.params_file) if args.params_file else {}
    values.update(parse_assignments(args.params))
    scenario = args.scenario or values.pop("scenario", None) or "ring_ramps"
    values.pop("scenario", None)
    controller = args.controller or values.pop("model", None) or "idm"
    values.pop("model", None)
    if args.steps is not None:
        values["steps"] = args.steps
    if args.seed is not None:
        values["seed"] = args.seed
    return scenario, controller, values


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # unwinds run_graph, which stops every node it started


def main(argv: list[str] | None = None) -> int:
    # SIGINT too, explicitly: started in the background of a non-interactive shell it is
    # inherited as ignored, and Python then installs no KeyboardInterrupt handler
    signal.signal(signal.SIGINT, _terminate)
    signal.signal(signal.SIGTERM, _terminate)
    args = arguments(argv)
    try:
        scenario, controller, values = collect_values(args)
        experiment = make_experiment(scenario, parse_controller_assignment(controller), values)
        if args.direct and (
            args.swaps
            or args.container
            or args.bag
            or args.markers
            or args.foxglove
            or args.real_time_factor is not None
        ):
            raise ParameterError(
                "--swap-at, --container, --bag, --markers, --foxglove and --real-time-factor "
                "need the ROS graph (drop --direct)"
            )
        if args.foxglove is not None:
            try:
                host_port(args.foxglove, default_host="127.0.0.1")
            except ValueError as error:
                raise ParameterError(f"--foxglove: {error}") from None
        if not 1 <= args.marker_period <= 100_000:
            raise ParameterError(f"--marker-period {args.marker_period} is outside 1…100000")
        if args.domain_id is not None and not 0 <= args.domain_id <= 232:
            raise ParameterError(f"--domain-id {args.domain_id} is outside 0…232")
        if args.real_time_factor is not None and not 0.01 <= args.real_time_factor <= 1000.0:
            raise ParameterError(f"--real-time-factor {args.real_time_factor} is outside 0.01…1000")
        for swap in args.swaps:
            parse_swap(swap, experiment.scenario.dt)
        if args.direct and (args.discovery_server or args.namespace):
            raise ParameterError(
                "--discovery-server and --namespace need the ROS graph (drop --direct)"
            )
        if args.namespace is not None:
            try:
                args = dataclasses.replace(args, namespace=run_namespace(args.namespace))
            except ValueError as error:
                raise ParameterError(f"--namespace: {error}") from None
        if args.discovery_server not in (None, "start"):
            try:
                host_port(args.discovery_server)
            except ValueError as error:
                raise ParameterError(f"--discovery-server: {error}") from None
        if args.bag and Path(args.bag).exists():
            raise ParameterError(f"bag folder {args.bag} already exists")
    except ParameterError as error:
        print(f"run.py: error: {error}", file=sys.stderr)
        return 2
    if not args.direct:
        ensure_overlay("run.py")
        from cf_common.graph_runner import GraphOptions, run_graph

        options = GraphOptions(
            container=args.container,
            swaps=args.swaps,
            bag=args.bag,
            trace=str(trace_beside(args.summary)) if args.summary else None,
            command_timeout_s=args.command_timeout,
            real_time_factor=args.real_time_factor,
            domain_id=args.domain_id,
            announce=True,
            discovery_server=args.discovery_server,
            namespace=args.namespace,
            markers=args.markers,
            marker_period_steps=args.marker_period,
            foxglove=args.foxglove,
        )
        try:
            summary = run_graph(experiment, split_values(values)[1], options)
        except (RuntimeError, FileNotFoundError) as error:  # DiscoveryServerError too
            print(f"run.py: error: {error}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("run.py: interrupted; the graph was stopped", file=sys.stderr)
            return 130
        return report(summary, args.summary)
    progress = None
    if not args.quiet and experiment.scenario.steps >= 1000:
        from tqdm import tqdm

        progress = tqdm(
            total=experiment.scenario.steps,
            unit="step",
            file=sys.stderr,
            leave=False,
            mininterval=0.5,
        )
    trace = new_trajectory(experiment.build()) if args.summary else None
    summary = run_direct(
        experiment, on_step=(lambda _: progress.update(1)) if progress else None, trajectory=trace
    )
    if trace is not None and trace.steps and args.summary:
        summary["trace"] = str(trace.save(trace_beside(args.summary)).resolve())
    if progress is not None:
        progress.close()
    return report(summary, args.summary)


def report(summary: dict, path: str | None) -> int:
    """Print the table; write the summary JSON if asked."""
    print(format_table(summary))
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
