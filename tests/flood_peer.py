"""A hostile peer that floods vehicles' state and command topics until SIGTERM.

    python tests/flood_peer.py EPISODE VEHICLE... (ROS_DOMAIN_ID from the environment)

Each round sends, on every named vehicle's ``state`` and ``cmd_accel`` topics, a forged
message of another episode, one of another vehicle, garbage bytes and a truncated message,
from reliable keep-last writers, as a peer on the domain could. At SIGTERM it prints the
number of messages it published and, per topic kind, the most readers its writers were ever
matched with (one JSON line) and exits 0. It prints ``ready`` once its writers exist, so a
test starts the graph on a flood already running. tests/test_hostile_input.py runs it
beside a graph: not one real state or command may be displaced by it.
"""

from __future__ import annotations

import json
import random
import signal
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions

from cf_common.cdr import Command, encode_command, encode_vehicle_state
from cf_common.qos import CONTROL_QOS
from cf_core.vehicle_state import VehicleState
from cf_msgs.msg import AccelCommand, VehicleState as VehicleStateMsg

# between rounds of 24 messages on 3 vehicles: ~7,000 messages/s alone, ~3,500 beside a
# graph, about as fast as one Python process publishes
ROUND_PAUSE_S = 0.002


def state(vehicle: str, step: int) -> VehicleState:
    return VehicleState(vehicle, step, step * 0.1, 10.0, 20.0, 0.0, 5.0, 30.0)


def payloads(episode: int, vehicle: str, other: str, step: int, rng: random.Random):
    """(topic kind, bytes) of one round for ``vehicle``."""
    forged = encode_command(Command(0, 0, step, episode + 1, vehicle, 3.0, "flood", False))
    wrong = encode_command(Command(0, 0, step, episode, other, -3.0, "flood", False))
    valid_state = encode_vehicle_state(state(vehicle, step), episode + 1)
    garbage = b"\x00\x00\x00\x00" + bytes(rng.randrange(256) for _ in range(rng.randrange(81)))
    return [
        ("command", forged),
        ("command", wrong),
        ("command", garbage),
        ("command", forged[: rng.randrange(1, len(forged) - 3)]),
        ("state", valid_state),
        ("state", encode_vehicle_state(state(other, step), episode)),
        ("state", garbage),
        ("state", valid_state[: rng.randrange(1, len(valid_state) - 3)]),
    ]


def main(argv: list[str]) -> int:
    episode, vehicles = int(argv[0]), argv[1:]
    stopped: list[int] = []
    # rclpy's own handlers would shut the context down under a publish in flight
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, lambda signum, frame: stopped.append(signum))
    node = rclpy.create_node("flood_peer")
    publishers = {}
    for v in vehicles:
        publishers["command", v] = node.create_publisher(
            AccelCommand, f"/vehicles/{v}/cmd_accel", CONTROL_QOS
        )
        publishers["state", v] = node.create_publisher(
            VehicleStateMsg, f"/vehicles/{v}/state", CONTROL_QOS
        )
    rng = random.Random(0)
    sent, step = 0, 0
    matched = {"command": 0, "state": 0}  # the most readers one writer of each kind matched
    print("ready", flush=True)
    while not stopped:
        for index, v in enumerate(vehicles):
            other = vehicles[(index + 1) % len(vehicles)]
            for kind, data in payloads(episode, v, other, step, rng):
                publishers[kind, v].publish(data)
                sent += 1
        if step % 100 == 0:
            for (kind, _), publisher in publishers.items():
                matched[kind] = max(matched[kind], publisher.get_subscription_count())
        step += 1
        time.sleep(ROUND_PAUSE_S)
    print(json.dumps({"sent": sent, "matched": matched}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
