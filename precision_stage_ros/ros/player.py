"""``precision-stage play``: a log's messages back on their topics (the ROS side).

What to publish and when is :mod:`precision_stage_ros.io.playback`'s; this
module creates one raw publisher per played topic with the QoS its recorder
saw offered, publishes the recorded bytes as they are, optionally drives
/clock from log time, and reports. Space pauses and resumes when stdin is a
terminal; Ctrl-C stops and still prints the summary.
"""

from __future__ import annotations

import contextlib
import importlib
import select
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, TextIO

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..errors import ConfigError
from ..io.cdr import encode_time_only
from ..io.playback import NS_PER_S, Pacer, Playback, Qos
from ..io.progress import ProgressLine
from ..io.topics import CLOCK, CLOCK_TOPIC, PLAYER_NODE
from .lifecycle import leaving_after
from .rclpy_private import raw_publish
from .telemetry import wait_all_acked

NODE_NAME = PLAYER_NODE
# A publication later than this after its due time counts as late in the summary.
LATE_S = 0.005
PROGRESS_EVERY_S = 0.1
# At the end, how long reliable subscribers get to acknowledge every message.
ACK_TIMEOUT_S = 60.0


def message_class(type_name: str) -> Any:
    """``sensor_msgs/msg/JointState`` → the Python message class (for its type support)."""
    try:
        package, kind, name = type_name.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise ConfigError(
            f"message type {type_name!r} is not available here (its ROS package is not "
            "installed), so its topic cannot be played; --exclude it"
        ) from None


def qos_profile(qos: Qos) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if qos.history == "keep_all" else HistoryPolicy.KEEP_LAST,
        depth=max(1, qos.depth),
        reliability=ReliabilityPolicy.BEST_EFFORT
        if qos.reliability == "best_effort"
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if qos.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


@dataclass
class PlaySummary:
    counts: dict[str, int] = field(default_factory=dict)
    """Published messages per topic (as published, after remaps)."""
    late: int = 0
    wall_s: float = 0.0
    log_s: float = 0.0
    loops: int = 0
    interrupted: bool = False

    def line(self) -> str:
        rate = self.log_s / self.wall_s if self.wall_s > 0 else float("inf")
        per_topic = ", ".join(f"{topic} {n}" for topic, n in sorted(self.counts.items()))
        how = "stopped by Ctrl-C after" if self.interrupted else "played"
        return (
            f"{how} {sum(self.counts.values())} messages in {self.wall_s:.3f} s "
            f"({self.log_s:.3f} s of log time: {rate:.2f}x): {per_topic}; "
            f"{self.late} published more than {LATE_S * 1000:g} ms late"
        )


@contextlib.contextmanager
def _keyboard(stream: TextIO) -> Iterator[bool]:
    """cbreak mode on a terminal (Space is read at once); yields whether it is one."""
    if not stream.isatty():
        yield False
        return
    import termios
    import tty

    fd = stream.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        yield True
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


DISCOVERY_S = 0.3
"""How long after the start play looks for other publishers of its topics (without a
wait for subscribers, which gives discovery its time already)."""


