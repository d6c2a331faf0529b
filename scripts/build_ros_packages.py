#!/usr/bin/env python3
"""Install the ROS packages of ros2_ws/src into the virtualenv's ament prefix, colcon-style.

What ``colcon build`` + ``ament_python`` would lay out, without colcon (not on this machine):
``<prefix>/lib/<package>/<executable>`` launchers (what ``ros2 run`` executes), the ament
index markers, ``share/<package>/package.xml`` and the bring-up config and launch files.
Sources stay in place (a .pth file puts them on the path), so edits need no rebuild.
"""
from __future__ import annotations

import re
import shutil
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOURCE = ROOT / "ros2_ws" / "src"
ENTRY = re.compile(r'"(\w+)\s*=\s*([\w.]+):(\w+)"')


def main() -> int:
    prefix = Path(sys.prefix)
    packages = sorted(p for p in SOURCE.iterdir()
                      if (p / "setup.py").exists() and (p / "package.xml").exists())
    site = Path(sysconfig.get_paths()["purelib"])
    (site / "cf_ros_packages.pth").write_text(
        "".join(f"{p}\n" for p in packages if (p / p.name).is_dir()))
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True, exist_ok=True)
    for package in packages:
        name = package.name
        (index / name).write_text("")
        share = prefix / "share" / name
        share.mkdir(parents=True, exist_ok=True)
        shutil.copy2(package / "package.xml", share / "package.xml")
        for folder in ("config", "launch"):
            if (package / folder).is_dir():
                target = share / folder
                shutil.rmtree(target, ignore_errors=True)
                shutil.copytree(package / folder, target)
        executables = ENTRY.findall((package / "setup.py").read_text())
        lib = prefix / "lib" / name
        if executables:
            lib.mkdir(parents=True, exist_ok=True)
        for executable, module, function in executables:
            path = lib / executable
            path.write_text(
                f"#!{sys.executable}\nimport os\nimport sys\n"
                f"os.environ.setdefault('AMENT_PREFIX_PATH', {str(prefix)!r})\n"
                f"from {module} import {function}\nsys.exit({function}())\n")
            path.chmod(0o755)
    print(f"installed {len(packages)} ROS packages into {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
