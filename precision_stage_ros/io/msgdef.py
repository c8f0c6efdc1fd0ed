"""ros2msg schema text, as rosbag2 writes it into MCAP.

The schema of a channel is the top-level ``.msg`` text followed, for every
type it depends on (recursively), by a line of 80 ``=``, a ``MSG: pkg/Type``
line and that type's text. The ``.msg`` files come from the ROS install
(``share/<pkg>/msg/``), found through AMENT_PREFIX_PATH or the interpreter's
prefix, where the pip wheels put them.

ROS-free: it reads text files only.
"""

from __future__ import annotations

import os
import re
import sys
from functools import cache
from pathlib import Path

from ..errors import LogError

PRIMITIVES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)
SEPARATOR = "=" * 80


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def normalise_type(type_name: str) -> tuple[str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' → (pkg, Type)."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise LogError(f"not a message type name: {type_name!r}")


@cache
def msg_text(package: str, name: str) -> str:
    for share in _share_dirs():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise LogError(
        f"message definition {package}/msg/{name}.msg not found under "
        f"{', '.join(str(s) for s in _share_dirs())}"
    )


_ARRAY = re.compile(r"\[[^\]]*\]$")
_BOUND = re.compile(r"<=\d+$")


def field_dependencies(package: str, text: str) -> list[tuple[str, str]]:
    """The non-primitive field types of one definition, in order of appearance."""
    deps: list[tuple[str, str]] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        type_token = line.split()[0]
        base = _BOUND.sub("", _ARRAY.sub("", type_token))
        if base in PRIMITIVES:
            continue
        if base == "Header":
            dep = ("std_msgs", "Header")
        elif "/" in base:
            dep = normalise_type(base)
        else:
            dep = (package, base)
        if dep not in deps:
            deps.append(dep)
    return deps


@cache
def concatenated_definition(type_name: str) -> str:
    """The full ros2msg text for ``type_name``, dependencies included."""
    package, name = normalise_type(type_name)
    top = msg_text(package, name)
    ordered: list[tuple[str, str]] = []
    stack = list(reversed(field_dependencies(package, top)))
    while stack:
        dep = stack.pop()
        if dep in ordered:
            continue
        ordered.append(dep)
        stack.extend(reversed(field_dependencies(dep[0], msg_text(*dep))))
    parts = [top.rstrip("\n")]
    for dep_package, dep_name in ordered:
        parts.append(
            f"{SEPARATOR}\nMSG: {dep_package}/{dep_name}\n"
            f"{msg_text(dep_package, dep_name).rstrip(chr(10))}"
        )
    return "\n".join(parts) + "\n"
