"""The live view end to end: the three nodes with the logger serving the run
(viewer: true), and a WebSocket client in this process that speaks the Foxglove
protocol as the app does. What the client receives must be what the log holds for
the same stamps; a parameter set through the server must take effect in the
controller and be recorded as `ros2 param set`'s is; a bad one is refused with the
node's reason; a client that sends junk changes nothing in the run or its log."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

from precision_stage_ros.analysis.logs import logged_interventions, open_run  # noqa: E402
from precision_stage_ros.io.cdr import decode_joint_state  # noqa: E402
from precision_stage_ros.io.live_view import SUBPROTOCOL  # noqa: E402
from precision_stage_ros.io.mcap_reader import McapReader  # noqa: E402
from precision_stage_ros.io.topics import STATUS  # noqa: E402
from precision_stage_ros.params.config import load_scenario  # noqa: E402

pytestmark = pytest.mark.ros  # starts ROS 2 node processes

RATE_HZ = 10_000.0
VIEW_HZ = 200.0
DURATION_S = 4.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class App:
    """The app's side of the protocol (JSON control, binary data)."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.data: dict[int, list[tuple[int, bytes]]] = {}
        self.json: list[dict] = []
        self.times = 0

    async def receive(self, timeout: float) -> None:
        raw = await asyncio.wait_for(self.ws.recv(), timeout)
        if isinstance(raw, str):
            self.json.append(json.loads(raw))
        elif raw[0] == 1:
            sub, log_time = struct.unpack_from("<IQ", raw, 1)
            self.data.setdefault(sub, []).append((log_time, bytes(raw[13:])))
        elif raw[0] == 2:
            self.times += 1

    async def next_json(self, op: str, request_id: str | None = None) -> dict:
        deadline = time.monotonic() + 30
        while True:
            for i, m in enumerate(self.json):
                if m["op"] == op and (request_id is None or m.get("id") == request_id):
                    return self.json.pop(i)
            assert time.monotonic() < deadline, (op, self.json[-5:])
            await self.receive(30)

    async def send(self, **message) -> None:
        await self.ws.send(json.dumps(message))


async def connect(port: int, procs) -> object:
    deadline = time.monotonic() + 60
    while True:
        try:
            return await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL])
        except OSError:
            assert all(p.poll() is None for p in procs), "a node left before serving"
            assert time.monotonic() < deadline, "the live view never served"
            await asyncio.sleep(0.2)


def start_viewing_logger(tmp_path, nodes, **popen) -> tuple[Path, int]:
    """The logger recording to run.mcap and serving the view on a free port."""
    log = tmp_path / "run.mcap"
    port = free_port()
    nodes.start(
        "logger",
        "logger",
        {"output_path": str(log), "viewer": True, "viewer_port": port, "viewer_rate_hz": VIEW_HZ},
        **popen,
    )
    return log, port


def what_each_said(nodes) -> list[str]:
    """Each node's exit and the end of its stderr, once it has left (up to 60 s: the run
    ends by itself); one still running is left to the fixture, which shows its stacks."""
    said = []
    for name, proc in nodes.procs.items():
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=60)
        if proc.returncode is None:
            said.append(f"--- {name}: still running")
        else:
            said.append(
                f"--- {name}: exit {proc.returncode}\n{proc.stderr.read().decode()[-3000:]}"
            )
    return said


