"""``python -m cf_common.discovery_probe TIMEOUT``: exit 0 once two participants, which can
meet only through the discovery server in ``ROS_DISCOVERY_SERVER``, have matched.

Two rclpy contexts make two DDS participants in this one process; one publishes and the
other subscribes on a probe topic. As clients of a server they discover each other only
through it (no multicast, no intra-participant shortcut). Exit 1 with one line on stderr
when they have not matched within TIMEOUT seconds.
"""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Empty

TOPIC = "/cf_discovery_probe"


def main() -> int:
    timeout_s = float(sys.argv[1]) if len(sys.argv) > 1 else 8.0
    contexts = [rclpy.Context(), rclpy.Context()]
    for context in contexts:
        rclpy.init(context=context)
    try:
        publisher_node = rclpy.create_node("cf_discovery_probe_pub", context=contexts[0])
        subscriber_node = rclpy.create_node("cf_discovery_probe_sub", context=contexts[1])
        publisher = publisher_node.create_publisher(Empty, TOPIC, 1)
        subscriber_node.create_subscription(Empty, TOPIC, lambda _: None, 1)
        executors = [SingleThreadedExecutor(context=c) for c in contexts]
        executors[0].add_node(publisher_node)
        executors[1].add_node(subscriber_node)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if publisher.get_subscription_count() > 0:
                return 0
            for executor in executors:
                executor.spin_once(timeout_sec=0.05)
        print("the probe's two participants did not match", file=sys.stderr)
        return 1
    finally:
        for context in contexts:
            context.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
