"""Test-wide setup: localhost-only discovery and a private ROS domain for this process."""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

import hypothesis_profiles

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def _reserve_domain() -> str:
    """A ROS domain for this test session alone, held until the process exits.

    Reserved with ``domain_coordinator`` (``graph_runner.held_domain``), as every graph
    ``run_graph`` starts reserves its own: so no graph of this or of another session on
    the host (another worktree's tests, a ``scripts/run.py``) is given this domain while
    the session runs. (It used to be ``10 + pid % 90``, reserved by nobody: a concurrent
    run could land on it, and its controllers, fakes and hostile messages then talked to
    this session's bridge.)
    """
    try:
        from cf_common.graph_runner import held_domain
    except ImportError:  # the tiers without ROS need no domain at all
        return str(10 + os.getpid() % 90)
    reservation = contextlib.ExitStack()
    domain = reservation.enter_context(held_domain())
    _RESERVATIONS.append(reservation)
    return str(domain)


_RESERVATIONS: list[contextlib.ExitStack] = []
# A domain chosen by whoever runs the tests wins. Under pytest-xdist (`make test` runs
# workers) each worker reserves its own: a worker inherits the domain its controller
# reserved (SESSION_DOMAIN says it was reserved, not chosen), and two workers' tests on
# one domain would see each other's nodes.
SESSION_DOMAIN = "CF_TEST_SESSION_DOMAIN"
if "ROS_DOMAIN_ID" not in os.environ or (
    "PYTEST_XDIST_WORKER" in os.environ
    and os.environ.get(SESSION_DOMAIN) == os.environ["ROS_DOMAIN_ID"]
):
    os.environ["ROS_DOMAIN_ID"] = os.environ[SESSION_DOMAIN] = _reserve_domain()
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

# Hypothesis profiles: "default", and "soak" (--hypothesis-profile soak or
# HYPOTHESIS_PROFILE=soak) for more examples of each whole-graph property test
hypothesis_profiles.register()


# each module's tier (pyproject.toml markers); a test marked itself keeps its own
TIERS = ("sim", "cli", "graph")
MODULE_TIERS = {
    "test_models": None,
    "test_metrics": None,
    "test_statistics": None,
    "test_lockstep": None,
    "test_markers": None,  # its graph tests are marked graph
    "test_message_definitions": None,
    "test_cdr": None,
    "test_group": None,
    "test_checkpoint_file": None,
    "test_training_parts": "sim",
    "test_learnable_task": "sim",
    "test_learning": "sim",
    "test_protocol": "sim",
    "test_ring_ramps": "sim",
    "test_safety": "sim",
    "test_world": "sim",
    "test_run_cli": "cli",
    "test_evaluate": "cli",
    "test_tuning": "cli",
    "test_layers": "cli",
    "test_ray_grid": "cli",
    "test_controller_node": "graph",
    "test_discovery": "graph",
    "test_faults": "graph",
    "test_graph": "graph",
    "test_hostile_input": None,
    "test_isolation": "graph",
    "test_messages": "graph",
    "test_model_parameters": "graph",
    "test_multihost": "graph",
    "test_namespaces": "graph",
    "test_node_process": "graph",
    "test_readme": "graph",
    "test_ros_cli": "graph",
    "test_swap": "graph",
    "test_teardown": "graph",
}


# a graph test that fails is run once more, as ROS 2's own launch tests are
# (launch_testing.markers.retry_on_failure): a DDS discovery race on a loaded CI machine
# must not hide a session's work, and a failure twice in a row still fails the suite. The
# first failure is listed in the summary (RERUN) and in docs/logs/RELIABILITY_LOG.md.
GRAPH_RERUNS = 1


def pytest_collection_modifyitems(config, items):
    """Give every test its module's tier unless it has one of its own (a module not in
    MODULE_TIERS is an error, so a new test file says which tier it is in), and every
    graph test ``GRAPH_RERUNS`` unless it is marked flaky itself; the ``slow`` tests go
    first."""
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1]
        if module not in MODULE_TIERS:
            raise pytest.UsageError(f"{module}: add it to MODULE_TIERS in tests/conftest.py")
        if not any(item.get_closest_marker(tier) for tier in TIERS):
            tier = MODULE_TIERS[module]
            if tier is not None:
                item.add_marker(getattr(pytest.mark, tier))
        if item.get_closest_marker("graph") and not item.get_closest_marker("flaky"):
            item.add_marker(pytest.mark.flaky(reruns=GRAPH_RERUNS))
    # the slow tests first (a stable sort): make test's workers then take them at the start
    # and end together, rather than one worker running the longest test alone at the end
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(autouse=True)
def no_stale_shared_memory(request):
    """Before a graph test: remove the Fast DDS shared-memory files no live process holds
    (what an earlier test's killed processes left, ``cf_common.process``). The session's
    tests share one ROS domain, so a new participant would get the ports a killed one held
    and could stall on them (seen at a participant's creation). Another worker's domain
    and its files are left to that worker."""
    if request.node.get_closest_marker("graph"):
        from cf_common.process import remove_stale_shm_files

        remove_stale_shm_files(own_domain=int(os.environ["ROS_DOMAIN_ID"]))
    yield


def pytest_report_header(config):
    """Where the ROS packages come from: the colcon overlay, sourced by `make test`."""
    import importlib.util

    spec = importlib.util.find_spec("cf_common")
    where = spec.origin if spec else "not importable: `. ros2_ws/install/setup.sh` first"
    return f"cf_common: {where}"


def ip(*arguments: str) -> None:
    subprocess.run(["ip", *arguments], check=True, capture_output=True, timeout=30)


