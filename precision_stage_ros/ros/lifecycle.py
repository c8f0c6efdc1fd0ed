"""A node process from start to end: ROS arguments and parameter files, the shared
`main` (:func:`run_node`), thread placement, the sim-time clock, and the shutdown whose
Fast DDS deadlock a watchdog ends."""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Protocol, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args, try_shutdown

from ..errors import ConfigError, LogError, PrecisionStageError
from ..params.config import read_params_document
from . import shm
from .hard_exit import HardExit
from .rclpy_private import (
    RCLError,
    detach_time_source,
)
from .signals import STOP


def drive_clock_from_samples(node: Node) -> None:
    """Let the lock-step loop, not a /clock subscription, advance sim time.

    The nodes run with use_sim_time, and /clock carries exactly the sample
    stamps t_k. rclpy's TimeSource would take every /clock message through a
    subscription of its own: one more delivery per sample to each process,
    which on a 2-core machine costs more than the whole control law, and it
    would only be serviced by an executor the loop does not run. So the
    subscription is dropped (the clock stays in ROS-time mode) and the loop
    calls the function :func:`sim_time_follower` makes with the stamp of each sample.
    """
    detach_time_source(node)


def place_threads(own: str, values: Mapping[str, object]) -> None:
    """Put every thread of this process (ours and Fast DDS's, made by now) on the CPUs
    of ``cpu_affinity``; threads made later inherit it. [-1] leaves them as they are."""
    cpus = set(values.get("cpu_affinity") or (-1,))  # type: ignore[call-overload]
    if cpus == {-1}:
        return
    if -1 in cpus:
        raise ConfigError(
            f"{own}: cpu_affinity: -1 (as started) cannot be combined with CPU indices "
            f"(given {sorted(cpus)})"
        )
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise ConfigError(
            f"{own}: cpu_affinity: CPU {', '.join(map(str, sorted(cpus - allowed)))} is not "
            f"available to this process (it may use {', '.join(map(str, sorted(allowed)))})"
        )
    for tid in os.listdir("/proc/self/task"):
        # A thread that ended meanwhile has nothing to place.
        with contextlib.suppress(ProcessLookupError):
            os.sched_setaffinity(int(tid), cpus)


def init_and_parse_args(argv: Sequence[str] | None, description: str) -> argparse.Namespace:
    """rclpy.init with the ROS arguments; the node's own options from the rest."""
    args = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(
        description=description, usage="%(prog)s [options] [--ros-args ...]"
    )
    parser.add_argument(
        "--allow-unknown-parameters",
        action="store_true",
        help="warn about, instead of refusing, parameters the node does not "
        "declare (by default a typo in a params file stops the node)",
    )
    # rcl reads a params file that is not UTF-8, or not a mapping, as no parameters
    # at all (the node would run on its defaults) or fails with a parser message:
    # our loader reads each first, and says which byte or line is wrong.
    for path in _params_files(args):
        read_params_document(path)
    try:
        own = remove_ros_args(args)[1:]
    except RCLError as exc:
        raise ConfigError(f"bad ROS arguments: {_rcl_reason(exc)}") from None
    options = parser.parse_args(own)
    # StopSignals, installed before any DDS thread exists, takes SIGINT and SIGTERM.
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        raise ConfigError(f"bad ROS arguments: {_rcl_reason(exc)}") from None
    return options


