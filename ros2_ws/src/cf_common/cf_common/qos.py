"""QoS profiles, chosen per topic.

- state and command, as read by a controller or the bridge (``CONTROL_QOS``): reliable,
  keep last 1000, volatile. The real traffic is one message per step each way, but any
  peer on the domain can publish on the same topic, and every sample, foreign or not,
  takes a place in the reader's queue until the node has taken and dropped it: with keep
  last 10, a flood of forged and garbage samples pushed real commands out (13 fallback
  steps in 600 with a 30 s command timeout; tests/flood_peer.py, issue 27). With 1000 a
  flood must outrun the node by 1000 samples before a real one is lost (0 fallback steps
  in 1,500 under the same flood). Keep-last never blocks a writer
  (keep-all would let a flood stall the bridge's own writes). rclpy here has no content
  filter, which would keep foreign episodes out of the queue altogether.
- state and command, as written (``CONTROL_WRITE_QOS``, the same profile): keep last
  1000, as deep as the snapshot's queue: a reliable writer resends only what its history
  still holds, so with 10 a recorder stalled for more than 10 steps lost the states and
  commands it missed while it kept every snapshot. Keep-last never blocks the step loop.
- snapshot: reliable, keep all: the recorder must see every step (back-pressure rather
  than loss).
- clock: reliable, keep last 1: only the newest time matters.
- departure notice: reliable, keep last 1, transient local: sent once when a vehicle
  leaves the network; a centralized controller that subscribes later must still get it.
  Its subscribers keep the last 10 (``DEPARTURE_READ_QOS``): a burst of hand-published or
  garbage samples on the topic must not push the bridge's one notice out of the queue
  before the controller has taken it.
- recording (the recorder's subscriptions to state, command and clock): reliable, keep all:
  a recorder that falls behind for a moment must not drop messages from a short queue.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from cf_core.ros_names import (  # noqa: F401 (the topics' one spelling, given with their QoS)
    FIGURES_TOPIC,
    MARKERS_TOPIC,
    ROAD_TOPIC,
    SNAPSHOT_TOPIC,
)

CONTROL_QOS = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.VOLATILE,
)
CONTROL_WRITE_QOS = CONTROL_QOS  # one profile both ways, for its two reasons (module doc)
SNAPSHOT_QOS = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_ALL,
    durability=DurabilityPolicy.VOLATILE,
)
RECORD_QOS = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_ALL,
    durability=DurabilityPolicy.VOLATILE,
)
CLOCK_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
)
# sent once, kept for a subscriber that comes later: a departure, an episode's end, the road
LATCHED_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DEPARTURE_QOS = LATCHED_QOS
# std_msgs/UInt64 on EPISODE_END_TOPIC: the id of the episode the bridge has finished, kept
# for a late subscriber (transient local); controllers end with it (stay_after_episode)
EPISODE_END_TOPIC = "/episode/end"
EPISODE_END_QOS = LATCHED_QOS
DEPARTURE_READ_QOS = QoSProfile(
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


CLOCK_TOPIC = "/clock"


def in_namespace(topic: str, namespace: str = "/") -> str:
    """``topic`` (absolute) under a run's ``namespace`` (a node's ``get_namespace()``):
    '/traffic/snapshot' under '/run1' is '/run1/traffic/snapshot'; under '/' unchanged.
    Every node of a namespaced run (``--namespace``) names its topics so."""
    return topic if namespace in ("", "/") else namespace.rstrip("/") + topic


def state_topic(vehicle_id: str, namespace: str = "/") -> str:
    return in_namespace(f"/vehicles/{vehicle_id}/state", namespace)


def command_topic(vehicle_id: str, namespace: str = "/") -> str:
    return in_namespace(f"/vehicles/{vehicle_id}/cmd_accel", namespace)


def departure_topic(vehicle_id: str, namespace: str = "/") -> str:
    """std_msgs/UInt64: the first step at which the vehicle is no longer in the network."""
    return in_namespace(f"/vehicles/{vehicle_id}/departed", namespace)


# visualization_msgs/MarkerArray (cf_bridge.markers): the road once, kept for a viewer that
# subscribes later (transient local); the vehicles each published step, reliable and deep
# enough that the recorder, which bags them (RECORD_QOS), misses none after a stall; a
# viewer's volatile reader (RViz, Foxglove's default) matches both
ROAD_QOS = LATCHED_QOS
MARKERS_QOS = QoSProfile(
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    durability=DurabilityPolicy.VOLATILE,
)
