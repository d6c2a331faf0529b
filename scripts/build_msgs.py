#!/usr/bin/env python3
"""Build the cf_msgs interface package from msgs_schema/ into the virtualenv (an ament prefix).

The ros-jazzy-* wheels export *__rosidl_generator_py CMake targets that name the wheel
builder's Python and NumPy include directories (/opt/python/...); they are repointed at
this interpreter's before configuring. Re-running does nothing when nothing changed.
"""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCHEMA = ROOT / "msgs_schema"
BUILD = ROOT / "build" / "cf_msgs"


def schema_digest() -> str:
    digest = hashlib.sha256()
    for path in sorted(SCHEMA.rglob("*")):
        if path.is_file():
            digest.update(path.relative_to(SCHEMA).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def repair_include_paths(prefix: Path) -> int:
    """Point the wheels' exported Python/NumPy include dirs at this interpreter's."""
    import numpy
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    fixed = 0
    for path in (prefix / "share").glob("*/cmake/*rosidl_generator_py*.cmake"):
        text = path.read_text()
        if "/opt/python/" not in text:
            continue
        lines = []
        for line in text.splitlines(keepends=True):
            if "INTERFACE_INCLUDE_DIRECTORIES" in line and "/opt/python/" in line:
                line = f'  INTERFACE_INCLUDE_DIRECTORIES "{python_include};{numpy_include}"\n'
            lines.append(line)
        path.write_text("".join(lines))
        fixed += 1
    return fixed


def main() -> int:
    prefix = Path(sys.prefix)
    stamp = prefix / "share" / "cf_msgs" / ".schema-digest"
    digest = schema_digest()
    if stamp.exists() and stamp.read_text() == digest:
        print("cf_msgs is up to date")
        return 0
    fixed = repair_include_paths(prefix)
    if fixed:
        print(f"repaired Python include paths in {fixed} exported CMake files")
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), CMAKE_PREFIX_PATH=str(prefix),
               PATH=f"{prefix / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}")
    BUILD.mkdir(parents=True, exist_ok=True)
    configure = ["cmake", str(SCHEMA), f"-DCMAKE_INSTALL_PREFIX={prefix}",
                 f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF",
                 "-DCMAKE_BUILD_TYPE=Release"]
    for command in (configure, ["cmake", "--build", ".", "--parallel", "2"],
                    ["cmake", "--install", "."]):
        result = subprocess.run(command, cwd=BUILD, env=env, capture_output=True, text=True)
        if result.returncode != 0:
            sys.stderr.write(result.stdout[-4000:] + result.stderr[-4000:])
            print(f"build_msgs: '{' '.join(command[:2])}' failed", file=sys.stderr)
            return 1
    stamp.write_text(digest)
    print(f"built and installed cf_msgs into {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
