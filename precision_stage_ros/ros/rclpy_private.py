"""Every use of rclpy's private API, in this one module, checked when it is imported.

The lock-step loop runs at up to 10 kHz of simulated time, and rclpy's public API
costs too much per sample for it (an executor per message, ``Time`` objects per clock
step, type checks per publish). So the nodes use rclpy's own lower layer, as
``rclpy.wait_for_message`` does:

- the C extension's ``WaitSet``, filled with the entities' handles, and the handles'
  ``take_message``, ``service_take_request`` and ``publish_raw``;
- the clock handle's ``set_ros_time_override`` with an ``rcl_time_point_t``;
- the node's ``TimeSource`` (to drop its /clock subscription);
- the node's parameter overrides (to check the names and values a params file gives
  before declaring them).

Those names change between distros, so each is looked up here, once, at import:
:data:`MISSING` lists what this rclpy lacks. Where a public equivalent exists the
module falls back to it (slower, same behaviour); where none does (the wait set,
taking a message, taking a request), importing this module fails with an ImportError
that names what is missing. Nothing here writes rclpy's private state.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

from rclpy.clock import ROSClock
from rclpy.clock_type import ClockType
from rclpy.context import Context
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.time import Time

_impl: Any = importlib.import_module("rclpy.impl.implementation_singleton").rclpy_implementation


def _lacks(owner: Any, *names: str) -> list[str]:
    return [name for name in names if not hasattr(owner, name)]


# What the loops cannot do without: no public rclpy API takes a message or a request
# without an executor, or waits on a chosen set of entities.
_REQUIRED = (
    _lacks(_impl, "WaitSet", "RCLError")
    + [f"Subscription.{n}" for n in _lacks(_impl.Subscription, "take_message")]
    + [f"Service.{n}" for n in _lacks(_impl.Service, "service_take_request")]
    + [f"WaitSet.{n}" for n in _lacks(getattr(_impl, "WaitSet", object), "add_subscription")]
    + [f"{cls.__name__}.handle" for cls in (Subscription, Service) if not hasattr(cls, "handle")]
)
if _REQUIRED:
    raise ImportError(
        "this rclpy lacks what the lock-step nodes need: " + ", ".join(sorted(_REQUIRED))
    )

MISSING: tuple[str, ...] = tuple(
    sorted(
        [f"Publisher.{n}" for n in _lacks(_impl.Publisher, "publish_raw")]
        + [f"Clock.{n}" for n in _lacks(_impl.Clock, "set_ros_time_override")]
        + _lacks(_impl, "rcl_time_point_t")
    )
)
"""The private names this rclpy lacks, each replaced by its public equivalent."""

RCLError: type[Exception] = _impl.RCLError
"""rcl's error type (a RuntimeError)."""

_FAST_PUBLISH = "Publisher.publish_raw" not in MISSING
_FAST_CLOCK = not {"Clock.set_ros_time_override", "rcl_time_point_t"} & set(MISSING)


def raw_publish(publisher: Publisher) -> Callable[[bytes], None]:
    """``publisher.publish`` for a serialized message, as the loops call it every
    sample: the handle's own ``publish_raw``, without rclpy's per-call type checks and
    use-guard (measured: 2.1 µs a call against 4.2 µs; the nodes publish three messages
    a sample). The guard keeps another thread from destroying the publisher during
    the call; these publishers are used and destroyed by the main thread only."""
    if _FAST_PUBLISH:
        return publisher.handle.publish_raw  # type: ignore[no-any-return]
    return publisher.publish


def taker(sub: Subscription) -> Callable[[], Any | None]:
    """``take(sub)`` as the loops call it, per message: the handle's ``take_message``
    bound once, without rclpy's use-guard (measured: 1.1 µs a take against 3.0 µs; the
    logger takes eight messages a sample). As for :func:`raw_publish`, the guard keeps
    another thread from destroying the subscription mid-call, and these are used and
    destroyed by the main thread only."""
    take_message, msg_type, raw = sub.handle.take_message, sub.msg_type, sub.raw

    def take_one() -> Any | None:
        taken = take_message(msg_type, raw)
        return None if taken is None else taken[0]

    return take_one


