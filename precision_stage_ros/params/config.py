"""Reading a ROS 2 ``--params-file`` into a scenario, without ROS.

The file is the one the nodes read::

    stage:
      ros__parameters:
        mass_kg: 0.65
    controller:
      ros__parameters:
        mode: adaptive

Node keys may be written ``stage`` or ``/stage``; ``/**`` applies to every
node, as in ROS, and node-specific keys win over it.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError
from .modes import ControlMode
from .schema import LOGGER_SCHEMA, check_values, without_builtins
from .values import (
    ControllerParams,
    StageParams,
    check_consistent,
    controller_params_from_values,
    stage_params_from_values,
)

BUNDLED_BENCHMARK = Path(__file__).resolve().parents[1] / "data" / "benchmark.yaml"
KNOWN_NODES = ("stage", "controller", "logger")


class _RosYamlLoader(yaml.SafeLoader):
    """YAML as ROS reads it: ``1e-8`` is a float (PyYAML's YAML 1.1 says string)."""


_RosYamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


class UniqueKeyLoader(yaml.SafeLoader):
    """Safe YAML that refuses a key given twice in one mapping (PyYAML keeps the last,
    silently: an acceptance file with ``rms_error_um`` twice judged the second)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _value in node.value:
            key = self.construct_object(key_node, deep=deep)  # type: ignore[no-untyped-call]
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is given twice", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """Both nodes' parameters, checked against each other."""

    stage: StageParams
    controller: ControllerParams
    source: str

    def with_mode(self, mode: ControlMode) -> Scenario:
        return replace(self, controller=replace(self.controller, mode=mode))


def default_params_file() -> Path:
    """The installed copy of ``config/benchmark.yaml``."""
    return BUNDLED_BENCHMARK


def read_params_document(path: str | Path) -> dict[Any, Any]:
    """A params file's YAML mapping, or ConfigError saying why it is not one (the
    nodes check this much before rcl reads the file: rcl takes a file that is not
    UTF-8, or not a mapping, as no parameters at all)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"params file {str(path)!r} does not exist") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"params file {str(path)!r} is not UTF-8 text (byte "
            f"0x{exc.object[exc.start]:02x} at offset {exc.start})"
        ) from None
    except OSError as exc:
        raise ConfigError(f"params file {str(path)!r} cannot be read: {exc.strerror}") from None
    try:
        document = yaml.load(text, Loader=_RosYamlLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(
            f"params file {str(path)!r} is not valid YAML{where}: {problem}"
        ) from None
    if document is None:
        document = {}
    if not isinstance(document, dict):
        raise ConfigError(
            f"params file {str(path)!r}: expected a mapping of node names, "
            f"got {type(document).__name__}"
        )
    return document


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Per-node parameter overrides from a params file, keyed by node name."""
    document = read_params_document(path)
    wildcard: dict[str, Any] = {}
    per_node: dict[str, dict[str, Any]] = {name: {} for name in KNOWN_NODES}
    namespaces: dict[str, str] = {}
    for key, section in document.items():
        node = str(key)
        if node != "/**":
            # As rcl reads node keys: "stage", "/axis1/stage", "/**/stage".
            namespace, _, node = ("/" + node.lstrip("/")).rpartition("/")
            if namespace not in ("/**", "/*"):
                namespaces.setdefault(namespace or "/", str(key))
        if node != "/**" and node not in KNOWN_NODES:
            raise ConfigError(
                f"params file {str(path)!r}: unknown node {key!r} "
                f"(expected one of {', '.join(KNOWN_NODES)}, in any namespace, "
                "or /**)"
            )
        if len(namespaces) > 1:
            raise ConfigError(
                f"params file {str(path)!r}: nodes in several namespaces "
                f"({', '.join(repr(k) for k in namespaces.values())}); "
                "one scenario has one stage"
            )
        if (
            not isinstance(section, dict)
            or set(section) != {"ros__parameters"}
            or not isinstance(section["ros__parameters"], dict)
        ):
            raise ConfigError(
                f"params file {str(path)!r}: node {key!r} must hold exactly "
                "one 'ros__parameters' mapping"
            )
        target = wildcard if node == "/**" else per_node[node]
        target.update(section["ros__parameters"])
    for node in KNOWN_NODES:
        per_node[node] = {**wildcard, **per_node[node]}
    return per_node


def load_scenario(
    path: str | Path | None = None, *, overrides: Mapping[str, Mapping[str, Any]] | None = None
) -> Scenario:
    """The scenario in ``path`` (default: the bundled benchmark), plus overrides."""
    source = Path(path) if path is not None else default_params_file()
    per_node = read_params_file(source)
    for node, values in (overrides or {}).items():
        per_node.setdefault(node, {}).update(values)
    # Every name is checked against its node's schema; the value types keep the
    # ones the ROS-free core uses (node plumbing such as timeouts is checked only).
    check_values("logger", LOGGER_SCHEMA, without_builtins(per_node["logger"]))
    stage = stage_params_from_values(without_builtins(per_node["stage"]))
    controller = controller_params_from_values(without_builtins(per_node["controller"]))
    check_consistent(stage, controller)
    return Scenario(stage=stage, controller=controller, source=str(source))


def parse_value(text: str, where: str) -> Any:
    """A value on the command line, read as a params file reads it (YAML)."""
    try:
        return yaml.load(text, Loader=_RosYamlLoader)
    except yaml.YAMLError:
        raise ConfigError(f"{where}: value {text!r} is not valid YAML") from None


def parse_overrides(items: Sequence[str]) -> dict[str, dict[str, object]]:
    """``controller.ks_n_s_per_m=70`` → {"controller": {"ks_n_s_per_m": 70.0}}."""
    out: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        node, dot, name = key.partition(".")
        if not sep or not dot or node not in ("stage", "controller") or not name:
            raise ConfigError(
                f"--set: {item!r} is not NODE.NAME=VALUE with NODE stage or controller"
            )
        out.setdefault(node, {})[name] = parse_value(text, f"--set {key}")
    return out
