"""One progress line for every command (ROS-free): `benchmark`'s runs, `sweep`'s scenarios
and `play`'s position all report through it.

On a terminal the line is redrawn in place and ended with a newline when the work is
done. Off a terminal (a CI log, a pipe) nothing can be redrawn, so what is written is a
choice of the command: a line at each quarter of the way (`benchmark`: a CI log stays
short), a line per update (`sweep --progress`), or nothing (`sweep` by default; its
summary follows).
"""

from __future__ import annotations

import sys
from typing import Literal, TextIO

OffTerminal = Literal["quarters", "every", "none"]


def bar(fraction: float, width: int = 30) -> str:
    """``[#####     ]``: the share done, in ``width`` characters."""
    filled = int(width * min(max(fraction, 0.0), 1.0))
    return "[" + ("#" * filled).ljust(width) + "]"


class ProgressLine:
    def __init__(self, stream: TextIO | None = None, *, off_terminal: OffTerminal = "quarters"):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False
        self.off_terminal = off_terminal
        self._quarter = -1
        self._open = False  # a line drawn in place, not yet ended

    def show(self, text: str, fraction: float, *, plain: str | None = None) -> None:
        """Report ``fraction`` (0..1) of the work done, as ``text`` (``plain`` off a
        terminal, where a bar would only repeat itself)."""
        done = fraction >= 1.0
        if self.tty:
            print("\r" + text, end="\n" if done else "", file=self.stream, flush=True)
            self._open = not done
            return
        if self.off_terminal == "every" or (
            self.off_terminal == "quarters" and int(fraction * 4) > self._quarter
        ):
            self._quarter = int(fraction * 4)
            print(text if plain is None else plain, file=self.stream, flush=True)

    def end(self) -> None:
        """End a line left open on a terminal (work stopped short of 100 %)."""
        if self._open:
            print(file=self.stream, flush=True)
            self._open = False
