"""What the three nodes share: QoS, the sim-time clock, the direct wait-and-take
loop and the shared `main` (topic names and layouts are in ``topics.py``).

The lock-step loop runs at up to 10 kHz of simulated time, so the nodes do
not use an executor per sample: each waits on an rcl wait set holding
exactly the subscriptions it needs, plus a stop guard condition (SIGINT/SIGTERM,
see :class:`StopSignals`), and takes messages straight from the subscriptions (the path
``rclpy.wait_for_message`` uses; that private API is in ``rclpy_private.py``). Services
(parameters, resets) are answered by calling their callbacks directly (:func:`serve_one`),
between samples.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, Protocol, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.service import Service
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.utilities import remove_ros_args, try_shutdown
from std_msgs.msg import UInt8MultiArray

from ..errors import ConfigError, LogError, PrecisionStageError
from ..io.batch import Batcher
from ..io.topics import DATA_DEPTH, PARAMETERS_TOPIC
from ..params.config import read_params_document
from ..params.values import disagreements
from . import early_stop, shm
from .rclpy_private import (
    RCLError,
    WaitSet,
    detach_time_source,
    entity_id,
    raw_publish,
    take_request,
)

# Reliable, keep-last with a deep history. Measured here, keep-all costs
# ~490 µs per round trip against ~110-190 µs for keep-last, so keep-all would
# cap the loop far below real time. The lock-step topics never have more than
# one sample in flight; only the logger could fall behind, and it would have
# to lag by DATA_DEPTH samples to lose one. It counts what it gets.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=DATA_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# The end-of-run marker is latched, so a late or busy reader still sees it.
DONE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# Flow control: only the latest value matters; latched, so a late reader has it.
LATEST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# On a stop, how long a node waits for its readers to acknowledge everything it has sent
# (the stage's and the controller's), and how long the logger stays to record it. A
# message the reader's shared-memory port had no room for (a logger behind, under
# load) is sent again only after the reader asks for it, and it asks when the next
# periodic heartbeat comes: Fast DDS's default period is 3 s (WriterTimes). 1 s lost
# 311 encoder samples and then 509 states of a run stopped by SIGTERM (make test
# WORKERS=2, and the stop test beside two CPU hogs, 2026-12-21). A wait ends at once
# when every reader has it all, so a stop is slow only when something is in repair.
STOP_FLUSH_S = 5.0
STOP_COLLECT_S = STOP_FLUSH_S + 2.0
"""How long, at most, a stopped logger stays while the stage's and the controller's
writers are on the graph (they leave as soon as it has acknowledged all they sent)."""

# The lock-step loops look at pending service requests every this many samples.
SERVICE_POLL_SAMPLES = 50


MEASUREMENT_BATCH_SAMPLES = 100
"""The timing topics' batch: 1 message per 100 samples (10 per second at 10 kHz)."""


