"""The lock-step loop's wait set: the node waits on an rcl wait set holding exactly the
subscriptions it needs, plus the stop guard (``signals.py``), and takes messages straight
from the subscriptions (the path ``rclpy.wait_for_message`` uses; that private API is in
``rclpy_private.py``). Services (parameters, resets) are answered by calling their callbacks
directly (:func:`serve_one`), between samples."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.node import Node
from rclpy.service import Service
from rclpy.subscription import Subscription

from .rclpy_private import (
    WaitSet,
    entity_id,
    take_request,
)
from .signals import STOP

# The lock-step loops look at pending service requests every this many samples.
SERVICE_POLL_SAMPLES = 50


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
