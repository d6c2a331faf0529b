"""Graphs through a Fast DDS discovery server (cf_common.discovery): one the run starts, one
on another "host" with no multicast between them, and one that is not there."""

from __future__ import annotations

import os

import pytest

from cf_common import discovery
from cf_common.graph_runner import START_SERVER, GraphOptions, run_graph
from cf_harness.experiment import make_experiment, run_direct
from cf_harness.run_options import parse_controller_assignment
from policies.figures import HEADWAY, JERK, SPEED
from test_graph import PATIENT_S, assert_same_figures


def test_a_graph_through_its_own_discovery_server_equals_the_in_process_run(tmp_path):
    experiment = make_experiment(
        "platoon",
        parse_controller_assignment("av_0=bcm,av_1=idm,av_2=gipps"),
        {"steps": 300, "num_controlled": 3},
    )
    ros = run_graph(
        experiment,
        {},
        GraphOptions(
            discovery_server=START_SERVER, log_dir=tmp_path / "logs", command_timeout_s=PATIENT_S
        ),
    )
    assert_same_figures(ros, run_direct(experiment))
    assert ros["fallback_steps"] == 0 and ros["node_failures"] == [], ros.get("fallback_events")
    assert ros["controlled"]["samples"] == 900  # the recorder saw every step
    host, port = discovery.parse_address(ros["discovery_server"])
    assert host == "127.0.0.1" and port > 0


def test_controllers_on_another_host_without_multicast(two_hosts_unicast, tmp_path):
    """The server and the bridge on host A, the controllers on host B; no multicast route."""
    host_a, host_b = (["ip", "netns", "exec", host] for host in two_hosts_unicast)
    server, address = discovery.start_server(host="10.231.7.1", wrap=host_a)
    try:
        experiment = make_experiment("ring_ramps", "bcm", {"steps": 300, "num_controlled": 3})
        ros = run_graph(
            experiment,
            {},
            GraphOptions(
                domain_id=int(os.environ["ROS_DOMAIN_ID"]),
                log_dir=tmp_path / "logs",
                command_timeout_s=PATIENT_S,
                discovery_server=address,
                wrap={"bridge": host_a, "recorder": host_a, "controller": host_b},
                # UDP only: no shared-memory shortcut between the two "hosts" of this machine
                environment={
                    "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                    "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
                },
            ),
        )
    finally:
        discovery.stop_server(server)
    direct = run_direct(experiment)
    assert_same_figures(ros, direct)
    for key in (HEADWAY.key, JERK.key, SPEED.key):
        assert ros["controlled"][key] == pytest.approx(direct["controlled"][key], abs=1e-9)
    assert ros["fallback_steps"] == 0 and ros["node_failures"] == [], ros.get("fallback_events")
    assert ros["discovery_server"] == address
    # the same two hosts with simple discovery: no multicast, so no controller ever attaches
    alone = run_graph(
        experiment,
        {},
        GraphOptions(
            domain_id=int(os.environ["ROS_DOMAIN_ID"]),
            log_dir=tmp_path / "simple",
            attach_timeout_s=3.0,
            wrap={"bridge": host_a, "recorder": host_a, "controller": host_b},
            environment={
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
            },
        ),
    )
    assert alone["fallback_steps"] == 300 * 3


def test_a_server_that_is_not_there_stops_the_run_in_one_line(capsys):
    from in_process import load_script

    run = load_script("run")
    port = discovery.free_udp_port()
    assert (
        run.main(
            ["--scenario", "platoon", "-p", "steps:=50", "--discovery-server", f"127.0.0.1:{port}"]
        )
        == 1
    )
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert error.startswith(f"run.py: error: no discovery server answers at 127.0.0.1:{port}")
    assert run.main(["--scenario", "platoon", "--discovery-server", "nowhere"]) == 2
    assert capsys.readouterr().err.strip() == (
        "run.py: error: --discovery-server: expected HOST:PORT, got 'nowhere'"
    )
