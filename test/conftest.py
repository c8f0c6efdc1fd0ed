"""Shared fixtures, and the per-test timeout's handler. Also pins every ROS process of
this test run to loopback and to a ROS domain of its own, so parallel runs (and
pytest-xdist's workers) on one machine never meet."""

from __future__ import annotations

import contextlib
import faulthandler
import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

from precision_stage_ros.app.ros_env import DomainLease

# The tests' ROS domains (benchmark runs take 140..232). Each is leased through a lock
# file held while in use, so that test runs and pytest-xdist workers side by side on one
# machine never share one: this process's own (the in-process contexts and the
# pipelines it runs) for the whole session, and one per ``nodes`` fixture
# (test/ros/conftest.py). 1..139 keeps Fast DDS's port arithmetic valid.
TEST_DOMAINS = range(1, 140)
_chosen = os.environ.get("PRECISION_STAGE_TEST_DOMAIN_ID")
SESSION_DOMAIN = DomainLease(
    domains=TEST_DOMAINS, domain_id=None if _chosen is None else int(_chosen)
)
# Whatever the shell's ROS_DOMAIN_ID (it may be the one a real robot uses).
os.environ["ROS_DOMAIN_ID"] = str(SESSION_DOMAIN.domain_id)


# A test run started in the background by a script (a CI runner, `make test &`)
# inherits SIGINT ignored, and so would every node it starts: a node then ignores
# a SIGINT until its own handlers are in (StopSignals.install, at the start of
# run_node), as rclpy's and rclcpp's nodes do before init. The tests that signal a
# node during its start-up assume a terminal's default, under which such a signal
# ends the interpreter (seen: 2 of 4 of those tests hung for 30 s in a background
# run, with the SIGINT lost). Python's own handler here means the nodes start with
# the default disposition (a handler is reset by exec; an ignored signal is not).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


_OWN_KERNEL_CACHE: list[str] = []


def _kernel_cache() -> None:
    # The batch kernels' cache (evaluate/kernel_cache.py): the suite's own, never the
    # user's (~/.cache): one directory per session, made fresh by the process that
    # starts the session (xdist's workers inherit it) and removed by it at the end
    # (3.4 MB a session; sixty of them were left in /tmp before).
    import tempfile

    if "PRECISION_STAGE_CACHE" not in os.environ:
        path = tempfile.mkdtemp(prefix="precision_stage_kernels-")
        os.environ["PRECISION_STAGE_CACHE"] = path
        _OWN_KERNEL_CACHE.append(path)


def pytest_unconfigure(config: pytest.Config) -> None:
    import shutil

    for path in _OWN_KERNEL_CACHE:
        shutil.rmtree(path, ignore_errors=True)
        os.environ.pop("PRECISION_STAGE_CACHE", None)
    _OWN_KERNEL_CACHE.clear()


def pytest_configure(config: pytest.Config) -> None:
    _kernel_cache()
    # The ROS layers skip where rclpy is absent (a core-only checkout); where the
    # ROS wheels are meant to be installed (`make test`, CI), that is a failure,
    # never a green run with the ROS tests silently left out.
    if os.environ.get("PRECISION_STAGE_REQUIRE_ROS") == "1":
        try:
            import rclpy  # noqa: F401
        except ImportError as exc:
            raise pytest.UsageError(
                f"PRECISION_STAGE_REQUIRE_ROS=1 but rclpy does not import: {exc}"
            ) from None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tests that start ROS node processes first, in their order: they take most of
    the suite's time (about 480 of its 690 s in one process), so the workers begin with
    them and the core's short tests fill in at the end, rather than a long module
    starting last. The workers take whole files (``--dist loadfile``): a module's tests
    may share one harness and depend on its order (test_live_tuning's)."""
    items.sort(key=lambda item: item.get_closest_marker("ros") is None)


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc; no process-name matching)."""
    parent_of = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stat:
                    # Field 4, after the parenthesised command, is the parent PID.
                    parent_of[int(entry)] = int(stat.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue  # gone meanwhile
    found, frontier = [], [pid]
    while frontier:
        children = [child for child, parent in parent_of.items() if parent in frontier]
        found += children
        frontier = children
    return found


def catches(pid: int, signum: int) -> bool:
    """Whether the process has a handler for ``signum`` (SigCgt in /proc)."""
    try:
        with open(f"/proc/{pid}/status") as status:
            caught = next(line for line in status if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(int(caught.split()[1], 16) >> (signum - 1) & 1)


def _on_timeout(item: pytest.Item, timeout_s: float) -> None:
    """A test past its timeout: every process it started that prints its stacks on
    SIGUSR1 (the nodes and the ``precision-stage`` command do) is asked to, this
    process's threads are dumped, and the test fails. Its fixtures then stop what it
    started (``Nodes.cleanup`` shows the stacks of the nodes it had to kill)."""
    asked = [pid for pid in descendants(os.getpid()) if catches(pid, signal.SIGUSR1)]
    for pid in asked:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGUSR1)
    if asked:
        time.sleep(1.0)  # for them to print (to their own stderr, or the test's)
    sys.stderr.write(
        f"\n+++ Timeout: {item.nodeid} after {timeout_s:g} s; processes asked "
        f"for their stacks: {asked}\n"
    )
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    pytest.fail(f"Timeout: the test ran for more than {timeout_s:g} s", pytrace=False)


@pytest.hookimpl(tryfirst=True)
def pytest_timeout_set_timer(item: pytest.Item, settings) -> bool:
    """pytest-timeout's timer, ours: a hung test fails alone (no CI kill), with the
    stacks of every process it started. SIGALRM in the main thread, as pytest-timeout's
    own ``signal`` method, which lets the test's teardown run."""
    timeout_s = settings.timeout
    if not timeout_s:
        return True

    def handler(_signum: int, _frame: object) -> None:
        _on_timeout(item, timeout_s)

    signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    return True


