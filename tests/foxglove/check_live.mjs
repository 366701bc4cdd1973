// `sheartwin run --foxglove` and `sheartwin replay --foxglove` watched by an independent
// client of Foxglove's WebSocket protocol: Foxglove's own @foxglove/ws-protocol client over
// npm `ws`, offering the subprotocol the SDK's server speaks (foxglove.sdk.v1). It lists the
// channels, subscribes to all, decodes every message from the advertised ros2msg schema with
// @foxglove/rosmsg2-serialization, and holds what it got against the MCAP log the same run
// wrote (read with @mcap/core): same topics and schemas, same log times, same CDR bytes. The
// live run starts paused; once the client is subscribed, a real rclpy (tests/ros/probe.py, in
// .venv-ros) sends two setpoints, resumes the node and records two channels: the client gets
// every DAQ message and setpoint of the run, and on those two channels rclpy's values.
//
//     node check_live.mjs SHEARTWIN_BINARY SCRATCH_DIR
//
// Run only inside `unshare -n` with loopback up (tests/run.sh): the server and the node's DDS
// traffic stay in a private network namespace.

import { spawn } from "node:child_process";
import { openSync } from "node:fs";
import { readFile } from "node:fs/promises";
import { join } from "node:path";
import { setTimeout as sleep } from "node:timers/promises";

import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import * as zstd from "@foxglove/wasm-zstd";
import wsProtocol from "@foxglove/ws-protocol";
import { McapIndexedReader } from "@mcap/core";
import WebSocket from "ws";

// A CommonJS package: its named exports come through the default one.
const { FoxgloveClient } = wsProtocol;
const [bin, scratch] = process.argv.slice(2);
const URL = "ws://127.0.0.1:8765";
const SUBPROTOCOL = "foxglove.sdk.v1";
// The small scene's trough speed (scenes/small.toml, drive.speed_m_s).
const SPEED_M_S = 2.0;
// What rclpy sets it to, and when (sim time, s); and a load setpoint.
const SETPOINT_M_S = 1.8;
const SETPOINTS = [`speed:${SETPOINT_M_S}@0.3`, "load:4000@0.5"];
// The channels rclpy records beside the client.
const PROBED = ["/sheartwin/lid/load_cell", "/sheartwin/trough/velocity"];

function fail(text) {
  throw new Error(text);
}

/** A child process, its stderr into SCRATCH/NAME.stderr; resolves on exit. */
function start(name, args, program = bin) {
  const stderr = openSync(join(scratch, `${name}.stderr`), "w");
  const child = spawn(program, args, { stdio: ["ignore", "ignore", stderr] });
  const exited = new Promise((resolve, reject) => {
    child.on("error", reject);
    child.on("exit", (code, signal) => resolve({ code, signal }));
  });
  return { child, exited };
}

/** One connection attempt: the client once the server's channels are advertised. */
function connect() {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(URL, [SUBPROTOCOL]);
    ws.binaryType = "arraybuffer";
    ws.on("error", reject);
    const client = new FoxgloveClient({ ws });
    const session = { client, ws, info: undefined, channels: new Map(), messages: [], times: [] };
    client.on("serverInfo", (info) => (session.info = info));
    client.on("advertise", (channels) => {
      for (const c of channels) session.channels.set(c.id, c);
      resolve(session);
    });
    client.on("time", (t) => session.times.push(t.timestamp));
  });
}

/** Connects (the server may not be up yet), subscribes to every channel and collects. */
async function watch(exited) {
  let done = false;
  exited.then(() => (done = true));
  for (;;) {
    if (done) fail(`the command ended before a client could connect to ${URL}`);
    try {
      const session = await connect();
      if (session.ws.protocol !== SUBPROTOCOL) fail(`subprotocol ${session.ws.protocol}`);
      const topicOf = new Map();
      for (const c of session.channels.values()) {
        topicOf.set(session.client.subscribe(c.id), c);
      }
      session.client.on("message", ({ subscriptionId, timestamp, data }) => {
        const c = topicOf.get(subscriptionId) ?? fail(`message on unknown subscription ${subscriptionId}`);
        // The client's view is a window on its receive buffer: keep a copy.
        const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength).slice();
        session.messages.push({ channel: c, logTime: timestamp, data: bytes });
      });
      return session;
    } catch (e) {
      if (e instanceof Error && e.message.startsWith("subprotocol")) throw e;
      await sleep(50);
    }
  }
}

/** The log as @mcap/core reads it: channels by topic, each with its messages in file order. */
async function readLog(path) {
  await zstd.isLoaded;
  const bytes = new Uint8Array(await readFile(path));
  const reader = await McapIndexedReader.Initialize({
    readable: {
      size: async () => BigInt(bytes.byteLength),
      read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
    },
    decompressHandlers: { zstd: (data, size) => zstd.decompress(data, Number(size)) },
  });
  const byTopic = new Map();
  for (const c of reader.channelsById.values()) {
    const s = reader.schemasById.get(c.schemaId);
    byTopic.set(c.topic, {
      encoding: c.messageEncoding,
      schemaName: s.name,
      schemaEncoding: s.encoding,
      schema: new TextDecoder().decode(s.data),
      messages: [],
    });
  }
  for await (const m of reader.readMessages()) {
    byTopic.get(reader.channelsById.get(m.channelId).topic).messages.push(m);
  }
  return byTopic;
}

