"""Test-wide setup: localhost-only discovery and a private ROS domain for this process."""
from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def _reserve_domain() -> str:
    """A ROS domain for this test session alone, held until the process exits.

    Reserved with ``domain_coordinator``, as every graph ``run_graph`` starts reserves its
    own: so no graph of this or of another session on the host (another worktree's tests,
    a ``scripts/run.py``) is given this domain while the session runs. (It used to be
    ``10 + pid % 90``, reserved by nobody: a concurrent run could land on it, and its
    controllers, fakes and hostile messages then talked to this session's bridge.)
    """
    try:
        from domain_coordinator import domain_id
    except ImportError:  # the tiers without ROS need no domain at all
        return str(10 + os.getpid() % 90)
    reservation = contextlib.ExitStack()
    domain = reservation.enter_context(domain_id())
    _RESERVATIONS.append(reservation)
    return str(domain)


_RESERVATIONS: list[contextlib.ExitStack] = []
if "ROS_DOMAIN_ID" not in os.environ:   # a domain chosen by whoever runs the tests wins
    os.environ["ROS_DOMAIN_ID"] = _reserve_domain()
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


def pytest_report_header(config):
    """Where the ROS packages come from: the colcon overlay, sourced by `make test`."""
    import importlib.util
    spec = importlib.util.find_spec("cf_common")
    where = spec.origin if spec else "not importable: `. ros2_ws/install/setup.sh` first"
    return f"cf_common: {where}"
