"""rclpy's private API is used in ``ros/rclpy_private.py`` alone, and written nowhere;
where an rclpy lacks a name of it, the module falls back to the public API and does the
same, or refuses to import, naming what is missing.

Those are the names that change between distros (the suite runs on Jazzy and Kilted):
read as the AST, so a docstring or a comment that names one does not count. An rclpy
without them is made by hiding names of the real one from the module (a probe process).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import precision_stage_ros

pytest.importorskip("rclpy")

from precision_stage_ros.ros import rclpy_private

# Each test needs rclpy, whose private names are what changes between distros: the
# Kilted job runs them again (`make test-kilted`: -m "ros or rclpy").
pytestmark = pytest.mark.rclpy

PACKAGE = Path(precision_stage_ros.__file__).parent
REPO = PACKAGE.parent
THE_MODULE = PACKAGE / "ros" / "rclpy_private.py"

PRIVATE_ATTRIBUTES = {
    "_rclpy",
    "rclpy_implementation",
    "_parameter_overrides",
    "_parameters",
    "_time_source",
    # The subscription's, publisher's, service's (and clock's, context's, guard
    # condition's) C handle.
    "handle",
}
# As bare names (an alias of the C extension); a local function may be named
# ``_parameters`` (io/cdr.py has one), so attributes alone count for the rest.
PRIVATE_NAMES = {"_rclpy", "rclpy_implementation"}
PRIVATE_MODULES = {"rclpy.impl.implementation_singleton", "rclpy.impl"}
# As strings (getattr, import_module): "handle" alone is too common a word to count.
PRIVATE_STRINGS = (PRIVATE_ATTRIBUTES - {"handle"}) | PRIVATE_MODULES


def uses(path: Path) -> list[str]:
    """Each private name ``path`` reads or writes, as ``line: name`` (``=`` when written)."""
    tree = ast.parse(path.read_text(), str(path))
    found = []
    for node in ast.walk(tree):
        name = None
        if isinstance(node, ast.Attribute) and node.attr in PRIVATE_ATTRIBUTES:
            name = node.attr + ("=" if isinstance(node.ctx, ast.Store) else "")
        elif isinstance(node, ast.Name) and node.id in PRIVATE_NAMES:
            name = node.id
        elif isinstance(node, ast.ImportFrom) and node.module in PRIVATE_MODULES:
            name = node.module
        elif isinstance(node, ast.Constant) and node.value in PRIVATE_STRINGS:
            # getattr(node, "_time_source") or importlib.import_module("rclpy.impl...")
            name = f"'{node.value}'"
        if name:
            found.append(f"{path.relative_to(REPO)}:{node.lineno}: {name}")
    return found


def python_files() -> list[Path]:
    return sorted(
        p
        for top in ("precision_stage_ros", "test", "benchmarks")
        for p in (REPO / top).rglob("*.py")
        if p != THE_MODULE and p != Path(__file__)
    )


def test_no_file_but_the_one_module_uses_private_rclpy():
    assert [use for path in python_files() for use in uses(path)] == []


def test_the_one_module_reads_private_state_and_writes_none():
    found = uses(THE_MODULE)
    assert found, "the scan finds nothing in the module that holds the private API"
    assert [use for use in found if use.endswith("=")] == []


def test_the_finder_sees_a_read_a_write_and_an_import(tmp_path):
    # The scan above proves nothing if it cannot see a use: shown on a file made for it.
    probe = REPO / "test" / "ros" / "_probe_private.py"
    probe.write_text(
        "from rclpy.impl.implementation_singleton import rclpy_implementation\n"
        "x = node._parameters\n"
        "node._parameter_overrides = {}\n"
        "sub.handle.take_message\n"
    )
    try:
        names = [use.split(": ")[1] for use in uses(probe)]
    finally:
        probe.unlink()
    assert names == [
        "rclpy.impl.implementation_singleton",
        "_parameters",
        "_parameter_overrides=",
        "handle",
    ]


def test_this_rclpy_has_every_fast_path():
    # The distros tested (Jazzy, Kilted) have all of them; a fallback is for others.
    assert rclpy_private.MISSING == ()


# A process whose rclpy lacks the names given (comma-separated in argv[1]): the C
# extension the module reads is swapped, while it is imported, for a view of it that
# hides them (rclpy's own modules keep the real one). Then the fast paths' users: a
# serialized message published and taken back through the module's wait set, and the
# node's sim-time clock set through its follower.
FALLBACK_PROBE = r"""
import importlib, json, sys
import rclpy
from rclpy.guard_condition import GuardCondition
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import UInt64

