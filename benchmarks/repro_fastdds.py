"""Minimal reproductions of the two Fast DDS faults the nodes work around (issue 24).

Plain rclpy, nothing of this package's nodes: two or three processes on Fast DDS's
shared-memory transport in a ROS domain of their own (default 230), on loopback.

``--case port``: **a lone port segment after clean exits.** A listener subscribes,
a talker publishes at about 2 kHz; the listener leaves cleanly (its node destroyed,
rclpy shut down) while the talker still sends, then the talker leaves cleanly too.
Each round then looks in /dev/shm for port segments of the domain that nobody holds
(``ros.shm.orphaned_ports``: no listener's ``_el``, no mutex, no process maps it).
The mechanism we read in Fast DDS 2.14's ``SharedMemGlobal::open_port``: a sender
whose port has gone makes it anew, and nobody is left to remove it. Workaround in
the product: every node removes orphaned port files as it leaves
(``lifecycle.shutdown``), and so does whoever started the nodes once all have left.

``--case deletion``: **a participant's deletion racing a peer's departure.** Three
peers, each with a publisher and a subscription on one topic, publishing at about
1 kHz; at one wall-clock instant they all destroy their nodes. Each times its
``destroy_node`` and ``rclpy.shutdown``; one over ``--grace-s`` is a hit and prints
every thread's stack (faulthandler). Seen on fresh-clone CI: a controller spun for
minutes in ``DomainParticipant::set_listener`` (called by the deletion) while Fast
DDS's UDP thread, in the participant listener's ``onWriterDiscovery`` for a peer
leaving at that moment, waited on a lock the deletion held. Upstream:
eProsima/Fast-DDS#6513 (open: ``set_listener``, called with an infinite timeout from
``delete_participant``, spins for as long as a participant-listener callback is in
flight); the wait was added by eProsima/Fast-DDS#3089. Workaround in the product:
``lifecycle.shutdown`` gives the deletion SHUTDOWN_GRACE_S, then leaves with the
exit code its run earned (a watchdog outside the GIL, ``ros/hard_exit.py``).

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python benchmarks/repro_fastdds.py \\
        --case port --rounds 20

Prints one line per round and a count. A fault seen once in many CI runs may not show
in a few rounds: the count is the measurement, whatever it is.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from precision_stage_ros.ros import shm

CHILD = r"""
import faulthandler, sys, time
import rclpy
from std_msgs.msg import Float64

role, topic = sys.argv[1], sys.argv[2]
stop_at, linger_s, grace_s = (float(a) for a in sys.argv[3:6])
rclpy.init()
node = rclpy.create_node(f"repro_{role}")
got = [0]
sub = node.create_subscription(Float64, topic, lambda m: got.__setitem__(0, got[0] + 1), 10)
pub = node.create_publisher(Float64, topic, 10) if role != "listener" else None
period_s = 0.0005 if role == "talker" else 0.001
end = stop_at + (linger_s if role == "talker" else 0.0)
msg = Float64()
while time.time() < end:
    if pub is not None:
        msg.data = time.time()
        pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=period_s)
faulthandler.dump_traceback_later(grace_s, exit=False)  # a hit: every thread's stack
started = time.monotonic()
node.destroy_node()
rclpy.shutdown()
took = time.monotonic() - started
faulthandler.cancel_dump_traceback_later()
print(f"{role}: received {got[0]}, deletion took {took:.3f} s", flush=True)
"""


def run_round(args: argparse.Namespace, topic: str) -> tuple[list[str], float, set[str]]:
    """One round: the children's lines, the slowest deletion, the lone ports after."""
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(args.domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
    }
    stop_at = time.time() + args.run_s
    roles = ("listener", "talker") if args.case == "port" else ("peer_a", "peer_b", "peer_c")
    linger = str(args.linger_s if args.case == "port" else 0.0)
    children = [
        subprocess.Popen(
            [sys.executable, "-c", CHILD, role, topic, repr(stop_at), linger, str(args.grace_s)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for role in roles
    ]
    lines: list[str] = []
    slowest = 0.0
    for child in children:  # ours, by PID
        try:
            out, _ = child.communicate(timeout=args.run_s + args.linger_s + 120)
        except subprocess.TimeoutExpired:
            child.kill()
            out, _ = child.communicate()
            out += f"\n(pid {child.pid} killed: still deleting after 120 s)"
            slowest = float("inf")
        lines += [line for line in out.splitlines() if line.strip()]
        for line in out.splitlines():
            if "deletion took" in line:
                slowest = max(slowest, float(line.rsplit(" ", 2)[-2]))
    lone = {name for name in shm.orphaned_ports() if shm.may_be_in_domain(name, args.domain_id)}
    return lines, slowest, lone


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=("port", "deletion"), required=True)
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--domain-id", type=int, default=230)
    parser.add_argument("--run-s", type=float, default=3.0, help="talking before the exits")
    parser.add_argument("--linger-s", type=float, default=0.3, help="port: talker after")
    parser.add_argument("--grace-s", type=float, default=5.0, help="deletion: a hit past it")
    parser.add_argument(
        "--keep", action="store_true", help="port: leave the lone ports (default: remove them)"
    )
    args = parser.parse_args()
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        print("error: set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST", file=sys.stderr)
        return 2
    hits = 0
    for n in range(args.rounds):
        lines, slowest, lone = run_round(args, f"repro_{os.getpid()}_{n}")
        hit = bool(lone) if args.case == "port" else slowest > args.grace_s
        hits += hit
        what = f"lone ports {sorted(lone)}" if lone else "no lone port"
        received = ", ".join(line.split(", deletion")[0] for line in lines if "received" in line)
        print(
            f"round {n + 1}: {received}; slowest deletion {slowest:.3f} s, {what}"
            + ("  <- HIT" if hit else "")
        )
        if hit or any("Thread 0x" in line for line in lines):
            print("\n".join(f"    {line}" for line in lines))
        if lone and not args.keep:
            for name in lone:
                (shm.SHM / name).unlink(missing_ok=True)
    print(
        f"repro_fastdds --case {args.case}: {hits} hit(s) in {args.rounds} rounds "
        f"(Fast DDS files now in {shm.SHM}: {len(shm.fastdds_files())}; "
        f"{Path(sys.executable).parent.parent.name})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
