"""Writing result files, with the package's error on every failure."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from ..errors import OutputError


@contextmanager
def open_output(path: Path, what: str) -> Iterator[IO[str]]:
    """``path`` opened for writing text. A failure to open, to write (a full disk:
    ``/dev/full``) or to finish the file is an OutputError naming it and why,
    never a traceback and never a file silently cut short."""
    try:
        handle = path.open("w", newline="", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"cannot write {what} {str(path)!r}: {exc.strerror}") from None
    try:
        with handle:
            yield handle
    except OSError as exc:
        raise OutputError(f"writing {what} {str(path)!r} failed: {exc.strerror or exc}") from None
