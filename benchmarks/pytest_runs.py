"""Run pytest as a child process and read what each test did from its junit XML (the load benchmarks' helper).

Used by ``loop_agent_killed.py`` (one test, many times) and ``suite_under_load.py`` (the whole suite, a few
times). Not a test and not part of the suite.
"""

from __future__ import annotations

import pathlib
import signal
import subprocess
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence

__all__ = ["junit_outcomes", "run_pytest"]


def junit_outcomes(junit: pathlib.Path) -> dict[str, str]:
    """``{test id: "passed" | "failed" | "error" | "skipped"}`` from a junit XML file (empty when it is missing).

    The id is ``classname::name`` (``test.integration.test_x::test_y[param]``), unique across the suite.
    """
    outcomes: dict[str, str] = {}
    if not junit.is_file():
        return outcomes
    try:
        root = ET.parse(junit).getroot()
    except ET.ParseError:
        return outcomes
    for case in root.iter("testcase"):
        name = f"{case.get('classname', '?')}::{case.get('name', '?')}"
        kinds = {child.tag for child in case}
        outcomes[name] = ("failed" if "failure" in kinds else "error" if "error" in kinds
                          else "skipped" if "skipped" in kinds else "passed")
    return outcomes


def run_pytest(command: Sequence[str], cwd: pathlib.Path, out: pathlib.Path,
               timeout_s: float) -> tuple[dict[str, str], float, int]:
    """Run ``command`` (a pytest command line) with ``--junitxml`` into ``out``; its output to ``out/pytest.log``.

    Returns ``(outcomes, wall time [s], exit status)``; a run over ``timeout_s`` is killed and reported with
    exit status -9 and whatever the XML holds (nothing, usually).
    """
    out.mkdir(parents=True, exist_ok=True)
    junit = out / "junit.xml"
    started = time.monotonic()
    with (out / "pytest.log").open("w") as log:
        # SIGINT back to its default in pytest and all it starts (started from a background job, it is ignored)
        proc = subprocess.Popen([*command, f"--junitxml={junit}"], cwd=cwd, stdout=log, stderr=subprocess.STDOUT,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        try:
            status = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            status = -9
    return junit_outcomes(junit), time.monotonic() - started, status
