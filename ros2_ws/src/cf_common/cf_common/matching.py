"""When a writer may publish: the one rule of matched against discovered readers (no ROS).

Kept apart from ``cf_common.publishing`` (which needs rclpy) so the bridge's pure
bookkeeping (``cf_bridge.lockstep``) shares it without importing ROS.
"""

from __future__ import annotations


def every_discovered_matched(matched: int, discovered: int) -> bool:
    """At least one subscriber, and every compatible one the graph shows is matched.

    ``matched`` is what the publisher itself counts; a subscriber already in the graph but
    not yet matched could miss the next message, so the count must reach the graph's.
    """
    return matched > 0 and matched >= discovered