class Telemetry:
    """A node's logger-only topics: published per sample, or batched (io/batch.py).

    ``send[topic]`` takes the place of that topic's ``publish`` in the loop, so the
    loop is the same either way. With ``batch_samples`` = 1 it is the publisher's
    own; otherwise the message joins the batch that goes out on ``batch_topic``.
    The ``measurements`` (the timing topics) go batched either way, at least
    MEASUREMENT_BATCH_SAMPLES at a time: two more messages per sample on these 2
    cores cost the loop a quarter of its speed (RTF 0.24-0.31 against 0.33-0.44,
    measured interleaved), and they are the logger's only.
    """

    def __init__(
        self,
        node: Node,
        topics: Mapping[str, Any],
        *,
        batch_samples: int,
        batch_topic: str,
        measurements: tuple[str, ...] = (),
    ):
        self.batch_samples = batch_samples
        self.batchers: list[Batcher] = []
        self.send: dict[str, Callable[[bytes], None]]
        self.publishers: list[Any] = []
        """Every publisher (acknowledgements are waited for on all of them)."""
        self.data_publishers: list[Any] = []
        """Those of ``topics``, whose readers the node waits for at start (the
        measurements' batches alone are for whoever records them)."""
        batch_pub = None
        if batch_samples > 1 or measurements:
            batch_pub = node.create_publisher(UInt8MultiArray, batch_topic, DATA_QOS)
            self.publishers.append(batch_pub)
        if batch_samples == 1:
            per_sample = [
                node.create_publisher(msg_type, topic, DATA_QOS)
                for topic, msg_type in topics.items()
            ]
            self.publishers += per_sample
            self.data_publishers = per_sample
            self.send = {
                topic: raw_publish(pub) for topic, pub in zip(topics, per_sample, strict=True)
            }
        else:
            assert batch_pub is not None
            self.data_publishers = [batch_pub]
            batcher = Batcher(batch_samples, tuple(topics), raw_publish(batch_pub))
            self.batchers.append(batcher)
            self.send = {topic: batcher.sender(topic) for topic in topics}
        if measurements:
            assert batch_pub is not None
            measured = Batcher(
                max(batch_samples, MEASUREMENT_BATCH_SAMPLES), measurements, raw_publish(batch_pub)
            )
            self.batchers.append(measured)
            self.send.update({topic: measured.sender(topic) for topic in measurements})

    def readers(self) -> int:
        """The fewest subscribers any of our data topics has."""
        return min(pub.get_subscription_count() for pub in self.data_publishers)

    def all_readers(self) -> int:
        """Subscribers on any of our topics, the measurements' included."""
        return sum(pub.get_subscription_count() for pub in self.publishers)

    def flush(self, *, acked_within_s: float = 0.0, also: Sequence[Any] = ()) -> None:
        """Publish what the batches hold. On a stop, with ``acked_within_s``, wait that
        long for the readers to have it, on these publishers and ``also`` (the node's
        lock-step ones): the node leaves next, and a writer destroyed with a message
        not yet acknowledged loses it."""
        for batcher in self.batchers:
            batcher.flush()
        # Every publisher, whether a batch went out now or not: the per-sample ones
        # may hold the message of the sample the stop came in (a fresh-clone CI run
        # lost the stage's last state so: encoder 5001, state 4999).
        if acked_within_s > 0:
            wait_all_acked([*self.publishers, *also], acked_within_s)

    def slack_samples(self) -> int:
        """Samples that may be sent yet unpublished here: a batch not yet full."""
        return self.batch_samples - 1


def wait_all_acked(publishers: Sequence[Any], within_s: float) -> bool:
    """Wait until every reader has acknowledged everything these publishers sent, for at
    most ``within_s`` in all (not each); whether they all had it in time."""
    deadline = time.monotonic() + within_s
    acked = True
    for pub in publishers:
        left_ns = max(0, int((deadline - time.monotonic()) * 1e9))
        acked = bool(pub.wait_for_all_acked(Duration(nanoseconds=left_ns))) and acked
    return acked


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
        for signum in self.SIGNALS:
            # The Python-level handler has nothing to do: the pipe carries the signal.
            signal.signal(signum, _ignore_signal)
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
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


