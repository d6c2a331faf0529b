#!/usr/bin/env python3
"""How many plain rclpy processes one discovery server lets discover each other on one host.

  scripts/discovery_limit.py [--processes 99,102,110] [--profile default,client]
                             [--wait 60] [--json results/discovery_limit.json]

For each count N and each profile: a Fast DDS discovery server, N processes that each make
one rclpy node (no code of this stack), and after ``--wait`` seconds the ``ros2`` CLI as a
super client of the server lists the nodes it sees (twice, 10 s apart). During the wait,
every 10 s, the host's UDP datagrams sent and dropped for a full receive buffer per second
(``/proc/net/snmp``: ``OutDatagrams``, ``RcvbufErrors``) and the share of both cores busy
(``/proc/stat``): a graph whose discovery has settled sends a few dozen a second and drops
none. ``default`` runs
the processes with Fast DDS's defaults; ``client`` with the environment every node of a
discovery-server graph gets (``cf_common.discovery.node_environment``: its participant
profile raises ``mutation_tries`` above Fast DDS's 100). The ``ros2`` CLI uses the same
profile as the processes. Writes the JSON record; one line per point on stderr.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

from cf_core.parameters import parameter
from cf_harness import run_options
from cf_harness.config_cli import parse_options
from cf_harness.overlay import ensure_overlay

PROFILES = ("default", "client")
ROS2 = str(Path(sys.prefix) / "bin" / "ros2")
# one participant: a node that spins until SIGINT (fixed code, never input)
PARTICIPANT = (
    "import sys, rclpy\n"
    "rclpy.init()\n"
    "node = rclpy.create_node(sys.argv[1])\n"
    "try:\n"
    "    rclpy.spin(node)\n"
    "except BaseException:\n"
    "    pass\n"
)


@dataclass(frozen=True)
class LimitOptions:
    """The command line."""

    processes: str = parameter("99,102,110", "comma-separated process counts")
    profile: str = parameter(",".join(PROFILES), "comma-separated: default, client")
    wait: float = parameter(60.0, "seconds between the last start and the first listing")
    json: str = parameter("results/discovery_limit.json", "the record to write")


def refuse(message: str) -> NoReturn:
    """Bad input: one line on stderr, exit status 2 (``cf_harness.run_options.refuse``)."""
    run_options.refuse("discovery_limit.py", message)


def environment(profile: str, address: str, domain: int, role: str) -> dict[str, str]:
    """A participant's environment under ``profile`` (role ``recorder``: a super client)."""
    from cf_common import discovery

    env = {**os.environ, **discovery.node_environment(role, address)}
    env["ROS_DOMAIN_ID"] = str(domain)
    if profile == "default":
        env.pop(discovery.PROFILE_VARIABLE, None)
    return env


def listed(env: dict[str, str]) -> int:
    """How many nodes the ``ros2`` CLI, as a super client, lists."""
    result = subprocess.run(
        [ROS2, "node", "list", "--no-daemon", "--spin-time", "10"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return len(result.stdout.split())


TRAFFIC_WINDOW_S = 10.0


def udp_counters() -> tuple[int, int]:
    """The host's UDP datagrams sent and dropped for a full receive buffer, so far."""
    lines = [line.split() for line in Path("/proc/net/snmp").read_text().splitlines()]
    names, values = [line for line in lines if line[0] == "Udp:"][:2]
    return int(values[names.index("OutDatagrams")]), int(values[names.index("RcvbufErrors")])


def cpu_times() -> tuple[int, int]:
    """(busy, total) CPU time of every core, in clock ticks, so far."""
    ticks = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return sum(ticks) - ticks[3] - ticks[4], sum(ticks)  # idle and iowait are not busy


def traffic(wait_s: float) -> list[dict]:
    """Sleep ``wait_s``, noting per ``TRAFFIC_WINDOW_S`` window the datagrams sent and
    dropped per second and the busy share of the CPU."""
    windows = []
    start = began = time.monotonic()
    (sent, dropped), (busy, total) = udp_counters(), cpu_times()
    while (left := wait_s - (began - start)) > 0:
        time.sleep(min(TRAFFIC_WINDOW_S, left))
        ended = time.monotonic()
        (sent2, dropped2), (busy2, total2) = udp_counters(), cpu_times()
        windows.append(
            {
                "t_s": round(ended - start, 1),
                "datagrams_per_s": round((sent2 - sent) / (ended - began)),
                "drops_per_s": round((dropped2 - dropped) / (ended - began)),
                "cpu_busy": round((busy2 - busy) / max(total2 - total, 1), 2),
            }
        )
        began, sent, dropped, busy, total = ended, sent2, dropped2, busy2, total2
    return windows


def measure(count: int, profile: str, wait_s: float) -> dict:
    """One point: start the server and ``count`` processes, list twice, stop them all."""
    from cf_common import discovery
    from cf_common.graph_runner import held_domain, stop_processes

    with held_domain() as domain:
        server, address = discovery.start_server(domain=domain)
        env = environment(profile, address, domain, "participant")
        processes = []
        try:
            for index in range(count):
                processes.append(
                    subprocess.Popen(
                        [sys.executable, "-c", PARTICIPANT, f"participant_{index}"],
                        env=env,
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )
                )
            windows = traffic(wait_s)
            cli = environment(profile, address, domain, "recorder")
            first = listed(cli)
            time.sleep(10.0)
            second = listed(cli)
        finally:
            stop_processes(processes)
            discovery.stop_server(server)
    return {"processes": count, "profile": profile, "listed": [first, second], "traffic": windows}


def main(argv: list[str] | None = None) -> int:
    args = parse_options(LimitOptions, argv, "discovery_limit.py", __doc__)
    ensure_overlay("discovery_limit.py")
    try:
        counts = [int(v) for v in args.processes.split(",")]
    except ValueError:
        refuse(f"--processes wants numbers like 99,102, got '{args.processes}'")
    if any(c < 1 or c > 400 for c in counts):
        refuse(f"--processes takes 1 to 400 processes per point, got '{args.processes}'")
    profiles = args.profile.split(",")
    if any(p not in PROFILES for p in profiles):
        refuse(f"--profile takes {', '.join(PROFILES)}, got '{args.profile}'")
    signal.signal(signal.SIGINT, signal.default_int_handler)
    command = "scripts/discovery_limit.py " + " ".join(sys.argv[1:] if argv is None else argv)
    rows = []
    for profile in profiles:
        for count in counts:
            row = measure(count, profile, args.wait)
            rows.append(row)
            last = row["traffic"][-1] if row["traffic"] else {}
            print(
                f"{profile}, {count} processes: the CLI listed {row['listed']}; the wait's "
                f"last {TRAFFIC_WINDOW_S:g} s: {last.get('datagrams_per_s')} datagrams/s, "
                f"{last.get('drops_per_s')} dropped/s, CPU {last.get('cpu_busy')} busy",
                file=sys.stderr,
                flush=True,
            )
            Path(args.json).write_text(
                json.dumps({"command": command.strip(), "rows": rows}, indent=1) + "\n"
            )
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