class Player:
    def __init__(self, playback: Playback, *, clock: bool):
        self.playback = playback
        self.context = Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(NODE_NAME, context=self.context)
        self.publishers: dict[str, Any] = {}
        for recorded, outlet in playback.outlets.items():
            self.publishers[recorded] = self.node.create_publisher(
                message_class(outlet.type_name), outlet.topic, qos_profile(outlet.qos)
            )
        self.clock_pub = None
        if clock and not playback.has_clock:
            self.clock_pub = self.node.create_publisher(
                message_class(CLOCK), CLOCK_TOPIC, QoSProfile(depth=100)
            )

    def warn_of_live_topics(self) -> None:
        """A played topic that another node publishes too: its subscribers get both
        streams merged (issue 25: play onto a live /stage/state said nothing). Said once,
        with the count of the others."""
        for recorded, publisher in self.publishers.items():
            topic = self.playback.outlets[recorded].topic
            others = self.node.count_publishers(publisher.topic_name) - 1
            if others > 0:
                print(
                    f"warning: {topic} has {others} other publisher(s) on the graph: its "
                    "subscribers get the log's messages and theirs merged (stop them, or "
                    "--remap / --namespace the playback)",
                    file=sys.stderr,
                )

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Until every played topic has a subscriber, or ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.publishers.values()):
                return True
            time.sleep(0.02)
        return False

    def run(
        self, *, rate: float | None, loop: bool, stdin: TextIO, progress: TextIO | None
    ) -> PlaySummary:
        playback = self.playback
        outlets = playback.outlets
        summary = PlaySummary(counts={o.topic: 0 for o in outlets.values()})
        if self.clock_pub is not None:
            summary.counts[CLOCK_TOPIC] = 0
        started = time.monotonic()
        next_progress = started
        line = None if progress is None else ProgressLine(progress, off_terminal="none")
        with _keyboard(stdin) as keyboard:
            try:
                while True:
                    pacer = Pacer(playback.start_ns, time.monotonic(), rate)
                    last_clock = None
                    publish = {name: raw_publish(p) for name, p in self.publishers.items()}
                    for log_ns, recorded, data in playback.messages:
                        self._wait(pacer, log_ns, keyboard, stdin)
                        now = time.monotonic()
                        if rate is not None and now - pacer.due_s(log_ns) > LATE_S:
                            summary.late += 1
                        if self.clock_pub is not None and log_ns != last_clock:
                            self.clock_pub.publish(encode_time_only(log_ns))
                            summary.counts[CLOCK_TOPIC] += 1
                            last_clock = log_ns
                        publish[recorded](data)
                        summary.counts[outlets[recorded].topic] += 1
                        if line is not None and now >= next_progress:
                            next_progress = now + PROGRESS_EVERY_S
                            self._progress(line, pacer, log_ns, summary)
                    summary.loops += 1
                    summary.log_s += (playback.end_ns - playback.start_ns) / NS_PER_S
                    if not loop:
                        break
            except KeyboardInterrupt:
                summary.interrupted = True
        summary.wall_s = time.monotonic() - started
        if line is not None:
            line.end()
        return summary

    def _wait(self, pacer: Pacer, log_ns: int, keyboard: bool, stdin: TextIO) -> None:
        """Until the message of ``log_ns`` is due; Space pauses and resumes."""
        while True:
            now = time.monotonic()
            delay = 0.0 if pacer.rate is None else pacer.due_s(log_ns) - now
            if not pacer.paused and delay <= 0.0:
                return
            timeout = 0.1 if pacer.paused else min(delay, 0.1)
            if keyboard:
                ready, _, _ = select.select([stdin], [], [], timeout)
                if ready and stdin.read(1) == " ":
                    if pacer.paused:
                        pacer.resume(time.monotonic())
                    else:
                        pacer.pause(time.monotonic())
            else:
                time.sleep(timeout)

    def _progress(self, out: ProgressLine, pacer: Pacer, log_ns: int, summary: PlaySummary) -> None:
        t = (log_ns - self.playback.start_ns) / NS_PER_S
        total = (self.playback.end_ns - self.playback.start_ns) / NS_PER_S
        state = "paused" if pacer.paused else "playing"
        out.show(
            f"{state}: {t:9.3f} / {total:.3f} s, {sum(summary.counts.values())} messages"
            + (" (Space: pause/resume)" if out.tty else ""),
            # Not done while it plays (a loop starts again): run() ends the line.
            min(t / total, 0.999) if total > 0 else 0.0,
        )

    def wait_for_acks(self, ack_timeout_s: float = ACK_TIMEOUT_S) -> None:
        """Let reliable subscribers acknowledge what was sent: a message a starved
        reader dropped is resent only on the next DDS heartbeat (~3 s), and leaving
        earlier loses it (seen under two CPU hogs: 393 of 500 samples)."""
        late = wait_all_acked(list(self.publishers.values()), ack_timeout_s)
        unacked = [
            self.playback.outlets[recorded].topic
            for recorded, publisher in self.publishers.items()
            if publisher in late
        ]
        if unacked:
            print(
                f"warning: after {ack_timeout_s:g} s, reliable subscribers of "
                f"{', '.join(unacked)} had not acknowledged every message",
                file=sys.stderr,
            )


def play(
    playback: Playback,
    *,
    rate: float | None,
    loop: bool,
    clock: bool,
    wait_for_subscribers_s: float,
    stdin: TextIO | None = None,
    progress: TextIO | None = None,
    report: Callable[[PlaySummary], None] = lambda _summary: None,
) -> PlaySummary:
    """Play ``playback``; ``report`` gets the summary once every subscriber has
    acknowledged what was sent (or the wait for that ended), before the player leaves
    the graph, which can hang in Fast DDS (``leaving_after``)."""
    player = Player(playback, clock=clock)
    with leaving_after(player.node, player.context):
        if wait_for_subscribers_s > 0 and not player.wait_for_subscribers(wait_for_subscribers_s):
            missing = [
                playback.outlets[t].topic
                for t, p in player.publishers.items()
                if p.get_subscription_count() == 0
            ]
            print(
                f"note: no subscriber after {wait_for_subscribers_s:g} s on "
                f"{', '.join(missing)}; playing anyway",
                file=sys.stderr,
            )
        # Looked for once discovery had time to see the others, while playing (a wait
        # before it would delay the start, and a Ctrl-C there).
        import threading

        look = threading.Timer(
            0.0 if wait_for_subscribers_s > 0 else DISCOVERY_S, player.warn_of_live_topics
        )
        look.daemon = True
        look.start()
        summary = player.run(rate=rate, loop=loop, stdin=stdin or sys.stdin, progress=progress)
        look.cancel()
        look.join(timeout=1.0)
        player.wait_for_acks()
        report(summary)
        return summary