hidden = set(filter(None, sys.argv[1].split(",")))
singleton = importlib.import_module("rclpy.impl.implementation_singleton")
real = singleton.rclpy_implementation


class Without:
    def __init__(self, inner, prefix):
        self._inner, self._prefix = inner, prefix

    def __getattr__(self, name):
        if self._prefix + name in hidden:
            raise AttributeError(name)
        value = getattr(self._inner, name)
        if not self._prefix and name in ("Publisher", "Clock", "Subscription", "Service",
                                         "WaitSet"):
            return Without(value, name + ".")
        return value

    def __call__(self, *args, **kwargs):
        return self._inner(*args, **kwargs)


# rclpy's modules bind the extension when first imported: each the module imports is
# imported before the swap, and none may have bound the view.
for name in ("clock", "clock_type", "context", "guard_condition", "node", "parameter",
             "publisher", "service", "subscription", "time"):
    importlib.import_module("rclpy." + name)
singleton.rclpy_implementation = Without(real, "")
try:
    from precision_stage_ros.ros import rclpy_private
finally:
    singleton.rclpy_implementation = real
bound = [n for n, m in list(sys.modules.items())
         if n.startswith("rclpy") and isinstance(getattr(m, "_rclpy", None), Without)]
assert not bound, f"rclpy's own modules took the view: {bound}"

rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node(
    "fallback_probe", parameter_overrides=[Parameter("use_sim_time", value=True)]
)
publisher = node.create_publisher(UInt64, "fallback_probe", 10)
subscription = node.create_subscription(UInt64, "fallback_probe", lambda m: None, 10, raw=True)
waits = rclpy_private.WaitSet(
    node.context, [subscription], [], GuardCondition(None, None, node.context)
)
for _ in range(1000):  # matched within the process; up to 10 s, a no-hang guard
    if publisher.get_subscription_count():
        break
    waits.wait(10_000_000)
publish, take = rclpy_private.raw_publish(publisher), rclpy_private.taker(subscription)
for k in (1, 2, 3):
    publish(serialize_message(UInt64(data=k)))
taken = []
for _ in range(500):  # up to 5 s; a no-hang guard
    if len(taken) == 3:
        break
    if waits.wait(10_000_000):
        message = take()
        while message is not None:
            taken.append(message)
            message = take()
rclpy_private.detach_time_source(node)
follow = rclpy_private.sim_time_follower(node)
follow(123_456_789_012)
now_ns = node.get_clock().now().nanoseconds
node.destroy_node()
rclpy.shutdown()
print(json.dumps({"missing": list(rclpy_private.MISSING), "now_ns": now_ns,
                  "taken": [bytes(m).hex() for m in taken],
                  "sent": [serialize_message(UInt64(data=k)).hex() for k in (1, 2, 3)]}))
"""

FALLBACKS = ("Clock.set_ros_time_override", "Publisher.publish_raw", "rcl_time_point_t")


def run_fallback_probe(env: dict, hidden: tuple[str, ...]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", FALLBACK_PROBE, ",".join(hidden)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.ros
@pytest.mark.parametrize(
    "hidden", [(), FALLBACKS, ("Publisher.publish_raw",), ("rcl_time_point_t",)]
)
def test_where_a_fast_path_is_missing_the_public_api_does_the_same(nodes, hidden):
    done = run_fallback_probe(nodes.env, hidden)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["missing"] == sorted(hidden)
    # What was published is what was taken, byte for byte, and the clock reads the
    # stamp it was given, whichever path did it.
    assert result["taken"] == result["sent"]
    assert result["now_ns"] == 123_456_789_012


@pytest.mark.parametrize(
    ("hidden", "named"),
    [
        (("WaitSet",), "WaitSet, WaitSet.add_subscription"),
        (("Subscription.take_message",), "Subscription.take_message"),
        (("Service.service_take_request", "RCLError"), "RCLError, Service.service_take_request"),
    ],
)
def test_without_what_no_public_api_replaces_the_import_fails_naming_it(hidden, named):
    done = run_fallback_probe({**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, hidden)
    assert done.returncode != 0
    assert f"ImportError: this rclpy lacks what the lock-step nodes need: {named}" in done.stderr
