"""The live view's ROS side: the logger's viewer parameters, and the app's
Parameters panel over a node's own parameter services (io/live_view.py is the rest).

Why in the logger and not a node of its own: the logger already takes every message
of the run, so the view adds no reader to the loop's topics. A viewer node would be
one more subscriber on every per-sample topic, one more delivery in each of the
stage's and the controller's publish calls, on the critical path of the loop.

A change made in the app goes through the node's ``set_parameters`` service, the
path of ``ros2 param set`` and ``precision-stage param set``: the node checks it,
applies it at its next sample boundary and records it, exactly as for those.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import ParameterEvent
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_parameter_events

from ..errors import ConfigError, PipelineError
from ..io.live_view import LiveView, ParameterItem, ViewedTopic
from ..params.schema import ParamValue, as_bool, as_float, as_int, as_str
from .param_tool import typed_value
from .service_reads import read_answer

SERVICE_TIMEOUT_S = 15.0
"""How long a read or write from the app waits for the node's answer. The answer comes
through the logger's own thread, in a process niced below the loop's and busy recording:
with 5 s, a loaded machine (fresh-clone CI on Kilted, two test workers beside another
suite) once answered the app's set with an empty list, the failure's answer; the status
saying why was not kept then (the test keeps it now), and a timeout is the likely cause."""


def _plain(value: Any) -> Any:
    """rclpy hands arrays as array('d') or numpy: the app wants lists."""
    if isinstance(value, (str, bytes, bool, int, float)) or value is None:
        return value
    return [v.item() if hasattr(v, "item") else v for v in value]


class NodeParameters:
    """:class:`io.live_view.ParameterAccess` over one node's parameter services,
    from a node of its own spun on a thread of its own (the logger's loop takes its
    messages by hand and must not share an executor)."""

    def __init__(self, context: Any, target: str, *, name: str, namespace: str):
        self.target = target
        self.prefix = target + "."
        self.node = Node(name, namespace=namespace, context=context)
        self.client = AsyncParameterClient(self.node, target)
        self.view: LiveView | None = None
        self.node.create_subscription(
            ParameterEvent, "/parameter_events", self._on_event, qos_profile_parameter_events
        )
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, name="viewer-ros", daemon=True)
        self.thread.start()

    def _wait(self, future: Any, what: str) -> Any:
        """A write's one answer (asked twice, it would be applied twice)."""
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(SERVICE_TIMEOUT_S):
            raise PipelineError(f"{self.target} did not answer {what} in {SERVICE_TIMEOUT_S:g} s")
        return future.result()

    def _services(self) -> None:
        # A node started after the logger may not be discovered yet: wait a little.
        if not self.client.wait_for_services(timeout_sec=SERVICE_TIMEOUT_S):
            raise PipelineError(f"{self.target} offers no parameter services (is it running?)")

    def _bare(self, name: str) -> str:
        if not name.startswith(self.prefix):
            raise ConfigError(f"{name!r} is not a parameter of {self.target}")
        return name[len(self.prefix) :]

    def _read(self, ask: Callable[[], Any], what: str) -> Any:
        """A read, asked again while unanswered (:mod:`.service_reads`); the executor
        spins on its own thread, so the wait only sleeps."""
        return read_answer(
            ask, lambda: time.sleep(0.01), timeout_s=SERVICE_TIMEOUT_S, what=f"{self.target} {what}"
        )

    def get(self, names: Sequence[str]) -> list[ParameterItem]:
        self._services()
        if names:
            bare = [self._bare(n) for n in names]
        else:
            listed = self._read(self.client.list_parameters, "list_parameters")
            bare = sorted(listed.result.names)
        got = self._read(lambda: self.client.get_parameters(bare), "get_parameters").values
        return [
            (self.prefix + n, _plain(parameter_value_to_python(v)))
            for n, v in zip(bare, got)
            if v.type != 0  # PARAMETER_NOT_SET: not one of the node's
        ]

    def set(self, items: Sequence[ParameterItem]) -> list[str]:
        self._services()
        refused: list[str] = []
        asked: list[Parameter] = []
        for name, value in items:
            try:
                bare = self._bare(name)
                asked.append(Parameter(bare, value=typed_value(self.target, bare, value)))
            except ConfigError as exc:
                refused.append(f"{self.target} refused {name} = {value!r}: {exc}")
        if asked:
            results = self._wait(self.client.set_parameters(asked), "set_parameters").results
            for parameter, result in zip(asked, results):
                if not result.successful:
                    refused.append(
                        f"{self.target} refused {parameter.name} = {parameter.value!r}: "
                        f"{result.reason}"
                    )
        return refused

    def _on_event(self, event: ParameterEvent) -> None:
        if event.node != self.target or self.view is None:
            return
        self.view.publish_parameters(
            [
                (self.prefix + p.name, _plain(parameter_value_to_python(p.value)))
                for p in list(event.new_parameters) + list(event.changed_parameters)
            ]
        )

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=5.0)
        self.node.destroy_node()


def _qualified(namespace: str, name: str) -> str:
    if name.startswith("/"):
        return name
    return namespace.rstrip("/") + "/" + name


class Viewer:
    """The logger's live view, as its parameters say (``viewer`` and the rest)."""

    def __init__(self, node: Node, values: Mapping[str, ParamValue], topics: Sequence[ViewedTopic]):
        target = as_str(values, "viewer_parameter_node")
        self.parameters = (
            NodeParameters(
                node.context,
                _qualified(node.get_namespace(), target),
                name=f"{node.get_name()}_viewer",
                namespace=node.get_namespace(),
            )
            if target
            else None
        )
        try:
            self.view = LiveView(
                address=as_str(values, "viewer_address"),
                port=as_int(values, "viewer_port"),
                rate_hz=as_float(values, "viewer_rate_hz"),
                topics=topics,
                allow_remote=as_bool(values, "viewer_allow_remote"),
                parameters=self.parameters,
            )
        except BaseException:
            if self.parameters is not None:
                self.parameters.close()
            raise
        if self.parameters is not None:
            self.parameters.view = self.view
        node.get_logger().info(
            f"live view on {self.view.url} (Foxglove: Open connection, Foxglove WebSocket)"
        )

    def close(self) -> None:
        self.view.close()
        if self.parameters is not None:
            self.parameters.close()
