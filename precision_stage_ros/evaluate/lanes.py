"""Two scenarios per pass of the kernel's sample loop, each on its own symbols.

One scenario's sample is a chain: the encoder reads the position the plant's last
step made, the law's force needs the estimates, the plant's step needs the force.
Its libm calls and divisions wait on each other, and the processor has little else
to do meanwhile. Two independent scenarios written into one loop body give it that
work: lane ``a``'s statements for sample k, then lane ``b``'s, each lane the very
statements of the one-scenario loop with its symbols renamed (``x`` is ``x__a`` and
``x__b``), so every row keeps its bits. Measured 2026-12-22 on the benchmark's
rows, one process, CPU time beside CI: 1.29 times the one-lane kernel (four lanes
1.32, not worth twice the code).

A lane that needs the supervisor stops where the one-lane loop breaks (its
``status`` set, its outputs after that sample unwritten) and the other lane runs on:
each ``if …: <bail>; break`` becomes ``if …: <bail>; live = False`` with the rest of
the sample in its ``else``.
"""

from __future__ import annotations

import ast
from collections.abc import Sequence

from ..model import codegen

LANES = ("a", "b")
"""The lanes' suffixes: two (see the module's text for four)."""
KEEP = frozenset({"k", "i"})
"""Loop counters every lane shares."""
LIVE = "live"
"""A lane's flag: it has not bailed (``live__a``, ``live__b``)."""


def _stored(statements: Sequence[ast.stmt]) -> set[str]:
    return {
        node.id
        for statement in statements
        for node in ast.walk(statement)
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store)
    }


def _all_names(statements: Sequence[ast.stmt]) -> set[str]:
    return {
        node.id
        for statement in statements
        for node in ast.walk(statement)
        if isinstance(node, ast.Name)
    }


def _parse(lines: Sequence[str]) -> list[ast.stmt]:
    return ast.parse("\n".join(lines)).body


def _stop(live: str) -> ast.stmt:
    return ast.parse(f"{live} = False").body[0]


def _without_breaks(statements: Sequence[ast.stmt], live: str) -> list[ast.stmt]:
    """The sample with each top-level ``if …: …; break`` ending the lane instead."""
    out: list[ast.stmt] = []
    for at, statement in enumerate(statements):
        if (
            isinstance(statement, ast.If)
            and statement.body
            and isinstance(statement.body[-1], ast.Break)
        ):
            if statement.orelse:
                raise ValueError("a bailing `if` with an `else` has no lane form")
            rest = _without_breaks(statements[at + 1 :], live)
            out.append(
                ast.If(
                    test=statement.test,
                    body=[*statement.body[:-1], _stop(live)],
                    orelse=rest,
                )
            )
            return out
        out.append(statement)
    return out


def paired_loop(
    per_scenario: Sequence[str],
    sample: Sequence[str],
    final: Sequence[str],
    *,
    per_pair: Sequence[str] = (),
    each_sample: Sequence[str] = (),
) -> list[str]:
    """The kernel's loop over its scenarios two at a time, at the function's depth:
    ``per_scenario`` (the row's loads and the state at t = 0), ``sample`` (sample k,
    its bails ending in ``break``) and ``final`` (after the samples) are the
    one-lane loop's, over ``n``; scenarios ``n0`` and ``n0 + 1`` run side by side.
    ``per_pair`` (once a pair, after its lanes' set-up) and ``each_sample`` (at the
    top of sample k, before either lane) are the pair's own, not renamed: what both
    lanes read (a block of the shared terms' table); a lane's names all carry its
    suffix, so these never meet them."""
    setup, body, tail = _parse(per_scenario), _parse(sample), _parse(final)
    everything = [*setup, *body, *tail]
    taken = _all_names(everything)
    if LIVE in taken:
        raise ValueError(f"the lanes' flag {LIVE!r} is a name of the kernel already")
    names = (_stored(everything) | {"n", LIVE}) - KEEP
    lane_body = _without_breaks(body, LIVE)
    if any(isinstance(node, ast.Break) for s in lane_body for node in ast.walk(s)):
        raise ValueError("a `break` the lanes cannot turn into a lane's end")
    one = (_indented(setup, 2), _indented(lane_body, 4), _indented(tail, 2))
    lines = [f"    for n0 in range(0, P.shape[0], {len(LANES)}):"]
    loop: list[str] = []
    ends: list[str] = []
    for offset, suffix in enumerate(LANES):
        mapping = {name: f"{name}__{suffix}" for name in names}
        clash = set(mapping.values()) & taken
        if clash:
            raise ValueError(f"lane names already in the kernel: {sorted(clash)}")
        # By the text, a hundredth of the time of renaming copies of the trees (0.27 s
        # a kernel, which every worker of a sweep paid, measured 2026-12-22).
        lane_setup, lane_sample, lane_tail = (codegen.renamed(part, mapping) for part in one)
        live = f"{LIVE}__{suffix}"
        # An odd last scenario fills both lanes: the same statements on the same row
        # write the same values twice (a third copy of the loop for it alone doubled
        # the compile time).
        lines.append(f"        n__{suffix} = min(n0 + {offset}, P.shape[0] - 1)")
        lines += lane_setup
        lines.append(f"        {live} = True")
        loop.append(f"            if {live}:")
        loop += lane_sample
        ends += lane_tail
    alive = " or ".join(f"{LIVE}__{suffix}" for suffix in LANES)
    lines += codegen.indent(per_pair, 2)
    lines.append("        for k in range(samples):")
    lines += codegen.indent(each_sample, 3)
    lines += loop
    lines += [f"            if not ({alive}):", "                break"]
    lines += ends
    return lines


def _indented(statements: Sequence[ast.stmt], depth: int) -> list[str]:
    pad = "    " * depth
    return [
        pad + line
        for s in statements
        for line in ast.unparse(ast.fix_missing_locations(s)).split("\n")
    ]
