"""SIGINT and SIGTERM as a request to stop, taken by a thread of ours (not rclpy's
handler), which wakes every wait."""

from __future__ import annotations

import os
import signal
import threading

from rclpy.context import Context
from rclpy.guard_condition import GuardCondition

from . import early_stop


class StopSignals:
    """SIGINT and SIGTERM as a request to stop, taken by a thread of ours.

    rclpy's own handler shuts the context down from its signal thread, at once,
    whatever the main thread is doing. A node creating or destroying a publisher
    at that moment crashed in native code (SIGSEGV, seen on fresh-clone CI: in
    ``Publisher.destroy`` after the logger was SIGKILLed, and while a node was
    still being made). So the nodes run without it. Python's own signal handler
    writes each signal's number to a wake-up pipe, in whichever thread the kernel
    chose (blocking the signals instead would not do: threads made at import,
    OpenBLAS's among them, keep them unblocked). A thread of ours reads the pipe,
    sets :attr:`requested` and triggers the wait sets' guard conditions; that is
    all. The main thread stops at its next wait, destroys its entities while the
    context is valid, and only then shuts the context down.

    A third signal ends the process at once, for a node stuck where it never
    waits (exit status 128 + the signal's number, as a shell reports it).
    """

    SIGNALS = frozenset(early_stop.STOP_SIGNALS)
    FORCE_AFTER = early_stop.FORCE_AFTER

    def __init__(self) -> None:
        self.requested = threading.Event()
        self._lock = threading.Lock()
        self._guards: list[GuardCondition] = []
        self._thread: threading.Thread | None = None

    def install(self) -> None:
        """Take the signals from now on (call from the main thread)."""
        if self._thread is not None:
            return
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)
        # The pipe first, then the handlers: from set_wakeup_fd on, every signal is in
        # the pipe, and each signal.signal() first hands a signal still pending to the
        # handler it replaces (early_stop's, which writes it down). The other order lost
        # a SIGINT that came between the swap and set_wakeup_fd, to a handler that does
        # nothing and a pipe not yet there (a node started and signalled 0.6 s later,
        # when it installs: fresh-clone CI, 2026-12-22). A signal in this order's
        # window is at worst counted twice (written down and piped): one request more
        # toward FORCE_AFTER, never a request lost.
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
        for signum in self.SIGNALS:
            # The Python-level handler has nothing to do: the pipe carries the signal.
            signal.signal(signum, _ignore_signal)
        self._thread = threading.Thread(
            target=self._take, args=(read_fd,), name="stop-signals", daemon=True
        )
        self._thread.start()
        # Signals that came while the process was still importing (early_stop.hold):
        # the same requests, handed to the thread through the same pipe.
        held = bytes(early_stop.held())
        if held:
            os.write(write_fd, held)

    def _take(self, read_fd: int) -> None:
        count = 0
        while True:
            for signum in os.read(read_fd, 64):
                if signum not in self.SIGNALS:
                    continue
                count += 1
                if count >= self.FORCE_AFTER:
                    os._exit(128 + signum)
                self.requested.set()
                with self._lock:
                    for guard in self._guards:
                        guard.trigger()

    def guard(self, context: Context) -> GuardCondition:
        """A guard condition triggered by the next stop signal (or at once if one came)."""
        guard = GuardCondition(None, None, context=context)
        with self._lock:
            self._guards.append(guard)
            if self.requested.is_set():
                guard.trigger()
        return guard

    def release(self, guard: GuardCondition) -> None:
        """Destroy ``guard``; never while the signal thread triggers it."""
        with self._lock:
            self._guards.remove(guard)
            guard.destroy()


def _ignore_signal(_signum: int, _frame: object) -> None:
    pass


STOP = StopSignals()
