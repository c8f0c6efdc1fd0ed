"""Probe foxglove-sdk's subscribe race, the reason io/live_view.py makes every channel
before its server starts (run it again when the SDK is upgraded).

    .venv/bin/python benchmarks/probe_viewer_subscribe_race.py [CHANNELS]

A client connects, and subscribes to each channel the moment it is advertised. With
the channels made after the client connected ("after"), the SDK can queue a channel's
advertisement before it records the channel for that client, and a quick subscription
is then refused with "Unknown channel ID". With them made before the server starts
("before", what LiveView does), none may be. Prints the refusals of each case; exits 1
if "before" had any.
"""

from __future__ import annotations

import asyncio
import importlib.metadata
import json
import sys
import threading
import time

import foxglove
import websockets

SUBPROTOCOL = "foxglove.sdk.v1"


async def subscribe_to_each(url: str, channels: int, connected: threading.Event) -> dict:
    """A client that subscribes to each channel as it is advertised; what it heard."""
    counts = {"advertised": 0, "refused": 0}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        connected.set()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and counts["advertised"] < channels:
            try:
                raw = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            message = {} if isinstance(raw, bytes) else json.loads(raw)
            if message.get("op") == "advertise":
                first = counts["advertised"]
                counts["advertised"] += len(message["channels"])
                subscriptions = [
                    {"id": first + i, "channelId": c["id"]}
                    for i, c in enumerate(message["channels"])
                ]
                await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            elif message.get("op") == "status" and "Unknown channel" in message["message"]:
                counts["refused"] += 1
        # The refusals of the last subscriptions come after their advertisements.
        try:
            while True:
                raw = await asyncio.wait_for(ws.recv(), 1.0)
                message = {} if isinstance(raw, bytes) else json.loads(raw)
                if message.get("op") == "status" and "Unknown channel" in message["message"]:
                    counts["refused"] += 1
        except TimeoutError:
            pass
    return counts


def refusals(channels: int, made_before_start: bool) -> tuple[int, int]:
    """(subscriptions refused, channels advertised) for one server and one client."""
    context = foxglove.Context()
    kept = []

    def make(i: int) -> None:
        kept.append(foxglove.Channel(f"/t{i}", message_encoding="json", context=context))

    if made_before_start:
        for i in range(channels):
            make(i)
    server = foxglove.start_server(host="127.0.0.1", port=0, context=context)
    connected = threading.Event()
    heard: dict = {}
    url = f"ws://127.0.0.1:{server.port}"
    thread = threading.Thread(
        target=lambda: heard.update(asyncio.run(subscribe_to_each(url, channels, connected)))
    )
    thread.start()
    connected.wait(10.0)
    if not made_before_start:
        for i in range(channels):
            make(i)
            time.sleep(0.001)  # as the logger made them, one topic at a time
    thread.join()
    server.stop()
    return heard["refused"], heard["advertised"]


def main() -> int:
    channels = int(sys.argv[1]) if len(sys.argv) > 1 else 300
    print(f"foxglove-sdk {importlib.metadata.version('foxglove-sdk')}")
    worst_before = 0
    for case in ("after", "before", "after", "before"):
        refused, advertised = refusals(channels, made_before_start=case == "before")
        print(f"channels made {case:6s} start: {refused:4d} of {advertised} subscriptions refused")
        if case == "before":
            worst_before = max(worst_before, refused)
    return 1 if worst_before else 0


if __name__ == "__main__":
    sys.exit(main())
