"""Signals of a logged run: pairing topics by stamp and the true error (the figures
every command reports are ``figures.py``'s, from ``analyze``)."""

from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np

from ..io.mcap_log import JointStateSeries, LoggedRun
from ..params.config import Scenario
from .logs import Interventions, parameters_at


def true_error(
    run: LoggedRun,
    scenario: Scenario,
    state: JointStateSeries,
    status: JointStateSeries,
    answer: np.ndarray,
    answered: np.ndarray,
    events: Interventions,
) -> tuple[np.ndarray, np.ndarray]:
    """(t_k, x_k − q_d(t_k)) for every stage sample of ``state``.

    ``answer``/``answered``: for each stage sample, its controller/status message
    (:func:`at_stamp`). The reference is what the controller used where it
    answered with one (reference_m); elsewhere (a missed or rejected sample, a
    stalled or restarted controller), q_d(t_k) with the parameters in effect at k. So the true
    error covers every sample the stage ran, answered or not.
    """
    dt_s = scenario.controller.dt_s
    ks = np.rint(state.stamp_ns * scenario.controller.sample_rate_hz / 1e9).astype(np.int64)
    reference = np.full(len(state), math.nan)
    if answered.any():
        reference[answered] = status.column("reference_m")[answer[answered]]
    from ..model.reference import MultisineReference

    changes = events.change_list
    change_samples = [c.sample for c in changes]
    # One reference per set of changes in effect (keyed by how many there are).
    evaluators: dict[int, Any] = {}
    # Also where it answered without one: a rejected or latched sample carries NaN.
    for i in np.flatnonzero(~np.isfinite(reference)).tolist():
        k = int(ks[i])
        in_effect = bisect.bisect_right(change_samples, k)
        evaluate = evaluators.get(in_effect)
        if evaluate is None:
            params = parameters_at(run, scenario.controller, changes[:in_effect])
            evaluate = evaluators[in_effect] = MultisineReference(
                amplitudes_m=params.reference_amplitudes_m,
                frequencies_hz=params.reference_frequencies_hz,
                velocity_m_per_s=params.reference_velocity_m_per_s,
                ramp_start_m=params.reference_ramp_start_m,
            ).evaluate
        reference[i] = evaluate(k * dt_s)[0]
    return ks * dt_s, state.position[:, 0] - reference


def spans(time_s: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """The [start, end] times of each run of consecutive True samples."""
    if not mask.any():
        return []
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(time_s[a]), float(time_s[b])) for a, b in zip(starts, ends)]


def at_stamp(series: JointStateSeries, stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each stamp, the index of the first message of ``series`` with that stamp,
    and whether there is one: a lookup (stage/state: the true state at t_k, however
    often t_k was answered; controller/status: the answer to t_k, if any). One-to-
    one pairing of messages is :func:`pair_by_stamp`."""
    if not len(series):
        return (np.zeros(stamps_ns.size, dtype=np.intp), np.zeros(stamps_ns.size, dtype=bool))
    keys = series.stamp_ns
    if keys.size > 1 and not (np.diff(keys) > 0).all():
        # Stamps repeat or go back (a duplicated, out-of-order or re-answered sample).
        keys, first = np.unique(keys, return_index=True)
    else:
        first = np.arange(keys.size, dtype=np.intp)
    at = np.minimum(np.searchsorted(keys, stamps_ns), keys.size - 1)
    return first[at], keys[at] == stamps_ns


def pair_by_stamp(a_ns: np.ndarray, b_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j): the j-th message of b carries the stamp of the i-th of a,
    occurrence for occurrence (the second message of a stamp pairs with the second).

    Two topics of one node are not aligned by position: a node killed between two
    publishes leaves one more message on one of them, and a duplicated or out-of-
    order sample is answered too, so stamps may repeat or go back.
    """
    if a_ns.size == b_ns.size and np.array_equal(a_ns, b_ns):
        index = np.arange(a_ns.size, dtype=np.intp)
        return index, index

    def keyed(stamps: np.ndarray) -> dict[tuple[int, int], int]:
        seen: dict[int, int] = {}
        out = {}
        for i, stamp in enumerate(stamps.tolist()):
            j = seen.get(stamp, 0)
            seen[stamp] = j + 1
            out[(stamp, j)] = i
        return out

    b = keyed(b_ns)
    pairs = [(i, b[key]) for key, i in keyed(a_ns).items() if key in b]
    if not pairs:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    ia, ib = zip(*pairs)
    return np.asarray(ia, dtype=np.intp), np.asarray(ib, dtype=np.intp)
