"""Write a ROS-free simulation as the same MCAP a ROS run leaves.

Same topics, types, stamps, QoS metadata and parameter records as the logger
writes, so ``analyze``, ``compare`` and ``replay`` treat both alike.
"""

from __future__ import annotations

from pathlib import Path

from ..evaluate.simulation import SimulationTrace
from ..params.config import Scenario
from ..params.values import as_values
from .cdr import encode_time_only, encode_uint64
from .mcap_log import McapLogWriter, QosDescription, RunRecord
from .messages import StatusRecord, message_shapes
from .topics import (
    CLOCK_TOPIC,
    COMMAND,
    DATA_DEPTH,
    DONE,
    ENCODER,
    ESTIMATES,
    STATE,
    STATUS,
    TYPES,
    sample_time_ns,
)

_DATA_QOS = QosDescription(history="keep_last", depth=DATA_DEPTH)
_DONE_QOS = QosDescription(history="keep_last", depth=1, durability="transient_local")


def write_simulation_log(
    path: Path,
    scenario: Scenario,
    trace: SimulationTrace,
    *,
    overwrite: bool = False,
    chunk_size_bytes: int = 1 << 20,
) -> None:
    """``trace`` must have been recorded with ``record_estimates=True``. An existing
    file is refused unless ``overwrite``, as the logger node does."""
    assert trace.estimates is not None
    writer = McapLogWriter(path, overwrite=overwrite, chunk_size_bytes=chunk_size_bytes)
    outcome = RunRecord(
        outcome="interrupted",
        expected_samples=None,
        reason="the offline writer failed before the end",
    )
    try:
        writer.add_parameters("stage", as_values(scenario.stage))
        writer.add_parameters("controller", as_values(scenario.controller))
        channels = {
            topic: writer.add_topic(
                topic, TYPES[topic], qos=_DONE_QOS if topic == DONE else _DATA_QOS
            )
            for topic in (CLOCK_TOPIC, ENCODER, STATE, COMMAND, ESTIMATES, STATUS, DONE)
        }
        shapes = message_shapes(trace.estimate_names)
        encoder, state, command = shapes.encoder, shapes.state, shapes.command
        estimates, status = shapes.estimates, shapes.status
        write = writer.write
        rate = scenario.stage.sample_rate_hz
        cols = zip(
            trace.measured_position_m.tolist(),
            trace.true_position_m.tolist(),
            trace.true_velocity_m_per_s.tolist(),
            trace.force_n.tolist(),
            trace.estimates.tolist(),
            trace.error_m.tolist(),
            trace.sliding_error_m_per_s.tolist(),
            trace.unsaturated_force_n.tolist(),
            trace.reference_m.tolist(),
            trace.velocity_estimate_m_per_s.tolist(),
            trace.saturated.tolist(),
            trace.adaptation_active.tolist(),
            trace.excitation_n.tolist(),
        )
        for k, (q_m, x, v, u, theta, e, s, u_raw, q_d, v_hat, sat, act, d) in enumerate(cols):
            t_ns = sample_time_ns(k, rate)
            write(channels[ENCODER], t_ns, encoder(t_ns, (q_m,)))
            write(channels[CLOCK_TOPIC], t_ns, encode_time_only(t_ns))
            write(channels[COMMAND], t_ns, command(t_ns, (), (), (u,)))
            write(channels[ESTIMATES], t_ns, estimates(t_ns, theta))
            write(
                channels[STATUS],
                t_ns,
                status(
                    t_ns,
                    StatusRecord(
                        sample_index=k,
                        error_m=e,
                        sliding_error_m_per_s=s,
                        unsaturated_force_n=u_raw,
                        force_n=u,
                        reference_m=q_d,
                        velocity_estimate_m_per_s=v_hat,
                        saturated=sat,
                        adaptation_active=act,
                        controller_started=k == 0,
                        excitation_n=d,
                    ).vector(),
                ),
            )
            write(channels[STATE], t_ns, state(t_ns, (x,), (v,), (u,)))
        last = sample_time_ns(max(0, len(trace.time_s) - 1), rate)
        write(channels[DONE], last, encode_uint64(len(trace.time_s)))
        outcome = RunRecord(outcome="complete", expected_samples=len(trace.time_s))
    finally:
        writer.close(outcome)
