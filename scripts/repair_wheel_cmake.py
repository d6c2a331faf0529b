#!/usr/bin/env python3
"""Repair the ros-jazzy-* wheels' exported CMake targets so colcon can build against them.

Why: the wheels export ``<pkg>__rosidl_generator_py`` CMake targets whose
``INTERFACE_INCLUDE_DIRECTORIES`` name the wheel builder's Python and NumPy include
directories (``/opt/python/...``). Any interface package built on top of them (our
``cf_msgs``, ``composition_interfaces`` of ../shared/ros2-tools) links those targets and
fails to configure or compile. This points them at the running interpreter's include
directories instead. Run it with the virtualenv's Python (the ament prefix, ``sys.prefix``)
before ``colcon build``; a second run changes nothing.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

WHEEL_BUILDER = "/opt/python/"


def repair(prefix: Path) -> int:
    """Rewrite every exported include list that names the wheel builder; return the count."""
    import numpy

    includes = f"{sysconfig.get_paths()['include']};{numpy.get_include()}"
    fixed = 0
    for path in sorted((prefix / "share").glob("*/cmake/*rosidl_generator_py*.cmake")):
        text = path.read_text()
        if WHEEL_BUILDER not in text:
            continue
        lines = [
            f'  INTERFACE_INCLUDE_DIRECTORIES "{includes}"\n'
            if "INTERFACE_INCLUDE_DIRECTORIES" in line and WHEEL_BUILDER in line
            else line
            for line in text.splitlines(keepends=True)
        ]
        path.write_text("".join(lines))
        fixed += 1
    return fixed


def main() -> int:
    prefix = Path(sys.prefix)
    fixed = repair(prefix)
    print(
        f"repair_wheel_cmake: repointed the Python include paths of {fixed} exported CMake "
        f"files in {prefix}"
        if fixed
        else "repair_wheel_cmake: nothing to repair"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
