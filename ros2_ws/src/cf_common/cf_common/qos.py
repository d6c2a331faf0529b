"""QoS profiles, chosen per topic.

- state and command, as read by a controller or the bridge (``CONTROL_QOS``): reliable,
  keep last 10, volatile: one message per step each way; a lost one would cost a fallback
  step, a deep queue would only hold stale steps.
- state and command, as written (``CONTROL_WRITE_QOS``): the same but keep last 1000, as
  deep as the snapshot's queue: a reliable writer resends only what its history still
  holds, so with 10 a recorder stalled for more than 10 steps lost the states and commands
  it missed while it kept every snapshot. Keep-last never blocks the step loop.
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
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy

CONTROL_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
CONTROL_WRITE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                               history=HistoryPolicy.KEEP_LAST,
                               durability=DurabilityPolicy.VOLATILE)
SNAPSHOT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_ALL, durability=DurabilityPolicy.VOLATILE)
RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_ALL, durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST)
DEPARTURE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           history=HistoryPolicy.KEEP_LAST,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
# std_msgs/UInt64 on EPISODE_END_TOPIC: the id of the episode the bridge has finished, kept
# for a late subscriber (transient local); controllers end with it (stay_after_episode)
EPISODE_END_TOPIC = "/episode/end"
EPISODE_END_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEPARTURE_READ_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                history=HistoryPolicy.KEEP_LAST,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)


def state_topic(vehicle_id: str) -> str:
    return f"/vehicles/{vehicle_id}/state"


def command_topic(vehicle_id: str) -> str:
    return f"/vehicles/{vehicle_id}/cmd_accel"


def departure_topic(vehicle_id: str) -> str:
    """std_msgs/UInt64: the first step at which the vehicle is no longer in the network."""
    return f"/vehicles/{vehicle_id}/departed"


SNAPSHOT_TOPIC = "/traffic/snapshot"
FIGURES_TOPIC = "/recorder/figures"