class SampleWaitSet:
    """A wait set over fixed subscriptions, the signal guard and the node's services.

    Every entity in a wait set costs time on every wait, and the node's seven
    parameter services would be most of them. So the per-sample waits leave
    the services out (``with_services=False``) and the loop calls
    :meth:`poll_services` every few samples instead; idle waits include them.
    """

    def __init__(self, node: Node, subscriptions: Sequence[Subscription]):
        self._node = node
        self._subscriptions = list(subscriptions)
        self._signal_guard = STOP.guard(node.context)
        self._services: list[Service] = []
        self._data_only: WaitSet
        self._with_services: WaitSet
        self._services_only: WaitSet
        self.refresh_services()
        self.interrupted = False

    def refresh_services(self) -> None:
        """Pick up services created after this wait set."""
        context, guard = self._node.context, self._signal_guard
        self._services = list(self._node.services)
        self._data_only = WaitSet(context, self._subscriptions, (), guard)
        self._with_services = WaitSet(context, self._subscriptions, self._services, guard)
        self._services_only = WaitSet(context, (), self._services, guard)

    def wait(self, timeout_ns: int, *, with_services: bool = True) -> list[int]:
        """Wait; return the ids (``rclpy_private.entity_id``) of the subscriptions
        that are ready.

        Pending service requests (parameter changes, resets) are served here,
        that is between samples, never in the middle of one.
        """
        ws = self._with_services if with_services and self._services else self._data_only
        ready = ws.wait(timeout_ns)
        # A stop is a wake-up with the flag set; a context shut down from outside
        # (not by a signal: see StopSignals) is looked for only when nothing came,
        # since Context.ok() takes its lock on every call (~1.5 µs a sample).
        if self._check_interrupted(look_at_context=not ready):
            return []
        if ws is self._with_services:
            self._serve_ready(ws)
        return ready

    def poll_services(self) -> None:
        """Serve every request already waiting; do not block."""
        if not self._services:
            return
        self._services_only.wait(0)
        if not self._check_interrupted():
            self._serve_ready(self._services_only)

    def stop_requested(self) -> bool:
        """Whether a stop signal came, looked at without waiting: a loop that finds
        its data without blocking (the stage looking for commands) must notice one too."""
        if STOP.requested.is_set():
            self.interrupted = True
        return self.interrupted

    def _check_interrupted(self, *, look_at_context: bool = True) -> bool:
        # The guard only wakes the wait: StopSignals sets `requested` before it
        # triggers any guard, so that flag alone says whether we were stopped.
        if STOP.requested.is_set() or (look_at_context and not self._node.context.ok()):
            self.interrupted = True
        return self.interrupted

    def _serve_ready(self, ws: WaitSet) -> None:
        ready = ws.ready_services()
        if ready:
            for srv in self._services:
                if entity_id(srv) in ready:
                    serve_one(srv)

    def destroy(self) -> None:
        STOP.release(self._signal_guard)


class PeerWatch:
    """Whether a peer has been absent for longer than ``timeout_s``.

    Fed with the peer's presence whenever the node looks: its data flowing, or
    its endpoints in the graph. Data is the quicker sign: a SIGKILLed process
    stays in the graph until its DDS lease runs out (measured here: 20 s after
    SIGKILL the stage's publisher was still listed). A peer that was never seen is
    not lost; it has not come yet.
    """

    def __init__(self, timeout_s: float, *, seen: bool = False):
        self.timeout_s = timeout_s
        self.seen = seen
        self.gone_since: float | None = None

    def lost(self, present: bool) -> bool:
        if present:
            self.seen = True
            self.gone_since = None
            return False
        if not self.seen:
            return False
        now = time.monotonic()
        if self.gone_since is None:
            self.gone_since = now
        return now - self.gone_since > self.timeout_s


# Endpoints of one participant are discovered one by one, so a node that sees a
# peer's data topic may see its other endpoints a little later: how long to look.
DISCOVERY_GRACE_S = 2.0