def take(sub: Subscription) -> Any | None:
    """One message (or raw bytes), or None when the queue is empty."""
    with sub.handle:
        taken = sub.handle.take_message(sub.msg_type, sub.raw)
    return None if taken is None else taken[0]


def take_request(srv: Service) -> tuple[Any, Any] | None:
    """One pending request of ``srv`` with its header, or None."""
    srv_type: Any = srv.srv_type
    with srv.handle:
        taken = srv.handle.service_take_request(srv_type.Request)
    if taken is None or taken[1] is None:
        return None
    return taken[0], taken[1]


def entity_id(entity: Subscription | Service) -> int:
    """The number a wait set reports for ``entity`` when it is ready."""
    return int(entity.handle.pointer)


class WaitSet:
    """rcl's wait set over fixed subscriptions and services and one guard condition.

    Every entity costs time on every wait, so a node makes one per set of entities
    it waits on; the handles are looked up once, here.
    """

    def __init__(
        self,
        context: Context,
        subscriptions: Sequence[Subscription],
        services: Sequence[Service],
        guard: GuardCondition,
    ):
        self._ws = _impl.WaitSet(len(subscriptions), 1, 0, 0, len(services), 0, context.handle)
        self._subscriptions = [sub.handle for sub in subscriptions]
        self._services = [srv.handle for srv in services]
        self._guard = guard.handle

    def wait(self, timeout_ns: int) -> list[int]:
        """Wait up to ``timeout_ns`` (0: do not block); the ids (:func:`entity_id`) of
        the subscriptions that are ready."""
        ws = self._ws
        ws.clear_entities()
        for handle in self._subscriptions:
            ws.add_subscription(handle)
        for handle in self._services:
            ws.add_service(handle)
        ws.add_guard_condition(self._guard)
        ws.wait(timeout_ns)
        return ws.get_ready_entities("subscription")  # type: ignore[no-any-return]

    def ready_services(self) -> list[int]:
        """The ids of the services the last wait found ready."""
        return self._ws.get_ready_entities("service")  # type: ignore[no-any-return]


def detach_time_source(node: Node) -> None:
    """Drop the node's /clock subscription (see ``lifecycle.drive_clock_from_samples``).
    Without a ``_time_source`` the subscription stays; it is never taken from, so
    the clock still follows only :func:`sim_time_follower`."""
    time_source = getattr(node, "_time_source", None)
    if time_source is not None:
        time_source.detach_node()


def sim_time_follower(node: Node) -> Callable[[int], None]:
    """``follow(t_ns)``: set the node's ROS clock to ``t_ns``. It sets the override on
    the clock's handle directly, as ``ROSClock.set_ros_time_override(Time(...))`` does,
    without building an rclpy ``Time`` each sample (measured: 2.7 µs a call that way)."""
    clock = node.get_clock()
    if not _FAST_CLOCK:
        assert isinstance(clock, ROSClock)
        set_time = clock.set_ros_time_override

        def follow_public(t_ns: int) -> None:
            set_time(Time(nanoseconds=t_ns))

        return follow_public
    set_override = clock.handle.set_ros_time_override
    time_point = _impl.rcl_time_point_t
    # rclpy.time.Time's default clock type, which that call passes.
    clock_type = ClockType.SYSTEM_TIME

    def follow(t_ns: int) -> None:
        set_override(time_point(t_ns, clock_type))

    return follow


def parameter_overrides(node: Node) -> Mapping[str, Parameter] | None:
    """The values the params files and ``-p`` give this node, by name, read-only; None
    where this rclpy does not expose them (then rclpy applies them at declaration)."""
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        return None
    return MappingProxyType(dict(overrides))
