"""Exceptions of the flycam tools (judge, bag reading and writing).

Every error a user can cause (a wrong path, a broken or foreign bag, an unwritable
output directory) is raised as a :class:`FlycamError` subclass with a one-line message
that names the file and the problem; command-line tools print that line and exit 2.
Errors from libraries underneath are chained with ``raise ... from err``.
"""

from __future__ import annotations

__all__ = ["BagError", "FlycamError", "MessageDefinitionError", "one_line"]


def one_line(text: object) -> str:
    """``str(text)`` with every run of whitespace (newlines included) collapsed to one space."""
    return " ".join(str(text).split())


class FlycamError(Exception):
    """Base class of the errors the flycam tools report to the user (one line, no traceback)."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


class BagError(FlycamError):
    """A run bag cannot be read or written: missing, not a bag, empty, truncated or of the wrong schema."""


class MessageDefinitionError(FlycamError):
    """The flycam_msgs ``.msg`` files cannot be found or parsed."""


class ReplayError(FlycamError):
    """A replay cannot go on: unknown topic or type, no subscribers in time, an agent died, ..."""
