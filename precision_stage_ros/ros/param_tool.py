"""`precision-stage param` and `precision-stage call`: what `ros2 param` and
`ros2 service call` do for this package's nodes, for machines without the ros2 CLI.

It goes through the standard parameter services (rclpy's AsyncParameterClient),
so a change is validated by the node and applied at its next sample boundary.
Values are read as YAML, like `ros2 param set`, then typed by the node's schema
when it is one of ours (so `70` sets a double to 70.0).
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from ..errors import ConfigError, PipelineError
from ..params.schema import SCHEMAS, ParamValue
from .lifecycle import leaving_after
from .service_reads import read_answer

TRIGGER_SERVICES = ("reset_estimates", "reset_fault")


def _qualified(node: str) -> str:
    return node if node.startswith("/") else "/" + node


def _typed(node: str, name: str, text: str) -> Any:
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigError(f"{name}: value {text!r} is not valid YAML") from None
    return typed_value(node, name, value)


def typed_value(node: str, name: str, value: Any) -> Any:
    """``value`` typed by the node's schema when it is one of ours (70 → 70.0 for a
    double: a client that cannot tell them apart must not be refused for it)."""
    schema = SCHEMAS.get(node.rsplit("/", 1)[-1])
    if schema is None:
        return value  # not one of ours: the node decides
    spec = next((s for s in schema if s.name == name), None)
    if spec is None:
        raise ConfigError(
            f"{node} has no parameter {name!r} (precision-stage params "
            f"{node.rsplit('/', 1)[-1]} lists them)"
        )
    coerced: ParamValue = spec.coerce(value)
    return list(coerced) if isinstance(coerced, tuple) else coerced


class _Session:
    """A private context and node for one command; DDS on loopback unless told otherwise."""

    def __init__(self, timeout_s: float):
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.timeout_s = timeout_s
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"precision_stage_cli_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def read(self, ask: Callable[[], Any], what: str) -> Any:
        """A read, asked again while unanswered (:mod:`.service_reads`)."""
        return read_answer(
            ask,
            lambda: self.executor.spin_once(timeout_sec=0.05),
            timeout_s=self.timeout_s,
            what=what,
        )

    def wait(self, future: Any, what: str) -> Any:
        """A write's one answer (asked twice, it would be applied twice)."""
        deadline = time.monotonic() + self.timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise PipelineError(f"{what}: no answer within {self.timeout_s:g} s")
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def parameters(self, node: str) -> AsyncParameterClient:
        client = AsyncParameterClient(self.node, node)
        if not client.wait_for_services(timeout_sec=self.timeout_s):
            raise PipelineError(
                f"node {node} did not answer within {self.timeout_s:g} s: is it running, "
                f"with ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} and "
                f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}?"
            )
        return client

    @contextlib.contextmanager
    def open(self) -> Iterator[_Session]:
        """The session for the block; then its executor stops and it leaves the graph
        (``leaving_after``)."""
        with leaving_after(self.node, self.context):
            try:
                yield self
            finally:
                self.executor.shutdown()


def param_command(
    action: str, node: str, name: str | None, value: str | None, *, timeout_s: float
) -> Iterator[str]:
    """The lines to print for ``param list|get|set``. A generator: the session leaves
    the graph once the caller has taken (and printed) the last line."""
    node = _qualified(node)
    if (action == "list" and name) or (action == "get" and value is not None):
        raise ConfigError(f"param {action}: too many arguments")
    if action in ("get", "set") and not name:
        raise ConfigError(f"param {action}: a parameter name is needed")
    if action == "set" and value is None:
        raise ConfigError("param set: a value is needed")
    typed = _typed(node, name, value) if action == "set" and name and value is not None else None
    with _Session(timeout_s).open() as session:
        client = session.parameters(node)
        if action == "list":
            names = sorted(session.read(client.list_parameters, f"{node} list").result.names)
            values = session.read(lambda: client.get_parameters(names), f"{node} get").values
            yield from (f"{n}: {_shown(v)}" for n, v in zip(names, values))
        elif action == "get":
            assert name is not None
            got = session.read(lambda: client.get_parameters([name]), f"{node} get").values
            if not got or got[0].type == 0:  # PARAMETER_NOT_SET
                raise ConfigError(f"{node} has no parameter {name!r}")
            yield f"{name}: {_shown(got[0])}"
        else:
            assert name is not None
            (result,) = session.wait(
                client.set_parameters([Parameter(name, value=typed)]), f"{node} set"
            ).results
            if not result.successful:
                raise ConfigError(f"{node} refused {name} = {value}: {result.reason}")
            yield f"{node}: {name} = {typed!r}, from its next sample"


def call_trigger(node: str, service: str, *, timeout_s: float) -> Iterator[str]:
    """The line to print for ``call``; a generator, as ``param_command``."""
    if service not in TRIGGER_SERVICES:
        raise ConfigError(f"call: service {service!r} is not one of {', '.join(TRIGGER_SERVICES)}")
    name = f"{_qualified(node)}/{service}"
    with _Session(timeout_s).open() as session:
        client = session.node.create_client(Trigger, name)
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise PipelineError(f"service {name} did not appear within {timeout_s:g} s")
        response = session.wait(client.call_async(Trigger.Request()), name)
        if not response.success:
            raise PipelineError(f"{name}: {response.message}")
        yield f"{name}: {response.message}"


def _shown(value_msg: Any) -> str:
    value = parameter_value_to_python(value_msg)
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return "[" + ", ".join(repr(v) for v in value) + "]"
    return repr(value)
