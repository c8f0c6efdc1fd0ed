"""The other nodes of the run: whether one has gone, whether it agrees on the shared
facts, and whether a topic has publishers it should not have."""

from __future__ import annotations

import time
from collections.abc import Mapping

from rclpy.node import Node

from ..errors import ConfigError
from ..io.topics import PARAMETERS_TOPIC
from ..params.values import disagreements
from .waitset import SampleWaitSet


class PeerWatch:
    """Whether a peer has been absent for longer than ``timeout_s``.

    Fed with the peer's presence whenever the node looks: its data flowing, or
    its endpoints in the graph. Data is the quicker sign: a SIGKILLed process
    stays in the graph until its DDS lease runs out (measured here: 20 s after
    SIGKILL the stage's publisher was still listed). A peer that was never seen is
    not lost; it has not come yet.
    """

    def __init__(self, timeout_s: float, *, seen: bool = False):
        self.timeout_s = timeout_s
        self.seen = seen
        self.gone_since: float | None = None

    def lost(self, present: bool) -> bool:
        if present:
            self.seen = True
            self.gone_since = None
            return False
        if not self.seen:
            return False
        now = time.monotonic()
        if self.gone_since is None:
            self.gone_since = now
        return now - self.gone_since > self.timeout_s


# Endpoints of one participant are discovered one by one, so a node that sees a
# peer's data topic may see its other endpoints a little later: how long to look.
DISCOVERY_GRACE_S = 2.0


def check_shared_parameters(
    node: Node,
    waiter: SampleWaitSet,
    *,
    own: str,
    own_values: Mapping[str, object],
    peer: str,
    peer_topic: str,
    timeout_s: float,
) -> bool:
    """Refuse to run with a peer that disagrees on a shared fact (the sample rate,
    the ripple pitch, the friction velocity scale: ``params.SHARED_PARAMETERS``).

    ``peer`` (``stage`` or ``controller``) is whoever publishes on ``peer_topic``;
    its values come from its start snapshot (latched). A peer that publishes no
    snapshot (a hand-made test node) is not checked. ConfigError names both values.
    True when a publisher on ``peer_topic`` was seen meanwhile (it may have left).
    """
    from .parameters import PeerSnapshots, publishers_of

    snapshots = PeerSnapshots(node)
    try:
        started = time.monotonic()
        seen: set[str] = set()
        while True:
            snapshots.take_all()
            peers = set(publishers_of(node, peer_topic))
            seen |= peers
            if not peers:
                # Nobody (any more): check what the peers that came and went sent.
                peers = {name for name in seen if name.lstrip("/") in snapshots.by_node}
                break
            snapshotting = peers & set(publishers_of(node, PARAMETERS_TOPIC))
            missing = [name for name in snapshotting if name.lstrip("/") not in snapshots.by_node]
            waited = time.monotonic() - started
            # A peer's snapshot publisher may be discovered a little after its data
            # topic; past DISCOVERY_GRACE_S a peer without one publishes none.
            if not missing and (snapshotting == peers or waited > DISCOVERY_GRACE_S):
                peers = snapshotting
                break
            if waited > timeout_s or waiter.interrupted:
                return bool(seen)
            waiter.wait(5_000_000)
        for name in sorted(peers):
            values = snapshots.by_node[name.lstrip("/")]
            pair = (own_values, values) if own == "stage" else (values, own_values)
            differ = disagreements(*pair)
            if differ:
                raise ConfigError(
                    f"{own}: the {peer} {name} disagrees on a shared parameter: "
                    + "; ".join(differ)
                )
        return bool(seen)
    finally:
        snapshots.destroy(node)


def refuse_other_publishers(
    node: Node, waiter: SampleWaitSet, *, own: str, topic: str, timeout_s: float
) -> None:
    """Refuse to run when another node publishes on our ``topic`` (a second stage or
    controller of another run or node set in this domain and namespace). Waits up
    to ``timeout_s`` first: a SIGKILLed node stays listed until its lease ends."""
    from .parameters import publishers_of

    started = time.monotonic()
    deadline = started + timeout_s
    # Look for a while before taking a single publisher for the only one.
    while time.monotonic() - started < DISCOVERY_GRACE_S and not waiter.interrupted:
        if len(publishers_of(node, topic)) > 1:
            break
        waiter.wait(20_000_000)
    while len(others := publishers_of(node, topic)) > 1:
        if time.monotonic() > deadline or waiter.interrupted:
            raise ConfigError(
                f"{own}: {topic} has {len(others)} publishers "
                f"({', '.join(others)}): another {own} shares this topic; "
                "run each node set in a namespace (-r __ns:=/axis1) or a "
                "ROS_DOMAIN_ID of its own"
            )
        waiter.wait(50_000_000)
