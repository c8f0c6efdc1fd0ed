"""Write a ROS-free simulation as the same MCAP a ROS run leaves.

Same topics, types, stamps, QoS metadata and parameter records as the logger
writes, so ``analyze``, ``compare`` and ``replay`` treat both alike. The messages are
encoded and written as rows of numpy records (``encode_many``, ``write_rows``), byte for
byte what encoding and writing them one by one gives.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..evaluate.simulation import SimulationTrace
from ..params.config import Scenario
from ..params.values import as_values
from .cdr import encode_time_only_many, encode_uint64
from .mcap_log import QosDescription, RunRecord
from .mcap_log_writer import McapLogWriter
from .messages import STATUS_FIELDS, StatusRecord, message_encoders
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
_BLOCK_SAMPLES = 8192
"""Samples encoded and written at once (about 8 MB of messages)."""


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
        encoders = message_encoders(trace.estimate_names)
        n = len(trace.time_s)
        rate = scenario.stage.sample_rate_hz
        # t_k by the one definition (a list of 20,000 costs about 10 ms).
        t_ns = np.array([sample_time_ns(k, rate) for k in range(n)], dtype=np.int64)
        force = trace.force_n
        # StatusRecord's fields as columns, in its order; what a simulation does not
        # have (faults, resets, live changes) takes the record's default.
        status_columns = {
            **StatusRecord._field_defaults,
            "sample_index": np.arange(n),
            "error_m": trace.error_m,
            "sliding_error_m_per_s": trace.sliding_error_m_per_s,
            "unsaturated_force_n": trace.unsaturated_force_n,
            "force_n": force,
            "reference_m": trace.reference_m,
            "velocity_estimate_m_per_s": trace.velocity_estimate_m_per_s,
            "saturated": trace.saturated,
            "adaptation_active": trace.adaptation_active,
            "controller_started": np.arange(n) == 0,
            "excitation_n": trace.excitation_n,
        }
        fields = [np.asarray(status_columns[f], dtype=float) for f in STATUS_FIELDS]
        # Each sample's messages in the order the loop publishes them, a block of
        # samples at a time: the encoded block is about 1 KB a sample, so a whole
        # 10-minute run at once would take gigabytes.
        for a in range(0, n, _BLOCK_SAMPLES):
            b = min(n, a + _BLOCK_SAMPLES)
            t = t_ns[a:b]
            status = np.column_stack([np.broadcast_to(f, n)[a:b] for f in fields])
            rows = {
                ENCODER: encoders.encoder.encode_many(t, trace.measured_position_m[a:b, None]),
                CLOCK_TOPIC: encode_time_only_many(t),
                COMMAND: encoders.command.encode_many(t, effort=force[a:b, None]),
                ESTIMATES: encoders.estimates.encode_many(t, trace.estimates[a:b]),
                STATUS: encoders.status.encode_many(t, status),
                STATE: encoders.state.encode_many(
                    t,
                    trace.true_position_m[a:b, None],
                    trace.true_velocity_m_per_s[a:b, None],
                    force[a:b, None],
                ),
            }
            writer.write_rows([channels[topic] for topic in rows], t, list(rows.values()))
        last = sample_time_ns(max(0, len(trace.time_s) - 1), rate)
        writer.write(channels[DONE], last, encode_uint64(len(trace.time_s)))
        outcome = RunRecord(outcome="complete", expected_samples=len(trace.time_s))
    finally:
        writer.close(outcome)
