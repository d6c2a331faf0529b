"""Reading the recorder's rosbag2 (MCAP) bags without ROS: cf_msgs types and traces."""

from __future__ import annotations

import math
from pathlib import Path

from cf_core.message_definitions import message_folder
from cf_core.vehicle_state import state_from_message
from policies.trajectory import Trajectory


def typestore_with_cf_msgs():
    """The ROS 2 Jazzy typestore plus cf_msgs."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(message_folder().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"cf_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def snapshots(bag: str | Path):
    """Every decoded /traffic/snapshot of a bag, in order (a namespaced run's
    /NAMESPACE/traffic/snapshot)."""
    from rosbags.rosbag2 import Reader

    bag = Path(bag)
    if bag.is_dir() and not (bag / "metadata.yaml").exists() and list(bag.glob("*.mcap")):
        raise ValueError(
            f"bag {bag} was not closed (its recorder was killed?): recover it "
            f"with scripts/reindex_bag.py {bag}"
        )
    store = typestore_with_cf_msgs()
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic.endswith("/traffic/snapshot")]
        for connection, _, raw in reader.messages(connections=wanted):
            yield store.deserialize_cdr(raw, connection.msgtype)


def trajectory_from_bag(bag: str | Path, all_vehicles: bool = False) -> Trajectory:
    """The trace of a recorded run: the leader and controllable vehicles (or every one)."""
    trace: Trajectory | None = None
    for snapshot in snapshots(bag):
        states = {v.vehicle_id: state_from_message(v) for v in snapshot.vehicles}
        applied = {
            v.vehicle_id: float(a)
            for v, a in zip(snapshot.vehicles, snapshot.applied_accel, strict=True)
            if math.isfinite(a)
        }
        if trace is None:
            controllable = [
                v.vehicle_id
                for v, c in zip(snapshot.vehicles, snapshot.controllable, strict=True)
                if c
            ]
            leader = ["leader"] if "leader" in states else []
            chosen = (
                ()
                if all_vehicles
                else tuple(
                    leader
                    + sorted(
                        controllable,
                        key=lambda v: (
                            int(v.rsplit("_", 1)[-1]) if v.rsplit("_", 1)[-1].isdigit() else 0
                        ),
                    )
                )
            )
            trace = Trajectory(chosen, float(snapshot.dt))
        names = {
            v.vehicle_id: n
            for v, n, c in zip(
                snapshot.vehicles, snapshot.controller, snapshot.controllable, strict=True
            )
            if c
        }
        trace.add(int(snapshot.step), states, applied, names)
    if trace is None:
        raise ValueError(f"bag {bag} holds no /traffic/snapshot messages")
    return trace
