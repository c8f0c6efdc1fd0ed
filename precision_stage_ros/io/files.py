"""Writing result files, with the package's error on every failure."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from ..errors import OutputError


@contextmanager
def open_output(path: Path, what: str) -> Iterator[IO[str]]:
    """``path`` opened for writing text. A failure to open, to write (a full disk:
    ``/dev/full``) or to finish the file is an OutputError naming it and why,
    never a traceback and never a file silently cut short.

    A regular file is written beside itself and renamed into place once whole, so a
    reader (another process, a sweep's Parquet reader) never sees half of it, and a
    failed write leaves the old file as it was. A device or a pipe is written as is."""
    with replaced_whole(path, what) as target:
        try:
            handle = target.open("w", newline="", encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"cannot write {what} {str(path)!r}: {exc.strerror}") from None
        try:
            with handle:
                yield handle
        except OSError as exc:
            raise OutputError(
                f"writing {what} {str(path)!r} failed: {exc.strerror or exc}"
            ) from None


@contextmanager
def replaced_whole(path: Path, what: str) -> Iterator[Path]:
    """The path to write ``path``'s new content to: a temporary name beside it, renamed
    over ``path`` when the block ends without an error (and removed when it does not);
    ``path`` itself when it is not a regular file (``/dev/full``, a pipe)."""
    if path.exists() and not path.is_file():
        yield path
        return
    temporary = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        yield temporary
        try:
            os.replace(temporary, path)
        except OSError as exc:
            raise OutputError(f"cannot write {what} {str(path)!r}: {exc.strerror}") from None
    finally:
        temporary.unlink(missing_ok=True)
