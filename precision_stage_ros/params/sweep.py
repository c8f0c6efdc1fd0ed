"""What a sweep varies: grids and Monte Carlo draws over the parameter schema.

``--vary stage.mass_kg=0.45:0.95:11`` (11 points from 0.45 to 0.95, ends included)
or ``--vary controller.ks_n_s_per_m=30,55,80`` (the values given) make a grid, the
product of the axes, the first axis slowest. ``--distribution
stage.mass_kg=normal(0.65,0.05)`` with ``--samples N --seed S`` makes N draws:
``normal(mean, sd)``, ``uniform(low, high)``, ``lognormal(mu, sigma)`` (ln x is
normal(mu, sigma)) and ``choice(a, b, ...)``. An element of an array parameter is
named by its index: ``stage.ripple_sin_n[0]``.

Every value is checked against the schema before any work. A distribution whose
support leaves the parameter's range is **truncated** to the range (a draw outside
is drawn again) when at most 1 % of its probability lies outside, and **refused**
otherwise: a truncation that large would make it another distribution. A uniform
must lie inside the range, a lognormal's support is (0, ∞).
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from ..errors import ConfigError
from .config import Scenario, parse_value
from .schema import SCHEMAS, ParamSpec, ParamType, spec_by_name
from .values import (
    as_values,
    check_consistent,
)

MAX_TRUNCATED = 0.01
MAX_SCENARIOS = 1_000_000
_TARGET = re.compile(r"(stage|controller)\.(\w+)(?:\[(\d+)\])?")
_NUMERIC = (ParamType.DOUBLE, ParamType.INTEGER)
_ELEMENTS = {ParamType.DOUBLE_ARRAY: ParamType.DOUBLE, ParamType.INTEGER_ARRAY: ParamType.INTEGER}


@dataclass(frozen=True)
class Target:
    """One varied parameter (or one element of an array parameter)."""

    node: str
    name: str
    index: int | None
    spec: ParamSpec

    @property
    def label(self) -> str:
        return f"{self.node}.{self.name}" + ("" if self.index is None else f"[{self.index}]")

    @property
    def value_type(self) -> ParamType:
        return (
            _ELEMENTS.get(self.spec.type, self.spec.type)
            if self.index is not None
            else (self.spec.type)
        )

    def check(self, value: object, base: Scenario) -> Any:
        """``value`` coerced and range-checked as this parameter (or element) takes it."""
        if self.index is None:
            return self.spec.check(value)
        current = list(as_values(getattr(base, self.node))[self.name])  # type: ignore[arg-type]
        if self.index >= len(current):
            raise ConfigError(
                f"{self.label}: the scenario's {self.name} has {len(current)} element(s)"
            )
        current[self.index] = value
        return self.spec.check(current)[self.index]  # type: ignore[index]


def parse_target(text: str) -> Target:
    match = _TARGET.fullmatch(text)
    if match is None:
        raise ConfigError(
            f"{text!r} is not NODE.NAME or NODE.NAME[i] with NODE stage or controller"
        )
    node, name, index = match.group(1), match.group(2), match.group(3)
    specs = spec_by_name(SCHEMAS[node])
    spec = specs.get(name)
    if spec is None or not spec.core:
        raise ConfigError(f"{node}: unknown parameter {name!r} (not one the model uses)")
    if (node, name) == ("controller", "mode"):
        # Every scenario runs in each of the sweep's modes: varying the mode would be
        # overwritten by them, and the rows mislabelled (issue 25).
        raise ConfigError(
            "controller.mode cannot be varied: a sweep runs every scenario in each mode it "
            "compares (--mode)"
        )
    if index is None and spec.type in _ELEMENTS:
        raise ConfigError(f"{node}.{name} is an array: name one element, {node}.{name}[0]")
    if index is not None and spec.type not in _ELEMENTS:
        raise ConfigError(f"{node}.{name} is not a numeric array; it takes no index")
    return Target(node, name, None if index is None else int(index), spec)


@dataclass(frozen=True)
class Axis:
    target: Target
    values: tuple[Any, ...]


def parse_vary(item: str, base: Scenario) -> Axis:
    """``NODE.NAME=start:stop:count`` or ``NODE.NAME=v1,v2,...``."""
    key, sep, text = item.partition("=")
    if not sep:
        raise ConfigError(f"--vary: {item!r} is not NODE.NAME=start:stop:count or =v1,v2,...")
    target = parse_target(key)
    where = f"--vary {target.label}"
    if text.count(":") == 2 and "," not in text:
        if target.value_type not in _NUMERIC:
            raise ConfigError(f"{where}: a range needs a number parameter; list the values")
        start, stop, count_text = (parse_value(part, where) for part in text.split(":"))
        if not (isinstance(count_text, int) and not isinstance(count_text, bool)):
            raise ConfigError(f"{where}: the count {count_text!r} is not a whole number")
        count = count_text
        if count < 2:
            raise ConfigError(f"{where}: a range of {count} point(s); it needs at least 2")
        for end in (start, stop):
            if isinstance(end, bool) or not isinstance(end, (int, float)):
                raise ConfigError(f"{where}: {end!r} is not a number")
        raw: list[Any] = [start + (stop - start) * i / (count - 1) for i in range(count)]
        if target.value_type is ParamType.INTEGER:
            raw = sorted(set(round(v) for v in raw))
    else:
        raw = [parse_value(part.strip(), where) for part in text.split(",") if part.strip()]
        if len(raw) < 2:
            raise ConfigError(f"{where}: {len(raw)} value(s); a sweep needs at least 2")
    values = tuple(_checked(target, v, base, where) for v in raw)
    if len(set(values)) < 2:
        raise ConfigError(f"{where}: the values are all the same")
    return Axis(target, values)


def _checked(target: Target, value: object, base: Scenario, where: str) -> Any:
    try:
        return target.check(value, base)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


_DISTRIBUTION = re.compile(r"(normal|uniform|lognormal|choice)\((.*)\)")


@dataclass(frozen=True)
class Distribution:
    target: Target
    kind: str
    args: tuple[Any, ...]
    low: float
    """The parameter's range: draws outside are drawn again (a truncated normal)."""
    high: float
    low_inclusive: bool

    def inside(self, value: float) -> bool:
        above = value >= self.low if self.low_inclusive else value > self.low
        return above and value <= self.high

    def draw(self, rng: Any, base: Scenario) -> Any:
        if self.kind == "choice":
            return self.args[int(rng.integers(len(self.args)))]
        for _ in range(10_000):  # at most 1 % is outside: never more than a few
            if self.kind == "normal":
                value = float(rng.normal(self.args[0], self.args[1]))
            elif self.kind == "uniform":
                value = float(rng.uniform(self.args[0], self.args[1]))
            else:
                value = float(rng.lognormal(self.args[0], self.args[1]))
            if self.inside(value):
                return self.target.check(value, base)
        raise ConfigError(f"--distribution {self.target.label}: no draw inside the range")


