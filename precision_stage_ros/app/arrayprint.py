"""``str(numpy.array(values))`` for a short vector of floats, without numpy.

``simulate`` prints the final estimates as the lesson's program does, through
numpy's array printing. Importing numpy takes about a quarter of the command's
time, and nothing else on that path needs it, so this module writes the same
text: numpy's defaults (8 digits, shortest round-trip digits, scientific notation
when a magnitude is below 1e-4 or at least 1e8 or the largest is over 1000 times
the smallest, columns padded alike, lines wrapped at 75 characters). Anything it
does not cover (non-finite values, an empty or long vector) is left to numpy
itself, and so are subnormal values, whose digits numpy's Dragon4 chooses otherwise.
``test/app/test_arrayprint.py`` compares it with numpy on random vectors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from decimal import Decimal

PRECISION = 8  # numpy's default print precision
LINE_WIDTH = 75  # numpy's default line width
SUMMARY_THRESHOLD = 1000  # numpy summarises longer arrays ("...")
SMALLEST_NORMAL = 2.2250738585072014e-308  # numpy prints subnormals with other digits


def array_str(values: Sequence[float]) -> str:
    """The text of ``str(numpy.array(values, dtype=float))``."""
    floats = [float(v) for v in values]
    if (
        not floats
        or len(floats) > SUMMARY_THRESHOLD
        or not all(math.isfinite(v) and (v == 0.0 or abs(v) >= SMALLEST_NORMAL) for v in floats)
    ):
        import numpy as np

        return str(np.array(floats, dtype=float))
    words = _scientific(floats) if _needs_scientific(floats) else _positional(floats)
    return _wrap(words)


def _needs_scientific(values: list[float]) -> bool:
    magnitudes = [abs(v) for v in values if v != 0.0]
    if not magnitudes:
        return False
    largest, smallest = max(magnitudes), min(magnitudes)
    return largest >= 1e8 or smallest < 1e-4 or largest / smallest > 1000.0


def _shortest(value: float) -> tuple[tuple[int, ...], int]:
    """Digits and exponent of the shortest decimal that reads back as |value|."""
    sign, digits, exponent = Decimal(repr(abs(value))).normalize().as_tuple()
    assert isinstance(exponent, int)
    return tuple(digits), exponent


def _sign(value: float) -> str:
    return "-" if math.copysign(1.0, value) < 0 else ""


def _positional_text(value: float) -> str:
    """Shortest digits, cut (rounded) at PRECISION decimals; '.' always shown."""
    digits, exponent = _shortest(value)
    if -exponent > PRECISION:
        text = f"{abs(value):.{PRECISION}f}".rstrip("0")
    else:
        text = format(Decimal((0, digits, exponent)), "f")
        if "." not in text:
            text += "."
    return _sign(value) + text


def _positional(values: list[float]) -> list[str]:
    texts = [_positional_text(v) for v in values]
    parts = [t.split(".") for t in texts]
    pad_left = max(len(i) for i, _ in parts)
    pad_right = max(len(f) for _, f in parts)
    return [f"{i:>{pad_left}}.{f:<{pad_right}}" for i, f in parts]


def _mantissa_exponent(value: float, precision: int) -> tuple[str, str, int]:
    """(integer digit, fraction digits, exponent): shortest, cut at ``precision``."""
    digits, exponent = _shortest(value)
    if len(digits) - 1 > precision:
        mantissa, exp_text = f"{abs(value):.{precision}e}".split("e")
        whole, _, fraction = mantissa.partition(".")
        return whole, fraction.rstrip("0"), int(exp_text)
    whole, fraction = str(digits[0]), "".join(map(str, digits[1:]))
    return whole, fraction, exponent + len(digits) - 1 if digits != (0,) else 0


def _scientific(values: list[float]) -> list[str]:
    first = [_mantissa_exponent(v, PRECISION) for v in values]
    precision = max(len(fraction) for _, fraction, _ in first)
    exp_digits = max(2, *(len(str(abs(e))) for _, _, e in first))
    parts = []
    for value in values:
        whole, fraction, exponent = _mantissa_exponent(value, precision)
        exp_sign = "-" if exponent < 0 else "+"
        parts.append(
            (
                _sign(value) + whole,
                fraction.ljust(precision, "0"),
                f"e{exp_sign}{abs(exponent):0{exp_digits}d}",
            )
        )
    pad_left = max(len(whole) for whole, _, _ in parts)
    return [f"{whole:>{pad_left}}.{fraction}{exp}" for whole, fraction, exp in parts]


def _wrap(words: list[str]) -> str:
    """numpy's one-dimensional layout: '[', words joined by ' ', wrapped lines
    indented by one space, ']'."""
    indent = " "
    width = LINE_WIDTH - len("]")
    text, line = "", indent
    for i, word in enumerate(words):
        if len(line) + len(word) > width and len(line) > len(indent):
            text += line.rstrip() + "\n"
            line = indent
        line += word
        if i < len(words) - 1:
            line += " "
    text += line
    return "[" + text[len(indent) :] + "]"
