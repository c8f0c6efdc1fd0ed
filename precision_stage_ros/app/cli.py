"""The ``precision-stage`` command: the sub-commands of app/commands/, assembled.

Every sub-command returns an exit code. A user mistake (bad file, bad value)
prints one ``error: ...`` line and exits 2, without a traceback.
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from ..errors import DamagedLog, PrecisionStageError
from .commands import NAMES
from .commands.common import (
    EXIT_OK,
    EXIT_USAGE,
    Terminated,
    refuse_existing_outputs,
)


class _Parser(argparse.ArgumentParser):
    """No abbreviated options: ``verify --set X`` must be refused, not taken as
    ``--settling-time X`` (verify has no --set; argparse would accept the prefix)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="precision-stage", description="Adaptive control of a high-precision motion stage."
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )
    for name in NAMES:
        importlib.import_module(f".commands.{name}", __package__).add_parser(sub)
    return parser


SYNOPSIS_BEGIN = "```sh"
SYNOPSIS_MARK = "<!-- the synopsis below is generated from the parsers: make generate -->"


def synopsis() -> str:
    """One line per command, its usage as argparse writes it (unwrapped, without -h):
    the synopsis in README.md and docs/cli.md, which test/app/test_cli_synopsis.py keeps
    equal to this."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    rows = []
    for command in sub.choices.values():
        command.formatter_class = _unwrapped
        usage = command.format_usage().removeprefix("usage: ").replace(" [-h]", "", 1)
        _prog, name, *options = " ".join(usage.split()).split(" ", 2)
        rows.append((name, options[0] if options else ""))
    width = max(len(name) for name, _ in rows)
    return "\n".join(
        f"precision-stage {name:<{width}} {options}".rstrip() for name, options in rows
    )


def _unwrapped(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=10_000)


def write_synopsis(readme: str) -> str:
    """The document (README.md, docs/cli.md) with its synopsis block (the ```sh block
    after SYNOPSIS_MARK) made :func:`synopsis`'s."""
    head, mark, rest = readme.partition(SYNOPSIS_MARK)
    if not mark:
        raise PrecisionStageError(f"the document has no {SYNOPSIS_MARK!r}")
    start = rest.index(SYNOPSIS_BEGIN)
    end = rest.index("```", start + len(SYNOPSIS_BEGIN))
    return head + mark + rest[:start] + SYNOPSIS_BEGIN + "\n" + synopsis() + "\n" + rest[end:]


def main(argv: Sequence[str] | None = None) -> int:
    # SIGUSR1 prints where every thread is, as the nodes do (ros.lifecycle.run_node): a
    # `play` or `benchmark` that seems stuck can be asked where (seen on fresh-clone
    # CI: a `play --drive` that did not end in 120 s, killed by the test's SIGUSR1,
    # which printed nothing). To the process's own stderr, file descriptor 2, as
    # ros.lifecycle.shutdown's watchdog: when main is called in a process that captures
    # sys.stderr, that has no file descriptor.
    faulthandler.register(signal.SIGUSR1, file=2, all_threads=True)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        refuse_existing_outputs(args)
        return int(args.func(args))
    except DamagedLog as exc:
        hint = (
            "; --skip-damaged reads the rest, leaving the damaged part out"
            if getattr(args, "skip_damaged", True) is False
            else ""
        )
        print(f"error: {exc}{hint}", file=sys.stderr)
        return EXIT_USAGE
    except PrecisionStageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Terminated as exc:
        print(f"error: stopped by {exc}", file=sys.stderr)
        return 128 + exc.signum
    except BrokenPipeError:
        # `precision-stage ... | head`: the reader left; that is not an error.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
