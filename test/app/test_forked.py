"""``map_forked``: independent jobs on forked children give what running them here gives."""

from __future__ import annotations

import os

import pytest

from precision_stage_ros.app import forked
from precision_stage_ros.errors import ConfigError


@pytest.fixture
def two_cpus(monkeypatch):
    # Fork whatever this machine (or a busy CI runner) allows, so the path is tested.
    monkeypatch.setattr(forked, "usable_cpus", lambda: 2)
    monkeypatch.setattr(forked, "other_python_threads", lambda: 0)


def square_and_pid(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def test_results_come_back_in_order_from_other_processes(two_cpus):
    results = forked.map_forked(square_and_pid, [1, 2, 3])
    assert [value for value, _ in results] == [1, 4, 9]
    pids = [pid for _, pid in results]
    assert pids[-1] == os.getpid() and os.getpid() not in pids[:-1]


def refuse(x: int) -> int:
    if x == 1:
        raise ConfigError(f"value {x} refused")
    return x


def test_an_error_in_a_child_is_raised_here_with_its_message(two_cpus):
    with pytest.raises(ConfigError, match="value 1 refused"):
        forked.map_forked(refuse, [1, 2])


def die(x: int) -> int:
    if x == 1:
        os._exit(3)
    return x


def test_a_child_that_dies_is_an_error_not_a_missing_result(two_cpus):
    with pytest.raises(forked.ChildFailed, match="without a result"):
        forked.map_forked(die, [1, 2])


def test_with_one_cpu_the_jobs_run_here(monkeypatch):
    monkeypatch.setattr(forked, "usable_cpus", lambda: 1)
    assert [pid for _, pid in forked.map_forked(square_and_pid, [1, 2])] == [os.getpid()] * 2


def test_with_other_threads_running_the_jobs_run_here(monkeypatch):
    monkeypatch.setattr(forked, "usable_cpus", lambda: 2)
    monkeypatch.setattr(forked, "other_python_threads", lambda: 1)
    assert [pid for _, pid in forked.map_forked(square_and_pid, [1, 2])] == [os.getpid()] * 2
