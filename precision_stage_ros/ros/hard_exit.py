"""A way out of a process whose main thread is stuck holding the GIL: POSIX timers that
call C functions from threads of their own (``timer_create`` with ``SIGEV_THREAD``), so
no Python runs when they fire.

Seen on fresh-clone CI (Jazzy and Kilted): a node's ``destroy_node`` spun for minutes in
Fast DDS's participant deletion, holding the GIL, while a peer left at the same moment.
A Python timer never runs then, and faulthandler's watchdog, the only other thread that
needs no GIL, can only end the process with exit code 1. Here each file the node alone
holds is removed by a timer that calls ``unlink(path)``, and a last timer calls
``_exit(code)`` with the code the run earned, so whoever started the node sees its true
result and no file is left behind.

The timer's function gets one ``union sigval`` argument, by value; on x86-64 and
aarch64 Linux that is the first integer register, so ``unlink`` reads it as its path
pointer and ``_exit`` as its int status (its low 32 bits). Where any of this is missing
(another platform, no such symbol), :meth:`HardExit.arm` returns False and the caller
keeps its other watchdogs.
"""

from __future__ import annotations

import ctypes
import os
import platform
from collections.abc import Iterable

_SIGEV_THREAD = 2
_CLOCK_MONOTONIC = 1


class _Sigval(ctypes.Union):
    _fields_ = (("sival_int", ctypes.c_int), ("sival_ptr", ctypes.c_void_p))


class _Sigevent(ctypes.Structure):
    """Linux's struct sigevent (64 bytes): the thread notification's fields."""

    _fields_ = (
        ("sigev_value", _Sigval),
        ("sigev_signo", ctypes.c_int),
        ("sigev_notify", ctypes.c_int),
        ("sigev_notify_function", ctypes.c_void_p),
        ("sigev_notify_attributes", ctypes.c_void_p),
        ("_pad", ctypes.c_int * 8),
    )


class _Timespec(ctypes.Structure):
    _fields_ = (("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long))


class _Itimerspec(ctypes.Structure):
    _fields_ = (("it_interval", _Timespec), ("it_value", _Timespec))


class HardExit:
    """Timers armed for one shutdown: :meth:`arm`, then :meth:`cancel` if it ended."""

    def __init__(self) -> None:
        self._timers: list[ctypes.c_void_p] = []
        self._keep: list[object] = []  # the paths' buffers, alive while a timer may fire
        self._libc: ctypes.CDLL | None = None

    def arm(
        self, *, unlink_at_s: float, unlink: Iterable[str], exit_at_s: float, code: int
    ) -> bool:
        """From now, remove each of ``unlink`` (absolute paths) at ``unlink_at_s`` and end
        the process with ``code`` at ``exit_at_s``. False (nothing armed) where the
        platform offers no such timers."""
        if platform.system() != "Linux" or platform.machine() not in ("x86_64", "aarch64"):
            return False
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            self._libc = libc
            unlink_fn = ctypes.cast(libc.unlink, ctypes.c_void_p).value
            exit_fn = ctypes.cast(libc._exit, ctypes.c_void_p).value
            for path in unlink:
                buffer = ctypes.create_string_buffer(os.fsencode(path))
                self._keep.append(buffer)
                self._timer(unlink_fn, _Sigval(sival_ptr=ctypes.addressof(buffer)), unlink_at_s)
            self._timer(exit_fn, _Sigval(sival_int=code), exit_at_s)
        except (AttributeError, OSError):
            self.cancel()
            return False
        return True

    def _timer(self, function: int | None, value: _Sigval, at_s: float) -> None:
        assert self._libc is not None
        event = _Sigevent()
        event.sigev_notify = _SIGEV_THREAD
        event.sigev_value = value
        event.sigev_notify_function = function
        timer = ctypes.c_void_p()
        if self._libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)):
            raise OSError(ctypes.get_errno(), "timer_create")
        self._timers.append(timer)
        whole = int(at_s)
        when = _Itimerspec(it_value=_Timespec(whole, int((at_s - whole) * 1e9)))
        if self._libc.timer_settime(timer, 0, ctypes.byref(when), None):
            raise OSError(ctypes.get_errno(), "timer_settime")

    def cancel(self) -> None:
        """Disarm every timer (the shutdown ended in time)."""
        if self._libc is not None:
            for timer in self._timers:
                self._libc.timer_delete(timer)
        self._timers.clear()
        self._keep.clear()
