"""ros/service_reads.py: a read whose answer a node dropped is asked again, and the
first answer to come is the result; with none, one error that names the read and how
often it was asked. Futures stand in for rclpy's (done(), result()); no DDS."""

from __future__ import annotations

import pytest

from precision_stage_ros.errors import PipelineError
from precision_stage_ros.ros.service_reads import read_answer


class Future:
    def __init__(self) -> None:
        self.value: object = None
        self.answered = False

    def done(self) -> bool:
        return self.answered

    def result(self) -> object:
        assert self.answered
        return self.value

    def answer(self, value: object) -> None:
        self.value, self.answered = value, True


class Node:
    """Drops the answers to its first ``dropped`` requests, answers the rest at once
    with the request's number; ``late`` answers the first request on the n-th pause."""

    def __init__(self, dropped: int, late: int | None = None) -> None:
        self.dropped = dropped
        self.late = late
        self.asked: list[Future] = []
        self.pauses = 0

    def ask(self) -> Future:
        future = Future()
        self.asked.append(future)
        if len(self.asked) > self.dropped:
            future.answer(len(self.asked))
        return future

    def pause(self) -> None:
        self.pauses += 1
        if self.late is not None and self.pauses == self.late:
            self.asked[0].answer("late first")


def test_an_answer_that_comes_is_taken_without_asking_again():
    node = Node(dropped=0)
    assert read_answer(node.ask, node.pause, timeout_s=5, what="get") == 1
    assert len(node.asked) == 1


def test_a_dropped_answer_is_asked_for_again_and_the_second_is_the_result():
    node = Node(dropped=1)
    got = read_answer(node.ask, node.pause, timeout_s=5, what="get", ask_again_s=0.0)
    assert got == 2 and len(node.asked) == 2


def test_a_late_first_answer_is_taken_if_it_comes_first():
    node = Node(dropped=10, late=1)
    got = read_answer(node.ask, node.pause, timeout_s=5, what="get", ask_again_s=60.0)
    assert got == "late first" and len(node.asked) == 1


def test_no_answer_at_all_is_one_error_naming_the_read_and_the_times_asked():
    node = Node(dropped=10**9)
    with pytest.raises(PipelineError) as raised:
        read_answer(node.ask, node.pause, timeout_s=0.05, what="/controller get", ask_again_s=0.0)
    message = str(raised.value)
    assert message.startswith("/controller get: no answer within 0.05 s (asked ")
    assert f"asked {len(node.asked)} times" in message and len(node.asked) >= 2
