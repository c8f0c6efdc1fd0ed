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

import math
from collections.abc import Callable
from typing import Any

from ..model import codegen
from ..model.controller import controller_sizes
from ..model.encoder import encoder_arguments, encoder_sizes
from ..model.equations import (
    ENCODER,
    ENCODER_NOISE,
    ERRORS,
    EXCITATION,
    LAW,
    PLANT_STATE,
    REFERENCE,
    REGRESSOR,
    UPDATE,
    VELOCITY_FILTER,
    controller_constants,
    encoder_constants,
    plant_blocks,
    plant_constants,
)
from ..model.plant import plant_sizes, sensed_body
from ..params.values import ControllerParams, StageParams


class NeedsSupervision(Exception):
    """A sample needs the safety supervisor; run the general loop instead."""


def compile_closed_loop(stage: StageParams, ctrl: ControllerParams) -> Callable[..., Any]:
    """``run(time_c, ref_c, meas_c, x_c, v_c, e_c, u_c, uraw_c, s_c, vhat_c, sat, act, est)``:
    fills the per-sample columns (and ``est``, a list, when not None) and returns the
    final θ̂. The blocks of :mod:`..model.equations`, in the lock-step order; only
    the lines between them (state, recording, the supervisor's bail-outs) are here."""
    encoder = encoder_arguments(stage)
    sizes = {**plant_sizes(stage), **controller_sizes(ctrl), **encoder_sizes(encoder)}
    constants: dict[str, object] = {
        **controller_constants(ctrl),
        **plant_constants(stage),
        **encoder_constants(**encoder),
        "isfinite": math.isfinite,
        "NeedsSupervision": NeedsSupervision,
        "samples": stage.samples,
        "dt": stage.dt_s,
        "max_jump": ctrl.max_position_jump_m,
        "x0": stage.initial_position_m,
        "v0": stage.initial_velocity_m_per_s,
    }
    for i, value in enumerate(ctrl.initial_estimates):
        constants[f"th0_{i}"] = value
    each = codegen.statements
    theta = "List⟨i in estimates: th_{i}⟩"
    excited = sizes["excited"]
    # With an excitation, run() also takes d's column (d_c).
    signature = "time_c, ref_c, meas_c, x_c, v_c, e_c, u_c, uraw_c, s_c, vhat_c, sat, act, est"
    lines = [
        f"def run({signature}{', d_c' if excited else ''}):",
        f"    {theta}, = (List⟨i in estimates: th0_{{i}}⟩,)",
        "    x = x0; v = v0; vhat = 0.0; previous_qm = None; last_u = 0.0; scale = 1.0",
    ]
    lines += codegen.indent(each([PLANT_STATE], sizes), 1)
    lines += [
        "    for k in range(samples):",
        "        t = k * dt",
    ]
    # The encoder sees the body the scenario says (and the recorded state is its).
    sensed = sensed_body(stage)
    lines += codegen.indent(codegen.renamed(each([ENCODER_NOISE, ENCODER], sizes), sensed), 2)
    lines += [  # the supervisor's checks: only plausible samples stay on this path
        "        if not isfinite(qm) or (previous_qm is not None"
        " and not abs(qm - previous_qm) <= max_jump):",
        "            raise NeedsSupervision(k)",
        "        tc = k * cdt",
    ]
    lines += codegen.indent(each([REFERENCE], sizes), 2)
    lines += [
        "        if previous_qm is None:",  # the filter is primed by its first sample
        "            previous_qm = qm",
    ]
    lines += codegen.indent(each([VELOCITY_FILTER], sizes), 2)
    lines.append("        previous_qm = qm")
    lines += codegen.indent(each([ERRORS, REGRESSOR, LAW], sizes), 2)
    lines += [
        "        if not isfinite(u):",
        "            raise NeedsSupervision(k)",
        "        last_u = u",
        "        if adapt:",
    ]
    lines += codegen.indent(each([UPDATE], sizes), 3)
    lines += codegen.indent(each([EXCITATION], sizes), 2)
    if excited:
        lines.append("        d_c[k] = d")
    lines += codegen.renamed(  # sample k, as simulate records it
        ["        time_c[k] = t; x_c[k] = x; v_c[k] = v; meas_c[k] = qm; ref_c[k] = qd"], sensed
    )
    lines += [
        "        e_c[k] = e; u_c[k] = u; uraw_c[k] = ur; s_c[k] = s; vhat_c[k] = vhat",
        "        sat[k] = saturated; act[k] = adapt",
        "        if est is not None:",
        f"            est.append([{theta}])",
    ]
    lines += codegen.indent(each(plant_blocks(stage), sizes), 2)
    lines.append(f"    return [{theta}]")
    return codegen.compile_function(
        "run", [codegen.expand(line, sizes) for line in lines], constants
    )
