"""ROS parameter declarations generated from :mod:`precision_stage_ros.schema`.

The schema is the one source: this module turns each spec into a
``ParameterDescriptor`` (type, description with unit, read-only flag, range),
declares it, refuses unknown names from a params file, and builds the
``on_set_parameters`` validator that returns the offending value in its reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterEvent,
    ParameterType,
    SetParametersResult,
)
from rcl_interfaces.srv import ListParameters
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..errors import ConfigError, PrecisionStageError
from ..io.cdr import decode_parameter_event
from ..io.topics import PARAMETERS_TOPIC
from ..params.schema import ROS_BUILTIN_PARAMETERS, ParamSpec, ParamType, ParamValue
from .rclpy_private import parameter_overrides, take

_ROS_TYPES = {
    ParamType.BOOL: ParameterType.PARAMETER_BOOL,
    ParamType.INTEGER: ParameterType.PARAMETER_INTEGER,
    ParamType.DOUBLE: ParameterType.PARAMETER_DOUBLE,
    ParamType.STRING: ParameterType.PARAMETER_STRING,
    ParamType.INTEGER_ARRAY: ParameterType.PARAMETER_INTEGER_ARRAY,
    ParamType.DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
    ParamType.STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor_for(spec: ParamSpec) -> ParameterDescriptor:
    unit = f" [{spec.unit}]" if spec.unit else ""
    choices = f" One of: {', '.join(spec.choices)}." if spec.choices else ""
    descriptor = ParameterDescriptor(
        name=spec.name,
        type=_ROS_TYPES[spec.type],
        description=f"{spec.description}{unit}{choices}",
        read_only=spec.read_only,
    )
    if spec.type is ParamType.DOUBLE and (spec.minimum is not None or spec.maximum is not None):
        descriptor.floating_point_range = [
            FloatingPointRange(
                from_value=-math.inf if spec.minimum is None else float(spec.minimum),
                to_value=math.inf if spec.maximum is None else float(spec.maximum),
                step=0.0,
            )
        ]
    elif spec.type is ParamType.INTEGER and spec.minimum is not None:
        descriptor.integer_range = [
            IntegerRange(
                from_value=int(spec.minimum),
                to_value=2**63 - 1 if spec.maximum is None else int(spec.maximum),
                step=1,
            )
        ]
    return descriptor


def _plain(value: Any) -> Any:
    """rclpy hands arrays out as array.array or lists; the schema wants tuples."""
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return tuple(value)
    return value


def declare_schema(
    node: Node, schema: Sequence[ParamSpec], *, allow_unknown: bool = False
) -> dict[str, ParamValue]:
    """Declare every parameter of ``schema``; return the checked start values.

    A name in the params file or on the command line that the schema does not
    know is an error (ROS would silently ignore the typo), unless
    ``allow_unknown``.
    """
    specs = {spec.name: spec for spec in schema}
    overrides = parameter_overrides(node)
    if overrides is None:
        # This rclpy keeps its overrides to itself: it applies them as each parameter
        # is declared, and a name no spec declares goes unseen.
        return _declare_with_rclpy_overrides(node, schema)
    unknown = sorted(set(overrides) - set(specs) - ROS_BUILTIN_PARAMETERS)
    if unknown:
        shown = ", ".join(f"{name!r} (value {_plain(overrides[name].value)!r})" for name in unknown)
        if not allow_unknown:
            raise ConfigError(f"{node.get_name()}: unknown parameter {shown}")
        node.get_logger().warning(f"ignoring unknown parameter {shown}")
    values: dict[str, ParamValue] = {}
    for spec in schema:
        override = overrides.get(spec.name)
        if override is None:
            parameter = node.declare_parameter(spec.name, spec.default, descriptor_for(spec))
        else:
            if override.value is None:
                raise ConfigError(
                    f"{spec.name}: the value given has no type ROS can read "
                    f"(an empty list [] is untyped in ROS), expected "
                    f"{spec.type.value}"
                )
            # ROS types `2` as an integer; where a double is due, accept it: the
            # checked value is declared in place of the override.
            checked = spec.check(_plain(override.value))
            parameter = node.declare_parameter(
                spec.name, checked, descriptor_for(spec), ignore_override=True
            )
        values[spec.name] = spec.check(_plain(parameter.value))
    return values


def _declare_with_rclpy_overrides(node: Node, schema: Sequence[ParamSpec]) -> dict[str, ParamValue]:
    """``declare_schema`` through the public API alone: rclpy applies each override."""
    values: dict[str, ParamValue] = {}
    for spec in schema:
        try:
            parameter = node.declare_parameter(spec.name, spec.default, descriptor_for(spec))
        except InvalidParameterTypeException as exc:
            raise ConfigError(f"{spec.name}: {exc}, expected {spec.type.value}") from None
        values[spec.name] = spec.check(_plain(parameter.value))
    return values


def make_validator(
    schema: Sequence[ParamSpec],
    current: Callable[[], Mapping[str, ParamValue]],
    build: Callable[[Mapping[str, ParamValue]], object],
    accept: Callable[[dict[str, ParamValue]], None],
) -> Callable[[list[Parameter]], SetParametersResult]:
    """An on-set callback: check each value, then the whole set, then hand it on.

    ``build`` runs the cross-field checks on the would-be values (it raises
    ConfigError); ``accept`` receives the accepted changes, which the node
    applies at its next sample boundary.
    """
    specs = {spec.name: spec for spec in schema}

    def validate(parameters: list[Parameter]) -> SetParametersResult:
        changes: dict[str, ParamValue] = {}
        try:
            for parameter in parameters:
                if parameter.name in ROS_BUILTIN_PARAMETERS:
                    continue
                spec = specs.get(parameter.name)
                if spec is None:
                    raise ConfigError(f"unknown parameter {parameter.name!r}")
                changes[parameter.name] = spec.check(_plain(parameter.value))
            if changes:
                build({**current(), **changes})
        except PrecisionStageError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if changes:
            accept(changes)
        return SetParametersResult(successful=True)

    return validate


# Each node publishes its full parameter set once, latched, so that the
# logger can store it in the log whatever the start order; the controller adds
# each set of changes when it takes effect. The depth keeps the start snapshot
# available to a late subscriber through many live changes.
SNAPSHOT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def publish_snapshot(node: Node) -> Publisher:
    """Publish every parameter of ``node`` as one ParameterEvent; keep the publisher."""
    publisher = node.create_publisher(ParameterEvent, PARAMETERS_TOPIC, SNAPSHOT_QOS)
    event = ParameterEvent()
    event.node = node.get_fully_qualified_name()
    names = sorted(node.list_parameters([], ListParameters.Request.DEPTH_RECURSIVE).names)
    event.new_parameters = [p.to_parameter_msg() for p in node.get_parameters(names)]
    publisher.publish(event)
    return publisher


def applied_changes(node: Node, stamp_ns: int, names: Sequence[str]) -> ParameterEvent:
    """The current values of ``names`` as ``changed_parameters``, stamped with the
    sample at which they took effect (the start snapshot uses ``new_parameters``)."""
    event = ParameterEvent()
    event.node = node.get_fully_qualified_name()
    event.stamp.sec, event.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    event.changed_parameters = [p.to_parameter_msg() for p in node.get_parameters(list(names))]
    return event


def snapshot_values(data: bytes) -> tuple[str, dict[str, object]]:
    """(node name without the leading slash, {name: value}) of a serialized start
    snapshot ({} for a record of applied changes). LogError if it does not decode."""
    event = decode_parameter_event(data)
    return event.node.lstrip("/"), {
        name: list(value) if isinstance(value, bytes) else value
        for name, value in event.new_parameters.items()
    }


class PeerSnapshots:
    """The start snapshots other nodes publish on PARAMETERS_TOPIC, by node name."""

    def __init__(self, node: Node):
        self._sub = node.create_subscription(
            ParameterEvent, PARAMETERS_TOPIC, lambda _msg: None, SNAPSHOT_QOS, raw=True
        )
        self.by_node: dict[str, dict[str, object]] = {}

    def take_all(self) -> None:
        while True:
            data = take(self._sub)
            if data is None:
                return
            try:
                name, values = snapshot_values(data)
            except PrecisionStageError:
                continue  # not ours to judge here; the logger records it as it came
            if values:
                self.by_node[name] = values

    def destroy(self, node: Node) -> None:
        node.destroy_subscription(self._sub)


def qualified_name(info: Any) -> str:
    """The fully qualified node name of a graph endpoint (``/axis1/stage``)."""
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


def publishers_of(node: Node, topic: str) -> list[str]:
    """The fully qualified names of the nodes publishing on ``topic`` (relative
    names are resolved in ``node``'s namespace)."""
    return sorted(
        qualified_name(info)
        for info in node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
    )
