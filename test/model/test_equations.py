"""The model's blocks, written out, are the reference program's loops bit for bit;
the notation unrolls as documented; the offline loop's text is what it was."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from precision_stage_ros.evaluate.loop import compile_closed_loop
from precision_stage_ros.model import codegen
from precision_stage_ros.model.codegen import Block, Vector, total
from precision_stage_ros.model.equations import LAW, UPDATE
from precision_stage_ros.model.reference import reference_function
from precision_stage_ros.params.config import load_scenario

GOLDEN = Path(__file__).parents[1] / "data" / "closed_loop_benchmark.py.txt"


def vectors(n):
    return {"estimates": n, "harmonics": (n - 4) // 2}


@pytest.mark.parametrize("n", [4, 6, 8, 10])
def test_dot_energy_and_update_equal_loops(n):
    rng = np.random.default_rng(n)
    gains = rng.uniform(0, 1e4, n)
    nominal, lower, upper = rng.uniform(-1, 1, n), -np.ones(n), np.ones(n)
    unpack = [f"{codegen.names('th', n)}, = theta", f"{codegen.names('y', n)}, = y"]
    law = codegen.function(
        "law",
        ("theta", "y", "s", "last_u", "scale"),
        [LAW],
        "model, energy",
        constants={"ks": 0.0, "limit": 1e300, "max_step": 1e300, "adaptive": True},
        sizes={**vectors(n), "dead_zone": 0},
        prologue=unpack,
    )
    constants = {"cdt": 1e-4, "sigma": 0.05}
    for i in range(n):
        constants.update(
            {
                f"neg_gain_{i}": -gains[i],
                f"th0_{i}": nominal[i],
                f"lo_{i}": lower[i],
                f"hi_{i}": upper[i],
            }
        )
    update = codegen.function(
        "update",
        ("theta", "y", "s", "energy"),
        [UPDATE],
        f"[{codegen.names('th', n)}]",
        constants=constants,
        sizes=vectors(n),
        prologue=unpack,
    )
    for _ in range(200):
        theta = list(rng.uniform(-1, 1, n))
        y = list(rng.standard_normal(n) * 10.0 ** rng.integers(-6, 3, n))
        s = float(rng.standard_normal())
        dot = energy = 0.0
        for t_i, y_i in zip(theta, y):
            dot += t_i * y_i
            energy += y_i * y_i
        assert law(theta, y, s, 0.0, 1.0) == (dot, energy)
        norm = 1.0 + energy
        expected = [
            min(max(t + 1e-4 * (-g * y_i * s / norm - 0.05 * (t - c)), lo), hi)
            for t, y_i, g, c, lo, hi in zip(theta, y, gains, nominal, lower, upper)
        ]
        assert update(theta, y, s, energy) == expected


def test_the_reference_is_the_lesson_multisine():
    ref = reference_function([4e-4, 1.5e-4], [2.0, 5.0])
    w1, w2 = 2.0 * math.pi * 2.0, 2.0 * math.pi * 5.0
    for k in range(0, 20_000, 37):
        t = k * 1e-4
        expected = (
            4e-4 * math.sin(w1 * t) + 1.5e-4 * math.sin(w2 * t),
            4e-4 * w1 * math.cos(w1 * t) + 1.5e-4 * w2 * math.cos(w2 * t),
            -4e-4 * w1**2 * math.sin(w1 * t) - 1.5e-4 * w2**2 * math.sin(w2 * t),
        )
        assert ref(t) == expected


def test_an_empty_reference_is_zero():
    assert reference_function([], [])(0.3) == (0.0, 0.0, 0.0)


def _demo(
    x: float,
    c: Vector,
    d: Vector,
    p: Vector,
    y: Vector,
    *,
    terms: int,
    none: int,
    ripple: int,
    flag: int,
) -> tuple[float, ...]:
    a = total(0.0, (c[i] * x for i in range(terms)), (d[i] for i in range(none)))
    for j in range(1, ripple + 1):
        p[j] = 2 * j * x
        y[2 * j + 2] = p[j]
    b = total(d[i] for i in range(none))
    if a > b:
        a = b
    if flag:
        b = a
    tail = x + total(c[i] * (x + 1.0) for i in range(terms))
    return a, b, tail


def test_the_notation_unrolls_as_documented():
    lines = codegen.statements(
        [Block("demo", "a Σ", _demo)], {"terms": 2, "none": 0, "ripple": 2, "flag": 0}
    )
    assert lines == [
        "# demo: a Σ",
        "a = 0.0 + c_0 * x + c_1 * x",
        "p_1 = 2 * 1 * x",
        "y_4 = p_1",
        "p_2 = 2 * 2 * x",
        "y_6 = p_2",
        "b = 0.0",
        "if a > b:",
        "    a = b",
        "tail = x + (c_0 * (x + 1.0) + c_1 * (x + 1.0))",
    ]
    assert codegen.names("y", 3) == "y_0, y_1, y_2"


def test_a_block_run_as_python_is_its_written_out_function():
    """The plain-Python reading of a block (``total`` summing left to right) and its
    written-out text compute the same numbers."""
    rng = np.random.default_rng(7)
    sizes = {"terms": 3, "none": 0, "ripple": 2, "flag": 1}
    for _ in range(50):
        x = float(rng.standard_normal())
        c = list(rng.standard_normal(3))
        constants = {f"c_{i}": c[i] for i in range(3)}
        written = codegen.function(
            "demo",
            ("x",),
            [Block("demo", "", _demo)],
            "a, b, tail",
            constants=constants,
            sizes=sizes,
        )
        assert written(x) == _demo(x, c, [], [0.0] * 3, [0.0] * 8, **sizes)


def test_a_loop_whose_bounds_are_not_sizes_is_refused():
    def bad(x: float, *, n: float) -> float:
        for _ in range(int(x)):
            x += 1.0
        return x

    with pytest.raises(SyntaxError, match="bounds must be sizes"):
        codegen.statements([Block("bad", "", bad)], {})


def test_a_traceback_shows_the_generated_line():
    import traceback

    f = codegen.compile_function("boom", ["def boom(x):", "    y = 1.0 / x", "    return y"], {})
    try:
        f(0.0)
    except ZeroDivisionError:
        text = traceback.format_exc()
    assert "y = 1.0 / x" in text
    assert "y = 1.0 / x" in codegen.source_of(f)


def test_the_offline_loop_is_written_as_before():
    """The benchmark's closed loop, as text. A change here is a change to the maths
    of every run: review the diff, then regenerate with
    ``python -c 'from test.model.test_equations import regenerate; regenerate()'``."""
    assert benchmark_loop_source() == GOLDEN.read_text()


def benchmark_loop_source() -> str:
    scenario = load_scenario()
    return codegen.source_of(compile_closed_loop(scenario.stage, scenario.controller))


def regenerate() -> None:
    GOLDEN.write_text(benchmark_loop_source())
