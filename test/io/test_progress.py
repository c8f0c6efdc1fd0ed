"""The one progress line: redrawn in place on a terminal, ended once; off a terminal
the choice of each command (every quarter, every update, or nothing)."""

from __future__ import annotations

import io

import pytest

from precision_stage_ros.app.commands.benchmark import RunProgress
from precision_stage_ros.app.sweep import Progress
from precision_stage_ros.io.progress import ProgressLine, bar


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_bar_fills_with_the_share_done():
    assert bar(0.0, 4) == "[    ]" and bar(0.5, 4) == "[##  ]" and bar(1.0, 4) == "[####]"
    assert bar(-1.0, 4) == "[    ]" and bar(7.0, 4) == "[####]"


def test_on_a_terminal_it_redraws_in_place_and_ends_the_line_once():
    out = Terminal()
    line = ProgressLine(out)
    for k in range(5):
        line.show(f"step {k}", k / 4)
    line.end()  # already ended at 100 %
    assert out.getvalue() == "".join(f"\rstep {k}" for k in range(5)) + "\n"
    stopped = Terminal()
    short = ProgressLine(stopped)
    short.show("half", 0.5)
    short.end()
    short.end()
    assert stopped.getvalue() == "\rhalf\n"


@pytest.mark.parametrize(
    ("off_terminal", "expected"),
    [
        ("quarters", ["0/8", "2/8", "4/8", "6/8", "8/8"]),
        ("every", [f"{k}/8" for k in range(9)]),
        ("none", []),
    ],
)
def test_off_a_terminal_it_writes_what_the_command_chose(off_terminal, expected):
    out = io.StringIO()
    line = ProgressLine(out, off_terminal=off_terminal)
    for k in range(9):
        line.show(f"[bar] {k}/8", k / 8, plain=f"{k}/8")
    line.end()
    assert out.getvalue().splitlines() == expected


def test_the_commands_lines(capsys):
    run = RunProgress("adaptive")
    for done in (0, 5_000, 10_000, 15_000, 20_000):
        run(done, 20_000)
    # Not a terminal under pytest: a line at each quarter, without the bar.
    assert capsys.readouterr().err.splitlines() == [
        f"adaptive: {done}/20000 samples" for done in (0, 5_000, 10_000, 15_000, 20_000)
    ]
    out = Terminal()
    sweep = Progress(4, out)
    sweep.advance(2)
    sweep.advance(2)
    drawn = out.getvalue()
    assert drawn.startswith("\rsweep [" + "#" * 15 + " " * 15 + "] 2/4 runs")
    assert drawn.endswith("\n") and drawn.count("\r") == 2 and "4/4 runs" in drawn
    quiet = io.StringIO()
    Progress(4, quiet).advance(4)
    assert quiet.getvalue() == ""
