"""Rewrite the build-machine include paths baked into the ROS generator wheels' CMake files.

The PyPI wheels of ROS 2 Jazzy were built in a manylinux image; their exported CMake
targets name that image's Python and numpy include directories, which do not exist here,
and CMake refuses such targets. This rewrites them to this interpreter's directories.
Idempotent: a second run changes nothing. Prints the number of files changed.
"""

from __future__ import annotations

import pathlib
import sys
import sysconfig

import numpy

BUILD_PYTHON_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILD_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def main() -> int:
    prefix = pathlib.Path(sys.prefix)
    replacements = {
        BUILD_NUMPY_INCLUDE: numpy.get_include(),
        BUILD_PYTHON_INCLUDE: sysconfig.get_paths()["include"],
    }
    changed = 0
    for path in (prefix / "share").glob("**/cmake/*.cmake"):
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
        new = text
        for old, repl in replacements.items():
            new = new.replace(old, repl)
        if new != text:
            path.write_text(new, encoding="utf-8", errors="surrogateescape")
            changed += 1
    print(changed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