/** Deep equality of plain data; numbers with Object.is (bit for bit, -0 is not 0). */
function same(a, b, where) {
  if (typeof a === "number" || typeof b === "number") {
    if (!Object.is(a, b)) fail(`${where}: ${a} != ${b}`);
  } else if (a !== null && typeof a === "object" && b !== null && typeof b === "object") {
    const keys = Object.keys(a).sort();
    if (JSON.stringify(keys) !== JSON.stringify(Object.keys(b).sort())) fail(`${where}: fields ${keys}`);
    for (const k of keys) same(a[k], b[k], `${where}.${k}`);
  } else if (a !== b) {
    fail(`${where}: ${JSON.stringify(a)} != ${JSON.stringify(b)}`);
  }
}

function sameBytes(a, b) {
  return a.length === b.length && a.every((x, i) => x === b[i]);
}

/** Every advertised channel is the log's channel of that topic, schema and all. */
function checkChannels(session, log, topics) {
  const advertised = [...session.channels.values()];
  const names = advertised.map((c) => c.topic).sort();
  if (JSON.stringify(names) !== JSON.stringify([...topics].sort())) {
    fail(`advertised ${names.join(", ")}; expected ${[...topics].sort().join(", ")}`);
  }
  for (const c of advertised) {
    const l = log.get(c.topic);
    if (c.encoding !== "cdr" || l.encoding !== "cdr") fail(`${c.topic}: encoding ${c.encoding}`);
    if (c.schemaEncoding !== "ros2msg") fail(`${c.topic}: schema encoding ${c.schemaEncoding}`);
    if (c.schemaName !== l.schemaName) fail(`${c.topic}: schema ${c.schemaName}, log ${l.schemaName}`);
    if (c.schema !== l.schema) fail(`${c.topic}: schema text differs from the log's`);
  }
}

/** Decodes each message from its advertised schema; checks the values a viewer plots. */
function decodeAll(session) {
  const readers = new Map();
  for (const c of session.channels.values()) {
    readers.set(c.id, new MessageReader(parse(c.schema, { ros2: true })));
  }
  for (const m of session.messages) {
    const r = readers.get(m.channel.id);
    m.decoded = r.readMessage(m.data);
    if (r.lastReadHadTrailingBytes()) fail(`${m.channel.topic}: bytes left over`);
    const stamp = m.decoded.header?.stamp ?? m.decoded.clock;
    // A DAQ sample's stamp is its sim time, and so is its log time (not diagnostics': wall-paced).
    if (stamp && m.channel.schemaName !== "diagnostic_msgs/msg/DiagnosticArray") {
      const ns = BigInt(stamp.sec) * 1_000_000_000n + BigInt(stamp.nanosec);
      if (ns !== m.logTime) fail(`${m.channel.topic}: stamp ${ns} ns at log time ${m.logTime}`);
    }
    const speed = m.channel.topic.endsWith("/trough/velocity") ? m.decoded.twist.linear.x : undefined;
    if (speed !== undefined && speed !== SPEED_M_S && speed !== SETPOINT_M_S) {
      fail(`trough velocity ${speed} m/s: neither the scene's ${SPEED_M_S} nor the setpoint's ${SETPOINT_M_S}`);
    }
  }
}

/**
 * The messages received on each topic are a run of consecutive messages of the log on it
 * (all of them when `whole`): same log times, same bytes, none missing in between.
 */
function checkMessages(session, log, { whole, partial = [], atLeast }) {
  const got = new Map();
  for (const m of session.messages) {
    if (!got.has(m.channel.topic)) got.set(m.channel.topic, []);
    got.get(m.channel.topic).push(m);
  }
  const counts = [];
  for (const [topic, list] of got) {
    const want = log.get(topic).messages;
    const all = whole && !partial.includes(topic);
    const first = all
      ? 0
      : want.findIndex((w) => w.logTime === list[0].logTime && sameBytes(w.data, list[0].data));
    if (first < 0) fail(`${topic}: first message (log time ${list[0].logTime}) is not in the log`);
    list.forEach((m, i) => {
      const w = want[first + i] ?? fail(`${topic}: message ${i} beyond the log's`);
      if (w.logTime !== m.logTime) fail(`${topic}: message ${i}: log time ${m.logTime}, log ${w.logTime}`);
      if (!sameBytes(w.data, m.data)) fail(`${topic}: message ${i} at ${m.logTime}: bytes differ`);
    });
    if (all && list.length !== want.length) fail(`${topic}: ${list.length} of ${want.length} messages`);
    counts.push(list.length);
  }
  for (const [topic, min] of atLeast) {
    const n = got.get(topic)?.length ?? 0;
    if (n < min) fail(`${topic}: ${n} messages, expected at least ${min}`);
  }
  return counts.reduce((a, b) => a + b, 0);
}

