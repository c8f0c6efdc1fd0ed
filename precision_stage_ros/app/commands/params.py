"""``precision-stage params``: print the parameter tables (Markdown)."""

from __future__ import annotations

import argparse
from typing import Any

from ...params.schema import SCHEMAS, markdown_table
from .common import (
    EXIT_OK,
)


def run(args: argparse.Namespace) -> int:
    nodes = [args.node] if args.node else list(SCHEMAS)
    print("\n\n".join(markdown_table(node, SCHEMAS[node]) for node in nodes))
    return EXIT_OK


def add_parser(sub: Any) -> None:
    par = sub.add_parser("params", help="print the parameter tables (Markdown)")
    par.add_argument("node", nargs="?", choices=sorted(SCHEMAS))
    par.set_defaults(func=run)
