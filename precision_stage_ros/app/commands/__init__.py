"""The ``precision-stage`` sub-commands, one module each: ``add_parser(sub)`` declares
the command's options, ``run(args)`` does it and returns the exit code. ``app/cli.py``
only assembles them (in the order of :data:`NAMES`, the order ``--help`` lists them)."""

from __future__ import annotations

NAMES = (
    "simulate",
    "benchmark",
    "analyze",
    "sweep",
    "commission",
    "check",
    "frf",
    "verify",
    "compare",
    "replay",
    "layout",
    "params",
    "param",
    "call",
    "play",
)
