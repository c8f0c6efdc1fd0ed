"""``precision-stage param``: list, get or set a running node's parameters (what `ros2 param`
does).
"""

from __future__ import annotations

import argparse
from typing import Any

from .common import (
    EXIT_OK,
    ros_tool,
)


def run(args: argparse.Namespace) -> int:
    for line in ros_tool().param_command(
        args.action, args.node, args.name, args.value, timeout_s=args.timeout
    ):
        print(line, flush=True)  # out before the session leaves the graph
    return EXIT_OK


def add_parser(sub: Any) -> None:
    live = sub.add_parser(
        "param", help="list, get or set a running node's parameters (what `ros2 param` does)"
    )
    live.add_argument("action", choices=("list", "get", "set"))
    live.add_argument("node", metavar="NODE", help="e.g. controller or /axis1/controller")
    live.add_argument("name", metavar="NAME", nargs="?")
    live.add_argument(
        "value",
        metavar="VALUE",
        nargs="?",
        help="YAML, as for ros2 param set: 70, [0.5, 10.0, ...], fixed",
    )
    live.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="how long to wait for the node (default 5 s)",
    )
    live.set_defaults(func=run)
