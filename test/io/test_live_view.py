"""The live view's server (io/live_view.py), from a WebSocket client speaking the
Foxglove protocol as the app does, with no ROS: decimation, the server's time,
latched topics, the Parameters panel, bad input, and a client that sends junk."""

from __future__ import annotations

import asyncio
import json
import socket
import struct

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from precision_stage_ros.errors import ConfigError  # noqa: E402
from precision_stage_ros.io.cdr import JointStateEncoder, decode_joint_state  # noqa: E402
from precision_stage_ros.io.live_view import (  # noqa: E402
    SUBPROTOCOL,
    LiveView,
    ViewedTopic,
    check_address,
)
from precision_stage_ros.io.topics import JOINT_STATE, sample_time_ns  # noqa: E402

MESSAGE_DATA = 1  # the protocol's binary opcodes
TIME = 2
RATE_HZ = 10_000.0


class FakeParameters:
    """A node's parameters: a double that must stay positive."""

    def __init__(self) -> None:
        self.values = {"/controller.ks_n_s_per_m": 50.0, "/controller.mode": "adaptive"}

    def get(self, names):
        return [(n, self.values[n]) for n in (names or sorted(self.values))]

    def set(self, items):
        refused = []
        for name, value in items:
            if isinstance(value, (int, float)) and value <= 0:
                refused.append(f"/controller refused {name} = {value!r}: must be > 0")
            else:
                self.values[name] = float(value)
        return refused


