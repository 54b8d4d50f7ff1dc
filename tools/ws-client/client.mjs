// An independent Foxglove WebSocket client for polyarm's live view
// (tests/live.rs): @foxglove/ws-protocol for the protocol, `ws` for the
// socket, protobufjs to decode each message with the schema its channel
// advertised (a protobuf FileDescriptorSet). Nothing of polyarm is shared.
//
//   node client.mjs --url ws://127.0.0.1:8765 --out result.json
//
// It retries the connection every --retry-ms (50) until --connect-timeout-s,
// subscribes to every channel it expects, and when the server closes the
// connection (or --max-s passes) writes what it saw as JSON: per-topic
// counts, encodings, schema names and schemas (base64, as advertised), the
// channels whose schema name was not the one expected, the last state
// (cycle, phase, joints), the arm's links and tip as the scene drew them,
// and the cycles it missed.
//
// With --pause-at-s A --pause-s P it stops reading its socket A seconds
// after its first message, for P seconds: a slow client, whose backlog the
// server must drop (oldest first) without slowing anything else.

import { createRequire } from "node:module";
import { writeFileSync } from "node:fs";

const require = createRequire(import.meta.url);
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const protobuf = require("protobufjs");
require("protobufjs/ext/descriptor");

// The subprotocol of the Foxglove SDK's server (inline schemas in `advertise`).
const SUBPROTOCOL = "foxglove.sdk.v1";
// Every channel of the live view and the schema it must carry: polyarm's
// own (the recording's too) or Foxglove's.
const EXPECTED = {
  "/scene/world": "foxglove.SceneUpdate",
  "/scene/arm": "foxglove.SceneUpdate",
  "/tf": "foxglove.FrameTransform",
  "/arm/state": "polyarm.v1.State",
  "/planner/tracking": "polyarm.v1.Tracking",
  "/derived/latency": "polyarm.v1.Latency",
  "/derived/qp": "polyarm.v1.Qp",
  "/derived/margins": "polyarm.v1.Margins",
  "/derived/joint_velocity": "polyarm.v1.JointVelocity",
  "/live/stats": "polyarm.v1.ViewerStats",
};

function args() {
  const out = { url: "", out: "", connectTimeoutS: 60, maxS: 300, retryMs: 50, pauseAtS: null, pauseS: 0 };
  const argv = process.argv.slice(2);
  for (let i = 0; i < argv.length; i += 2) {
    const [k, v] = [argv[i], argv[i + 1]];
    if (k === "--url") out.url = v;
    else if (k === "--out") out.out = v;
    else if (k === "--connect-timeout-s") out.connectTimeoutS = Number(v);
    else if (k === "--max-s") out.maxS = Number(v);
    else if (k === "--retry-ms") out.retryMs = Number(v);
    else if (k === "--pause-at-s") out.pauseAtS = Number(v);
    else if (k === "--pause-s") out.pauseS = Number(v);
    else throw new Error(`unknown argument ${k}`);
  }
  if (!out.url || !out.out) throw new Error("usage: client.mjs --url WS_URL --out FILE");
  return out;
}

const result = {
  connected: false,
  server_name: null,
  advertised: {},
  unexpected_schemas: [],
  messages: {},
  decode_errors: 0,
  states: 0,
  state_cycle_gaps: 0,
  last_state: null,
  done_seen: false,
  arm_scene: null,
  world_scene: null,
  tf_children: [],
  close_code: null,
  error: null,
  // With --pause-at-s: the last state's cycle before the pause and the
  // first after it, and the states decoded after it.
  pause: null,
};

function finish(code) {
  writeFileSync(opts.out, JSON.stringify(result, null, 2));
  process.exit(code);
}

function onState(m) {
  if (result.last_state && m.cycle > result.last_state.cycle + 1) {
    result.state_cycle_gaps += m.cycle - result.last_state.cycle - 1;
  }
  result.states += 1;
  if (result.pause && result.pause.resumed && result.pause.first_cycle_after === null) {
    result.pause.first_cycle_after = m.cycle;
  }
  if (result.pause && result.pause.resumed) result.pause.states_after += 1;
  result.done_seen ||= m.phase === 2;
  result.last_state = {
    cycle: m.cycle,
    run_cycle: m.run_cycle ?? m.runCycle,
    phase: m.phase,
    links: m.links,
    q: m.q,
  };
}

