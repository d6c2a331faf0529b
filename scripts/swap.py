#!/usr/bin/env python3
"""Change the controllers of a running graph through their parameter services.

  scripts/swap.py --model bcm --all
  scripts/swap.py --model idm --vehicle av_1 -p idm.time_headway:=1.0

What ``ros2 param set /controller_av_1 model bcm`` does, for one or every controller node.
``--all`` swaps a controller for every vehicle the bridge controls (its read-only
``controllable_ids`` parameter; without a bridge in the graph, every controller node
discovered). It waits up to ``--timeout`` for each node and its parameter service, and
exits 1 naming every vehicle it could not swap (not found, unreachable, or rejected with
the node's reason: the old model keeps driving there).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

from cf_core.parameters import ParameterError, parameter
from cf_core.ros_names import run_namespace
from cf_harness.config_cli import parse_options
from cf_harness.experiment import split_values
from cf_harness.overlay import ensure_overlay
from cf_harness.run_options import parse_assignments, refuse

DISCOVERY_SETTLE_S = 3.0  # without a bridge: --all stops listening this long after a new node


def typed_changes(changes: dict[str, str]) -> dict[str, object]:
    """``MODEL.NAME`` values in the parameter's declared type (a range or type error is
    refused here, with its reason)."""
    settings, models = split_values(changes)
    if settings:
        raise ParameterError(
            f"'{next(iter(settings))}' is not a model parameter "
            "(MODEL.NAME); the model itself is --model"
        )
    return {
        f"{model}.{name}": value for model, typed in models.items() for name, value in typed.items()
    }


@dataclass(frozen=True)
class SwapOptions:
    """The command line; one of ``vehicle`` and ``all`` is required."""

    model: str | None = parameter(None, "model to switch to")
    vehicle: list[str] = parameter([], "vehicle id (repeatable)")
    all: bool = parameter(False, "every vehicle the bridge controls")
    params: list[str] = parameter(
        [], "also set a model parameter", flag="-p", metavar="NAME:=VALUE"
    )
    namespace: str | None = parameter(
        None, "the run's namespace (scripts/run.py --namespace NAME)", metavar="NAME"
    )
    timeout: float | None = parameter(
        None,
        "wait for the nodes and their services (s; default 30, enough for a loaded 2-core machine)",
    )


def arguments(argv: list[str] | None = None) -> SwapOptions:
    args = parse_options(SwapOptions, argv, "swap.py", __doc__)
    if bool(args.vehicle) == args.all:
        refuse("swap.py", "give --vehicle (one or more) or --all, not both")
    return args


def main(argv: list[str] | None = None) -> int:
    args = arguments(argv)
    try:
        parameters_given = typed_changes(parse_assignments(args.params))
    except ParameterError as error:
        print(f"swap.py: error: {error}", file=sys.stderr)
        return 2
    try:
        namespace = run_namespace(args.namespace) if args.namespace is not None else "/"
    except ValueError as error:
        print(f"swap.py: error: --namespace: {error}", file=sys.stderr)
        return 2
    if args.model is None and not parameters_given:
        print("swap.py: error: nothing to change (give --model or -p)", file=sys.stderr)
        return 2
    ensure_overlay("swap.py")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from cf_common.node_plan import (
        BRIDGE_NODE,
        CONTROLLABLE_IDS_PARAMETER,
        CONTROLLER_HOST_NODE,
        CONTROLLER_PREFIX,
        controller_node_name,
    )
    from cf_common.process import SWAP_TIMEOUT_S

    timeout = args.timeout if args.timeout is not None else SWAP_TIMEOUT_S
    rclpy.init()
    try:
        # in the run's namespace: the nodes' relative names resolve under it
        node = rclpy.create_node("swap_client", namespace=namespace)
        deadline = time.monotonic() + timeout

        def remaining() -> float:
            return max(0.1, deadline - time.monotonic())

        def controllers() -> set[str]:
            return {
                n
                for n, ns in node.get_node_names_and_namespaces()
                if ns == namespace and n.startswith(CONTROLLER_PREFIX) and n != CONTROLLER_HOST_NODE
            }

        vehicles: list[str] = list(args.vehicle)
        if args.all:
            vehicles = controlled_by_bridge(
                node, AsyncParameterClient, BRIDGE_NODE, CONTROLLABLE_IDS_PARAMETER, deadline
            )
            if not vehicles:
                vehicles = discovered(node, controllers, deadline, CONTROLLER_PREFIX)
                if vehicles:
                    print(
                        f"swap.py: no {BRIDGE_NODE} in the graph: swapping the "
                        f"{len(vehicles)} controllers discovered",
                        file=sys.stderr,
                    )
        wanted = {v: controller_node_name(v) for v in vehicles}
        while time.monotonic() < deadline and not set(wanted.values()) <= controllers():
            rclpy.spin_once(node, timeout_sec=0.1)
        parameters = [Parameter("model", value=args.model)] if args.model else []
        parameters += [Parameter(name, value=value) for name, value in parameters_given.items()]
        failures: dict[str, str] = {}
        if not wanted:
            print(
                "swap.py: error: no controller node found on ROS_DOMAIN_ID="
                f"{os.environ.get('ROS_DOMAIN_ID', '0')} within {timeout:g} s",
                file=sys.stderr,
            )
            return 1
        for vehicle, target_name in wanted.items():
            client = AsyncParameterClient(node, target_name)
            if not client.wait_for_services(timeout_sec=remaining()):
                failures[vehicle] = (
                    "no controller node"
                    if target_name not in controllers()
                    else "parameter service not reachable"
                )
                continue
            future = client.set_parameters_atomically(parameters)
            rclpy.spin_until_future_complete(node, future, timeout_sec=remaining())
            result = future.result()
            if result is None:
                failures[vehicle] = "no answer"
            elif result.result.successful:
                print(f"{target_name}: set {', '.join(p.name for p in parameters)}")
            else:
                failures[vehicle] = f"rejected: {result.result.reason}"
        node.destroy_node()
        if failures:
            print(
                f"swap.py: error: not swapped ({len(failures)} of {len(wanted) or 1}): "
                + "; ".join(f"{v}: {why}" for v, why in failures.items()),
                file=sys.stderr,
            )
            return 1
        return 0
    finally:
        rclpy.try_shutdown()


def controlled_by_bridge(
    node, client_type, bridge: str, parameter: str, deadline: float
) -> list[str]:
    """The bridge's controllable vehicles (empty: no bridge answered before ``deadline``;
    a bridge that is not there is given at most a third of the wait)."""
    import rclpy

    client = client_type(node, bridge)
    wait = max(0.1, (deadline - time.monotonic()) / 3)
    if not client.wait_for_services(timeout_sec=wait):
        return []
    future = client.get_parameters([parameter])
    rclpy.spin_until_future_complete(
        node, future, timeout_sec=max(0.1, deadline - time.monotonic())
    )
    result = future.result()
    if result is None or not result.values:
        return []
    return [v for v in result.values[0].string_array_value if v]


def discovered(node, controllers, deadline: float, prefix: str) -> list[str]:
    """Vehicles of the controller nodes discovered until none is new for
    ``DISCOVERY_SETTLE_S`` (or ``deadline``)."""
    import rclpy

    seen: set[str] = set()
    settle = None
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
        now = controllers()
        if now - seen:
            seen |= now
            settle = time.monotonic() + DISCOVERY_SETTLE_S
        if settle is not None and time.monotonic() >= settle:
            break
    return sorted(name[len(prefix) :] for name in seen)


if __name__ == "__main__":
    sys.exit(main())
