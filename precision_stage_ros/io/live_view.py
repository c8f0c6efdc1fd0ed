"""The live view: a running loop served to the Foxglove app over its WebSocket
protocol, with the foxglove-sdk package (ROS-free; the `viewer` extra).

Whoever records the run (the logger node) hands every message to :class:`LiveView`
as it records it: the raw CDR bytes and their log time (the simulated time they
carry). The view forwards them unchanged, as ROS 2 messages (``cdr`` with the
``ros2msg`` schema a log's channels carry), so what the app shows is byte for byte
what the log holds:

- a per-sample topic is decimated for display: of each 1/rate_hz of simulated time,
  the first message is sent. The buckets are the same on every topic, so the app
  receives the same samples on all of them (an error beside its state).
- any other topic (parameter events, /rosout, the end-of-run marker) is sent whole;
  a latched one (the parameter snapshots) is sent again to each new subscriber,
  as a transient-local ROS topic would be.
- /clock's stamps are the server's time (the protocol's ``time`` capability).
- a :class:`ParameterAccess` (the controller's parameter services, in ros/viewer.py)
  answers the app's Parameters panel; a refusal is a status message that carries
  the node's reason.

Every channel is made before the server starts (the topics are the view's
construction argument, and there is no adding one later): foxglove-sdk (0.26 to at
least 0.30) queues a channel's advertisement to a connected client before it records
the channel for that client, so a client that subscribes as soon as it hears of a
channel made while it was connected can be told "Unknown channel ID" and get nothing
on that topic. Measured with benchmarks/live_view_subscribe_race.py: 3 and 6 of 300
such subscriptions refused in two runs, none of 300 for channels made before start.

The SDK runs the server on threads of its own; a client that is slow, disconnects
or sends junk is the SDK's to handle (it drops the client's backlog or the
client), and never blocks :meth:`LiveView.offer`, which only hands bytes over.
"""

from __future__ import annotations

import ipaddress
import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from ..errors import ConfigError
from .msgdef import concatenated_definition

SUBPROTOCOL = "foxglove.sdk.v1"
"""The WebSocket subprotocol the SDK's server speaks (it refuses a client without it)."""
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
NS_PER_S = 1_000_000_000

ParameterItem = tuple[str, Any]
"""A parameter as the app names it (``/node.name``) and its value (plain Python)."""


class ParameterAccess(Protocol):
    """Where the Parameters panel's reads and writes go."""

    def get(self, names: Sequence[str]) -> list[ParameterItem]:
        """The named parameters' values (all of them for no names)."""
        ...

    def set(self, items: Sequence[ParameterItem]) -> list[str]:
        """Ask for each change; the reasons of those refused (each names its value)."""
        ...


def check_address(address: str, allow_remote: bool) -> None:
    """A server binds to loopback unless its user says otherwise (it has no
    authentication, and whoever reaches it can set the controller's parameters)."""
    if address == "localhost":
        return
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:
        raise ConfigError(
            f"viewer_address {address!r} is not an IP address (or 'localhost')"
        ) from None
    if not ip.is_loopback and not allow_remote:
        raise ConfigError(
            f"viewer_address {address!r} is not a loopback address: other machines could "
            "reach the live view and set parameters; set viewer_allow_remote to mean it"
        )


def _sdk() -> Any:
    try:
        import foxglove
    except ImportError:
        raise ConfigError(
            "viewer needs the foxglove-sdk package: pip install 'precision_stage_ros[viewer]'"
        ) from None
    return foxglove


@dataclass(frozen=True)
class ViewedTopic:
    """One recorded topic the view serves; its index in the view's topics is what
    :meth:`LiveView.offer` takes."""

    topic: str
    type_name: str
    per_sample: bool
    """Decimated to rate_hz (see the module docstring); otherwise sent whole."""
    latched: bool = False
    """Sent again to each new subscriber (a transient-local topic)."""


@dataclass
class _Topic:
    channel: Any
    per_sample: bool
    latched: bool
    clock: bool
    last_bucket: int = -1
    kept: list[tuple[int, bytes]] = field(default_factory=list)


