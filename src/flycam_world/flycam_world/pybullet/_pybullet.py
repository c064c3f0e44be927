"""pybullet, imported without its banner.

``import pybullet`` prints "pybullet build time: ..." from C onto the process's stdout or stderr.
Command-line tools promise one-line errors and machine-readable stdout, so the import runs with
both file descriptors pointed at /dev/null. Import ``p`` from here instead of pybullet.
"""

from __future__ import annotations

import os
import sys
from types import ModuleType

__all__ = ["p"]


def _import_quietly() -> ModuleType:
    sys.stdout.flush()
    sys.stderr.flush()
    saved = (os.dup(1), os.dup(2))
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        import pybullet

        return pybullet
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


p = _import_quietly()