class Client:
    """The app's side: JSON control messages, binary data messages."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.data: dict[int, list[tuple[int, bytes]]] = {}
        self.times: list[int] = []
        self.json: list[dict] = []

    async def next_json(self, op: str, timeout: float = 5.0) -> dict:
        while True:
            for i, m in enumerate(self.json):
                if m["op"] == op:
                    return self.json.pop(i)
            await self.receive(timeout)

    async def receive(self, timeout: float = 5.0) -> None:
        raw = await asyncio.wait_for(self.ws.recv(), timeout)
        if isinstance(raw, str):
            self.json.append(json.loads(raw))
        elif raw[0] == MESSAGE_DATA:
            sub, log_time = struct.unpack_from("<IQ", raw, 1)
            self.data.setdefault(sub, []).append((log_time, bytes(raw[13:])))
        elif raw[0] == TIME:
            self.times.append(struct.unpack_from("<Q", raw, 1)[0])

    async def drain(self, seconds: float) -> None:
        try:
            while True:
                await self.receive(seconds)
        except TimeoutError:
            pass

    async def send(self, **message) -> None:
        await self.ws.send(json.dumps(message))


def _view(*topics: ViewedTopic, **kw) -> LiveView:
    return LiveView(
        address="127.0.0.1", port=0, rate_hz=kw.pop("rate_hz", 200.0), topics=topics, **kw
    )


def _run(view: LiveView, body) -> None:
    async def main() -> None:
        async with websockets.connect(view.url, subprotocols=[SUBPROTOCOL]) as ws:
            client = Client(ws)
            await body(client)

    try:
        asyncio.run(main())
    finally:
        view.close()


def test_per_sample_topics_are_decimated_on_the_same_samples_and_clock_is_the_time():
    view = _view(
        ViewedTopic("/stage/state", JOINT_STATE, per_sample=True),
        ViewedTopic("/controller/status", JOINT_STATE, per_sample=True),
        ViewedTopic("/clock", "rosgraph_msgs/msg/Clock", per_sample=True),
        rate_hz=200.0,
    )
    state, status, clock = 0, 1, 2
    encode = JointStateEncoder(name=["stage_x"], positions=1).encode

    async def body(client: Client) -> None:
        info = await client.next_json("serverInfo")
        assert "time" in info["capabilities"]
        channels = (await client.next_json("advertise"))["channels"]
        by_topic = {c["topic"]: c for c in channels}
        # The log's schema: ros2msg text of the type, dependencies included.
        assert by_topic["/stage/state"]["schemaEncoding"] == "ros2msg"
        assert by_topic["/stage/state"]["encoding"] == "cdr"
        assert "MSG: std_msgs/Header" in by_topic["/stage/state"]["schema"]
        await client.send(
            op="subscribe",
            subscriptions=[
                {"id": 1, "channelId": by_topic["/stage/state"]["id"]},
                {"id": 2, "channelId": by_topic["/controller/status"]["id"]},
                {"id": 3, "channelId": by_topic["/clock"]["id"]},
            ],
        )
        await asyncio.sleep(0.3)  # the subscription reaches the server's thread
        for k in range(1000):  # 0.1 s at 10 kHz
            t_ns = sample_time_ns(k, RATE_HZ)
            view.offer(state, t_ns, encode(t_ns, (1e-6 * k,)))
            view.offer(status, t_ns, encode(t_ns, (2e-6 * k,)))
            view.offer(clock, t_ns, struct.pack("<4xiI", t_ns // 10**9, t_ns % 10**9))
        await client.drain(1.0)
        # 200 Hz of 10 kHz: every 50th sample, k = 0, 50, ..., 950, on both topics.
        expected = [sample_time_ns(k, RATE_HZ) for k in range(0, 1000, 50)]
        assert [t for t, _ in client.data[1]] == expected
        assert [t for t, _ in client.data[2]] == expected
        # The bytes are the recorded message's, unchanged.
        for t_ns, payload in client.data[1]:
            record = decode_joint_state(payload)
            assert record.stamp_ns == t_ns
            assert record.position == (1e-6 * round(t_ns * RATE_HZ / 1e9),)
        assert client.times == expected

    _run(view, body)


def test_a_latched_topic_is_sent_again_to_each_new_subscriber_and_others_whole():
    view = _view(
        ViewedTopic("/snap", "std_msgs/msg/UInt64", per_sample=False, latched=True),
        ViewedTopic("/events", "std_msgs/msg/UInt64", per_sample=False),
    )
    snapshots, events = 0, 1
    for t_ns, value in ((0, 7), (0, 8)):  # before anyone connected
        view.offer(snapshots, t_ns, struct.pack("<4xQ", value))
        view.offer(events, t_ns, struct.pack("<4xQ", value))

    async def body(client: Client) -> None:
        channels = (await client.next_json("advertise"))["channels"]
        ids = {c["topic"]: c["id"] for c in channels}
        await client.send(
            op="subscribe",
            subscriptions=[
                {"id": 1, "channelId": ids["/snap"]},
                {"id": 2, "channelId": ids["/events"]},
            ],
        )
        await client.drain(1.0)
        assert [p for _, p in client.data[1]] == [struct.pack("<4xQ", v) for v in (7, 8)]
        assert 2 not in client.data  # not latched: what was sent before is gone
        for value in range(5):  # not per sample: never decimated, even at one stamp
            view.offer(events, 1000, struct.pack("<4xQ", value))
        await client.drain(1.0)
        assert len(client.data[2]) == 5

    _run(view, body)


def test_parameters_panel_reads_sets_and_hears_a_refusal_with_the_nodes_reason():
    parameters = FakeParameters()
    view = _view(parameters=parameters)

    async def body(client: Client) -> None:
        info = await client.next_json("serverInfo")
        assert "parameters" in info["capabilities"]
        await client.send(op="getParameters", parameterNames=[], id="all")
        got = await client.next_json("parameterValues")
        assert got["id"] == "all"
        assert {p["name"]: p["value"] for p in got["parameters"]} == parameters.values
        # A whole double goes as a float (typed), so the app shows 50.0, not 50.
        ks = next(p for p in got["parameters"] if p["name"].endswith("ks_n_s_per_m"))
        assert ks["type"] == "float64"
        await client.send(
            op="setParameters",
            parameters=[{"name": "/controller.ks_n_s_per_m", "value": 80}],
            id="set",
        )
        answer = await client.next_json("parameterValues")
        assert answer["parameters"] == [
            {"name": "/controller.ks_n_s_per_m", "type": "float64", "value": 80.0}
        ]
        assert parameters.values["/controller.ks_n_s_per_m"] == 80.0
        await client.send(
            op="setParameters",
            parameters=[{"name": "/controller.ks_n_s_per_m", "value": -5.0}],
            id="bad",
        )
        status = await client.next_json("status")
        assert status["id"] == "bad"
        assert "refused" in status["message"] and "-5.0" in status["message"]
        answer = await client.next_json("parameterValues")
        assert answer["parameters"][0]["value"] == 80.0  # the node kept its value
        # Values pushed by the node's parameter events reach a subscribed client.
        await client.send(op="subscribeParameterUpdates", parameterNames=["/controller.mode"])
        await asyncio.sleep(0.3)
        view.publish_parameters([("/controller.mode", "fixed")])
        pushed = await client.next_json("parameterValues")
        assert pushed["parameters"] == [{"name": "/controller.mode", "value": "fixed"}]

    _run(view, body)


def test_a_client_that_subscribes_at_once_is_told_of_every_channel_and_refused_none():
    # foxglove-sdk refuses, now and then, a subscription to a channel made while the
    # client was connected (io/live_view.py): the view makes all of its channels
    # before it serves, so the first advertisement names every topic, and subscribing
    # to all of them at once is answered on each (latched: its message is sent again
    # to the new subscriber, so no wait for the subscription is needed), with no status.
    topics = [
        ViewedTopic(f"/t{i}", "std_msgs/msg/UInt64", per_sample=False, latched=True)
        for i in range(40)
    ]
    view = _view(*topics)
    for i in range(len(topics)):
        view.offer(i, 10 + i, struct.pack("<4xQ", i))

    async def body(client: Client) -> None:
        channels = (await client.next_json("advertise"))["channels"]
        assert sorted(c["topic"] for c in channels) == sorted(t.topic for t in topics)
        index = {t.topic: i for i, t in enumerate(topics)}
        await client.send(
            op="subscribe",
            subscriptions=[{"id": index[c["topic"]], "channelId": c["id"]} for c in channels],
        )
        while len(client.data) < len(topics):
            await client.receive()
        await client.drain(0.5)
        assert client.data == {i: [(10 + i, struct.pack("<4xQ", i))] for i in range(len(topics))}
        assert [m for m in client.json if m["op"] == "status"] == []

    _run(view, body)


def test_junk_from_a_client_leaves_the_server_serving():
    view = _view(ViewedTopic("/events", "std_msgs/msg/UInt64", per_sample=False))
    topic = 0

    async def body(client: Client) -> None:
        channels = (await client.next_json("advertise"))["channels"]
        await client.ws.send(b"\xff\x00junk")
        await client.ws.send("not json")
        await client.send(op="subscribe", subscriptions=[{"id": 4, "channelId": channels[0]["id"]}])
        await asyncio.sleep(0.3)
        view.offer(topic, 5, struct.pack("<4xQ", 1))
        await client.drain(1.0)
        assert client.data[4] == [(5, struct.pack("<4xQ", 1))]
        # And a second client is served beside the first.
        async with websockets.connect(view.url, subprotocols=[SUBPROTOCOL]) as ws:
            second = Client(ws)
            assert (await second.next_json("serverInfo"))["op"] == "serverInfo"

    _run(view, body)


def test_a_port_in_use_is_one_error_naming_it():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"127.0.0.1:{port}.*in use"):
            LiveView(address="127.0.0.1", port=port, rate_hz=200.0, topics=())


@pytest.mark.parametrize("address", ["0.0.0.0", "192.168.1.10", "::"])
def test_an_address_other_machines_reach_needs_the_explicit_flag(address):
    with pytest.raises(ConfigError, match="viewer_allow_remote"):
        check_address(address, allow_remote=False)
    check_address(address, allow_remote=True)


@pytest.mark.parametrize("address", ["127.0.0.1", "127.0.0.2", "::1", "localhost"])
def test_loopback_addresses_need_no_flag(address):
    check_address(address, allow_remote=False)


def test_an_address_that_is_not_one():
    with pytest.raises(ConfigError, match="'stage.local' is not an IP address"):
        check_address("stage.local", allow_remote=False)
