"""A read from a node's services (list or get its parameters), asked again while no
answer has come, until one does or the time is up.

Why: a node that answers a client it has not yet fully matched drops the answer.
rmw_fastrtps waits 100 ms for the asker's response reader to match its response writer,
then gives up (ros2/rmw_fastrtps#390, #467), and rclpy only logs "failed to send
response (timeout)" in the node's stderr; the asker is told nothing and waits for its
whole timeout. A first request made just after the services were discovered, on a
loaded machine, is the one at risk. That is the likely cause of a fresh-clone CI failure
(2026-12-24): the live view's server closed at the run's end while the app still waited
for the controller's parameters (the controller's stderr, where rclpy would have said
so, was not kept). Asked again, the read is answered (the reader has matched by then),
and whichever answer comes first is taken.

Only reads are asked again: a set or a trigger asked twice would be applied and
recorded twice, so those wait for their one answer (``param_tool``, ``viewer``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from ..errors import PipelineError

ASK_AGAIN_S = 1.0
"""How long a read waits for its answer before it is asked again: ten times
rmw_fastrtps's 100 ms match wait, and far above an answer's usual 1-100 ms."""


def read_answer(
    ask: Callable[[], Any],
    pause: Callable[[], object],
    *,
    timeout_s: float,
    what: str,
    ask_again_s: float = ASK_AGAIN_S,
) -> Any:
    """The result of the first of ``ask()``'s futures to be done.

    ``ask`` sends the request and returns its future; ``pause`` lets the answers
    arrive for a moment (spins the asker's executor, or sleeps where another thread
    spins it). PipelineError naming ``what`` when none came within ``timeout_s``."""
    start = asked_at = time.monotonic()
    futures = [ask()]
    while True:
        for future in futures:
            if future.done():
                return future.result()
        now = time.monotonic()
        if now - start >= timeout_s:
            raise PipelineError(
                f"{what}: no answer within {timeout_s:g} s (asked {len(futures)} times)"
            )
        if now - asked_at >= ask_again_s:
            futures.append(ask())
            asked_at = now
        pause()
