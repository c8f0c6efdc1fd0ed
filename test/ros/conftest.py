"""The one fixture module of the tests that start ROS 2 node processes.

``nodes`` gives a test its own ROS domain and stops whatever it started, whatever
happens; a node still running at teardown fails the test with its stack, and so do
Fast DDS shared-memory files it left. Test modules mark themselves ``ros``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time

import pytest

from precision_stage_ros.app.pipeline import node_command
from precision_stage_ros.app.ros_env import DomainLease, loopback_env
from precision_stage_ros.params.config import default_params_file
from precision_stage_ros.ros import shm

SHM = shm.SHM


fastdds_shm_files = shm.fastdds_files
_per_process = shm.per_process


def children_of(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc; no process-name matching)."""
    # Field 4 of stat (after the parenthesised command) is the parent PID.
    return [
        child
        for child, stat in _per_process("stat")
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid
    ]


def my_children() -> list[int]:
    return children_of(os.getpid())


from ..conftest import TEST_DOMAINS  # noqa: E402

_next_domain = os.getpid() % len(TEST_DOMAINS)


def where_it_is(proc: subprocess.Popen) -> str:
    """The Python stacks of a node that did not leave (SIGUSR1: faulthandler, see
    ``ros.lifecycle.run_node``), when the test reads its stderr; else a note."""
    if proc.stderr is None:
        return "(stderr not captured: start it with stderr=subprocess.PIPE to see its stack)"
    proc.send_signal(signal.SIGUSR1)
    time.sleep(1.0)
    proc.kill()
    proc.wait()
    err = proc.stderr.read()  # bytes, or text when the test started it with text=True
    return (err.decode(errors="replace") if isinstance(err, bytes) else err)[-4000:]


class Nodes:
    """Node processes of one test, stopped and cleaned up whatever happens."""

    def __init__(self, *, fastdds_profile: bool = True) -> None:
        self.before = fastdds_shm_files()
        # A domain of its own for each test, and never the last test's: a node that
        # test killed stays in the graph for its DDS lease (~20 s), and a stale stage
        # or controller would take part in this test's run.
        global _next_domain
        self.lease = DomainLease(domains=TEST_DOMAINS, first=_next_domain)
        _next_domain = TEST_DOMAINS.index(self.lease.domain_id) + 1
        # As `precision-stage benchmark` runs the nodes: with the package's Fast DDS
        # profile, whose 100 ms heartbeat lets each node's stop end as soon as its
        # readers have everything (by Fast DDS's 3 s default a run's last message was
        # acknowledged only 2.6 s after it was sent, and each run's stop waited that
        # long, measured). The tests of a stop under Fast DDS's own defaults, what
        # `ros2 run` gives, carry the fastdds_defaults marker.
        self.env = loopback_env(self.lease.domain_id, fastdds_profile=fastdds_profile)
        self.procs: dict[str, subprocess.Popen] = {}
        self.said: dict[str, str] = {}
        self.killed = False

    def start(
        self,
        name: str,
        node: str,
        overrides: dict | None = None,
        *,
        params_file=None,
        ros_args: tuple[str, ...] = (),
        **popen,
    ) -> subprocess.Popen:
        argv = node_command(node, params_file or default_params_file(), overrides or {})
        proc = subprocess.Popen(argv + list(ros_args), env=self.env, **popen)
        self.procs[name] = proc
        return proc

    def kill(self, name: str) -> None:
        """SIGKILL: the process cannot remove its shared memory, so teardown does."""
        self.procs[name].kill()
        self.procs[name].wait(timeout=10)
        self.killed = True

    def progress(self) -> dict:
        """Block until the stage reports its next 10 % of the run."""
        return json.loads(self.procs["stage"].stdout.readline())

    def cleanup(self) -> None:
        still_running = []
        stacks = []
        for name, proc in self.procs.items():
            if proc.poll() is None:
                still_running.append(name)
                stacks.append(f"--- {name}:\n{where_it_is(proc)}")
                proc.kill()
                proc.wait()
        # What each node said on a stderr the test piped and did not read to its end:
        # never a traceback (issue 25; what the nodes print to the test's own stderr
        # is looked at by test/conftest.py's report hook).
        for name, proc in self.procs.items():
            if proc.stderr is not None and not proc.stderr.closed:
                with contextlib.suppress(OSError, ValueError):
                    self.said[name] = proc.stderr.read().decode(errors="replace")
        tracebacks = {
            n: t for n, t in self.said.items() if "Traceback (most recent call last)" in t
        }
        # As the benchmark's pipeline does once its nodes have left.
        shm.remove_orphaned_port_files()
        # Only this test's own leftovers: a file some live process still maps
        # (another user's ROS process, this test process's own context) is not
        # one, nor a port file of another domain.
        domain_id = int(self.env["ROS_DOMAIN_ID"])
        leftovers = shm.stale_files(self.before, domain_id)
        if self.killed or still_running:
            # SIGKILLed processes cannot remove their files: teardown does, so that
            # a failed test does not leave them behind for every later run.
            for name in leftovers:
                (SHM / name).unlink(missing_ok=True)
        # A node still running at teardown did not leave when it should have.
        self.lease.release()
        assert not still_running, (
            f"still running at teardown, killed: {still_running}\n" + "\n".join(stacks)
        )
        assert not tracebacks, f"a node printed a traceback: {tracebacks}"
        assert self.killed or leftovers == set(), (
            f"left in /dev/shm: {sorted(leftovers)}\n" + self._exits()
        )

    def _exits(self) -> str:
        """How each process ended, with what it said when its stderr was captured and
        not read by the test (an intermittent leftover needs this to be understood)."""
        out = []
        for name, proc in self.procs.items():
            said = self.said.get(name, "")[-2000:]
            out.append(f"--- {name}: exit {proc.returncode}\n{said}")
        return "\n".join(out)


@pytest.fixture
def nodes(request):
    n = Nodes(fastdds_profile=request.node.get_closest_marker("fastdds_defaults") is None)
    yield n
    n.cleanup()
