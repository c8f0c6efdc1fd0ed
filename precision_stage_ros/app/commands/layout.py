"""``precision-stage layout``: the Foxglove layout: print or --write it, or check a layout file
against the topics and fields the nodes publish.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ...io.files import open_output
from ...params.config import load_scenario
from .common import (
    EXIT_FAILURE,
    EXIT_OK,
    add_overwrite,
)


def run(args: argparse.Namespace) -> int:
    from ...io.foxglove_layout import check_layout, layout_text, read_layout

    params_file = Path(args.params_file) if args.params_file else None
    names = load_scenario(params_file).controller.estimate_names
    if args.file is None:
        text = layout_text(names)
        if args.write:
            with open_output(Path(args.write), "layout") as out:
                out.write(text)
            print(f"wrote {args.write}")
        else:
            sys.stdout.write(text)
        return EXIT_OK
    problems = check_layout(read_layout(args.file), names)
    for problem in problems:
        print(f"FAIL {problem}")
    if problems:
        print(
            f"error: layout {args.file!r}: {len(problems)} path(s) name what no node publishes",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    print(f"PASS {args.file}: every topic and field it names exists")
    return EXIT_OK


def add_parser(sub: Any) -> None:
    lay = sub.add_parser(
        "layout",
        help="the Foxglove layout: print or --write it, or check a layout file against "
        "the topics and fields the nodes publish",
    )
    lay.add_argument("file", nargs="?", help="a layout to check (default: print the layout)")
    lay.add_argument("--write", metavar="F", help="write the layout to F")
    add_overwrite(lay)
    lay.add_argument(
        "--params-file",
        metavar="F",
        help="the scenario whose estimates it plots (default: the bundled benchmark)",
    )
    lay.set_defaults(func=run)
