"""Two hosts: the bridge and recorder in one network namespace, the controllers in another,
joined by a veth pair (conftest.py ``two_hosts``); discovery across the link. Needs root and
iproute2 (CI runs as root).
"""

import os

from cf_common.graph_runner import GraphOptions, run_graph
from cf_harness.experiment import make_experiment, run_direct
from test_graph import PATIENT_S, assert_same_figures, read_bag


def test_controllers_on_another_host_equal_the_in_process_run(two_hosts, tmp_path):
    experiment = make_experiment("ring_ramps", "bcm", {"steps": 300, "num_controlled": 3})
    host_a, host_b = (["ip", "netns", "exec", host] for host in two_hosts)
    bag = tmp_path / "bag"
    ros = run_graph(
        experiment,
        {},
        GraphOptions(
            domain_id=int(os.environ["ROS_DOMAIN_ID"]),
            bag=str(bag),
            log_dir=tmp_path / "logs",
            command_timeout_s=PATIENT_S,
            wrap={"bridge": host_a, "recorder": host_a, "controller": host_b},
            # UDP only: no shared-memory shortcut between the two "hosts" of this one machine
            environment={
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
            },
        ),
    )
    direct = run_direct(experiment)
    assert_same_figures(ros, direct)
    assert ros["fallback_steps"] == 0 and ros["node_failures"] == [], ros.get("fallback_events")
    commands = read_bag(bag)["/vehicles/av_1/cmd_accel"]
    assert len(commands) == 300 and {c.controller for c in commands} == {"bcm"}
