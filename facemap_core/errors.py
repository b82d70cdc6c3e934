"""One exception type for every user-facing failure.

The CLI prints ``FaceMapError`` as a single line (``facemap: error: <path>: <what>``)
and exits non-zero; other exceptions are bugs and show a traceback only with
``--debug``.
"""

from __future__ import annotations

from pathlib import Path


class FaceMapError(Exception):
    """A problem with the user's input, named by file where there is one."""

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.line = line
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = ""
        if self.path is not None:
            where = self.path
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        return where + self.message
