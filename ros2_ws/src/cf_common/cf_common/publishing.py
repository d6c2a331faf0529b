"""Publishing that survives a peer's unclean death.

Fast DDS can fail a publish (``RCLError: cannot publish data``) while a reliable
subscriber of the topic dies uncleanly, e.g. a recorder killed with SIGKILL
(ros2/rmw_fastrtps#313). A node of the graph must not crash because another one died:
the publish is retried a few times, then dropped with a throttled warning.
"""

from __future__ import annotations

import time
from typing import Any

from cf_common.matching import every_discovered_matched

try:  # rclpy's error type for a failed rcl call (a RuntimeError)
    from rclpy._rclpy_pybind11 import RCLError
except ImportError:  # pragma: no cover - other rclpy builds
    RCLError = RuntimeError

RETRIES = 3
RETRY_PAUSE_S = 0.01
# after its last publish, how long a node waits for its samples to be acknowledged before
# it exits (a reader that fell behind gets its resends meanwhile)
ACKNOWLEDGE_WAIT_S = 10.0


def publish(publisher: Any, message: Any, logger: Any) -> bool:
    """Publish ``message``; on a middleware failure retry, then warn and drop it.
    Returns whether the message went out."""
    for attempt in range(RETRIES + 1):
        try:
            publisher.publish(message)
            return True
        except RCLError as error:
            if attempt == RETRIES:
                logger.warning(
                    f"could not publish on {publisher.topic_name} "
                    f"({str(error).splitlines()[0]}); message dropped",
                    throttle_duration_sec=5.0,
                )
                return False
            time.sleep(RETRY_PAUSE_S)
    return False


def endpoint_nodes(endpoints: Any) -> list[tuple[str, str]]:
    """(namespace, node name) of each endpoint the ROS graph reports."""
    return [(e.node_namespace, e.node_name) for e in endpoints]


def compatible_subscribers(node: Any, topic: str) -> list[tuple[str, str]] | None:
    """The nodes whose subscriptions on ``topic`` the graph shows and ``node``'s own
    publisher there can match (QoS compared as the graph reports both: a profile made
    here has "default" deadline and lease, which reads as incompatible with any
    discovered one); None while the graph does not show the node's publisher yet."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible

    own = [
        e.qos_profile
        for e in node.get_publishers_info_by_topic(topic)
        if e.node_name == node.get_name() and e.node_namespace == node.get_namespace()
    ]
    if not own:
        return None
    return endpoint_nodes(
        e
        for e in node.get_subscriptions_info_by_topic(topic)
        if qos_check_compatible(own[0], e.qos_profile)[0] != QoSCompatibility.ERROR
    )


def reaches_every_subscriber(node: Any, publisher: Any) -> bool:
    """``publisher`` (of ``node``) has matched every compatible subscriber the graph shows,
    and at least one. A volatile writer's sample never reaches a reader it matches later:
    a controller whose first command went out once the recorder's reader had matched, but
    before the bridge's had, lost it (the bridge waited its whole timeout, then fell back).
    """
    subscribers = compatible_subscribers(node, publisher.topic_name)
    return subscribers is not None and every_discovered_matched(
        publisher.get_subscription_count(), len(subscribers)
    )


def wait_until_acknowledged(publishers: list[Any], timeout_s: float) -> list[str]:
    """Wait, at most ``timeout_s`` in all, until every reliable subscriber has acknowledged
    every sample of ``publishers``; return the topics still unacknowledged then.

    A reliable writer resends a lost sample only while it exists: a node that exits right
    after its last publish takes with it the repairs a reader that fell behind still needs
    (a recorder stalled for 600 steps lost every state after the stall: the bridge had
    finished and exited before the resends).
    """
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    late = []
    for publisher in publishers:
        remaining = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
            late.append(publisher.topic_name)
    return late


def acknowledge_before_exit(publishers: list[Any], logger: Any, moment: str) -> list[str]:
    """Before a node goes: wait (``ACKNOWLEDGE_WAIT_S`` at most, for all) until every
    reliable reader has acknowledged ``publishers``' samples, and warn once, naming the
    ``moment`` waited from, if some are still unacknowledged then. Returns those topics."""
    late = wait_until_acknowledged(publishers, ACKNOWLEDGE_WAIT_S)
    if late:
        logger.warning(
            f"{len(late)} topics not acknowledged by every subscriber within "
            f"{ACKNOWLEDGE_WAIT_S:.0f} s of {moment} (first: {late[0]}): a reader that fell "
            "behind may miss their last samples"
        )
    return late
