"""Test-wide setup: localhost-only discovery and a private ROS domain for this process."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


def pytest_report_header(config):
    """Where the ROS packages come from: the colcon overlay, sourced by `make test`."""
    import importlib.util
    spec = importlib.util.find_spec("cf_common")
    where = spec.origin if spec else "not importable: `. ros2_ws/install/setup.sh` first"
    return f"cf_common: {where}"
