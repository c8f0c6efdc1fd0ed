"""Fast DDS's shared-memory files, and removing those a killed node left behind.

A participant that exits cleanly removes its files in /dev/shm; one that is
SIGKILLed or crashes cannot, and they stay until someone removes them. A file is
only ever removed when it appeared after the run started, can belong to the run's
domain, and no live process has it mapped (so not another run's, nor anyone
else's): a live participant keeps its segments and its port files mapped.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

SHM = Path("/dev/shm")
_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing", "fastdds_", "sem.fastdds_")
# A port's segment: fastrtps_portN (Fast DDS 2, Jazzy) or fastdds_portN (3, Kilted).
_PORT = re.compile(r"fast(?:rtps|dds)_port\d+")
# Its named mutex: sem.<port>_mutex.
_MUTEX = re.compile(rf"sem\.({_PORT.pattern})_mutex")


def fastdds_files() -> set[str]:
    """Fast DDS shared-memory files (segments, locks, semaphores) now present."""
    if not SHM.is_dir():
        return set()
    return {p.name for p in SHM.iterdir() if p.name.startswith(_PREFIXES)}


def per_process(name: str) -> Iterator[tuple[int, str]]:
    """(pid, text of /proc/PID/NAME) for every process whose file can be read now."""
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                yield int(entry.name), (entry / name).read_text()
            except OSError:
                continue


Identity = tuple[int, int]
"""A file's (device, inode). Who uses a file is told by what it is, not by its name: a
process in another mount namespace (a test worker with a /dev/shm of its own, a
container) maps a ``fastrtps_port7000_el`` of its own, which is not ours (seen: a node
beside the suite's other worker kept the files it should have removed as it left)."""


def _in_maps(maps: str) -> set[Identity]:
    """The /dev/shm files a /proc/PID/maps text maps, by identity (its device and
    inode columns: ``address perms offset MAJOR:MINOR INODE path``)."""
    out = set()
    for line in maps.splitlines():
        if "/dev/shm/" not in line:
            continue
        fields = line.split(maxsplit=5)
        if len(fields) < 6:
            continue
        major, _, minor = fields[3].partition(":")
        try:
            out.add((os.makedev(int(major, 16), int(minor, 16)), int(fields[4])))
        except ValueError:
            continue
    return out


def _held_open(fds: list[Path]) -> set[Identity]:
    """The /dev/shm files that these /proc/PID/fd entries are open on, by identity."""
    out = set()
    for fd in fds:
        try:
            if not os.readlink(fd).startswith("/dev/shm/"):
                continue
            st = os.stat(fd)  # the file itself, in whichever namespace it is
        except OSError:
            continue
        out.add((st.st_dev, st.st_ino))
    return out


def _identities(pid: int | str) -> set[Identity]:
    """The /dev/shm files process ``pid`` (or "self") maps or holds open now (the lock
    files of Fast DDS's ports are held open, not mapped)."""
    proc = Path("/proc") / str(pid)
    try:
        out = _in_maps((proc / "maps").read_text())
    except OSError:
        return set()
    try:
        fds = list((proc / "fd").iterdir())
    except OSError:
        return out
    return out | _held_open(fds)


def _present() -> dict[Identity, str]:
    """This namespace's Fast DDS files, by identity."""
    out = {}
    for name in fastdds_files():
        try:
            st = os.stat(SHM / name)
        except OSError:
            continue  # gone meanwhile
        out[(st.st_dev, st.st_ino)] = name
    return out


def used_by(pid: int | str) -> set[str]:
    """The Fast DDS files of this /dev/shm that process ``pid`` (or "self") maps or
    holds open now."""
    used = _identities(pid)
    return {name for identity, name in _present().items() if identity in used}


def held_only_by_this_process() -> set[str]:
    """Fast DDS files this process uses and no other live process does, with the
    named semaphores of such ports (mapped only while in use, they go with their port):
    what a participant that cannot be deleted leaves for nobody else."""
    present = _present()
    own = _identities("self") & present.keys()
    for entry in Path("/proc").iterdir():
        if own and entry.name.isdigit() and int(entry.name) != os.getpid():
            own -= _identities(entry.name)
    names = {present[identity] for identity in own}
    return names | {f"sem.{name}_mutex" for name in names if _PORT.fullmatch(name)}


def may_be_in_domain(name: str, domain_id: int) -> bool:
    """Whether a Fast DDS file can belong to a participant of ``domain_id``. Port
    files of the domain's ports (7400 + 250 · domain + offset) can; so can segments
    (named at random) and the ports below 7400 that every participant on loopback
    opens (7000 + its index, whatever its domain): those are judged by who maps them."""
    digits = (
        "".join(ch for ch in name.split("port", 1)[1] if ch.isdigit()) if "port" in name else ""
    )
    if not digits or int(digits) < 7400:
        return True
    first = 7400 + 250 * domain_id
    return first <= int(digits) < first + 250


def in_use() -> set[str]:
    """Shared-memory files some live process maps or holds open now: a participant's
    lock files (``_el``) are held open and never mapped, so maps alone would call a
    live participant's locks stale (another run's, beside this one)."""
    present = _present()
    used: set[Identity] = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            used |= _identities(entry.name)
    out = {name for identity, name in present.items() if identity in used}
    # A port's named mutex is mapped only while it is taken, but it is the port's as
    # long as the port is in use (seen: a test process's own participant kept port
    # 7000, whose mutex a node had made anew, and that mutex was taken for stale).
    return out | {f"sem.{name}_mutex" for name in out if _PORT.fullmatch(name)}


def orphaned_port_mutexes() -> set[str]:
    """Port mutexes (``sem.fastrtps_portN_mutex``; ``fastdds_`` from Fast DDS 3, Kilted)
    whose port (``fastrtps_portN``) is gone and that no live process maps: nobody can
    use them any more, and Fast DDS does not remove them itself then.

    How they come about is not yet reproduced in isolation (a sender that finds a port
    unhealthy removes the port and makes it anew; users of a port leaving together);
    removing them is safe either way, so the nodes do as they leave
    (``lifecycle.shutdown``), and so does whoever started them once all have left."""
    return _orphans(fastdds_files(), mutexes=True, ports=False)


def orphaned_ports() -> set[str]:
    """Port segments (``fastrtps_portN``; ``fastdds_`` from Fast DDS 3) left alone: no
    listener's lock file (``_el``), no mutex, and no live process maps or holds them.
    Fast DDS leaves such a port after clean exits now and then (seen in 3 of about 10
    fresh-clone CI runs of 2026-12-20, after processes that all exited 0): a sender
    that opens a port which no longer exists makes it anew (``SharedMemGlobal::
    open_port``), and nobody is left to remove it. Nobody can use one either: a
    listener holds its ``_el`` open, and whoever opens or makes a port first takes its
    mutex (``open_port_internal`` opens or creates ``sem.<port>_mutex`` and holds it
    while it maps the segment), so a port without one is in nobody's hands."""
    return _orphans(fastdds_files(), mutexes=False, ports=True)


def _orphans(present: set[str], *, mutexes: bool, ports: bool) -> set[str]:
    """The orphaned port mutexes and/or ports among ``present``, with one look at who
    uses what (``in_use`` reads every process's maps and descriptors)."""
    candidates = {
        name
        for name in present
        if (mutexes and (m := _MUTEX.fullmatch(name)) and m[1] not in present)
        or (
            ports
            and _PORT.fullmatch(name)
            and f"{name}_el" not in present
            and f"sem.{name}_mutex" not in present
        )
    }
    return candidates - in_use() if candidates else set()


def remove_orphaned_port_files() -> list[str]:
    """Remove :func:`orphaned_port_mutexes` and :func:`orphaned_ports`; returns their
    names. Each node does as it leaves, and so does whoever started the nodes once they
    have all left (the benchmark's pipeline, the tests): nodes leaving at the same
    moment each see the others still using the port, so the last one's look can come
    too early."""
    removed = sorted(_orphans(fastdds_files(), mutexes=True, ports=True))
    # A port someone began to open since (its mutex is there now) is theirs.
    removed = [
        name
        for name in removed
        if not (_PORT.fullmatch(name) and (SHM / f"sem.{name}_mutex").exists())
    ]
    for name in removed:
        (SHM / name).unlink(missing_ok=True)
    return removed


def stale_files(before: set[str], domain_id: int) -> set[str]:
    """Files that appeared since ``before``, may be the domain's, and no live process
    maps or holds open."""
    return {
        name for name in fastdds_files() - before - in_use() if may_be_in_domain(name, domain_id)
    }


def remove_stale(before: set[str], domain_id: int) -> list[str]:
    """Remove :func:`stale_files`; returns their names."""
    removed = sorted(stale_files(before, domain_id))
    for name in removed:
        (SHM / name).unlink(missing_ok=True)
    return removed
