"""A Fast DDS discovery server for a graph: start one, point the nodes at it, check one.

With simple discovery every participant announces itself to every other by multicast, and
each one's endpoints (with rclpy, every node's parameter services too) reach everyone: the
traffic and the matching grow with the square of the processes, and networks without
multicast carry none of it. With a discovery server every node is a client that talks to
the server only, and learns only about the endpoints it matches. Monitoring nodes that
look at the whole graph before subscribing (the recorder; the ``ros2`` CLI) are super
clients, which learn everything the server knows (``node_environment``).

No rclpy import here: this is process management. ``probe`` starts
``python -m cf_common.discovery_probe``, the one part that speaks DDS.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from cf_core.network import host_port

DEFAULT_HOST = "127.0.0.1"
START_TIMEOUT_S = 10.0
PROBE_TIMEOUT_S = 8.0
READY_LINE = "Server is running"
# roles whose node looks at the whole graph before it subscribes
SUPER_CLIENT_ROLES = ("recorder",)


class DiscoveryServerError(RuntimeError):
    """A discovery server that cannot be started or reached (one line, naming it)."""


def parse_address(text: str) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port); a DiscoveryServerError naming the text otherwise."""
    try:
        return host_port(text)
    except ValueError:
        raise DiscoveryServerError(f"a discovery server is HOST:PORT, not '{text}'") from None


def server_executable() -> Path:
    """The venv's ``fast-discovery-server`` (the Fast DDS wheel ships it)."""
    path = Path(sys.prefix) / "bin" / "fast-discovery-server"
    if not path.exists():
        raise DiscoveryServerError(f"no {path}: the Fast DDS wheels are not installed (make setup)")
    return path


def server_environment() -> dict[str, str]:
    """The server's environment: the Fast DDS libraries the wheels keep in the venv."""
    site = Path(sys.prefix) / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    folders = [Path(sys.prefix) / "lib", site / "site-packages" / "ros_fastrtps.libs"]
    existing = os.environ.get("LD_LIBRARY_PATH", "")
    return {
        **os.environ,
        "LD_LIBRARY_PATH": os.pathsep.join(
            [*(str(f) for f in folders), *([existing] if existing else [])]
        ),
    }


# RTPS well-known ports (the DDS interoperability spec's defaults, which Fast DDS uses): a
# domain's participants take ports PORT_BASE + DOMAIN_GAIN * domain + 0 ... DOMAIN_GAIN - 1
PORT_BASE = 7400
DOMAIN_GAIN = 250


def domain_ports(domain: int) -> range:
    """The UDP ports the participants of ``domain`` may take."""
    start = PORT_BASE + DOMAIN_GAIN * domain
    return range(start, start + DOMAIN_GAIN)


def free_udp_port(host: str = DEFAULT_HOST, avoid: range | None = None) -> int:
    """A UDP port that is free on ``host`` now and not in ``avoid`` (a domain's RTPS ports:
    a server there would take a port one of that domain's participants needs)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe_socket:
            probe_socket.bind((host, 0))
            port = int(probe_socket.getsockname()[1])
        if avoid is None or port not in avoid:
            return port


def start_server(
    host: str = DEFAULT_HOST,
    port: int | None = None,
    wrap: list[str] | None = None,
    domain: int | None = None,
) -> tuple[subprocess.Popen, str]:
    """Start a discovery server listening on ``host`` (``port``: a free one outside
    ``domain``'s RTPS ports) and return it with its ``HOST:PORT`` once it runs; ``wrap``
    prefixes the command (``ip netns exec``)."""
    port = port or free_udp_port(
        host if wrap is None else DEFAULT_HOST, None if domain is None else domain_ports(domain)
    )
    command = [*(wrap or []), str(server_executable()), "-i", "0", "-l", host, "-p", str(port)]
    process = subprocess.Popen(
        command,
        env=server_environment(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    deadline = time.monotonic() + START_TIMEOUT_S
    lines = []
    assert process.stdout is not None
    os.set_blocking(process.stdout.fileno(), False)
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if line:
            lines.append(line.strip())
            if READY_LINE in line:
                return process, f"{host}:{port}"
            continue
        if process.poll() is not None:
            break
        time.sleep(0.02)
    stop_server(process)
    said = next((line for line in reversed(lines) if line), "no output")
    raise DiscoveryServerError(f"the discovery server on {host}:{port} did not start: {said}")


def stop_server(process: subprocess.Popen) -> None:
    """Stop a server ``start_server`` started (as the graph runner stops a node)."""
    from cf_common.graph_runner import stop_process  # it imports this module

    stop_process(process)
    if process.stdout is not None:
        process.stdout.close()


# Fast DDS participant profile of the server's clients (its comment says why)
CLIENT_PROFILE = Path(__file__).with_name("fastdds_client.xml")
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def node_environment(role: str, address: str) -> dict[str, str]:
    """What a node of ``role`` needs in its environment to use the server at ``address``.

    Besides the server's address:
    - UDP is the only transport (``FASTDDS_BUILTIN_TRANSPORTS``; rmw_fastrtps adds its own
      shared-memory transport under the LOCALHOST discovery range, hence SUBNET, which
      under a server changes nothing else: a client announces itself to the server only).
      With a hundred client processes on two cores, shared memory stalled: a sender
      regenerating a port it found unhealthy waited on that port's interprocess mutex
      while holding its writer's lock, and the process's receive threads queued behind it
      (gdb); over UDP the same graphs ran with no fallback step.
    - ``CLIENT_PROFILE`` (unless the user names a profile file): more participants per
      host and domain than Fast DDS's default 100.
    """
    env = {
        "ROS_DISCOVERY_SERVER": address,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
    }
    if PROFILE_VARIABLE not in os.environ:
        env[PROFILE_VARIABLE] = str(CLIENT_PROFILE)
    if role in SUPER_CLIENT_ROLES:
        env["ROS_SUPER_CLIENT"] = "TRUE"
    return env


def probe(address: str, wrap: list[str] | None = None, timeout_s: float = PROBE_TIMEOUT_S) -> None:
    """Check that a discovery server answers at ``address``: two participants that can only
    meet through it must match within ``timeout_s``; a DiscoveryServerError otherwise."""
    parse_address(address)
    env = {**os.environ, **node_environment("probe", address)}
    command = [*(wrap or []), sys.executable, "-m", "cf_common.discovery_probe", str(timeout_s)]
    try:
        result = subprocess.run(
            command, env=env, capture_output=True, text=True, timeout=timeout_s + 20
        )
    except subprocess.TimeoutExpired:
        raise DiscoveryServerError(f"no discovery server answers at {address}") from None
    if result.returncode != 0:
        reason = (result.stderr.strip().splitlines() or ["no answer"])[-1]
        raise DiscoveryServerError(
            f"no discovery server answers at {address} within {timeout_s:g} s ({reason})"
        )