function onArmScene(m) {
  const arm = m.entities.find((e) => e.id === "arm");
  const tips = m.entities.find((e) => e.id === "tips");
  if (!arm || arm.lines.length === 0) return;
  const points = arm.lines[0].points;
  const tip = points[points.length - 1];
  result.arm_scene = {
    frame_id: arm.frameId,
    links: points.length / 2,
    tip: [tip.x, tip.y],
    joints: arm.spheres.length,
    tip_spheres: tips ? tips.spheres.length : 0,
  };
}

function onWorldScene(m) {
  const obstacles = m.entities.find((e) => e.id === "obstacles");
  result.world_scene = {
    entities: m.entities.map((e) => e.id),
    obstacle_lines: obstacles ? obstacles.lines.length : 0,
  };
}

const HANDLERS = {
  "/arm/state": onState,
  "/scene/arm": onArmScene,
  "/scene/world": onWorldScene,
  "/tf": (m) => {
    if (!result.tf_children.includes(m.childFrameId)) result.tf_children.push(m.childFrameId);
  },
};

// Stops reading `ws` for --pause-s, --pause-at-s after the first message.
function schedulePause(ws) {
  if (opts.pauseAtS === null || result.pause) return;
  result.pause = { last_cycle_before: null, first_cycle_after: null, states_after: 0, resumed: false };
  setTimeout(() => {
    result.pause.last_cycle_before = result.last_state ? result.last_state.cycle : null;
    ws.pause();
    setTimeout(() => {
      result.pause.resumed = true;
      ws.resume();
    }, opts.pauseS * 1000);
  }, opts.pauseAtS * 1000);
}

function attach(ws) {
  const client = new FoxgloveClient({ ws });
  const bySubscription = new Map();
  client.on("open", () => {
    result.connected = true;
  });
  client.on("serverInfo", (info) => {
    result.server_name = info.name;
  });
  client.on("advertise", (channels) => {
    for (const ch of channels) {
      result.advertised[ch.topic] = {
        encoding: ch.encoding,
        schema_name: ch.schemaName,
        schema_encoding: ch.schemaEncoding ?? null,
        schema: ch.schema,
      };
      if (EXPECTED[ch.topic] !== ch.schemaName) {
        result.unexpected_schemas.push(`${ch.topic}: ${ch.schemaName}`);
      }
      if (!(ch.topic in EXPECTED) || ch.encoding !== "protobuf") continue;
      const root = protobuf.Root.fromDescriptor(Buffer.from(ch.schema, "base64"));
      const type = root.lookupType(ch.schemaName);
      bySubscription.set(client.subscribe(ch.id), { topic: ch.topic, type });
    }
  });
  client.on("message", ({ subscriptionId, data }) => {
    const sub = bySubscription.get(subscriptionId);
    if (!sub) return;
    schedulePause(ws);
    result.messages[sub.topic] = (result.messages[sub.topic] ?? 0) + 1;
    try {
      const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      const msg = sub.type.toObject(sub.type.decode(bytes), { longs: Number, defaults: true });
      HANDLERS[sub.topic]?.(msg);
    } catch (e) {
      result.decode_errors += 1;
      result.error = String(e);
    }
  });
  client.on("error", (e) => {
    if (result.connected) result.error = String(e?.message ?? e);
  });
  client.on("close", (event) => {
    if (!result.connected) return;
    result.close_code = event?.code ?? null;
    finish(0);
  });
}

const opts = args();
const started = Date.now();
setTimeout(() => {
  result.error = `still connected after ${opts.maxS} s`;
  finish(result.connected ? 0 : 2);
}, opts.maxS * 1000);

function connect() {
  const ws = new WebSocket(opts.url, [SUBPROTOCOL]);
  ws.on("error", () => {});
  ws.on("close", () => {
    if (result.connected) return;
    if (Date.now() - started > opts.connectTimeoutS * 1000) {
      result.error = `no server at ${opts.url} within ${opts.connectTimeoutS} s`;
      finish(2);
    }
    setTimeout(connect, opts.retryMs);
  });
  attach(ws);
}
connect();
