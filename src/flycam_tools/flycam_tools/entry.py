"""Console entry points of the flycam tools that write results (judge, director, sim).

Each imports its tool only inside a ``try``: a Ctrl-C while numpy, matplotlib or rosbags are
still loading (about a second) then ends with the tool's one line, not with a traceback of the
import machinery. Once loaded, the tool's ``main`` handles Ctrl-C itself (nothing half-written).

    python -m flycam_tools.entry judge BAG --out DIR      # what run_formation.sh runs
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence

__all__ = ["EXIT_BROKEN_PIPE", "EXIT_INTERRUPTED", "TOOLS", "director", "judge", "main", "sim"]

EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141
"""128 + SIGPIPE: what a shell tool returns when its reader went away (``flycam-judge BAG | head``)."""
TOOLS: dict[str, tuple[str, str]] = {
    "judge": ("flycam_tools.judge", "flycam-judge"),
    "director": ("flycam_tools.director", "flycam-director"),
    "sim": ("flycam_tools.sim", "flycam-sim"),
}
"""Tool name -> (module with ``main(argv)``, program name)."""


def _run(tool: str, argv: Sequence[str] | None) -> int:
    module, prog = TOOLS[tool]
    try:
        main_of_tool = importlib.import_module(module).main
        return int(main_of_tool(None if argv is None else list(argv)))
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # The reader of stdout closed it (e.g. `| head`). The tools print only after their files
        # are complete, so nothing is lost; point stdout at /dev/null so that the interpreter's
        # final flush does not raise a second time, and exit quietly as a shell tool would.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_BROKEN_PIPE


def judge() -> int:
    """``flycam-judge``."""
    return _run("judge", None)


def director() -> int:
    """``flycam-director``."""
    return _run("director", None)


def sim() -> int:
    """``flycam-sim``."""
    return _run("sim", None)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m flycam_tools.entry TOOL [args...]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in TOOLS:
        print(f"flycam_tools.entry: error: the first argument must be one of {', '.join(TOOLS)}", file=sys.stderr)
        return 2
    sys.argv = [TOOLS[args[0]][1], *args[1:]]
    return _run(args[0], args[1:])


if __name__ == "__main__":
    sys.exit(main())
