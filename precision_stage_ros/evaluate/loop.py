"""The offline closed loop as one function per scenario, from the model's blocks.

``simulate`` can run the same objects as the nodes (Encoder, SupervisedController,
Plant). Their method calls and small lists cost about two thirds of the time,
so for the ROS-free run this module writes the blocks of
:mod:`precision_stage_ros.model.equations` (the very statements the objects'
functions are written from) into one loop over the samples. The result is
bit-for-bit the objects' (``test/evaluate/test_loop.py`` compares every
recorded signal).

The supervisor's checks have no fast form: when a sample would be rejected
(non-finite, an implausible jump) or the law yields no finite force, the
loop gives up (:class:`NeedsSupervision`) and ``simulate`` runs the objects.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ..model import codegen
from ..model.codegen import Vector
from ..model.controller import controller_sizes
from ..model.encoder import encoder_arguments, encoder_sizes
from ..model.equations import (
    ERRORS,
    EXCITATION,
    LAW,
    REFERENCE,
    REGRESSOR,
    UPDATE,
    VELOCITY_FILTER,
    controller_constants,
)
from ..model.plant import plant_sizes, sensed_body
from ..model.safety import JUMP_CHECK
from ..model.stage_equations import (
    ENCODER,
    ENCODER_NOISE,
    PLANT_STATE,
    encoder_constants,
    plant_blocks,
    plant_constants,
)
from ..params.values import ControllerParams, StageParams


def start(
    th: Vector, *, estimates: int, th0: Vector, x0: float, v0: float
) -> tuple[Vector, float, float, float, float, float, float]:
    for i in range(estimates):
        th[i] = th0[i]
    x = x0
    v = v0
    vhat = 0.0
    previous_qm = 0.0
    last_u = 0.0
    scale = 1.0
    return th, x, v, vhat, previous_qm, last_u, scale


START = codegen.Block(
    "start", "θ̂ = θ₀, the stage at x₀ and v₀, the filter and the slew limit at rest", start
)


def clock(k: int, *, dt: float, cdt: float) -> tuple[float, float]:
    t = k * dt
    tc = k * cdt
    return t, tc


CLOCK = codegen.Block("clock", "t_k = k·dt (the stage's), and the controller's", clock)


class NeedsSupervision(Exception):
    """A sample needs the safety supervisor; run the general loop instead."""


@dataclass(frozen=True)
class ClosedLoopText:
    """The closed loop of one scenario's structure as lines of Python, before they
    are made a function: :func:`compile_closed_loop` makes them ``simulate``'s loop,
    :mod:`.batch` a loop over many scenarios."""

    sizes: dict[str, int]
    constants: dict[str, object]
    """Every symbol the lines read, by name, with this scenario's value."""
    start: list[str]
    """The state at t = 0 (θ̂, plant, filter), unindented."""
    sample: list[str]
    """Sample k, unindented, in the lock-step order."""
    theta: str
    """The estimates' names, ``th_0, th_1, …``."""


def closed_loop_text(
    stage: StageParams,
    ctrl: ControllerParams,
    *,
    bail: Sequence[str],
    record: Sequence[str],
) -> ClosedLoopText:
    """The blocks of :mod:`..model.equations` (and :data:`START`, :data:`CLOCK`) in the
    lock-step order. Only the control flow between them is text here: which of the
    supervisor's checks bail (its jump test is :data:`..model.safety.JUMP_CHECK`), the
    filter's priming, the caller's ``bail`` statements and the recording of
    sample k, ``record``, over the symbols ``t x v qm qd e u ur s vhat saturated adapt d``."""
    encoder = encoder_arguments(stage)
    sizes = {**plant_sizes(stage), **controller_sizes(ctrl), **encoder_sizes(encoder)}
    constants: dict[str, object] = {
        **controller_constants(ctrl),
        **plant_constants(stage),
        **encoder_constants(**encoder),
        "isfinite": math.isfinite,
        "samples": stage.samples,
        "dt": stage.dt_s,
        "max_jump": ctrl.max_position_jump_m,
        "x0": stage.initial_position_m,
        "v0": stage.initial_velocity_m_per_s,
    }
    for i, value in enumerate(ctrl.initial_estimates):
        constants[f"th0_{i}"] = value
    start, sample, theta = _lines(
        tuple(sorted(sizes.items())),
        tuple(sorted(sensed_body(stage).items())),
        tuple(plant_blocks(stage)),
        tuple(bail),
        tuple(record),
    )
    return ClosedLoopText(
        sizes=sizes, constants=constants, start=list(start), sample=list(sample), theta=theta
    )


