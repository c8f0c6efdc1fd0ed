"""The README's command synopsis is the parsers' (app/cli.py's synopsis), and lists
every command (issue 28: it had lost `play` and `layout`)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from precision_stage_ros.app.cli import build_parser, synopsis, write_synopsis
from precision_stage_ros.app.commands import NAMES

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["README.md", "docs/cli.md"])
def test_the_synopsis_is_the_parsers(name):
    text = (REPO / name).read_text()
    assert write_synopsis(text) == text, f"{name}'s synopsis is stale: run `make generate`"


def test_the_synopsis_has_every_command_once_in_order():
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert tuple(sub.choices) == NAMES
    names = [line.split()[1] for line in synopsis().splitlines()]
    assert names == list(NAMES)
    # Each line is the command's own usage: every option it declares is there.
    for line, (name, command) in zip(synopsis().splitlines(), sub.choices.items(), strict=True):
        for action in command._actions:
            if action.option_strings and "-h" not in action.option_strings:
                assert any(flag in line for flag in action.option_strings), (name, action.dest)
