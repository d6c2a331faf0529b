"""Publishing that survives a peer's unclean death.

Fast DDS can fail a publish (``RCLError: cannot publish data``) while a reliable
subscriber of the topic dies uncleanly, e.g. a recorder killed with SIGKILL
(ros2/rmw_fastrtps#313). A node of the graph must not crash because another one died:
the publish is retried a few times, then dropped with a throttled warning.
"""
from __future__ import annotations

import time
from typing import Any

try:  # rclpy's error type for a failed rcl call (a RuntimeError)
    from rclpy._rclpy_pybind11 import RCLError
except ImportError:  # pragma: no cover - other rclpy builds
    RCLError = RuntimeError

RETRIES = 3
RETRY_PAUSE_S = 0.01


def publish(publisher: Any, message: Any, logger: Any) -> bool:
    """Publish ``message``; on a middleware failure retry, then warn and drop it.
    Returns whether the message went out."""
    for attempt in range(RETRIES + 1):
        try:
            publisher.publish(message)
            return True
        except RCLError as error:
            if attempt == RETRIES:
                logger.warning(f"could not publish on {publisher.topic_name} "
                               f"({str(error).splitlines()[0]}); message dropped",
                               throttle_duration_sec=5.0)
                return False
            time.sleep(RETRY_PAUSE_S)
    return False