def check_shared_parameters(
    node: Node,
    waiter: SampleWaitSet,
    *,
    own: str,
    own_values: Mapping[str, object],
    peer: str,
    peer_topic: str,
    timeout_s: float,
) -> bool:
    """Refuse to run with a peer that disagrees on a shared fact (the sample rate,
    the ripple pitch, the friction velocity scale: ``params.SHARED_PARAMETERS``).

    ``peer`` (``stage`` or ``controller``) is whoever publishes on ``peer_topic``;
    its values come from its start snapshot (latched). A peer that publishes no
    snapshot (a hand-made test node) is not checked. ConfigError names both values.
    True when a publisher on ``peer_topic`` was seen meanwhile (it may have left).
    """
    from .parameters import PeerSnapshots, publishers_of

    snapshots = PeerSnapshots(node)
    try:
        started = time.monotonic()
        seen: set[str] = set()
        while True:
            snapshots.take_all()
            peers = set(publishers_of(node, peer_topic))
            seen |= peers
            if not peers:
                # Nobody (any more): check what the peers that came and went sent.
                peers = {name for name in seen if name.lstrip("/") in snapshots.by_node}
                break
            snapshotting = peers & set(publishers_of(node, PARAMETERS_TOPIC))
            missing = [name for name in snapshotting if name.lstrip("/") not in snapshots.by_node]
            waited = time.monotonic() - started
            # A peer's snapshot publisher may be discovered a little after its data
            # topic; past DISCOVERY_GRACE_S a peer without one publishes none.
            if not missing and (snapshotting == peers or waited > DISCOVERY_GRACE_S):
                peers = snapshotting
                break
            if waited > timeout_s or waiter.interrupted:
                return bool(seen)
            waiter.wait(5_000_000)
        for name in sorted(peers):
            values = snapshots.by_node[name.lstrip("/")]
            pair = (own_values, values) if own == "stage" else (values, own_values)
            differ = disagreements(*pair)
            if differ:
                raise ConfigError(
                    f"{own}: the {peer} {name} disagrees on a shared parameter: "
                    + "; ".join(differ)
                )
        return bool(seen)
    finally:
        snapshots.destroy(node)


def refuse_other_publishers(
    node: Node, waiter: SampleWaitSet, *, own: str, topic: str, timeout_s: float
) -> None:
    """Refuse to run when another node publishes on our ``topic`` (a second stage or
    controller of another run or node set in this domain and namespace). Waits up
    to ``timeout_s`` first: a SIGKILLed node stays listed until its lease ends."""
    from .parameters import publishers_of

    started = time.monotonic()
    deadline = started + timeout_s
    # Look for a while before taking a single publisher for the only one.
    while time.monotonic() - started < DISCOVERY_GRACE_S and not waiter.interrupted:
        if len(publishers_of(node, topic)) > 1:
            break
        waiter.wait(20_000_000)
    while len(others := publishers_of(node, topic)) > 1:
        if time.monotonic() > deadline or waiter.interrupted:
            raise ConfigError(
                f"{own}: {topic} has {len(others)} publishers "
                f"({', '.join(others)}): another {own} shares this topic; "
                "run each node set in a namespace (-r __ns:=/axis1) or a "
                "ROS_DOMAIN_ID of its own"
            )
        waiter.wait(50_000_000)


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


def wait_until(predicate: Callable[[], bool], timeout_s: float, waiter: SampleWaitSet) -> bool:
    """Poll ``predicate`` (graph state) while serving services; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline or waiter.interrupted:
            return False
        waiter.wait(5_000_000)
    return True


def serve_one(srv: Service) -> None:
    """Take one request and answer it, as an executor would, but now.

    An executor is not used because it would also take the node's data
    subscriptions, whose messages belong to the lock-step loop.
    """
    taken = take_request(srv)
    if taken is None:
        return
    request, header = taken
    srv_type: Any = srv.srv_type
    response = srv.callback(request, srv_type.Response())
    srv.send_response(response, header)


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
    # fresh-clone CI: a controller spun for 5 minutes in destroy_node holding it, and
    # the timer never ran. faulthandler's watchdog is a C thread that needs no GIL:
    # past a further 10 s it prints every thread's stack and leaves with exit code 1
    # (the shared-memory files are then left to whoever started the node: the
    # pipeline and the tests remove those no process maps).
    # To the process's own stderr (file descriptor 2): `param` and `call` may run in a
    # process that captures sys.stderr (the tests), which has no descriptor then.
    faulthandler.dump_traceback_later(SHUTDOWN_GRACE_S + 10.0, exit=True, file=2)
    try:
        if node is not None:
            node.destroy_node()
        try_shutdown(context=context)
    finally:
        watchdog.cancel()
        faulthandler.cancel_dump_traceback_later()
    # What Fast DDS left that nobody can use (see shm.orphaned_port_mutexes).
    with contextlib.suppress(OSError):
        shm.remove_orphaned_port_mutexes()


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