class LiveView:
    """A Foxglove WebSocket server for one run (see the module docstring)."""

    def __init__(
        self,
        *,
        address: str,
        port: int,
        rate_hz: float,
        topics: Sequence[ViewedTopic],
        allow_remote: bool = False,
        parameters: ParameterAccess | None = None,
        name: str = "precision_stage_ros",
    ):
        check_address(address, allow_remote)
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise ConfigError(f"viewer_rate_hz must be a positive rate, not {rate_hz!r}")
        self._fx = _sdk()
        from foxglove.websocket import Capability

        self.rate_hz = rate_hz
        self.parameters = parameters
        self._topics: list[_Topic] = []
        self._by_channel_id: dict[int, _Topic] = {}
        self._lock = threading.Lock()
        self._context = self._fx.Context()
        # All channels before the server (the module docstring says why).
        for viewed in topics:
            self._add_topic(viewed)
        capabilities = [Capability.Time]
        if parameters is not None:
            capabilities.append(Capability.Parameters)
        try:
            self._server = self._fx.start_server(
                name=name,
                host=address,
                port=port,
                capabilities=capabilities,
                server_listener=_Listener(self),
                supported_encodings=[MESSAGE_ENCODING],
                context=self._context,
            )
        except RuntimeError as exc:  # the SDK's FoxgloveError, e.g. the port in use
            reason = str(exc).removeprefix("FoxgloveError: ")
            for entry in self._topics:
                entry.channel.close()
            raise ConfigError(f"viewer: cannot serve on {address}:{port}: {reason}") from None
        self.address = address

    @property
    def port(self) -> int:
        """The port served (the one the OS chose for viewer_port 0)."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.address}:{self.port}"

    def _add_topic(self, viewed: ViewedTopic) -> None:
        schema = self._fx.Schema(
            name=viewed.type_name,
            encoding=SCHEMA_ENCODING,
            data=concatenated_definition(viewed.type_name).encode(),
        )
        channel = self._fx.Channel(
            viewed.topic, message_encoding=MESSAGE_ENCODING, schema=schema, context=self._context
        )
        entry = _Topic(channel, viewed.per_sample, viewed.latched, clock=viewed.topic == "/clock")
        self._topics.append(entry)
        self._by_channel_id[int(channel.id())] = entry

    def offer(self, index: int, t_ns: int, data: bytes) -> None:
        """One recorded message (raw CDR, its log time) on the topic of that index in
        the view's topics; sent if the view takes it."""
        entry = self._topics[index]
        if entry.per_sample:
            bucket = math.floor(t_ns * self.rate_hz / NS_PER_S)
            if bucket == entry.last_bucket:
                return
            entry.last_bucket = bucket
        elif entry.latched:
            with self._lock:
                entry.kept.append((t_ns, data))
        entry.channel.log(data, log_time=t_ns)
        if entry.clock:
            self._server.broadcast_time(t_ns)

    def publish_parameters(self, items: Sequence[ParameterItem]) -> None:
        """Values that changed (seen on /parameter_events), to subscribed clients."""
        if items:
            self._server.publish_parameter_values([_parameter(n, v) for n, v in items])

    def _resend(self, channel_id: int) -> None:
        entry = self._by_channel_id.get(channel_id)
        if entry is None or not entry.latched:
            return
        with self._lock:
            kept = list(entry.kept)
        for t_ns, data in kept:
            entry.channel.log(data, log_time=t_ns)

    def _status_error(self, message: str, request_id: str | None) -> None:
        from foxglove.websocket import StatusLevel

        self._server.publish_status(message, StatusLevel.Error, request_id)

    def close(self) -> None:
        self._server.stop()
        for entry in self._topics:
            entry.channel.close()


def _parameter(name: str, value: Any) -> Any:
    """A foxglove Parameter; floats typed as such (a whole 70.0 would read as 70)."""
    from foxglove import Parameter, ParameterType

    if isinstance(value, float):
        return Parameter(name, value=value, type=ParameterType.Float64)
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, float) for v in value):
        return Parameter(name, value=list(value), type=ParameterType.Float64Array)
    if isinstance(value, tuple):
        value = list(value)
    return Parameter(name, value=value)


class _Listener:
    """The SDK's callbacks (on its threads). Nothing raised here may reach the SDK,
    which would only print it: every failure goes to the client as a status."""

    def __init__(self, view: LiveView):
        self.view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.view._resend(int(channel.id))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None

    def on_get_parameters(
        self, client: Any, param_names: list[str], request_id: str | None = None
    ) -> list[Any]:
        access = self.view.parameters
        if access is None:
            return []
        try:
            return [_parameter(n, v) for n, v in access.get(list(param_names))]
        except Exception as exc:
            self.view._status_error(f"parameters: {exc}", request_id)
            return []

    def on_set_parameters(
        self, client: Any, parameters: list[Any], request_id: str | None = None
    ) -> list[Any]:
        access = self.view.parameters
        names = [p.name for p in parameters]
        if access is None:
            return []
        try:
            refused = access.set([(p.name, p.get_value()) for p in parameters])
            for reason in refused:
                self.view._status_error(reason, request_id)
            # The answer is what the node holds now, whether or not it took the change.
            return [_parameter(n, v) for n, v in access.get(names)]
        except Exception as exc:
            self.view._status_error(f"parameters: {exc}", request_id)
            return []

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        return None

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        return None