@pytest.hookimpl(tryfirst=True)
def pytest_timeout_cancel_timer(item: pytest.Item) -> bool:
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    return True


def describe(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as cmdline:
            return f"{pid}: " + cmdline.read().replace(b"\0", b" ").decode(errors="replace")[:300]
    except OSError:
        return f"{pid}: (gone)"


def running_children() -> set[int]:
    """This process's children that are still running (not zombies: those have exited)."""
    me = os.getpid()
    out = set()
    for pid in descendants(me):
        try:
            with open(f"/proc/{pid}/stat") as stat:
                state, parent = stat.read().rsplit(")", 1)[1].split()[:2]
        except (OSError, ValueError):
            continue
        if int(parent) == me and state != "Z" and not _lives_with_the_interpreter(pid):
            out.add(pid)
    return out


def _lives_with_the_interpreter(pid: int) -> bool:
    """multiprocessing's resource tracker: started once (by a process pool, a Dask
    cluster), it stays until this interpreter exits, by design."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as cmdline:
            return b"multiprocessing.resource_tracker" in cmdline.read()
    except OSError:
        return False


@pytest.fixture(scope="module", autouse=True)
def no_process_outlives_its_module():
    """A process a module's tests started and left running fails that module, by name,
    instead of the test that next counts this process's children or Fast DDS files
    (seen with two workers: a later test blamed for another's leftover). Children get
    a few seconds to finish leaving (a Dask worker's exit, a node's shutdown grace)."""
    before = running_children()
    yield
    deadline = time.monotonic() + 10.0
    while (left := running_children() - before) and time.monotonic() < deadline:
        time.sleep(0.1)
    named = [describe(pid) for pid in sorted(left)]
    for pid in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    for pid in left:
        with contextlib.suppress(ChildProcessError):
            os.waitpid(pid, 0)
    assert not left, "still running after the module's tests, killed:\n" + "\n".join(named)


REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parent / "data"
BENCHMARK_YAML = REPO / "config" / "benchmark.yaml"


@pytest.fixture(scope="session")
def reference_data() -> dict:
    return json.loads((DATA / "reference_benchmark.json").read_text())


@pytest.fixture(scope="session")
def benchmark_scenario():
    from precision_stage_ros.params.config import load_scenario

    return load_scenario(BENCHMARK_YAML)


TRACEBACK = "Traceback (most recent call last)"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """No test's output shows a Python traceback (issue 25): every error a command or a
    node meets reaches the user as one ``error:`` line. What the test process and the
    processes that share its stderr (the nodes, unless a test reads theirs) printed is
    looked at; a passing test that printed one fails, with it."""
    outcome = yield
    report = outcome.get_result()
    if report.when == "call" and report.passed:
        for title, text in report.sections:
            if TRACEBACK in text and "stderr" in title:
                report.outcome = "failed"
                at = text.index(TRACEBACK)
                report.longrepr = f"{title} shows a traceback:\n{text[at : at + 3000]}"
                break