def network_namespaces(multicast: bool):
    """Two "hosts", namespaces cfA-* (10.231.7.1) and cfB-*, removed after.

    ``multicast``: one veth link between them (cfB-* is 10.231.7.2), multicast routed over
    it, as on a LAN. Without: cfB-* is 10.231.8.2, behind a router namespace cfR-* that
    forwards unicast only (Linux routes no multicast without a multicast routing daemon),
    as between subnets of a cloud VPC. A link's own multicast flag would not do: a socket
    that names its interface sends multicast over a veth whatever the flag says.
    """
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    tag = uuid.uuid4().hex[:6]
    hosts = (f"cfA-{tag}", f"cfB-{tag}")
    router = f"cfR-{tag}"
    created = []

    def link(left: str, right: str, left_address: str, right_address: str, name: str) -> None:
        ends = (f"{name}l{tag}", f"{name}r{tag}")
        ip("link", "add", ends[0], "type", "veth", "peer", "name", ends[1])
        for host, end, address in ((left, ends[0], left_address), (right, ends[1], right_address)):
            ip("link", "set", end, "netns", host)
            ip("-n", host, "addr", "add", address, "dev", end)
            ip("-n", host, "link", "set", end, "up")
            if multicast:
                ip("-n", host, "link", "set", end, "multicast", "on")
                ip("-n", host, "route", "add", "224.0.0.0/4", "dev", end)

    try:
        for host in (*hosts, *(() if multicast else (router,))):
            ip("netns", "add", host)
            created.append(host)
            ip("-n", host, "link", "set", "lo", "up")
        if multicast:
            link(hosts[0], hosts[1], "10.231.7.1/24", "10.231.7.2/24", "cf")
        else:
            link(hosts[0], router, "10.231.7.1/24", "10.231.7.254/24", "ca")
            link(router, hosts[1], "10.231.8.254/24", "10.231.8.2/24", "cb")
            subprocess.run(
                ["ip", "netns", "exec", router, "sysctl", "-qw", "net.ipv4.ip_forward=1"],
                check=True,
                capture_output=True,
                timeout=30,
            )
            ip("-n", hosts[0], "route", "add", "default", "via", "10.231.7.254")
            ip("-n", hosts[1], "route", "add", "default", "via", "10.231.8.254")
        yield hosts
    finally:
        for host in created:  # deleting a namespace deletes its ends of the veth pairs
            subprocess.run(["ip", "netns", "delete", host], capture_output=True, timeout=30)


@pytest.fixture
def two_hosts():
    """Two "hosts" with multicast between them, as a LAN has."""
    yield from network_namespaces(multicast=True)


@pytest.fixture
def two_hosts_unicast():
    """Two "hosts" with no multicast between them, as a cloud VPC has."""
    yield from network_namespaces(multicast=False)


_RERUNS: list[tuple[str, list[str]]] = []  # (test, the first failure's error lines)
_CPU: list[tuple[float, str]] = []  # (CPU seconds, test) under CF_TEST_CPU=1


def _cpu_seconds() -> float:
    """User and system CPU of this process and of its children that have ended."""
    import resource

    return sum(
        usage.ru_utime + usage.ru_stime
        for usage in (
            resource.getrusage(resource.RUSAGE_SELF),
            resource.getrusage(resource.RUSAGE_CHILDREN),
        )
    )


_CPU_START = pytest.StashKey[float]()


def pytest_runtest_setup(item):
    """CF_TEST_CPU=1: note the CPU used before the test's setup."""
    if os.environ.get("CF_TEST_CPU") == "1":
        item.stash[_CPU_START] = _cpu_seconds()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """CF_TEST_CPU=1: the CPU a test used, setup to teardown, its own and its ended
    children's (a test's processes must end with it), reported with its teardown (the
    suite's time is CPU on two cores: where the CPU goes is what to cut)."""
    report = yield
    if call.when == "teardown" and _CPU_START in item.stash:
        report.user_properties.append(("cpu_s", _cpu_seconds() - item.stash[_CPU_START]))
    return report


def pytest_runtest_logreport(report):
    """Keep why a test that is rerun failed the first time (pytest-rerunfailures says only
    that it was rerun), and each test's CPU under CF_TEST_CPU=1 (from its worker)."""
    for name, value in report.user_properties:
        if name == "cpu_s":
            _CPU.append((value, report.nodeid))
    if report.outcome == "rerun":
        errors = [line for line in report.longreprtext.splitlines() if line.startswith("E ")]
        _RERUNS.append(
            (report.nodeid, rerun_lines(errors) or report.longreprtext.splitlines()[-1:])
        )


RERUN_HEAD, RERUN_TAIL = 6, 25


def rerun_lines(errors: list[str]) -> list[str]:
    """A first failure's error lines for the summary: its first lines (what failed) and its
    last (the end of a failed command's output, which an assertion message ends with)."""
    if len(errors) <= RERUN_HEAD + RERUN_TAIL:
        return errors
    skipped = len(errors) - RERUN_HEAD - RERUN_TAIL
    return errors[:RERUN_HEAD] + [f"E   ... {skipped} lines ..."] + errors[-RERUN_TAIL:]


def pytest_terminal_summary(terminalreporter):
    """Each rerun's first failure, so a CI log says what went wrong before the rerun;
    under CF_TEST_CPU=1 the 30 tests that used the most CPU."""
    if _CPU:
        total = sum(cpu for cpu, _ in _CPU)
        terminalreporter.section(f"most CPU (of {total:.0f} s in all tests)")
        for cpu, nodeid in sorted(_CPU, reverse=True)[:30]:
            terminalreporter.line(f"{cpu:8.1f} s  {nodeid}")
    if _RERUNS:
        terminalreporter.section("why each rerun test failed first")
        for nodeid, lines in _RERUNS:
            terminalreporter.line(nodeid)
            for line in lines:
                terminalreporter.line("    " + line)
