"""Output directories of the flycam tools: never overwritten by surprise, never left half-written.

- :func:`check_output_dir`: ``--out DIR`` must be new or empty, unless the user passed
  ``--overwrite`` (one-line :class:`~flycam_tools.errors.FlycamError` otherwise).
- :func:`staged_output`: a tool writes its results into a staging directory beside DIR; only when
  everything is written are the files moved into DIR (with Ctrl-C held back for those few
  renames). On any error or Ctrl-C the staging directory is removed: DIR is either untouched or
  holds the complete new results. Overwriting replaces the tool's own earlier results in DIR
  (the names it owns, e.g. ``*.png``) so that old and new files never mix; other files are kept.

Pure Python.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

from flycam_tools.errors import FlycamError

__all__ = [
    "OVERWRITE_OPTION",
    "beside_bag",
    "check_output_dir",
    "staged_output",
]

OVERWRITE_OPTION = "--overwrite"
STAGING_PREFIX = ".partial-"


def beside_bag(bag: str | os.PathLike[str], suffix: str) -> Path:
    """The default output folder of a tool: ``<BAG><suffix>`` beside the bag (for a bare ``run.mcap``
    file: ``run<suffix>``; for "." or "/", named after the real directory)."""
    path = Path(bag)
    if not path.name:
        path = path.resolve()
    name = path.stem if path.is_file() else path.name
    return path.parent / f"{name}{suffix}"


def check_output_dir(path: str | os.PathLike[str], *, overwrite: bool, typed: bool = True) -> None:
    """Raise FlycamError when ``path`` is a file, or a non-empty directory and ``overwrite`` is false.

    ``typed``: the user gave ``path`` with ``--out`` (the message names the option), else it is the
    tool's default output directory.
    """
    out = Path(path)
    where = f"--out {out}" if typed else f"{out} (the default output directory)"
    if out.exists() and not out.is_dir():
        raise FlycamError(f"{where}: exists and is not a directory")
    if out.is_dir() and not overwrite and any(out.iterdir()):
        raise FlycamError(
            f"{where}: directory is not empty; choose another --out DIR, "
            f"or pass {OVERWRITE_OPTION} to replace the results in it"
        )


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _commit(staging: Path, out: Path, owned: Iterable[str]) -> None:
    """Move the staged files into ``out`` (created if needed), replacing the tool's own earlier results."""
    if not out.exists():
        os.rename(staging, out)
        return
    if not any(out.iterdir()):
        os.rename(staging, out)  # rename(2) replaces an empty directory
        return
    for pattern in owned:
        for old in out.glob(pattern):
            _remove(old)
    for entry in staging.iterdir():
        _remove(out / entry.name)
        os.replace(entry, out / entry.name)
    staging.rmdir()


@contextmanager
def staged_output(path: str | os.PathLike[str], *, owned: Iterable[str] = ()) -> Iterator[Path]:
    """Yield a fresh staging directory; on a normal exit move its contents into ``path``.

    ``owned``: glob patterns of the files this tool writes into ``path`` (removed from it before the
    new ones move in, so that a rerun that writes fewer files leaves no stale ones). On an
    exception, KeyboardInterrupt included, the staging directory is deleted and ``path`` is left
    as it was. SIGINT and SIGTERM that arrive during the final renames are held back until the
    results are complete, then the run just ends normally (the results are there).
    """
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}{STAGING_PREFIX}", dir=out.parent))
        umask = os.umask(0)
        os.umask(umask)
        staging.chmod(0o777 & ~umask)  # mkdtemp makes it 0700; the results get the usual permissions
    except OSError as err:
        raise FlycamError(f"{out}: cannot write the results: {err.strerror or err}") from err
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    held: list[int] = []

    def hold(signum: int, _frame: FrameType | None) -> None:
        held.append(signum)

    in_main = threading.current_thread() is threading.main_thread()  # signal handlers live there only
    previous = {sig: signal.signal(sig, hold) for sig in (signal.SIGINT, signal.SIGTERM)} if in_main else {}
    try:
        _commit(staging, out, owned)
    except OSError as err:
        shutil.rmtree(staging, ignore_errors=True)
        raise FlycamError(f"{out}: cannot write the results: {err.strerror or err}") from err
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