/** The server's time followed the data: it never ran behind the last message's log time. */
function checkTime(session) {
  if (!session.info.capabilities.includes("time")) fail("the server has no `time` capability");
  const last = session.messages.reduce((t, m) => (m.logTime > t ? m.logTime : t), 0n);
  const time = session.times.at(-1) ?? fail("no time message");
  if (time < last) fail(`server time ${time} behind the last message at ${last}`);
}

/** rclpy's values on each probed channel are the client's at the same stamps, bit for bit. */
async function checkProbe(session, path) {
  const probe = JSON.parse(await readFile(path, "utf8"));
  for (const topic of PROBED) {
    const got = new Map();
    for (const m of session.messages.filter((m) => m.channel.topic === topic)) {
      got.set(`${m.decoded.header.stamp.sec} ${m.decoded.header.stamp.nanosec}`, m.decoded);
    }
    const theirs = probe.messages[topic];
    if (theirs.length < 500) fail(`rclpy got ${theirs.length} messages on ${topic}`);
    for (const r of theirs) {
      const key = `${r.header.stamp.sec} ${r.header.stamp.nanosec}`;
      same(got.get(key) ?? fail(`${topic} at ${key}: rclpy got it, the client did not`), r, `${topic} at ${key}`);
    }
  }
  const speeds = probe.messages[PROBED[1]].map((m) => m.twist.linear.x);
  if (speeds[0] !== SPEED_M_S || speeds.at(-1) !== SETPOINT_M_S) fail(`rclpy saw speeds ${speeds[0]} to ${speeds.at(-1)}`);
  return PROBED.reduce((n, t) => n + probe.messages[t].length, 0);
}

async function live() {
  const mcap = join(scratch, "live.mcap");
  const run = start("run", [
    "run", "--scene", "scenes/small.toml", "--paused", "--pace", "realtime", "--duration", "1.0",
    "--foxglove", "--mcap", mcap,
  ]);
  const session = await watch(run.exited);
  // The server takes the subscriptions in its own time: a moment before anything is sent.
  await sleep(500);
  const probeOut = join(scratch, "probe.json");
  const probe = start("probe", [
    "tests/ros/probe.py", "record", "--resume", "--until-sim", "0.95", "--out", probeOut,
    // /clock too: it tells rclpy when the run has come far enough.
    ...[...PROBED, "/clock"].flatMap((t) => ["--topic", t]), ...SETPOINTS.flatMap((s) => ["--setpoint", s]),
  ], ".venv-ros/bin/python");
  const [{ code }, probed] = await Promise.all([run.exited, probe.exited]);
  if (code !== 0) fail(`sheartwin run exited ${code} (see ${scratch}/run.stderr)`);
  if (probed.code !== 0) fail(`probe.py exited ${probed.code} (see ${scratch}/probe.stderr)`);
  session.client.close();
  const log = await readLog(mcap);
  checkChannels(session, log, log.keys());
  decodeAll(session);
  // Every message of the run but the node's first log line and the wall-paced diagnostics of
  // before the subscriptions: all 1000 samples on each DAQ channel, both setpoints.
  const withMessages = [...log].filter(([, l]) => l.messages.length > 0).map(([t]) => t);
  const n = checkMessages(session, log, {
    whole: true,
    partial: ["/rosout", "/diagnostics"],
    atLeast: withMessages.map((t) => [t, 1]),
  });
  for (const t of ["/sheartwin/setpoint/speed", "/sheartwin/setpoint/load", "/sheartwin/lid/load_cell"]) {
    if (!withMessages.includes(t)) fail(`the log has nothing on ${t}`);
  }
  checkTime(session);
  const probedCount = await checkProbe(session, probeOut);
  console.log(`foxglove live: ${session.channels.size} channels, ${n} messages (every sample and setpoint of the run), same log times and bytes as ${mcap}, and rclpy's ${probedCount} values on ${PROBED.join(", ")}: ok`);
  return mcap;
}

async function replay(mcap) {
  // Time to connect before the first message: then every message of the log comes through.
  const play = start("replay", ["replay", mcap, "--delay", "2", "--foxglove"]);
  const session = await watch(play.exited);
  const { code } = await play.exited;
  if (code !== 0) fail(`sheartwin replay exited ${code} (see ${scratch}/replay.stderr)`);
  session.client.close();
  const log = await readLog(mcap);
  const recorded = [...log].filter(([, l]) => l.messages.length > 0).map(([t]) => t);
  checkChannels(session, log, recorded);
  decodeAll(session);
  const n = checkMessages(session, log, { whole: true, atLeast: recorded.map((t) => [t, 1]) });
  checkTime(session);
  console.log(`foxglove replay: ${session.channels.size} channels, all ${n} messages of the log, same log times and bytes: ok`);
}

try {
  await replay(await live());
  process.exit(0);
} catch (e) {
  console.error(`check_live.mjs: ${e.stack ?? e}`);
  process.exit(1);
}
