"""The process shape every node shares (cf_common.process): a teardown that hangs is ended
with its stacks and the work's own exit status."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest

pytest.importorskip("rclpy")

# A node whose DDS teardown hangs: in C++ with the GIL held, as a controller once did in
# rcl_node_fini (ctypes.PyDLL keeps the GIL through the foreign call, so no Python thread or
# signal handler can run while it sleeps), or running Python (a loop of calls, whose frames
# change all the time: faulthandler's native dump of them could segfault CPython 3.11).
HANGING_TEARDOWN = """
import ctypes, sys, time
import cf_common.process as process
process.TEARDOWN_LIMIT_S = 1.0

def busy(until):
    while time.monotonic() < until:
        sum(abs(x) for x in range(50))

def make_and_spin():
    try:
        {work}                                 # the node's work
    finally:
        process.limit_teardown()
        {teardown}                             # the teardown

code = process.run_node(make_and_spin, "hanging_node", own_signals=True, exit_process=False)
print("run_node returned", code, flush=True)
"""
GIL_HELD = "ctypes.PyDLL(None).sleep({sleep_s})"
PYTHON_LOOP = "busy(time.monotonic() + {sleep_s})"
WORKS = [
    ("pass", 0),
    ("raise KeyboardInterrupt", 0),
    ("raise process.NodeFailure('no swap')", 1),
    ("raise process.ParameterError('bad')", 2),
    ("raise RuntimeError('bug')", 1),
]


def hanging(work: str, teardown: str, sleep_s: float) -> str:
    return HANGING_TEARDOWN.format(work=work, teardown=teardown.format(sleep_s=sleep_s))


def run_script(source: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(source)],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ),
    )


def cut_short(work: str, teardown: str, status: int) -> str:
    """Run a node whose teardown would take 100 s; assert the limit ended it, with the
    work's status and before run_node returned. Its stderr."""
    started = time.monotonic()
    result = run_script(hanging(work, teardown, sleep_s=100))
    took = time.monotonic() - started
    assert result.returncode == status, result.stdout + result.stderr
    assert "make_and_spin" in result.stderr  # the stack shows where it hung
    assert "run_node returned" not in result.stdout
    assert took < 30, took  # ended by the limit, not by the 100 s sleep
    return result.stderr


@pytest.mark.parametrize(("work", "status"), WORKS)
def test_a_teardown_that_hangs_with_the_gil_held_ends_with_its_stacks_and_status(work, status):
    # the Python watchdog never gets the GIL: faulthandler's native dump and the exit timer
    # end it, TEARDOWN_GIL_GRACE_S (2 s) after the 1 s limit
    stderr = cut_short(work, GIL_HELD, status)
    assert "Timeout (0:00:03)!" in stderr
    assert "the teardown is still running" not in stderr


@pytest.mark.parametrize(("work", "status"), [WORKS[0], WORKS[2], WORKS[3]])
def test_a_teardown_running_python_past_the_limit_ends_at_it_with_its_stacks(work, status):
    # a loop of calls: the Python watchdog reads its frames under the GIL at 1 s and ends
    # the process with the work's status, before the native dump (3 s) could read them
    stderr = cut_short(work, PYTHON_LOOP, status)
    assert "Timeout (0:00:01)! the teardown is still running" in stderr
    assert "Timeout (0:00:03)!" not in stderr
    assert "in busy" in stderr


def test_a_teardown_within_the_limit_is_not_cut_short_and_the_limit_ends_with_it():
    # an instant teardown under a 1 s limit, then 4 s of life after run_node returned: both
    # watchdogs and the exit timer were cancelled, or the process would have ended with
    # its stacks and code 0, not with the 3 it exits with
    result = run_script(
        hanging("pass", PYTHON_LOOP, sleep_s=0)
        + textwrap.dedent("""
        time.sleep(4.0)
        sys.exit(3)
    """)
    )
    assert result.returncode == 3, result.stdout + result.stderr
    assert "run_node returned 0" in result.stdout
    assert "Timeout" not in result.stderr


def test_the_timeout_banner_reads_like_faulthandlers():
    from cf_common.process import timeout_banner

    assert [timeout_banner(s) for s in (1.0, 5.0, 7.5, 65.0, 3725.0)] == [
        "Timeout (0:00:01)!",
        "Timeout (0:00:05)!",
        "Timeout (0:00:07)!",
        "Timeout (0:01:05)!",
        "Timeout (1:02:05)!",
    ]


def test_stale_shared_memory_files_are_removed_and_live_ones_kept():
    """Fast DDS files no process has open or mapped go; one this process holds stays."""
    import uuid

    from cf_common.process import SHM_PREFIX, remove_stale_shm_files

    tag = uuid.uuid4().hex[:12]
    stale, held = f"{SHM_PREFIX}cftest_{tag}_stale", f"{SHM_PREFIX}cftest_{tag}_held"
    for path in (stale, stale + "_el", held):
        with open(path, "w") as handle:
            handle.write("x")
    with open(held) as holder:
        assert remove_stale_shm_files() >= 2
        assert not os.path.exists(stale) and not os.path.exists(stale + "_el")
        assert os.path.exists(held)
        assert holder.read() == "x"
    os.unlink(held)


def test_port_files_go_only_from_a_domain_nobody_holds_or_the_callers_own():
    """Beside another session's graphs (make test's workers): a stale port file of a domain
    someone holds stays, unless it is the caller's own domain; one of a free domain goes;
    one outside every domain's port range stays."""
    from cf_common.graph_runner import held_domain
    from cf_common.process import (
        DOMAIN_PORT_BASE,
        DOMAIN_PORT_GAIN,
        SHM_PREFIX,
        port_domain,
        remove_stale_shm_files,
    )

    def port_file(domain: int) -> str:  # the last port of the domain's range: nobody's
        return f"{SHM_PREFIX}port{DOMAIN_PORT_BASE + DOMAIN_PORT_GAIN * (domain + 1) - 1}"

    free_domain = 200  # domain_coordinator hands out 1-100 only
    outside = f"{SHM_PREFIX}port{DOMAIN_PORT_BASE - 1}"
    with held_domain() as held:
        files = [port_file(held), port_file(held) + "_el", port_file(free_domain), outside]
        assert [port_domain(path) for path in files] == [held, held, free_domain, None]
        try:
            for path in files:
                with open(path, "w") as handle:
                    handle.write("x")
            remove_stale_shm_files(own_domain=None)
            assert [os.path.exists(path) for path in files] == [True, True, False, True]
            remove_stale_shm_files(own_domain=held)
            assert [os.path.exists(path) for path in files] == [False, False, False, True]
        finally:
            for path in files:
                if os.path.exists(path):
                    os.unlink(path)


@pytest.mark.parametrize(
    ("code", "text"),
    [
        (0, "0"),
        (2, "2"),
        (None, "None"),
        (-11, "-11 (SIGSEGV)"),
        (-9, "-9 (SIGKILL)"),
        (-99, "-99"),
    ],
)
def test_a_graph_names_the_signal_that_ended_a_node(code, text):
    from cf_common.graph_runner import status_text

    assert status_text(code) == text
