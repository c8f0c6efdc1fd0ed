"""Opening result files, with the package's error on failure."""

from __future__ import annotations

from pathlib import Path
from typing import IO

from .errors import OutputError


def open_output(path: Path, what: str) -> IO[str]:
    """``path`` opened for writing text, or OutputError naming it and why."""
    try:
        return path.open("w", newline="", encoding="utf-8")
    except OSError as exc:
        raise OutputError(f"cannot write {what} {str(path)!r}: {exc.strerror}") from None
