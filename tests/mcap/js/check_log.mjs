// sheartwin's MCAP logs opened with Foxglove's npm readers, the TypeScript side of what
// Foxglove Studio uses: @mcap/core's McapIndexedReader (zstd chunks through
// @foxglove/wasm-zstd), each schema parsed by @foxglove/rosmsg as ros2msg, every message
// decoded by @foxglove/rosmsg2-serialization's MessageReader.
//
//     node check_log.mjs EXPECTED.json
//
// EXPECTED.json (written by tests/mcap/check_logs.py and check_run_log.py from the Python
// readers, which check the values against the twin): {"path", "message_count",
// "channel_count", "messages": [[topic, schema name, log time ns, decoded], ...]} in file
// order. Every message must decode to exactly those values, with no byte left over.

import { readFile } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import * as zstd from "@foxglove/wasm-zstd";

/** An in-memory file as @mcap/core's IReadable. */
function readable(bytes) {
  return {
    size: async () => BigInt(bytes.byteLength),
    read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
  };
}

/** Plain data: typed arrays (uint8[] fields) as arrays, so they compare with JSON. */
function plain(value) {
  if (ArrayBuffer.isView(value)) return Array.from(value);
  if (Array.isArray(value)) return value.map(plain);
  if (value !== null && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  }
  return value;
}

/** Deep equality; numbers with Object.is, so -0 differs from 0 and NaN equals NaN. */
function same(a, b, where) {
  if (typeof a === "number" || typeof b === "number") {
    if (!Object.is(a, b)) throw new Error(`${where}: ${a} != ${b}`);
    return;
  }
  if (Array.isArray(a) || Array.isArray(b)) {
    if (!Array.isArray(a) || !Array.isArray(b) || a.length !== b.length) {
      throw new Error(`${where}: ${JSON.stringify(a)} != ${JSON.stringify(b)}`);
    }
    a.forEach((x, i) => same(x, b[i], `${where}[${i}]`));
    return;
  }
  if (a !== null && b !== null && typeof a === "object" && typeof b === "object") {
    const keys = Object.keys(a).sort();
    same(keys.length, Object.keys(b).length, `${where} (field count)`);
    for (const k of keys) {
      if (!(k in b)) throw new Error(`${where}: no field ${k}`);
      same(a[k], b[k], `${where}.${k}`);
    }
    return;
  }
  if (a !== b) throw new Error(`${where}: ${JSON.stringify(a)} != ${JSON.stringify(b)}`);
}

async function main() {
  const expected = JSON.parse(await readFile(process.argv[2], "utf8"));
  await zstd.isLoaded;
  const reader = await McapIndexedReader.Initialize({
    readable: readable(new Uint8Array(await readFile(expected.path))),
    decompressHandlers: { zstd: (data, size) => zstd.decompress(data, Number(size)) },
  });
  if (reader.header.profile !== "ros2") throw new Error(`profile ${reader.header.profile}`);
  same(Number(reader.statistics.messageCount), expected.message_count, "message count");
  same(reader.channelsById.size, expected.channel_count, "channel count");
  const metadata = [];
  for await (const m of reader.readMetadata()) metadata.push(m.name);
  same(metadata.sort(), expected.metadata, "metadata records");
  for (const name of ["rosbag2", "sheartwin"]) {
    if (!metadata.includes(name)) throw new Error(`no ${name} metadata record`);
  }

  // One MessageReader per schema, from the schema's own text.
  const readers = new Map();
  for (const [id, schema] of reader.schemasById) {
    if (schema.encoding !== "ros2msg") throw new Error(`${schema.name}: encoding ${schema.encoding}`);
    const text = new TextDecoder().decode(schema.data);
    readers.set(id, new MessageReader(parse(text, { ros2: true })));
  }
  // File order, as the Python readers list them (log time order equals it per channel).
  const got = [];
  for await (const m of reader.readMessages()) {
    const channel = reader.channelsById.get(m.channelId);
    if (channel.messageEncoding !== "cdr") throw new Error(`${channel.topic}: ${channel.messageEncoding}`);
    const r = readers.get(channel.schemaId);
    const decoded = r.readMessage(m.data);
    if (r.lastReadHadTrailingBytes()) throw new Error(`${channel.topic}: bytes left over`);
    got.push({ topic: channel.topic, schema: reader.schemasById.get(channel.schemaId).name, logTime: m.logTime, decoded });
  }
  const key = (topic, logTime) => `${topic} ${logTime}`;
  // Messages on one channel at one log time keep their order; compare channel by channel.
  const byChannel = (list) => {
    const out = new Map();
    for (const x of list) {
      if (!out.has(x.topic)) out.set(x.topic, []);
      out.get(x.topic).push(x);
    }
    return out;
  };
  const want = byChannel(expected.messages.map(([topic, schema, logTime, decoded]) => ({ topic, schema, logTime: BigInt(logTime), decoded })));
  const have = byChannel(got);
  same([...have.keys()].sort(), [...want.keys()].sort(), "topics with messages");
  for (const [topic, list] of want) {
    const mine = have.get(topic);
    same(mine.length, list.length, `${topic}: message count`);
    list.forEach((w, i) => {
      const h = mine[i];
      const where = key(topic, w.logTime);
      if (h.logTime !== w.logTime) throw new Error(`${where}: log time ${h.logTime}`);
      if (h.schema !== w.schema) throw new Error(`${where}: schema ${h.schema}`);
      same(plain(h.decoded), w.decoded, where);
    });
  }
  console.log(`foxglove npm readers: ${expected.path}: ${got.length} messages on ${have.size} topics, every value equal: ok`);
}

main().catch((e) => {
  console.error(`check_log.mjs: ${e.stack ?? e}`);
  process.exit(1);
});
