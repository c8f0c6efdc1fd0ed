"""Functions written out from the model's equations (:mod:`.equations`).

An equation block is a list of Python statements over named symbols, with two
notations for what repeats with the scenario's sizes (harmonics, reference and
noise terms, estimates):

- ``for j in ripple: <statement>; <statement>`` — the statements, once for each
  j (1-based for harmonics, 0-based for the rest; see :data:`.equations.SIZES`),
  with ``{expression}`` replaced by its value: ``y_{2*j+2}`` is ``y_4`` for j = 1;
- ``Σ⟨i in reference: <term>⟩`` — the sum of the term over i, left to right, as
  a flat chain of ``+`` (an empty sum drops out of the chain; alone it is 0.0);
- ``List⟨i in estimates: <term>⟩`` — the terms separated by commas.

Everything is written out (unrolled) with the constants bound as globals of the
generated function, because a Python loop over four to ten elements, or an
attribute lookup, costs more than the arithmetic. The text is registered with
:mod:`linecache`, so a traceback shows the generated line.
"""

from __future__ import annotations

import hashlib
import linecache
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

_REPEAT = re.compile(r"(Σ|List)⟨(\w+) in (\w+): ([^⟩]*)⟩")
_FIELD = re.compile(r"\{([^{}]+)\}")
_EMPTY = "∅"
_CODE: dict[str, Any] = {}  # source → code object: the text depends only on the sizes


@dataclass(frozen=True)
class Block:
    """One equation of the model, as the statements that compute it."""

    name: str
    equation: str
    """The equation as the lesson writes it (documentation; shown in the golden text)."""
    statements: tuple[str, ...]


def _fill(template: str, index: str, value: int) -> str:
    return _FIELD.sub(lambda m: str(eval(m.group(1), {index: value})), template)


def _indices(size_name: str, sizes: Mapping[str, int]) -> range:
    count = sizes[size_name]
    # Harmonics are numbered from 1 as in the lesson (a_s,1 …); the rest from 0.
    return range(1, count + 1) if size_name in ("ripple", "harmonics") else range(count)


def _expand_sums(text: str, sizes: Mapping[str, int]) -> str:
    def one(match: re.Match[str]) -> str:
        kind, index, size_name, term = match.groups()
        terms = [_fill(term, index, i) for i in _indices(size_name, sizes)]
        if kind == "List":
            return ", ".join(terms)
        return " + ".join(terms) if terms else _EMPTY

    text = _REPEAT.sub(one, text)
    if _EMPTY in text:
        text = text.replace(f" + {_EMPTY}", "").replace(f"{_EMPTY} + ", "")
        text = text.replace(_EMPTY, "0.0")
    return text


def statements(blocks: Sequence[Block], sizes: Mapping[str, int]) -> list[str]:
    """The blocks' statements written out for ``sizes``, one per line (compound
    statements keep their own indented lines)."""
    out: list[str] = []
    for block in blocks:
        lines: list[str] = []
        for statement in block.statements:
            head, _, body = statement.partition(": ")
            match = re.fullmatch(r"for (\w+) in (\w+)", head)
            if match is None:
                lines.extend(_expand_sums(statement, sizes).split("\n"))
                continue
            index, size_name = match.groups()
            for i in _indices(size_name, sizes):
                for part in body.split("; "):
                    lines.append(_expand_sums(_fill(part, index, i), sizes))
        # A block whose statements all repeat zero times (a feature that is off)
        # leaves nothing behind, not even its heading.
        if lines:
            out.append(f"# {block.name}: {block.equation}")
            out.extend(lines)
    return out


def renamed(lines: Sequence[str], names: Mapping[str, str]) -> list[str]:
    """``lines`` with each whole symbol in ``names`` replaced (``x`` but not ``x0``)."""
    if not names:
        return list(lines)
    pattern = re.compile(r"\b(" + "|".join(map(re.escape, names)) + r")\b")
    return [
        line if line.lstrip().startswith("#") else pattern.sub(lambda m: names[m.group(1)], line)
        for line in lines
    ]


def expand(text: str, sizes: Mapping[str, int]) -> str:
    """One line with its Σ⟨…⟩ and List⟨…⟩ written out."""
    return _expand_sums(text, sizes)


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
    lines += indent([expand(line, sizes) for line in prologue], 1)
    lines += indent(statements(blocks, sizes), 1)
    lines.append(f"    return {expand(returns, sizes)}")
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
