// A Foxglove WebSocket client that is not stereoflow's (@foxglove/ws-protocol over ws), for the
// daemon's tests.
//
//   node foxglove_client.js URL check SECONDS   subscribe to every advertised channel for
//       SECONDS, decode the first message of each with protobufjs from the advertised schema,
//       then send three bad messages and collect the status replies; prints one JSON object
//       (with `time`: the server's Time messages)
//   node foxglove_client.js URL slow SECONDS    subscribe to everything and stop reading for
//       SECONDS (the socket paused), then close; prints what arrived
//   node foxglove_client.js URL scene SECONDS   subscribe to /scene only and print one JSON line
//       each time its ROI cones differ from the last message's (then exit after SECONDS)
//
// In check mode latencyMs is capture -> client (the points' timestamp) and publishMs is
// publish -> client (the summaries' header.t_done_ns), both against this process's
// CLOCK_MONOTONIC (process.hrtime), the daemon's clock.
//
// Exits 1 naming the failure (no serverInfo or advertise within 10 s, a message that does not
// decode).
"use strict";
const WebSocket = require("ws");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

function fail(msg) {
  console.error(`foxglove_client: ${msg}`);
  process.exit(1);
}

const [url, mode, secondsArg] = process.argv.slice(2);
const seconds = Number(secondsArg || 3);
if (!url || !["check", "slow", "scene"].includes(mode)) fail("usage: node foxglove_client.js URL check|slow|scene SECONDS");

const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const out = { serverInfo: null, channels: [], counts: {}, decoded: {}, statuses: [], latencyMs: {}, publishMs: {} };
const bySub = new Map();
const types = new Map();
const latency = [];
const publish = [];
let lastCones = null;

// The ROI cones of a decoded SceneUpdate (entity "roi"), rounded to the millimetre.
function sceneCones(m) {
  const roi = (m.entities || []).find((e) => e.id === "roi");
  if (!roi) return null;
  const mm = (v) => Math.round((v || 0) * 1000);
  return (roi.cylinders || []).map((c) => ({
    centre: [mm(c.pose.position.x), mm(c.pose.position.y), mm(c.pose.position.z)],
    size: [mm(c.size.x), mm(c.size.y), mm(c.size.z)],
    bottom: c.bottomScale ?? c.bottom_scale ?? 0, top: c.topScale ?? c.top_scale ?? 0,
  }));
}
let timer = setTimeout(() => fail("no serverInfo/advertise within 10 s"), 10000);

