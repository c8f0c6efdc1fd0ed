"""The terms every scenario of a batch computes alike, computed once per batch.

A sweep's scenarios differ in the plant and the gains, seldom in the reference, the
sensor's noise or the disturbance: ``sin(ref_w_0 * tc)`` is then the same number at
sample k for every scenario of the batch, and the kernel (:mod:`.batch`) would call
libm for it once per scenario. This module finds such terms in the kernel's sample
statements and rewrites each as a load from a table, ``TAB[k, j]``, which the kernel
fills once per batch, before its first scenario, by evaluating the very same
expression over the same inputs: the same double, so every row stays bit for bit its
own ``simulate``.

A term is shared when it is a call of ``sin``, ``cos`` or ``tanh`` (or an expression
holding one) that reads nothing but

- ``k``, and the symbols the batch shares: its parameter columns that have one value
  in every row (``shared``), its fixed symbols and the functions;
- names the sample assigns once, at its top level, from such symbols alone
  (``t = k * dt``, ``noise = …``), never names of the state (assigned at the start,
  or more than once: ``x``, ``previous_qm``, ``th_0``…).

A statement whose whole right-hand side is such a term becomes one load; inside any
other statement, its largest shared sub-expressions do.
"""

from __future__ import annotations

import ast
import functools
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

TABLE = "TAB"
"""The table's name in the kernel: one row per sample, one column per term."""
CALLS = frozenset({"sin", "cos", "tanh"})
"""The libm calls worth a table entry (a product or a sum costs less than its load)."""
FUNCTIONS = frozenset({"sin", "cos", "tanh", "round", "abs", "isfinite", "min", "max"})


@dataclass(frozen=True)
class SharedTerms:
    sample: tuple[str, ...]
    """The sample's statements with the shared terms read from the table."""
    table: tuple[str, ...]
    """Sample k's statements that fill row k of the table (and what they read)."""
    terms: int
    """The table's columns (0: nothing shared; the sample is unchanged)."""


def _reads(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}


def _assigned(statements: Sequence[ast.stmt]) -> Counter[str]:
    count: Counter[str] = Counter()
    for statement in statements:
        for node in ast.walk(statement):
            if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                count[node.id] += 1
    return count


def _has_call(node: ast.AST) -> bool:
    return any(
        isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in CALLS
        for n in ast.walk(node)
    )


def _load(column: int, index: str) -> ast.expr:
    return ast.parse(f"{TABLE}[{index}, {column}]", mode="eval").body


class _Hoister(ast.NodeTransformer):
    """Replaces the largest shared sub-expressions holding a call with table loads."""

    def __init__(self, known: set[str], terms: list[ast.expr], index: str):
        self.known, self.terms, self.index = known, terms, index

    def visit(self, node: ast.AST) -> ast.AST:
        if isinstance(node, ast.expr) and _has_call(node) and _reads(node) <= self.known:
            self.terms.append(node)
            return ast.copy_location(_load(len(self.terms) - 1, self.index), node)
        visited: ast.AST = super().visit(node)
        return visited


@functools.lru_cache(maxsize=64)
def shared_terms(
    start: tuple[str, ...], sample: tuple[str, ...], shared: frozenset[str], index: str = "k"
) -> SharedTerms:
    """``sample``'s statements (after ``start``'s) with the terms that read only
    ``shared`` symbols (and what is computed from them alone) read from the table.
    ``index``: sample k's row of the table (``k``; ``k & 4095`` for a table of 4,096
    rows filled a block at a time), in the loads and in the stores alike."""
    start_body = ast.parse("\n".join(start)).body
    body = ast.parse("\n".join(sample)).body
    start_names = _assigned(start_body)
    count = _assigned(body)
    known = {name for name in {*shared, *FUNCTIONS} if not count[name] and not start_names[name]}
    known.add("k")
    terms: list[ast.expr] = []
    table: list[ast.stmt] = []
    out: list[ast.stmt] = []
    for statement in body:
        target = (
            statement.targets[0].id
            if isinstance(statement, ast.Assign)
            and len(statement.targets) == 1
            and isinstance(statement.targets[0], ast.Name)
            else None
        )
        if (
            target is not None
            and isinstance(statement, ast.Assign)
            and count[target] == 1
            and target not in start_names
            and _reads(statement.value) <= known
        ):
            # Computed from shared symbols alone: the table's part runs it too, and a
            # later term may read it.
            known.add(target)
            table.append(statement)
            if _has_call(statement.value):
                terms.append(statement.value)
                table.append(_store(len(terms) - 1, ast.Name(id=target, ctx=ast.Load()), index))
                out.append(
                    ast.Assign(targets=statement.targets, value=_load(len(terms) - 1, index))
                )
            else:
                out.append(statement)
            continue
        before = len(terms)
        rewritten = _Hoister(known, terms, index).visit(statement)
        table.extend(_store(j, terms[j], index) for j in range(before, len(terms)))
        out.append(rewritten)  # type: ignore[arg-type]
    if not terms:
        return SharedTerms(sample=tuple(sample), table=(), terms=0)
    lines = tuple(ast.unparse(ast.fix_missing_locations(s)) for s in out)
    return SharedTerms(
        sample=tuple(line for s in lines for line in s.split("\n")),
        table=tuple(ast.unparse(ast.fix_missing_locations(s)) for s in table),
        terms=len(terms),
    )


def _store(column: int, value: ast.expr, index: str) -> ast.stmt:
    store = ast.parse(f"{TABLE}[{index}, {column}] = 0.0").body[0]
    assert isinstance(store, ast.Assign)
    store.value = value
    return store