@functools.lru_cache(maxsize=64)
def _lines(
    size_items: tuple[tuple[str, int], ...],
    sensed_items: tuple[tuple[str, str], ...],
    plant: tuple[codegen.Block, ...],
    bail: tuple[str, ...],
    record: tuple[str, ...],
) -> tuple[tuple[str, ...], tuple[str, ...], str]:
    """The loop's lines for a structure (cached: a sweep asks for them per scenario,
    and writing them out costs milliseconds)."""
    sizes, sensed = dict(size_items), dict(sensed_items)
    each = codegen.statements
    theta = codegen.names("th", sizes["estimates"])
    start = each([START, PLANT_STATE], sizes)
    bailing = codegen.indent(list(bail), 1)
    sample = each([CLOCK], sizes)
    # The encoder sees the body the scenario says (and the recorded state is its).
    sample += codegen.renamed(each([ENCODER_NOISE, ENCODER], sizes), sensed)
    sample += each([JUMP_CHECK], sizes)
    sample += [  # the supervisor's checks: only plausible samples stay on this path
        "if not isfinite(qm) or (k > 0 and not plausible):",
        *bailing,
    ]
    sample += each([REFERENCE], sizes)
    sample += [
        "if k == 0:",  # the filter is primed by its first sample
        "    previous_qm = qm",
    ]
    sample += each([VELOCITY_FILTER], sizes)
    sample.append("previous_qm = qm")
    sample += each([ERRORS, REGRESSOR, LAW], sizes)
    sample += [
        "if not isfinite(u):",
        *bailing,
        "last_u = u",
        "if adapt:",
    ]
    sample += codegen.indent(each([UPDATE], sizes), 1)
    sample += each([EXCITATION], sizes)
    sample += codegen.renamed(list(record), sensed)  # sample k, as the caller records it
    sample += each(plant, sizes)
    return tuple(start), tuple(sample), theta


def compile_closed_loop(stage: StageParams, ctrl: ControllerParams) -> Callable[..., Any]:
    """``run(time_c, ref_c, meas_c, x_c, v_c, e_c, u_c, uraw_c, s_c, vhat_c, sat, act, est)``:
    fills the per-sample columns (and ``est``, a list, when not None) and returns the
    final θ̂ (see :func:`closed_loop_text`)."""
    excited = ctrl.excitation != "none"
    record = [
        "time_c[k] = t; x_c[k] = x; v_c[k] = v; meas_c[k] = qm; ref_c[k] = qd",
        "e_c[k] = e; u_c[k] = u; uraw_c[k] = ur; s_c[k] = s; vhat_c[k] = vhat",
        "sat[k] = saturated; act[k] = adapt",
        *(["d_c[k] = d"] if excited else []),
        "if est is not None:",
        f"    est.append([{codegen.names('th', len(ctrl.initial_estimates))}])",
    ]
    text = closed_loop_text(stage, ctrl, bail=["raise NeedsSupervision(k)"], record=record)
    # With an excitation, run() also takes d's column (d_c).
    signature = "time_c, ref_c, meas_c, x_c, v_c, e_c, u_c, uraw_c, s_c, vhat_c, sat, act, est"
    lines = [
        f"def run({signature}{', d_c' if excited else ''}):",
        *codegen.indent(text.start, 1),
        "    for k in range(samples):",
        *codegen.indent(text.sample, 2),
        f"    return [{text.theta}]",
    ]
    constants = {**text.constants, "NeedsSupervision": NeedsSupervision}
    return codegen.compile_function("run", lines, constants)
