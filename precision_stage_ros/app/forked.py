"""Independent jobs on more than one core: forked children for all but the last.

``simulate --mode both`` runs two independent closed loops. On these 2-core
machines the second costs as long as the first, so it runs in a forked child
while this process runs the other: the child has everything imported and
compiled already, and sends its result back through a pipe (pickled). With one
usable CPU, without ``fork``, or with other Python threads running (a fork copies
their locks in whatever state they are), the jobs run one after the other here.
Either way each job is the same computation, so the results are the same bits.
"""

from __future__ import annotations

import os
import pickle
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from ..errors import PrecisionStageError

Item = TypeVar("Item")
Result = TypeVar("Result")


class ChildFailed(PrecisionStageError):
    """A forked job ended without sending its result."""


def usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def other_python_threads() -> int:
    return threading.active_count() - 1


def map_forked(job: Callable[[Item], Result], items: Sequence[Item]) -> list[Result]:
    """``[job(item) for item in items]``, each item but the last in a forked child of
    its own, all at once (meant for a few jobs: ``simulate``'s two modes). An
    exception a job raises is raised here."""
    if len(items) < 2 or not hasattr(os, "fork") or usable_cpus() < 2 or other_python_threads() > 0:
        return [job(item) for item in items]
    children = [_start(job, item) for item in items[:-1]]
    last = job(items[-1])
    return [*(_collect(pid, read_fd) for pid, read_fd in children), last]


def _start(job: Callable[[Item], Result], item: Item) -> tuple[int, int]:
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: run the job, send the outcome, leave without clean-up
        os.close(read_fd)
        status = 0
        try:
            try:
                outcome: tuple[bool, object] = (True, job(item))
            except BaseException as exc:  # sent to the parent, which raises it
                outcome = (False, exc)
            with os.fdopen(write_fd, "wb") as pipe:
                pickle.dump(outcome, pipe, protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException:
            status = 1
        finally:
            os._exit(status)
    os.close(write_fd)
    return pid, read_fd


def _collect(pid: int, read_fd: int) -> Any:
    with os.fdopen(read_fd, "rb") as pipe:
        data = pipe.read()
    _, status = os.waitpid(pid, 0)
    if not data:
        raise ChildFailed(
            f"a forked simulation (pid {pid}) ended without a result "
            f"(wait status {status}); run again, or with one mode at a time"
        )
    ok, value = pickle.loads(data)
    if not ok:
        assert isinstance(value, BaseException)
        raise value
    return value
