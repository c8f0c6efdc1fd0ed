"""Only stale Fast DDS files of the run's own domain are ever removed."""

from __future__ import annotations

import mmap
import os
import subprocess
import sys

import pytest

from precision_stage_ros.ros import shm

pytestmark = pytest.mark.skipif(not shm.SHM.is_dir(), reason="no /dev/shm on this system")

DOMAIN = 231  # ports 65150..65399


def make(name: str) -> str:
    path = shm.SHM / name
    if path.exists():
        pytest.skip(f"{path} exists: a participant of domain {DOMAIN} is running")
    path.write_bytes(b"\0" * 4096)
    return name


def test_a_stale_file_of_the_domain_goes_and_nothing_else_does():
    pid = os.getpid()
    before_name = make(f"fastrtps_port{65150 + 3}")
    before = shm.fastdds_files()
    stale = make(f"sem.fastrtps_port{65150 + 7}_mutex")
    segment = make(f"fastrtps_test{pid:x}segment")
    other_domain = make(f"fastrtps_port{7400 + 250 * 3 + 7}")
    mapped = make(f"fastrtps_port{65150 + 9}")
    # The mutex of a port in use is the port's, though it is mapped only while taken.
    mapped_mutex = make(f"sem.fastrtps_port{65150 + 9}_mutex")
    # A live participant's lock file is held open, not mapped (another run's, beside).
    held = make(f"fastrtps_test{pid:x}segment_el")
    with open(shm.SHM / mapped, "r+b") as handle, open(shm.SHM / held, "rb"):
        view = mmap.mmap(handle.fileno(), 0)
        try:
            removed = shm.remove_stale(before, DOMAIN)
        finally:
            view.close()
    try:
        assert stale in removed and segment in removed
        assert not (shm.SHM / stale).exists() and not (shm.SHM / segment).exists()
        for kept in (before_name, other_domain, mapped, mapped_mutex, held):
            assert kept not in removed and (shm.SHM / kept).exists()
    finally:
        for name in (before_name, stale, segment, other_domain, mapped, mapped_mutex, held):
            (shm.SHM / name).unlink(missing_ok=True)


def test_a_port_mutex_goes_with_its_port_and_only_when_nobody_maps_it():
    orphan = make(f"sem.fastrtps_port{65150 + 11}_mutex")
    orphan_3 = make(f"sem.fastdds_port{65150 + 14}_mutex")  # Fast DDS 3 (Kilted)
    with_port = make(f"sem.fastrtps_port{65150 + 12}_mutex")
    port = make(f"fastrtps_port{65150 + 12}")
    mapped = make(f"sem.fastrtps_port{65150 + 13}_mutex")
    try:
        with open(shm.SHM / mapped, "r+b") as handle:
            view = mmap.mmap(handle.fileno(), 0)
            try:
                found = shm.orphaned_port_mutexes()
            finally:
                view.close()
        assert orphan in found and orphan_3 in found
        assert not {with_port, port, mapped} & found
    finally:
        for name in (orphan, orphan_3, with_port, port, mapped):
            (shm.SHM / name).unlink(missing_ok=True)


def test_a_port_left_alone_goes_and_one_anybody_has_stays():
    # Fast DDS's own rules (SharedMemGlobal): a listener holds the port's _el open,
    # and whoever opens or makes a port holds its mutex meanwhile.
    alone = make(f"fastrtps_port{65150 + 21}")
    alone_3 = make(f"fastdds_port{65150 + 22}")  # Fast DDS 3 (Kilted)
    listened = make(f"fastrtps_port{65150 + 23}")
    listener = make(f"fastrtps_port{65150 + 23}_el")
    being_opened = make(f"fastrtps_port{65150 + 24}")
    its_mutex = make(f"sem.fastrtps_port{65150 + 24}_mutex")
    mapped = make(f"fastrtps_port{65150 + 25}")
    names = (alone, alone_3, listened, listener, being_opened, its_mutex, mapped)
    try:
        with open(shm.SHM / mapped, "r+b") as handle:
            view = mmap.mmap(handle.fileno(), 0)
            try:
                found = shm.orphaned_ports()
                removed = shm.remove_orphaned_port_files()
            finally:
                view.close()
        assert {alone, alone_3} <= found and {alone, alone_3} <= set(removed)
        assert not {listened, being_opened, mapped} & (found | set(removed))
        for kept in (listened, listener, being_opened, its_mutex, mapped):
            assert (shm.SHM / kept).exists()
        assert not (shm.SHM / alone).exists() and not (shm.SHM / alone_3).exists()
    finally:
        for name in names:
            (shm.SHM / name).unlink(missing_ok=True)


NAMESAKE = r"""
import sys
held = open(sys.argv[1], "wb")  # a file of the same name in the child's own /dev/shm
print("ready", flush=True)
sys.stdin.read()
"""


def _in_own_namespace(code: str, *args: str) -> list[str]:
    """``python -c code args`` in a mount namespace with a /dev/shm of its own, as
    test/tools/isolated-python runs the suite's workers."""
    userns = "" if os.getuid() == 0 else "--user --map-root-user"
    return [
        "sh",
        "-c",
        f"exec unshare {userns} --mount --propagation private -- sh -c "
        '\'mount -t tmpfs -o mode=1777 tmpfs /dev/shm && exec "$0" "$@"\' "$@"',
        "sh",
        sys.executable,
        "-c",
        code,
        *args,
    ]


def test_a_namesake_in_another_mount_namespace_is_not_ours():
    # Seen on fresh-clone CI: a node leaving kept its fastrtps_port7000_el because a
    # node of the suite's other worker (its own /dev/shm) held one of that name too.
    name = make(f"fastrtps_port{65150 + 30}_el")
    child = subprocess.Popen(
        _in_own_namespace(NAMESAKE, str(shm.SHM / name)),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        if child.stdout.readline().strip() != "ready":
            child.kill()
            _, err = child.communicate()
            pytest.skip(f"this machine makes no mount namespace, so no namesake: {err}")
        # The child holds its namesake open; nobody holds ours.
        assert name not in shm.in_use()
        assert name in shm.stale_files(set(), DOMAIN)
        with open(shm.SHM / name, "rb"):
            assert name in shm.in_use()
            assert name in shm.held_only_by_this_process()  # the namesake is not a holder
    finally:
        if child.poll() is None:
            child.communicate(input="", timeout=30)
        (shm.SHM / name).unlink(missing_ok=True)