client.on("error", (e) => fail(`error: ${e && e.message ? e.message : e}`));
client.on("serverInfo", (info) => { out.serverInfo = info; });
client.on("status", (s) => out.statuses.push(s));
client.on("advertise", (channels) => {
  clearTimeout(timer);
  for (const ch of channels) {
    out.channels.push({ id: ch.id, topic: ch.topic, schemaName: ch.schemaName, encoding: ch.encoding });
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(ch.schema, "base64"));
    types.set(ch.id, protobuf.Root.fromDescriptor(set).lookupType(ch.schemaName));
    if (mode !== "scene" || ch.topic === "/scene") bySub.set(client.subscribe(ch.id), ch);
  }
  if (mode === "slow") ws._socket.pause();
  setTimeout(finish, seconds * 1000);
});
// The server's clock (capability "time"): how many Time messages, whether they increase, and
// how many points and summaries arrived stamped later than the last Time before them.
let serverTime = null;
client.on("time", ({ timestamp }) => {
  const t = BigInt(timestamp);
  const q = out.time || (out.time = { n: 0, increasing: true, updatesAfterTime: 0, behindMs: 0 });
  if (serverTime !== null && t <= serverTime) q.increasing = false;
  serverTime = t;
  q.n += 1;
  q.behindMs = Number(process.hrtime.bigint() - t) / 1e6;
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const ch = bySub.get(subscriptionId);
  if (!ch) fail(`message on unknown subscription ${subscriptionId}`);
  out.counts[ch.topic] = (out.counts[ch.topic] || 0) + 1;
  if ((ch.topic === "/flow/points" || ch.topic === "/flow/summary") && out.time &&
      BigInt(timestamp) > serverTime)
    out.time.updatesAfterTime += 1;
  if (ch.topic === "/flow/points") {
    // The daemon stamps points with their capture time (CLOCK_MONOTONIC, as process.hrtime).
    latency.push(Number(process.hrtime.bigint() - BigInt(timestamp)) / 1e6);
  }
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  if (ch.schemaName === "foxglove.CompressedImage") {
    // Arrival times, for the rate; every image a JPEG.
    const now = Number(process.hrtime.bigint()) / 1e9;
    const r = out.images || (out.images = {});
    const q = r[ch.topic] || (r[ch.topic] = { n: 0, first: now, last: now });
    q.n += 1;
    q.last = now;
    const m = types.get(ch.id).decode(bytes);
    if (m.format !== "jpeg" || m.data[0] !== 0xff || m.data[1] !== 0xd8) fail(`${ch.topic}: not a JPEG`);
    q.frameId = m.frameId ?? m.frame_id;
  }
  if (ch.topic === "/scene") {
    const m = types.get(ch.id).toObject(types.get(ch.id).decode(bytes), { longs: String, defaults: true });
    const ids = (m.entities || []).map((e) => e.id);
    if (!ids.includes("roi") || !ids.includes("flow")) fail(`/scene without its roi and flow entities: ${ids}`);
    const cones = JSON.stringify(sceneCones(m));
    if (mode === "scene" && cones !== lastCones) console.log(JSON.stringify({ cones: sceneCones(m), ids }));
    lastCones = cones;
  }
  if (ch.topic === "/flow/summary") {
    // Which updates arrived: the header's sequence counts every update the daemon published.
    const m = types.get(ch.id).decode(bytes);
    const seq = Number(m.header.sequence);
    publish.push(Number(process.hrtime.bigint() - BigInt((m.header.tDoneNs ?? m.header.t_done_ns).toString())) / 1e6);
    const q = out.summarySeq || (out.summarySeq = { first: seq, last: seq, n: 0 });
    q.first = Math.min(q.first, seq);
    q.last = Math.max(q.last, seq);
    q.n += 1;
  }
  if (!(ch.topic in out.decoded)) {
    const msg = types.get(ch.id).toObject(types.get(ch.id).decode(bytes), { longs: String, defaults: true });
    if (ch.schemaName === "foxglove.PointCloud") {
      const stride = msg.pointStride ?? msg.point_stride;
      if (!msg.fields || msg.fields.length < 3 || (msg.data.length % stride) !== 0) fail("bad PointCloud");
    }
    out.decoded[ch.topic] = ch.schemaName;
  }
});

function finish() {
  if (mode === "slow") {
    ws._socket.resume();
    ws.close();
    console.log(JSON.stringify(out));
    process.exit(0);
  }
  if (mode === "scene") {
    ws.close();
    process.exit(0);
  }
  const percentiles = (v) => {
    v.sort((a, b) => a - b);
    return v.length ? { n: v.length, p50: v[Math.floor(v.length * 0.5)],
                        p99: v[Math.min(v.length - 1, Math.floor(v.length * 0.99))] } : {};
  };
  out.latencyMs = percentiles(latency);
  out.publishMs = percentiles(publish);
  const before = out.statuses.length;
  ws.send("this is not json");
  ws.send(JSON.stringify({ op: "subscribe", subscriptions: [{ id: 999, channelId: 12345 }] }));
  ws.send(Buffer.from([1, 0, 0, 0, 0]));
  const until = Date.now() + 5000;
  const wait = () => {
    if (out.statuses.length - before >= 3 || Date.now() > until) {
      ws.close();
      console.log(JSON.stringify(out));
      process.exit(0);
    }
    setTimeout(wait, 20);
  };
  wait();
}