def _rcl_reason(exc: Exception) -> str:
    """rcl's message without its source locations (", at /project/src/...")."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text.split(", at /")[0]


def _params_files(args: Sequence[str]) -> list[str]:
    """The ``--params-file F`` arguments after ``--ros-args``."""
    out = []
    inside = False
    for i, arg in enumerate(args):
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg == "--params-file" and i + 1 < len(args):
            out.append(args[i + 1])
    return out


class NodeApp(Protocol):
    """A node wrapper as :func:`run_node` runs it."""

    node: Node

    def close(self) -> None: ...


App = TypeVar("App", bound=NodeApp)


def run_node(
    argv: Sequence[str] | None,
    description: str,
    make: Callable[[bool], App],
    body: Callable[[App], None],
) -> int:
    """The shared ``main`` of the nodes: exit codes and a clean shutdown on every path.

    0: done, or stopped by SIGINT/SIGTERM; 2: a user mistake (bad parameter, unwritable
    log), printed as one ``error:`` line; 1: the run failed (e.g. peers never appeared).
    """
    # A crash in native code (rcl, Fast DDS) names the Python line it came from
    # (that is how the SIGSEGV that StopSignals avoids was found).
    faulthandler.enable()
    # SIGUSR1 prints where every thread is, for a node that seems stuck (the tests
    # send it to a node that did not leave in time).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    # From here a signal is a request to stop, never an exception at an arbitrary line.
    STOP.install()
    try:
        options = init_and_parse_args(argv, description)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2
    app: App | None = None
    code = 1  # an exception none of the below names: a failed run
    try:
        app = make(options.allow_unknown_parameters)
        body(app)
        code = 0
    except (ConfigError, LogError) as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        code = 2
    except PrecisionStageError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        code = 1
    except RCLError as exc:
        # No signal shuts the context down under us (StopSignals), so this is the
        # middleware failing: one line that says so, not a traceback.
        print(f"error: ROS middleware: {_rcl_reason(exc)}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if app is not None:
            app.close()
        shutdown(app.node if app is not None else None, exit_code=code)
    return code


# How long destroying a node may take before the node leaves without it.
SHUTDOWN_GRACE_S = float(os.environ.get("PRECISION_STAGE_SHUTDOWN_GRACE_S", "20"))


def shutdown(node: Node | None, *, exit_code: int = 0, context: Context | None = None) -> None:
    """Destroy the node, its entities first, and then shut its context down (the
    default one unless ``context`` is given: ``play``'s own).

    Fast DDS 2.14 can deadlock here: seen on fresh-clone CI, a controller that had
    finished its run spun for minutes in ``DomainParticipant::set_listener`` (called by
    the participant's deletion) while Fast DDS's UDP thread, in the participant
    listener's ``onWriterDiscovery`` for a peer that was leaving at the same moment,
    waited on a lock the deletion held. So a watchdog gives the deletion
    SHUTDOWN_GRACE_S; past it the node says so, removes the shared-memory files only
    it holds, and leaves with the exit code its run earned.
    """
    watchdog = threading.Timer(SHUTDOWN_GRACE_S, _leave_stuck_shutdown, args=(exit_code,))
    watchdog.daemon = True
    watchdog.start()
    # The timer is Python: it runs only if the deletion lets go of the GIL. Seen on
    # fresh-clone CI (Jazzy, and Kilted's stage beside a second stage leaving): a node
    # spun for minutes in destroy_node holding it, and the timer never ran. So C timers
    # that need no GIL (hard_exit.py) do the same a moment later: remove the files only
    # this node holds (known now, while its participant is whole) and leave with the
    # code the run earned; faulthandler's C thread first prints every thread's stack.
    # Where such timers cannot be made, faulthandler ends the node 10 s later, with
    # exit code 1 (its files then left to whoever started it: the pipeline and the
    # tests remove those no process maps). To the process's own stderr (file
    # descriptor 2): `param` and `call` may run in a process that captures sys.stderr
    # (the tests), which has no descriptor then.
    # What the node printed is out before any of these ends it (they _exit: no flush).
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stream.flush()
    hard = HardExit()
    try:
        mine = sorted(str(shm.SHM / name) for name in shm.held_only_by_this_process())
    except OSError:
        mine = []
    armed = hard.arm(
        unlink_at_s=SHUTDOWN_GRACE_S + 1.0,
        unlink=mine,
        exit_at_s=SHUTDOWN_GRACE_S + 1.5,
        code=exit_code,
    )
    faulthandler.dump_traceback_later(
        SHUTDOWN_GRACE_S + (0.5 if armed else 10.0), exit=not armed, file=2
    )
    try:
        if node is not None:
            node.destroy_node()
        try_shutdown(context=context)
    finally:
        hard.cancel()
        watchdog.cancel()
        faulthandler.cancel_dump_traceback_later()
    # What Fast DDS left that nobody can use (shm.orphaned_port_mutexes, orphaned_ports).
    with contextlib.suppress(OSError):
        shm.remove_orphaned_port_files()


@contextlib.contextmanager
def leaving_after(node: Node, context: Context) -> Iterator[None]:
    """Run the block, then leave the graph through ``shutdown``: the command line's own
    participants (``play``, ``play --drive``, ``param``, ``call``) print their result
    inside the block, so it is out before a deletion that may hang. Past the grace the
    process ends with 0 when the block finished, 2 (``main``'s code for our errors)
    when it raised."""
    failed = True
    try:
        yield
        failed = False
    finally:
        shutdown(node, exit_code=2 if failed else 0, context=context)


def _leave_stuck_shutdown(exit_code: int) -> None:
    removed = 0
    for name in shm.held_only_by_this_process():
        with contextlib.suppress(OSError):
            (shm.SHM / name).unlink()
            removed += 1
    print(
        f"warning: the middleware did not finish destroying this node within "
        f"{SHUTDOWN_GRACE_S:g} s (a Fast DDS deadlock when a peer leaves at the same "
        f"moment); leaving without it, {removed} shared-memory file(s) of ours removed",
        file=sys.stderr,
        flush=True,
    )
    os._exit(exit_code)
