"""One exception type for every bad input a user can hand us (files, fields, keys).

Its message is one line, ``PATH: what is wrong``, so the CLI can print ``error: <message>``
and exit 2 without a traceback.
"""

from __future__ import annotations

from pathlib import Path


class WallsimError(Exception):
    """A user-facing error about one input (a file, a field, a key)."""

    def __init__(self, source: str | Path, message: str):
        self.source = str(source)
        self.message = " ".join(str(message).split())  # always one line
        super().__init__(f"{self.source}: {self.message}")
