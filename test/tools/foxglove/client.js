// The test suite's Foxglove client: Foxglove's own protocol library (@foxglove/ws-protocol,
// pinned in package-lock.json, installed by `make test` with `npm ci`) against a live view,
// as an app built on it connects (test/ros/test_viewer.py).
//
//   node client.js URL SUBPROTOCOL NAME=VALUE MESSAGES TIMEOUT_MS
//
// It connects offering SUBPROTOCOL only (retrying while the server is not yet listening),
// subscribes to /stage/encoder and /controller/status, decodes each message with the ros2msg
// schema the server advertised (@foxglove/rosmsg2-serialization), asks for every parameter,
// sets NAME to the number VALUE once MESSAGES encoder messages have been decoded, and prints one
// JSON line when the answer has come: what the server said, and the last decoded encoder
// message. A refused handshake prints {"refused": ...} and exits 3.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const { parse } = require("@foxglove/rosmsg");
const WebSocket = require("ws");

const [url, subprotocol, assignment, messagesArg, timeoutArg] = process.argv.slice(2);
const [paramName, paramValue] = assignment.split("=");
const wanted = Number(messagesArg);
const deadline = Date.now() + Number(timeoutArg);
const TOPICS = ["/stage/encoder", "/controller/status"];

const result = {
  server: null, capabilities: [], channels: [], advertised: {}, decoded: {}, statuses: [],
  parameters: 0, set: null, encoder: null,
};
const readers = new Map(); // subscription id -> { topic, reader }

function finish(code) {
  console.log(JSON.stringify(result));
  process.exit(code);
}

function connect() {
  const ws = new WebSocket(url, [subprotocol]);
  let opened = false;
  ws.on("unexpected-response", (_request, response) => {
    result.refused = `HTTP ${response.statusCode}`;
    finish(3);
  });
  ws.on("error", (error) => {
    // Not listening yet: the logger starts its server as it starts.
    if (error.code === "ECONNREFUSED" && Date.now() < deadline) {
      setTimeout(connect, 100);
    } else if (result.refused === undefined) {
      result.error = String(error);
      finish(4);
    }
  });
  ws.on("open", () => {
    opened = true;
    result.subprotocol = ws.protocol;
  });
  ws.on("close", () => {
    if (opened) finish(5); // the server closed before the parameter's answer
  });
  run(new FoxgloveClient({ ws }));
}

function run(client) {
  let asked = false;
  client.on("serverInfo", (info) => {
    result.server = info.name;
    result.capabilities = info.capabilities;
  });
  client.on("advertise", (channels) => {
    for (const channel of channels) {
      result.channels.push(channel.topic);
      // A topic advertised again (a channel of a new id) is subscribed again; its count
      // goes on, and how often it was advertised is in the result.
      result.advertised[channel.topic] = (result.advertised[channel.topic] ?? 0) + 1;
      if (!TOPICS.includes(channel.topic)) continue;
      const reader = new MessageReader(parse(channel.schema, { ros2: true }));
      readers.set(client.subscribe(channel.id), { topic: channel.topic, reader });
      result.decoded[channel.topic] ??= 0;
    }
  });
  client.on("status", (status) => result.statuses.push(status.message));
  client.on("message", ({ subscriptionId, data }) => {
    const entry = readers.get(subscriptionId);
    if (entry === undefined) return;
    const message = entry.reader.readMessage(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
    result.decoded[entry.topic] += 1;
    if (entry.topic === "/stage/encoder") {
      result.encoder = { sec: message.header.stamp.sec, nanosec: message.header.stamp.nanosec, position: Array.from(message.position) };
    }
    if (!asked && result.decoded["/stage/encoder"] >= wanted) {
      asked = true;
      client.getParameters([], "all");
    }
  });
  client.on("parameterValues", ({ parameters, id }) => {
    if (id === "all") {
      result.parameters = parameters.length;
      client.setParameters([{ name: paramName, value: Number(paramValue) }], "set");
    } else if (id === "set") {
      result.set = parameters;
      finish(0);
    }
  });
}

setTimeout(() => {
  result.error = "timed out";
  finish(6);
}, Math.max(0, deadline - Date.now()));
connect();
