"""Functions written out from the model's equations (:mod:`.equations`).

An equation block is an ordinary Python function (wrapped in a :class:`Block`),
which the linter, the type checker and an editor read like any other: its
parameters are the symbols it reads (the state, the constants and the sizes), its
body the statements, its ``return`` the symbols it writes. To run it for one
scenario, the body is written out (unrolled) for the scenario's sizes:

- ``for j in range(…)`` whose bounds are sizes: the body once for each j, with j's
  value in its place; ``if <sizes>:`` is kept or dropped (a feature on or off);
- ``name[…]`` where ``name`` is a :data:`Vector` or :data:`Matrix` parameter and the
  index is a number once the loop variables are in: the symbol ``name_<index>``
  (``y[2 * j + 2]`` is ``y_4`` for j = 1, ``phi[i][j]`` is ``phi_0_1``);
- ``total(term for i in range(n))``: the terms as one chain of ``+``, left to right
  (empty, 0.0); ``total(a, (… for i in …), (… for j in …))`` is one chain of them all,
  as Python computes it.

Everything is written out, with the constants bound as globals of the generated
function, because a Python loop over four to ten elements, or an attribute
lookup, costs more than the arithmetic. The text is registered with
:mod:`linecache`, so a traceback shows the generated line.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
import linecache
import math
import operator
import re
import textwrap
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeAlias

Vector: TypeAlias = list[float]
"""A parameter of a block that stands for numbered symbols: ``th[i]`` is ``th_<i>``."""
Matrix: TypeAlias = list[list[float]]
"""Numbered twice: ``phi[i][j]`` is ``phi_<i>_<j>``."""

TWO_PI = 2.0 * math.pi
MATH = {"sin": math.sin, "cos": math.cos, "tanh": math.tanh}
"""The functions the written-out blocks call (``round`` is the builtin: ties to even)."""

_DIMENSIONS = {"Vector": 1, "Matrix": 2}
_CODE: dict[str, Any] = {}  # source → code object: the text depends only on the sizes


def total(*parts: float | Iterable[float]) -> float:
    """Σ of the terms, left to right from the first (what the written-out chain of
    ``+`` computes); a part is one term or an iterable of terms."""
    out: float | None = None
    for part in parts:
        for term in part if isinstance(part, Iterable) else (part,):
            out = term if out is None else out + term
    return 0.0 if out is None else out


@dataclass(frozen=True, eq=False)
class Block:
    """One equation of the model: the lesson's form, and the function that computes it."""

    name: str
    equation: str
    """The equation as the lesson writes it (documentation; shown in the generated text)."""
    function: Callable[..., Any]

    @functools.cached_property
    def _parsed(self) -> tuple[tuple[ast.stmt, ...], dict[str, int]]:
        definition = _definition(self.function)
        arguments = definition.args
        dimensions = {
            a.arg: _DIMENSIONS[a.annotation.id]
            for a in (*arguments.posonlyargs, *arguments.args, *arguments.kwonlyargs)
            if isinstance(a.annotation, ast.Name) and a.annotation.id in _DIMENSIONS
        }
        body = list(definition.body)
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body = body[1:]  # the docstring
        if body and isinstance(body[-1], ast.Return):
            body = body[:-1]  # what the block writes: documentation for the generator
        return tuple(body), dimensions

    def lines(self, sizes: Mapping[str, int]) -> list[str]:
        """The body written out for ``sizes``, one line per simple statement."""
        return list(self._lines(tuple(sorted(sizes.items()))))

    @functools.lru_cache(maxsize=256)  # noqa: B019 (the blocks are module constants)
    def _lines(self, size_items: tuple[tuple[str, int], ...]) -> tuple[str, ...]:
        # Cached: a parameter change at run time writes the functions out again with
        # the same sizes (measured for the benchmark's loop, plant, law and encoder: a
        # first writing-out 14-19 ms, against 5-6 ms with the earlier text templates).
        body, dimensions = self._parsed
        out: list[str] = []
        for statement in _Unroller(dict(size_items), {}, dimensions).statements(body):
            out.extend(ast.unparse(statement).split("\n"))
        return tuple(out)


def _definition(function: Callable[..., Any]) -> ast.FunctionDef:
    """The ``def`` of a module-level function, parsed from its own lines only (measured:
    parsing the three modules of blocks whole took 10 of a first writing-out's 20 ms;
    inspect.getsource tokenizes the file again for each function)."""
    filename = inspect.getsourcefile(function)
    lines = linecache.getlines(filename) if filename else []
    first = function.__code__.co_firstlineno - 1
    if lines[first : first + 1] and lines[first].startswith("def "):
        end = first + 1
        # The body and the signature's continuation are indented; its `) -> …:` is not.
        while end < len(lines) and (
            not lines[end].strip() or lines[end][0] in " \t)" or lines[end].startswith("#")
        ):
            end += 1
        source = "".join(lines[first:end])
    else:  # decorated, nested, or without a file
        source = textwrap.dedent(inspect.getsource(function))
    definition = ast.parse(source).body[0]
    assert isinstance(definition, ast.FunctionDef)
    return definition


