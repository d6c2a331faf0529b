#!/usr/bin/env python3
"""Change the controllers of a running graph through their parameter services.

  scripts/swap.py --model bcm --all
  scripts/swap.py --model idm --vehicle av_1 -p idm.time_headway:=1.0

What ``ros2 param set /controller_av_1 model bcm`` does, for one or every controller node.
A rejected change prints the node's reason; the old model keeps driving.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cf_harness.run_options import parse_assignments
from cf_core.parameters import ParameterError, parse_text

PREFIX = "controller_"
HOST_NODE = "controller_container_host"  # the container process itself, not a controller


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default=None, help="model to switch to")
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--vehicle", action="append", default=[], help="vehicle id (repeatable)")
    target.add_argument("--all", action="store_true", help="every controller node found")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        metavar="NAME:=VALUE", help="also set a model parameter")
    parser.add_argument("--timeout", type=float, default=10.0, help="discovery/service wait (s)")
    args = parser.parse_args()
    try:
        changes = parse_assignments(args.params)
    except ParameterError as error:
        print(f"swap.py: error: {error}", file=sys.stderr)
        return 2
    if args.model is None and not changes:
        print("swap.py: error: nothing to change (give --model or -p)", file=sys.stderr)
        return 2

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    rclpy.init()
    try:
        node = rclpy.create_node("swap_client")
        deadline = time.monotonic() + args.timeout
        wanted = [f"{PREFIX}{v}" for v in args.vehicle]
        names: list[str] = []
        settle = None  # with --all: keep listening 1 s after the first controller appears
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            names = sorted(n for n in node.get_node_names()
                           if n.startswith(PREFIX) and n != HOST_NODE)
            if wanted and set(wanted) <= set(names):
                break
            if args.all and names:
                settle = settle or time.monotonic() + 1.0
                if time.monotonic() >= settle:
                    break
        targets = wanted or names
        missing = [t for t in targets if t not in names]
        if not targets or missing:
            print(f"swap.py: error: no controller node {', '.join(missing) or 'found'}",
                  file=sys.stderr)
            return 1
        parameters = [Parameter("model", value=args.model)] if args.model else []
        for name, text in changes.items():
            value = text
            for kind in (bool, int, float):
                try:
                    value = parse_text(text, kind)
                    break
                except ParameterError:
                    continue
            parameters.append(Parameter(name, value=value))
        failures = 0
        for target_name in targets:
            client = AsyncParameterClient(node, target_name)
            if not client.wait_for_services(timeout_sec=args.timeout):
                print(f"{target_name}: parameter service not reachable")
                failures += 1
                continue
            future = client.set_parameters_atomically(parameters)
            rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
            result = future.result()
            if result is None:
                print(f"{target_name}: no answer")
                failures += 1
            elif result.result.successful:
                print(f"{target_name}: set {', '.join(p.name for p in parameters)}")
            else:
                print(f"{target_name}: rejected: {result.result.reason}")
                failures += 1
        node.destroy_node()
        return 1 if failures else 0
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