def test_the_app_sees_the_log_and_sets_the_controllers_parameters(tmp_path, nodes):
    log, port = start_viewing_logger(tmp_path, nodes, stderr=subprocess.PIPE)
    nodes.start("controller", "controller", {}, stderr=subprocess.PIPE)
    nodes.start(
        "stage", "stage", {"duration_s": DURATION_S}, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    procs = list(nodes.procs.values())
    outcome: dict[str, object] = {}
    rounds: list[str] = []  # what the app asked and was told, for a failure's message

    async def session() -> None:
        ws = await connect(port, procs)
        app = App(ws)
        # Channels are advertised as the logger creates them, in one or more messages.
        ids: dict[str, int] = {}
        while not {"/clock", "/stage/state", STATUS, "/precision_stage/parameters"} <= set(ids):
            ids.update(
                {c["topic"]: c["id"] for c in (await app.next_json("advertise"))["channels"]}
            )
        await ws.send(b"\xff\x00junk")  # the SDK answers with a status; nothing else
        await app.send(
            op="subscribe",
            subscriptions=[
                {"id": 1, "channelId": ids[STATUS]},
                {"id": 2, "channelId": ids["/stage/state"]},
                {"id": 3, "channelId": ids["/clock"]},
            ],
        )
        # The Parameters panel: the controller's own, named as foxglove_bridge does.
        # (Empty, with a status saying why, until the controller is on the graph.)
        values: dict[str, object] = {}
        while "/controller.ks_n_s_per_m" not in values:
            asked = time.monotonic()
            await app.send(op="getParameters", parameterNames=[], id="all")
            answer = await app.next_json("parameterValues", "all")
            values = {p["name"]: p["value"] for p in answer["parameters"]}
            rounds.append(
                f"getParameters answered {len(values)} in {time.monotonic() - asked:.2f} s; "
                f"statuses so far {[m.get('message') for m in app.json if m['op'] == 'status']}"
            )
        started = load_scenario().controller
        assert values["/controller.ks_n_s_per_m"] == started.ks_n_s_per_m
        assert values["/controller.mode"] == started.mode.value
        # Samples are flowing before the change is made, so it lands mid-run.
        while len(app.data.get(1, [])) < 20:
            await app.receive(30)
        # 80 as the app may send a whole double: typed by the schema, as param set does.
        await app.send(
            op="setParameters",
            parameters=[{"name": "/controller.ks_n_s_per_m", "value": 80}],
            id="set",
        )
        answer = await app.next_json("parameterValues", "set")
        outcome["set"] = answer["parameters"]
        # Whatever the server said of it (an empty answer comes with a status saying why).
        outcome["set_statuses"] = [m for m in app.json if m["op"] == "status"]
        await app.send(
            op="setParameters",
            parameters=[{"name": "/controller.force_limit_n", "value": -1.0}],
            id="bad",
        )
        outcome["refusal"] = (await app.next_json("status", "bad"))["message"]
        outcome["kept"] = (await app.next_json("parameterValues", "bad"))["parameters"]
        # A second client that subscribes to everything and vanishes mid-run, without
        # a close handshake: the run and its log must not notice.
        other = await connect(port, procs)
        advertised = json.loads(await other.recv())
        while advertised["op"] != "advertise":
            advertised = json.loads(await other.recv())
        await other.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [
                        {"id": i, "channelId": c["id"]}
                        for i, c in enumerate(advertised["channels"], start=1)
                    ],
                }
            )
        )
        await asyncio.sleep(0.5)
        other.transport.abort()
        # Everything until the logger closes the server at the end of the run.
        try:
            while True:
                await app.receive(120)
        except websockets.ConnectionClosed:
            pass
        outcome["data"] = app.data
        outcome["times"] = app.times

    session_start = time.monotonic()
    try:
        asyncio.run(session())
    except Exception as exc:
        # Seen once (fresh-clone CI r1 of e3c026b, quiet, 2026-12-24): the server closed
        # the connection while the app still asked for the controller's parameters, the
        # run (complete in its log) over by then. What each side said, for the next time.
        raise AssertionError(
            f"the app's session failed after {time.monotonic() - session_start:.1f} s: {exc!r}\n"
            + "\n".join(rounds + what_each_said(nodes))
        ) from exc
    for name, proc in nodes.procs.items():
        assert proc.wait(timeout=180) == 0, (name, proc.stderr.read().decode()[-2000:])

    assert outcome["set"] == [
        {"name": "/controller.ks_n_s_per_m", "type": "float64", "value": 80.0}
    ], outcome["set_statuses"]
    refusal = str(outcome["refusal"])
    assert "/controller refused force_limit_n = -1.0" in refusal, refusal
    assert outcome["kept"][0]["value"] > 0  # the node kept its limit

    # What the app received is byte for byte what the log holds at those stamps.
    logged = {
        t_ns: bytes(data)
        for channel, t_ns, data in McapReader(log).messages()
        if channel.topic == STATUS
    }
    received = outcome["data"][1]
    assert len(received) > 50
    for t_ns, payload in received:
        assert payload == logged[t_ns]
        assert decode_joint_state(payload).stamp_ns == t_ns
    # Decimated to the view's rate: one sample in each 1/VIEW_HZ of simulated time,
    # the same samples on the stage's state as on the controller's status.
    period_ns = int(1e9 / VIEW_HZ)
    stamps = np.array([t for t, _ in received])
    assert np.all(stamps % period_ns == 0)
    assert np.all(np.diff(stamps) >= period_ns)
    state_stamps = {t for t, _ in outcome["data"][2]}
    assert set(stamps.tolist()) <= state_stamps | {int(stamps[-1])}
    assert outcome["times"] > 0

    # The change took effect at a sample and is recorded as param set's is: analyze
    # and replay read it from the log like any other.
    run = open_run(log)
    assert run.run_record.outcome == "complete"
    changes = logged_interventions(run, sample_rate_hz=RATE_HZ).changes
    assert [v for v in changes.values()] == [{"ks_n_s_per_m": 80.0}]
    (k,) = changes
    assert 0 < k < DURATION_S * RATE_HZ
    status = run.joint_states(STATUS)
    assert status.column("last_change_sample")[-1] == k
    # Every sample is in the log, the view notwithstanding.
    assert run.counts[STATUS] == DURATION_S * RATE_HZ