_OPERATORS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.FloorDiv: operator.floordiv,
    ast.Mod: operator.mod,
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
}


def _value(node: ast.expr, names: Mapping[str, int]) -> Any:
    """The value of an expression over sizes and loop variables only: integer arithmetic,
    comparisons, ``and``/``or``/``not`` and ``range(…)`` (evaluated here: compiling each
    index cost more than the rest of the writing out)."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        return names[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
        return _OPERATORS[type(node.op)](_value(node.left, names), _value(node.right, names))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.Not)):
        value = _value(node.operand, names)
        return -value if isinstance(node.op, ast.USub) else not value
    if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _OPERATORS:
        compare = _OPERATORS[type(node.ops[0])]
        return compare(_value(node.left, names), _value(node.comparators[0], names))
    if isinstance(node, ast.BoolOp):
        values = [_value(v, names) for v in node.values]
        return all(values) if isinstance(node.op, ast.And) else any(values)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "range":
        return range(*(_value(arg, names) for arg in node.args))
    raise SyntaxError(f"{ast.unparse(node)}: not an expression of sizes")


def _only(node: ast.AST, names: Mapping[str, int]) -> bool:
    """Whether ``node`` reads nothing but ``names`` (and ``range``)."""
    return all(n.id in names or n.id == "range" for n in ast.walk(node) if isinstance(n, ast.Name))


def _generator(node: ast.expr) -> tuple[str, ast.expr, ast.expr] | None:
    """(variable, iterable, term) of ``(term for variable in iterable)``."""
    if not (isinstance(node, ast.GeneratorExp) and len(node.generators) == 1):
        return None
    loop = node.generators[0]
    if loop.ifs or not isinstance(loop.target, ast.Name):
        raise SyntaxError(f"{ast.unparse(node)}: one loop variable, no condition")
    return loop.target.id, loop.iter, node.elt


def _rebuilt(node: ast.AST, fields: Mapping[str, Any]) -> Any:
    """A node like ``node`` with ``fields`` (and its line numbers, which unparsing reads)."""
    new = node.__class__(**fields)
    for name in node._attributes:
        if hasattr(node, name):
            setattr(new, name, getattr(node, name))
    return new


class _Unroller:
    """Writes statements out for sizes and loop variables. It never changes the block's
    own syntax tree: a node that changes is rebuilt, one that does not is shared (copying
    the trees first took more than half of a first writing-out)."""

    def __init__(
        self, sizes: Mapping[str, int], bound: Mapping[str, int], dimensions: Mapping[str, int]
    ):
        self.sizes = sizes
        self.bound = bound  # the loop variables' values
        self.dimensions = dict(dimensions)

    def _with(self, variable: str, value: int) -> _Unroller:
        return _Unroller(self.sizes, {**self.bound, variable: value}, self.dimensions)

    def _static(self, node: ast.expr) -> bool:
        return _only(node, {**self.sizes, **self.bound})

    def _range(self, node: ast.expr) -> Sequence[int]:
        if not self._static(node):
            raise SyntaxError(f"{ast.unparse(node)}: a loop's bounds must be sizes")
        values = _value(node, {**self.sizes, **self.bound})
        assert isinstance(values, range)
        return values

    def statements(self, body: Sequence[ast.stmt]) -> list[ast.stmt]:
        out: list[ast.stmt] = []
        for statement in body:
            if isinstance(statement, ast.For) and isinstance(statement.target, ast.Name):
                for value in self._range(statement.iter):
                    out += self._with(statement.target.id, value).statements(statement.body)
            elif isinstance(statement, ast.If) and self._static(statement.test):
                on = _value(statement.test, {**self.sizes, **self.bound})
                out += self.statements(statement.body if on else statement.orelse)
            elif isinstance(statement, ast.If):
                fields = {
                    "test": self.visit(statement.test),
                    "body": self.statements(statement.body),
                    "orelse": self.statements(statement.orelse),
                }
                out.append(_rebuilt(statement, fields))
            else:
                out.append(self.visit(statement))
        return out

    def visit(self, node: Any) -> Any:
        method = getattr(self, "visit_" + node.__class__.__name__, None)
        return method(node) if method is not None else self._children(node)

    def _children(self, node: ast.AST) -> Any:
        fields: dict[str, Any] = {}
        changed = False
        for name in node._fields:
            value = getattr(node, name, None)
            if isinstance(value, list):
                new: Any = [self.visit(v) if isinstance(v, ast.AST) else v for v in value]
                changed = changed or any(a is not b for a, b in zip(new, value))
            elif isinstance(value, ast.AST):
                new = self.visit(value)
                changed = changed or new is not value
            else:
                new = value
            fields[name] = new
        return _rebuilt(node, fields) if changed else node

    def visit_Name(self, node: ast.Name) -> ast.expr:
        if node.id in self.bound:
            return ast.Constant(self.bound[node.id])
        return node

    def visit_Subscript(self, node: ast.Subscript) -> ast.expr:
        node = self._children(node)
        assert isinstance(node, ast.Subscript)
        base = node.value
        if not (isinstance(base, ast.Name) and base.id in self.dimensions):
            return node
        if not _only(node.slice, {}):
            raise SyntaxError(f"{ast.unparse(node)}: a symbol's index must be a number")
        name = f"{base.id}_{_value(node.slice, {})}"
        if self.dimensions[base.id] > 1:
            self.dimensions[name] = self.dimensions[base.id] - 1
        return ast.Name(name, node.ctx)

    def visit_Call(self, node: ast.Call) -> ast.expr:
        if not (isinstance(node.func, ast.Name) and node.func.id == "total"):
            kept: ast.expr = self._children(node)
            return kept
        terms: list[ast.expr] = []
        for part in node.args:
            parts = _generator(part)
            if parts is None:
                terms.append(self.visit(part))
                continue
            variable, iterable, term = parts
            terms += [self._with(variable, value).visit(term) for value in self._range(iterable)]
        if not terms:
            return ast.Constant(0.0)
        out = terms[0]
        for term in terms[1:]:
            out = ast.BinOp(out, ast.Add(), term)
        return out


def names(prefix: str, count: int) -> str:
    """``th_0, th_1, …``: the symbols of a :data:`Vector` parameter, written out."""
    return ", ".join(f"{prefix}_{i}" for i in range(count))


def statements(blocks: Sequence[Block], sizes: Mapping[str, int]) -> list[str]:
    """The blocks' statements written out for ``sizes``, one per line (compound
    statements keep their own indented lines)."""
    out: list[str] = []
    for one in blocks:
        lines = one.lines(sizes)
        # A block whose statements all repeat zero times (a feature that is off)
        # leaves nothing behind, not even its heading.
        if lines:
            out.append(f"# {one.name}: {one.equation}")
            out.extend(lines)
    return out


def renamed(lines: Sequence[str], names: Mapping[str, str]) -> list[str]:
    """``lines`` with each whole symbol in ``names`` replaced (``x`` but not ``x0``, nor
    an attribute: ``P.shape`` keeps its ``shape``)."""
    if not names:
        return list(lines)
    pattern = re.compile(r"(?<![.\w])(" + "|".join(map(re.escape, names)) + r")\b")
    return [
        line if line.lstrip().startswith("#") else pattern.sub(lambda m: names[m.group(1)], line)
        for line in lines
    ]


def function(
    name: str,
    args: Sequence[str],
    blocks: Sequence[Block],
    returns: str,
    *,
    constants: Mapping[str, object],
    sizes: Mapping[str, int],
    prologue: Sequence[str] = (),
) -> Callable[..., Any]:
    """``def name(*args)``: the prologue, the blocks' statements, ``return returns``."""
    lines = [f"def {name}({', '.join(args)}):"]
    lines += indent(prologue, 1)
    lines += indent(statements(blocks, sizes), 1)
    lines.append(f"    return {returns}")
    return compile_function(name, lines, constants)


def indent(lines: Sequence[str], depth: int) -> list[str]:
    pad = "    " * depth
    return [pad + line if line else line for line in lines]


def compile_function(
    name: str, source_lines: Sequence[str], constants: Mapping[str, object]
) -> Callable[..., Any]:
    """Compile ``source_lines`` (a whole ``def name(...)``) with ``constants`` as
    its globals; its text is kept in :mod:`linecache` under a name of its own."""
    source = "\n".join(source_lines) + "\n"
    code = _CODE.get(source)
    if code is None:
        digest = hashlib.sha1(source.encode()).hexdigest()[:12]
        filename = f"<precision_stage_ros generated {name} {digest}>"
        linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
        code = _CODE[source] = compile(source, filename, "exec")
    namespace: dict[str, object] = dict(constants)
    exec(code, namespace)
    function = namespace[name]
    assert callable(function)
    return function


def source_of(function: Callable[..., Any]) -> str:
    """The generated text of a function made by :func:`compile_function`."""
    return "".join(linecache.getlines(function.__code__.co_filename))