def _normal_cdf(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def parse_distribution(item: str, base: Scenario) -> Distribution:
    key, sep, text = item.partition("=")
    match = _DISTRIBUTION.fullmatch(text.strip()) if sep else None
    if match is None:
        raise ConfigError(
            f"--distribution: {item!r} is not NODE.NAME=KIND(ARGS), KIND one of normal, "
            "uniform, lognormal, choice"
        )
    target = parse_target(key)
    where = f"--distribution {target.label}"
    kind = match.group(1)
    args = tuple(parse_value(a.strip(), where) for a in match.group(2).split(",") if a.strip())
    spec = target.spec
    low = -math.inf if spec.minimum is None else float(spec.minimum)
    high = math.inf if spec.maximum is None else float(spec.maximum)
    if kind == "choice":
        if len(args) < 2:
            raise ConfigError(f"{where}: choice needs at least 2 values")
        values = tuple(_checked(target, v, base, where) for v in args)
        return Distribution(target, kind, values, low, high, not spec.min_exclusive)
    if target.value_type is not ParamType.DOUBLE:
        raise ConfigError(f"{where}: {kind} draws real numbers; use choice(...) for this one")
    if len(args) != 2 or not all(
        isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args
    ):
        raise ConfigError(f"{where}: {kind} takes two finite numbers, got {match.group(2)!r}")
    a, b = float(args[0]), float(args[1])
    if kind == "uniform":
        if not a < b:
            raise ConfigError(f"{where}: uniform(low, high) needs low < high")
        for end in (a, b):
            _checked(target, end, base, where)
    elif b <= 0:
        raise ConfigError(f"{where}: {kind}'s second argument (the spread) must be > 0")
    else:
        outside = _outside(kind, a, b, low, high)
        if outside > MAX_TRUNCATED:
            raise ConfigError(
                f"{where}: {kind}({a:g}, {b:g}) puts {100 * outside:.3g} % of its draws "
                f"outside the parameter's range ({_range(spec)}); more than "
                f"{100 * MAX_TRUNCATED:g} % would be truncated away, so it is refused"
            )
    return Distribution(target, kind, (a, b), low, high, not spec.min_exclusive)


def _outside(kind: str, a: float, b: float, low: float, high: float) -> float:
    """The probability that a normal(a, b) or a lognormal(a, b) draw is outside [low, high]."""
    if kind == "normal":
        return _normal_cdf((low - a) / b) + (1.0 - _normal_cdf((high - a) / b))
    # lognormal: ln x is normal(a, b), and x > 0.
    below = _normal_cdf((math.log(low) - a) / b) if low > 0 else 0.0
    above = 1.0 - _normal_cdf((math.log(high) - a) / b) if high < math.inf else 0.0
    return below + above


def _range(spec: ParamSpec) -> str:
    low = "-inf" if spec.minimum is None else f"{spec.minimum:g}"
    high = "inf" if spec.maximum is None else f"{spec.maximum:g}"
    return f"{'(' if spec.min_exclusive else '['}{low}, {high}]"


Point = dict[str, Any]
"""One scenario's varied values, by target label."""


def grid_points(axes: Sequence[Axis]) -> list[Point]:
    labels = [axis.target.label for axis in axes]
    if len(set(labels)) != len(labels):
        raise ConfigError("--vary: a parameter is varied twice")
    total = math.prod(len(axis.values) for axis in axes)
    if total > MAX_SCENARIOS:
        raise ConfigError(f"the grid has {total} points; at most {MAX_SCENARIOS} per sweep")
    return [dict(zip(labels, values)) for values in itertools.product(*(a.values for a in axes))]


def monte_carlo_points(
    distributions: Sequence[Distribution], samples: int, seed: int, base: Scenario
) -> list[Point]:
    """``samples`` draws; the same seed gives the same draws, in the same order."""
    import numpy as np

    labels = [d.target.label for d in distributions]
    if len(set(labels)) != len(labels):
        raise ConfigError("--distribution: a parameter is drawn twice")
    if not 1 <= samples <= MAX_SCENARIOS:
        raise ConfigError(f"--samples: {samples} must be between 1 and {MAX_SCENARIOS}")
    rng = np.random.Generator(np.random.PCG64(seed))
    return [{d.target.label: d.draw(rng, base) for d in distributions} for _ in range(samples)]


def apply_point(
    base: Scenario, point: Mapping[str, Any], targets: Mapping[str, Target]
) -> Scenario:
    """The base scenario with the point's values, checked as a params file is: each
    value against its parameter's spec, then the value types' own checks and the two
    nodes' consistency. (Only the changed values are checked again: the base's were,
    and a sweep plans a million scenarios this way.)"""
    changes: dict[str, dict[str, Any]] = {"stage": {}, "controller": {}}
    try:
        for label, value in point.items():
            target = targets[label]
            node = changes[target.node]
            if target.index is None:
                node[target.name] = target.spec.check(value)
            else:
                current = node.get(target.name, getattr(getattr(base, target.node), target.name))
                items = list(current)
                items[target.index] = value
                node[target.name] = target.spec.check(tuple(items))
        stage = replace(base.stage, **changes["stage"]) if changes["stage"] else base.stage
        controller = (
            replace(base.controller, **changes["controller"])
            if changes["controller"]
            else base.controller
        )
        check_consistent(stage, controller)
    except ConfigError as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in point.items())
        raise ConfigError(f"the scenario {shown}: {exc}") from None
    return Scenario(stage=stage, controller=controller, source=base.source)


def set_arguments(
    point: Mapping[str, Any], base: Scenario, targets: Mapping[str, Target]
) -> list[str]:
    """``--set`` arguments that make ``base`` the point's scenario (an element of an
    array as the whole array)."""
    scenario = apply_point(base, point, targets)
    out: list[str] = []
    for label in point:
        target = targets[label]
        value = as_values(getattr(scenario, target.node))[target.name]
        if isinstance(value, tuple):
            text = "[" + ", ".join(repr(v) for v in value) + "]"
        elif isinstance(value, bool):
            text = "true" if value else "false"
        else:
            text = repr(value)
        out.append(f"{target.node}.{target.name}={text}")
    return sorted(set(out), key=out.index)
