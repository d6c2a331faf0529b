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

# A node whose DDS teardown hangs in C++ with the GIL held, as a controller once did in
# rcl_node_fini: ctypes.PyDLL keeps the GIL through the foreign call, so no Python thread
# or signal handler can run while it sleeps.
HANGING_TEARDOWN = """
import ctypes, sys
import cf_common.process as process
process.TEARDOWN_LIMIT_S = 1.0

def make_and_spin():
    try:
        {work}                                 # the node's work
    finally:
        process.limit_teardown()
        ctypes.PyDLL(None).sleep({sleep_s})   # the teardown

code = process.run_node(make_and_spin, "hanging_node", own_signals=True, exit_process=False)
print("run_node returned", code, flush=True)
"""


def run_script(source: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(source)],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ),
    )


@pytest.mark.parametrize(
    ("work", "status"),
    [
        ("pass", 0),
        ("raise KeyboardInterrupt", 0),
        ("raise process.NodeFailure('no swap')", 1),
        ("raise process.ParameterError('bad')", 2),
        ("raise RuntimeError('bug')", 1),
    ],
)
def test_a_teardown_that_hangs_with_the_gil_held_ends_with_its_stacks_and_status(work, status):
    started = time.monotonic()
    result = run_script(HANGING_TEARDOWN.format(sleep_s=100, work=work))
    took = time.monotonic() - started
    assert result.returncode == status, result.stdout + result.stderr
    assert "Timeout (0:00:01)!" in result.stderr
    assert "make_and_spin" in result.stderr  # the stack shows where it hung
    assert "run_node returned" not in result.stdout
    assert took < 30, took  # ended by the limit, not by the 100 s sleep


def test_a_teardown_within_the_limit_is_not_cut_short_and_the_limit_ends_with_it():
    # an instant teardown under a 1 s limit, then 2 s of life after run_node returned: the
    # watchdog and the exit timer were cancelled, or the process would have ended with
    # its stacks and code 0, not with the 3 it exits with
    result = run_script(
        HANGING_TEARDOWN.format(sleep_s=0, work="pass")
        + textwrap.dedent("""
        import time
        time.sleep(2.0)
        sys.exit(3)
    """)
    )
    assert result.returncode == 3, result.stdout + result.stderr
    assert "run_node returned 0" in result.stdout
    assert "Timeout" not in result.stderr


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