@pytest.mark.parametrize("case", ["port_in_use", "remote_address"])
def test_a_viewer_that_cannot_serve_is_one_error_line_and_no_log(tmp_path, nodes, case):
    log = tmp_path / "run.mcap"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        if case == "port_in_use":
            overrides = {"viewer_port": taken.getsockname()[1]}
            needle = f"cannot serve on 127.0.0.1:{taken.getsockname()[1]}"
        else:
            overrides = {"viewer_address": "0.0.0.0", "viewer_port": 0}
            needle = "'0.0.0.0' is not a loopback address"
        proc = nodes.start(
            "logger",
            "logger",
            {"output_path": str(log), "viewer": True, **overrides},
            stderr=subprocess.PIPE,
        )
        assert proc.wait(timeout=60) == 2
    err = proc.stderr.read().decode()
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and needle in errors[0], err
    assert not log.exists()  # nothing left for overwrite: false to refuse next time


CLIENT = Path(__file__).resolve().parent.parent / "tools" / "foxglove" / "client.js"


def foxglove_client(port: int, subprotocol: str, assignment: str, **popen) -> subprocess.Popen:
    """Foxglove's own npm client (test/tools/foxglove/client.js, installed by make test)."""
    argv = ["node", str(CLIENT), f"ws://127.0.0.1:{port}", subprotocol, assignment, "20", "120000"]
    env = {**os.environ, "NODE_PATH": str(CLIENT.parent / "node_modules")}
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, text=True, **popen)


def test_foxgloves_own_client_subscribes_decodes_and_sets_a_parameter(tmp_path, nodes):
    """@foxglove/ws-protocol, as an app built on it connects: with foxglove.sdk.v1 (the
    subprotocol the SDK's server speaks, and the README says is supported) it decodes
    the CDR messages by the advertised schemas, and its parameter set takes effect in
    the controller and is in the log. Offering only foxglove.websocket.v1 (the
    library's default, Lichtblick's) is refused at the handshake, as the README says."""
    log, port = start_viewing_logger(tmp_path, nodes)
    client = foxglove_client(port, SUBPROTOCOL, "/controller.ks_n_s_per_m=70.0")
    old = foxglove_client(port, "foxglove.websocket.v1", "/controller.ks_n_s_per_m=90.0")
    nodes.start("controller", "controller")
    nodes.start("stage", "stage", {"duration_s": 2.0})
    said = json.loads(client.communicate(timeout=180)[0])
    refused = json.loads(old.communicate(timeout=180)[0])
    for name, proc in nodes.procs.items():
        assert proc.wait(timeout=180) == 0, name
    # Whole, as a string: pytest would cut the dict short.
    assert client.returncode == 0, json.dumps(said)
    assert old.returncode == 3 and refused["refused"] == "HTTP 400", refused

    assert said["subprotocol"] == SUBPROTOCOL and "parameters" in said["capabilities"]
    assert {"/stage/encoder", "/controller/status", "/clock"} <= set(said["channels"])
    assert said["decoded"]["/stage/encoder"] >= 20 and said["decoded"]["/controller/status"] > 0
    # What it decoded is what the log holds at that stamp.
    encoder = said["encoder"]
    t_ns = encoder["sec"] * 1_000_000_000 + encoder["nanosec"]
    logged = {
        stamp: decode_joint_state(bytes(data))
        for channel, stamp, data in McapReader(log).messages()
        if channel.topic == "/stage/encoder"
    }
    assert list(logged[t_ns].position) == encoder["position"]
    assert said["parameters"] > 20  # every parameter the server offers, the controller's among them
    assert said["set"] == [{"name": "/controller.ks_n_s_per_m", "type": "float64", "value": 70.0}]
    changes = logged_interventions(open_run(log), sample_rate_hz=RATE_HZ).changes
    assert list(changes.values()) == [{"ks_n_s_per_m": 70.0}]
