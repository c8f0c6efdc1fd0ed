"""A stop signal that comes while a node process is still importing.

Until :meth:`signals.StopSignals.install` takes SIGINT and SIGTERM, Python's default
handler raises KeyboardInterrupt at whatever line runs, and at some lines the
interpreter swallows it: raised in a callback (seen on fresh-clone CI: "Exception
ignored in: <function _get_module_lock.<locals>.cb>", during an import), it is
printed and dropped, and the node went on to wait for peers that had already been
stopped, until the test killed it. So a node module, run as a process, calls
:func:`hold` before its first heavy import: from then on a signal is only written
down, and ``install`` turns what was written down into a stop request (the node
leaves at its first wait, with exit 0). Only the standard library is imported here,
so that holding starts a few milliseconds into the process.
"""

from __future__ import annotations

import os
import signal

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
FORCE_AFTER = 3
"""The stop signal that ends the process at once, for a process stuck where it never
stops on its own (exit status 128 + the signal's number, as a shell reports it);
``StopSignals`` counts the held ones with its own."""
_held: list[int] = []


def _write_down(signum: int, _frame: object) -> None:
    _held.append(signum)
    if len(_held) >= FORCE_AFTER:  # stuck in an import: leave, as StopSignals would
        os._exit(128 + signum)


def hold() -> None:
    """Write SIGINT and SIGTERM down instead of raising (call from the main thread)."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, _write_down)


def held() -> list[int]:
    """The stop signals written down so far, in order."""
    return list(_held)
