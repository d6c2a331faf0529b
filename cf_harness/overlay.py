"""Scripts that start ROS nodes run inside the colcon overlay without the user sourcing it.

The graph's nodes and messages live in the overlay ``ros2_ws/install`` (built by
``make setup``); its ``setup.sh`` sets the variables they need (``AMENT_PREFIX_PATH``,
``PYTHONPATH``, ``LD_LIBRARY_PATH``, ...). Library paths are read when a process starts, so
a script that finds the overlay unsourced re-executes itself once with the environment
``setup.sh`` makes. A checkout whose overlay is not built gets one line naming the
command to run and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OVERLAY = ROOT / "ros2_ws" / "install"
SOURCED_MARK = "CF_OVERLAY_SOURCED"  # set in the re-executed process: never loop


class OverlayError(RuntimeError):
    """The overlay is missing or cannot be sourced (the message says what to do)."""


def overlay_sourced(environment: Mapping[str, str] | None = None) -> bool:
    """Whether ``environment`` (default: this process's) has the overlay on its paths."""
    environment = os.environ if environment is None else environment
    prefixes = environment.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    return any(Path(p).resolve().is_relative_to(OVERLAY.resolve()) for p in prefixes if p)


def overlay_environment() -> dict[str, str]:
    """This process's environment with ``ros2_ws/install/setup.sh`` sourced."""
    setup = OVERLAY / "setup.sh"
    if not setup.is_file():
        raise OverlayError(
            f"the ROS 2 overlay is not built ({setup} is missing): run `make setup` first"
        )
    done = subprocess.run(
        ["sh", "-c", '. "$0" >/dev/null && env -0', str(setup)],
        capture_output=True,
        cwd=ROOT,
        env=dict(os.environ),
    )
    if done.returncode != 0:
        reason = done.stderr.decode(errors="replace").strip().splitlines()
        raise OverlayError(
            f"sourcing {setup} failed: {reason[-1] if reason else done.returncode}"
            "; rebuild it with `make setup`"
        )
    pairs = (entry.partition("=") for entry in done.stdout.decode().split("\0") if entry)
    return {name: value for name, _, value in pairs}


def ensure_overlay(prog: str) -> None:
    """Return if the overlay is sourced; else re-execute this script inside it, or print
    one line (``prog: error: ...``) and exit 2 when there is no overlay to source."""
    if overlay_sourced() or os.environ.get(SOURCED_MARK):
        return
    try:
        environment = overlay_environment()
    except OverlayError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    environment[SOURCED_MARK] = "1"
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], environment)
