"""The process shape every node shares (cf_common.process): a teardown that hangs is ended."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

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
        pass                                   # the node's work
    finally:
        process.limit_teardown()
        ctypes.PyDLL(None).sleep({sleep_s})   # the teardown

code = process.run_node(make_and_spin, "hanging_node", own_signals=True, exit_process=False)
print("run_node returned", code, flush=True)
"""


def run_script(source: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(source)], capture_output=True,
                          text=True, timeout=120, env=dict(os.environ))


def test_a_teardown_that_hangs_with_the_gil_held_ends_the_process_with_its_stacks():
    result = run_script(HANGING_TEARDOWN.format(sleep_s=100))
    assert result.returncode == 1, result.stdout + result.stderr
    assert "Timeout (0:00:01)!" in result.stderr
    assert "make_and_spin" in result.stderr        # the stack shows where it hung
    assert "run_node returned" not in result.stdout


def test_a_teardown_within_the_limit_is_not_cut_short_and_the_limit_ends_with_it():
    # an instant teardown under a 1 s limit, then 2 s of life after run_node returned: the
    # watchdog was cancelled, or it would have ended the process with code 1
    result = run_script(HANGING_TEARDOWN.format(sleep_s=0) + textwrap.dedent("""
        import time
        time.sleep(2.0)
        sys.exit(code)
    """))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "run_node returned 0" in result.stdout
    assert "Timeout" not in result.stderr
