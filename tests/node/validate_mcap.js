// Checks an MCAP file with readers that are not stereoflow's: @mcap/core's stream reader (every
// record, CRCs validated, the file ends with its footer and magic) and its indexed reader (the
// summary, statistics, chunk indexes and message indexes, every message read through the index
// with CRCs validated); then decodes the first message of every channel with protobufjs from
// the schema's own FileDescriptorSet (or JSON.parse) and checks what each message type promises.
//
//   node validate_mcap.js FILE.mcap '{"/camera/left/image": 40, ...}'
//
// Prints one JSON object with the counts; exits 1 naming the first failure.
"use strict";
const fs = require("fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

function fail(msg) {
  console.error(`validate_mcap: ${msg}`);
  process.exit(1);
}

async function main() {
  const [file, expectedJson] = process.argv.slice(2);
  if (!file) fail("usage: node validate_mcap.js FILE [EXPECTED_TOPIC_COUNTS_JSON]");
  const expected = expectedJson ? JSON.parse(expectedJson) : {};
  const bytes = fs.readFileSync(file);

  // 1. Every record, in file order.
  const stream = new McapStreamReader({ validateCrcs: true, includeChunks: true });
  stream.append(bytes);
  const records = {};
  let last;
  for (let r; (r = stream.nextRecord()) !== undefined; last = r) {
    records[r.type] = (records[r.type] || 0) + 1;
  }
  if (!stream.done()) fail(`stream reader stopped with ${stream.bytesRemaining()} bytes left`);
  if (!last || last.type !== "Footer") fail("the last record is not the footer");
  for (const t of ["Header", "Schema", "Channel", "Chunk", "MessageIndex", "DataEnd",
                   "ChunkIndex", "Statistics", "SummaryOffset"]) {
    if (!records[t]) fail(`no ${t} record`);
  }

  // 2. Through the index.
  const fd = await fs.promises.open(file, "r");
  const readable = {
    size: async () => BigInt(bytes.length),
    read: async (offset, size) => {
      const buf = Buffer.alloc(Number(size));
      await fd.read(buf, 0, Number(size), Number(offset));
      return buf;
    },
  };
  const reader = await McapIndexedReader.Initialize({ readable });
  const stats = reader.statistics;
  if (!stats) fail("no statistics in the summary");
  if (reader.chunkIndexes.length !== records.Chunk) {
    fail(`${reader.chunkIndexes.length} chunk indexes for ${records.Chunk} chunks`);
  }
  const perTopic = {};
  const first = new Map();
  let total = 0;
  let lastTime = -1n;
  for await (const m of reader.readMessages({ validateCrcs: true })) {
    const ch = reader.channelsById.get(m.channelId);
    if (!ch) fail(`message on channel ${m.channelId} that the summary does not list`);
    perTopic[ch.topic] = (perTopic[ch.topic] || 0) + 1;
    if (m.logTime < lastTime) fail(`log times out of order on ${ch.topic}`);
    lastTime = m.logTime;
    if (!first.has(m.channelId)) first.set(m.channelId, m);
    ++total;
  }
  await fd.close();
  if (BigInt(total) !== stats.messageCount) {
    fail(`${total} messages read through the index, statistics say ${stats.messageCount}`);
  }
  for (const [id, n] of stats.channelMessageCounts) {
    const topic = reader.channelsById.get(id).topic;
    if (BigInt(perTopic[topic] || 0) !== n) fail(`${topic}: ${perTopic[topic]} read, ${n} counted`);
  }
  for (const [topic, n] of Object.entries(expected)) {
    if ((perTopic[topic] || 0) !== n) fail(`${topic}: ${perTopic[topic] || 0} messages, expected ${n}`);
  }

  // 3. Decode one message per channel with the schema the file carries.
  const decoded = {};
  for (const [id, m] of first) {
    const ch = reader.channelsById.get(id);
    const schema = reader.schemasById.get(ch.schemaId);
    let msg;
    if (ch.messageEncoding === "json") {
      msg = JSON.parse(Buffer.from(m.data).toString("utf8"));
    } else if (ch.messageEncoding === "protobuf") {
      if (!schema || schema.encoding !== "protobuf") fail(`${ch.topic}: no protobuf schema`);
      const set = descriptor.FileDescriptorSet.decode(schema.data);
      const root = protobuf.Root.fromDescriptor(set);
      const type = root.lookupType(schema.name);
      msg = type.toObject(type.decode(m.data), { longs: String, defaults: true });
      if (msg.data !== undefined) msg.data = Buffer.from(msg.data);
    } else {
      fail(`${ch.topic}: unexpected message encoding ${ch.messageEncoding}`);
    }
    const name = schema ? schema.name : "";
    if (name === "foxglove.CompressedImage") {
      const png = msg.data.slice(0, 8).equals(Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]));
      const jpeg = msg.data[0] === 0xff && msg.data[1] === 0xd8;
      if (!((msg.format === "png" && png) || (msg.format === "jpeg" && jpeg))) {
        fail(`${ch.topic}: format ${msg.format} does not match the data`);
      }
    } else if (name === "foxglove.RawImage") {
      if (msg.data.length !== msg.step * msg.height) fail(`${ch.topic}: ${msg.data.length} bytes`);
    } else if (name === "foxglove.CameraCalibration") {
      if (msg.K.length !== 9 || msg.R.length !== 9 || msg.P.length !== 12) fail(`${ch.topic}: K/R/P`);
      if (!(msg.K[0] > 0 && msg.width > 0 && msg.height > 0)) fail(`${ch.topic}: empty calibration`);
    } else if (name === "foxglove.FrameTransform") {
      const q = msg.rotation;
      const n = Math.hypot(q.x || 0, q.y || 0, q.z || 0, q.w || 0);
      if (Math.abs(n - 1) > 1e-6) fail(`${ch.topic}: rotation is not a unit quaternion (${n})`);
    } else if (name === "foxglove.PointCloud") {
      if (!msg.fields || msg.fields.length !== 3 || msg.data.length % (msg.pointStride ?? msg.point_stride) !== 0) {
        fail(`${ch.topic}: fields or data size`);
      }
    } else if (name === "stereoflow.v1.FlowSummaryMsg") {
      if (!msg.header || (msg.header.frameId ?? msg.header.frame_id) !== "world") fail(`${ch.topic}: header`);
    }
    decoded[ch.topic] = name || ch.messageEncoding;
  }
  console.log(JSON.stringify({ records, perTopic, chunks: reader.chunkIndexes.length, decoded }));
}

main().catch((e) => fail(e.stack || String(e)));
