"""The environment the benchmark's node processes run in: DDS on loopback only, the Fast DDS
profile its version reads, a ROS domain leased for one run (``DomainLease``), and each
node's CPU (``placement``)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

from ..errors import ConfigError, PipelineError

NODE_MODULES = {
    "stage": "precision_stage_ros.ros.stage_node",
    "controller": "precision_stage_ros.ros.controller_node",
    "logger": "precision_stage_ros.ros.logger_node",
}

_DATA = Path(__file__).resolve().parent.parent / "data"
FASTDDS_PROFILES = {2: _DATA / "fastdds_loopback.xml", 3: _DATA / "fastdds3_loopback.xml"}
"""Larger shared-memory buffers, writers that do not wake Fast DDS's event thread for every
message, and UDP on 127.0.0.1 only (the first file says why), by Fast DDS major version:
Fast DDS 3 (Kilted) spells the writer's times in snake case and refuses the whole file
with the old spelling, which Fast DDS 2 (Jazzy) needs."""
_PROFILE_VARIABLE = {2: "FASTRTPS_DEFAULT_PROFILES_FILE", 3: "FASTDDS_DEFAULT_PROFILES_FILE"}
"""The variable each Fast DDS major version documents for its profiles file."""
PROFILE_VARIABLES = tuple(_PROFILE_VARIABLE.values())


def fastdds_major() -> int | None:
    """The major version of the Fast DDS the nodes load: from the installed ROS wheels
    (``ros-fastrtps`` 2.x, ``ros-fastdds`` 3.x), else from the library in an ament
    prefix (a ROS distro's /opt/ros/<distro>); None when neither tells."""
    from importlib import metadata

    for wheel, major in (("ros-fastdds", 3), ("ros-fastrtps", 2)):
        with contextlib.suppress(metadata.PackageNotFoundError):
            if metadata.version(wheel).split(".")[0] == str(major):
                return major
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        lib = Path(prefix) / "lib"
        if any(lib.glob("libfastdds.so.3*")):
            return 3
        if any(lib.glob("libfastrtps.so.2*")):
            return 2
    return None


def loopback_env(
    domain_id: int, base: Mapping[str, str] | None = None, *, fastdds_profile: bool = False
) -> dict[str, str]:
    """The environment of every node process: DDS on loopback, a private domain.

    ``fastdds_profile`` (benchmark's nodes): Fast DDS reads FASTDDS_PROFILES' file for
    its version, unless the environment names a profiles file of its own, which is
    kept (or the version is unknown: the nodes then run on Fast DDS's defaults)."""
    env = dict(os.environ if base is None else base)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    major = fastdds_major() if fastdds_profile else None
    if major in FASTDDS_PROFILES and not any(env.get(name) for name in PROFILE_VARIABLES):
        env[_PROFILE_VARIABLE[major]] = str(FASTDDS_PROFILES[major])
    return env


# benchmark's own domains: above the 0..100 that people and this package's
# test suite use, up to 232, the last one Fast DDS's port arithmetic allows.
BENCHMARK_DOMAINS = range(140, 233)
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "precision_stage_ros-domains"


class DomainLease:
    """A ROS domain held for one benchmark run, so that two runs never share one.

    Every ROS process of a run keeps DDS on loopback, so only runs on this machine
    can meet; they take their domain under an exclusive lock (flock) on a file per
    domain. The kernel drops the lock when the holder exits, however it exits.
    """

    def __init__(
        self,
        domain_id: int | None = None,
        *,
        domains: range = BENCHMARK_DOMAINS,
        first: int | None = None,
    ):
        """``domain_id``: that one or an error; else the first free one of ``domains``
        from index ``first`` on (default: spread by PID), wrapping round."""
        try:
            DOMAIN_LOCKS.mkdir(mode=0o1777, parents=True, exist_ok=True)
        except OSError as exc:
            raise PipelineError(
                f"cannot create {str(DOMAIN_LOCKS)!r} for the domain locks: {exc.strerror}"
            ) from None
        self._handle: IO[bytes] | None = None
        if domain_id is not None:
            if not 0 <= domain_id <= BENCHMARK_DOMAINS.stop - 1:
                raise ConfigError(
                    f"--domain-id: value {domain_id} is not a ROS domain "
                    f"(0..{BENCHMARK_DOMAINS.stop - 1})"
                )
            if not self._take(domain_id):
                raise PipelineError(
                    f"ROS domain {domain_id} is in use by another "
                    "precision-stage benchmark on this machine"
                )
            self.domain_id = domain_id
            return
        start = os.getpid() if first is None else first  # spread the first tries
        for i in range(len(domains)):
            candidate = domains[(start + i) % len(domains)]
            if self._take(candidate):
                self.domain_id = candidate
                return
        raise PipelineError(
            f"every domain of {domains.start}..{domains.stop - 1} is in use by another "
            "precision-stage run"
        )

    def _take(self, domain_id: int) -> bool:
        import fcntl

        handle = (DOMAIN_LOCKS / f"{domain_id}.lock").open("ab")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            return False
        self._handle = handle
        return True

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()  # closing drops the lock
            self._handle = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.release()


# With a CPU of its own, the stage looks for each command this long before it
# blocks (its command_spin_us): see placement().
STAGE_SPIN_US = 1000.0


PLACEMENT_ROLES = ("stage", "controller", "logger")
PLACEMENT_FORM = "auto, none, or a CPU index per node as STAGE/CONTROLLER/LOGGER (e.g. 0/1/0)"


def placement(
    choice: str, cpus: set[int] | None = None, *, paced: bool = False
) -> dict[str, dict[str, object]]:
    """Per-node overrides for ``benchmark --cpus``: ``cpu_affinity``, and the
    stage's ``command_spin_us`` when its CPU is its own.

    ``auto`` on two usable CPUs, A and B the first two, depends on the stage's
    pacing (measured on these 2-core machines: docs/performance.md, Process
    topology). In lock-step, ``A/B/A``: the controller on a core of its own, the
    stage and the logger on the other; against the stage apart (``A/B/B``, the
    earlier default) a higher RTF in 8 of 10 interleaved rounds over two days
    (one equal), medians of 3 of 0.23-0.25 against 0.16-0.20, and the command
    write's p99 0.14-0.41 ms against 0.5-2.7 ms. Paced (``paced``: pacing
    realtime), ``A/B/B``: the stage, which keeps the wall clock, on a core of its
    own, looking for each command; more samples on time at 1 and 2 kHz in 3 of 3
    rounds (2 kHz: 72-79 % against 56-63 %). On three or more, ``A/B/C`` either
    way: each node a core, the stage looking (by those measurements; not measured
    on such a machine). ``STAGE/CONTROLLER/LOGGER`` puts each node on the CPU
    given. The stage looks for each command for up to STAGE_SPIN_US before it
    blocks only on a CPU that no other node shares: looking elsewhere would keep
    that node off its CPU. ``none``, or ``auto`` with a single CPU: every node as
    it is started (the params file's cpu_affinity and command_spin_us).
    """
    usable = sorted(os.sched_getaffinity(0) if cpus is None else cpus)
    if choice == "none":
        return {}
    if choice == "auto":
        if len(usable) < 2:
            return {}
        a, b = usable[:2]
        chosen: tuple[int, ...] = (
            tuple(usable[:3]) if len(usable) > 2 else (a, b, b) if paced else (a, b, a)
        )
    else:
        chosen = _explicit_placement(choice, usable)
    roles = dict(zip(PLACEMENT_ROLES, chosen, strict=True))
    out: dict[str, dict[str, object]] = {
        role: {"cpu_affinity": [cpu]} for role, cpu in roles.items()
    }
    if roles["stage"] not in (roles["controller"], roles["logger"]):
        out["stage"]["command_spin_us"] = STAGE_SPIN_US
    return out


def _explicit_placement(choice: str, usable: Sequence[int]) -> tuple[int, ...]:
    parts = choice.split("/")
    if len(parts) != len(PLACEMENT_ROLES) or not all(p.strip().isdigit() for p in parts):
        raise ConfigError(f"--cpus: expected {PLACEMENT_FORM}, got {choice!r}")
    chosen = tuple(int(p) for p in parts)
    missing = sorted(set(chosen) - set(usable))
    if missing:
        raise ConfigError(
            f"--cpus {choice}: CPU {', '.join(map(str, missing))} is not available to this "
            f"process (it may use {', '.join(map(str, usable))})"
        )
    return chosen
