"""What the live view costs the loop (issue 13: no more than 10 %).

`precision-stage benchmark --mode adaptive` without the view, and with the logger
serving it (`--viewer PORT`) and a client in this process subscribed to every channel
as the app would be, interleaved (this machine's speed drifts by ±25 % within
minutes). Prints each run's real-time factor, the client's message count, and the
medians with their ratio.

    .venv/bin/python benchmarks/bench_viewer.py [--runs 3]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def watch(port: int, counts: dict[str, int], stop: threading.Event) -> None:
    """The app's side: connect when the logger serves, subscribe to every channel."""
    import websockets

    from precision_stage_ros.io.live_view import SUBPROTOCOL

    async def session() -> None:
        while not stop.is_set():
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL])
            except OSError:
                await asyncio.sleep(0.1)
                continue
            next_id = 1
            try:
                async for raw in ws:
                    if isinstance(raw, str):
                        message = json.loads(raw)
                        if message["op"] == "advertise":
                            subscriptions = []
                            for channel in message["channels"]:
                                subscriptions.append({"id": next_id, "channelId": channel["id"]})
                                next_id += 1
                            await ws.send(
                                json.dumps({"op": "subscribe", "subscriptions": subscriptions})
                            )
                    else:
                        counts["messages"] += 1
            except websockets.ConnectionClosed:
                pass
            counts["sessions"] += 1

    asyncio.run(session())


def benchmark(out: Path, viewer_port: int | None) -> dict:
    from bench_timing import benchmark as adaptive_benchmark  # this directory's

    extra = () if viewer_port is None else ("--viewer", str(viewer_port))
    return adaptive_benchmark(None, out, extra)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    rtf: dict[str, list[float]] = {"without": [], "with": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            result = benchmark(Path(tmp) / f"off{i}", None)
            rtf["without"].append(result["realtime_factor"])
            print(f"run {i + 1}: without the view  RTF {result['realtime_factor']:.3f}", flush=True)
            port = free_port()
            counts = {"messages": 0, "sessions": 0}
            stop = threading.Event()
            client = threading.Thread(target=watch, args=(port, counts, stop), daemon=True)
            client.start()
            start = time.monotonic()
            result = benchmark(Path(tmp) / f"on{i}", port)
            stop.set()
            client.join(timeout=10)
            rtf["with"].append(result["realtime_factor"])
            print(
                f"run {i + 1}: with the view     RTF {result['realtime_factor']:.3f} "
                f"({counts['messages']} messages to the client in "
                f"{time.monotonic() - start:.1f} s)",
                flush=True,
            )
    without, with_view = statistics.median(rtf["without"]), statistics.median(rtf["with"])
    print(
        f"median RTF without the view {without:.3f}, with it {with_view:.3f}: "
        f"{with_view / without:.3f} of the speed ({(1 - with_view / without) * 100:+.1f} % slower)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
