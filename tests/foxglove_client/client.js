// Watch a Foxglove WebSocket server the way the Foxglove app does, and report what it saw.
//
// node client.js URL [--duration S] [--connect-timeout S]
//
// Connects with Foxglove's own protocol client (@foxglove/ws-protocol over ws), subscribes to
// every advertised channel (also those advertised later), decodes each message from its CDR
// bytes with the channel's advertised ros2msg schema (@foxglove/rosmsg +
// @foxglove/rosmsg2-serialization), and when the server closes the connection or after S
// seconds prints one JSON object on stdout: serverInfo, the channels as last advertised, and per
// topic the message count, decode errors, the first and last decoded message, and the channel
// ids it was advertised under with the messages received on each (a topic advertised anew is
// subscribed again; its counts go on).
'use strict';

const { FoxgloveClient } = require('@foxglove/ws-protocol');
const { parse } = require('@foxglove/rosmsg');
const { MessageReader } = require('@foxglove/rosmsg2-serialization');
const WebSocket = require('ws');

function option(name, fallback) {
  const i = process.argv.indexOf(name);
  return i > 0 ? Number(process.argv[i + 1]) : fallback;
}

const url = process.argv[2];
const duration = option('--duration', 60);
const connectTimeout = option('--connect-timeout', 30);
const started = Date.now();
const report = { serverInfo: null, channels: {}, topics: {}, connected: false };

function plain(value) {
  if (typeof value === 'bigint') return Number(value);
  if (ArrayBuffer.isView(value)) return Array.from(value, plain);
  if (Array.isArray(value)) return value.map(plain);
  if (value !== null && typeof value === 'object') {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  }
  return value;
}

let client = null;
let finished = false;

function finish(code) {
  if (finished) return;
  finished = true;
  if (client !== null) client.close();
  // exit only once the pipe has taken the whole report
  process.stdout.write(JSON.stringify(report) + '\n', () => process.exit(code));
}

function connect() {
  // foxglove-sdk servers speak the protocol as 'foxglove.sdk.v1' (the Foxglove app offers both).
  const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, 'foxglove.sdk.v1']);
  client = new FoxgloveClient({ ws });
  const bySubscription = new Map();
  client.on('open', () => {
    report.connected = true;
    setTimeout(() => finish(0), duration * 1000);
  });
  client.on('error', () => {});
  client.on('close', () => {
    if (report.connected) {
      finish(0);
      return;
    }
    client = null;
    if (Date.now() - started > connectTimeout * 1000) finish(2);
    else setTimeout(connect, 200);
  });
  client.on('serverInfo', (info) => { report.serverInfo = info; });
  client.on('advertise', (channels) => {
    for (const channel of channels) {
      report.channels[channel.topic] = channel;
      const topic = report.topics[channel.topic] ??
        { count: 0, errors: 0, error: null, first: null, last: null, ids: [], counts: [] };
      report.topics[channel.topic] = topic;
      topic.ids.push(channel.id);
      topic.counts.push(0);
      const advertisement = topic.counts.length - 1;
      let reader = null;
      try {
        reader = new MessageReader(parse(channel.schema, { ros2: true }));
      } catch (err) {
        topic.error = `schema: ${err.message}`;
      }
      bySubscription.set(client.subscribe(channel.id), { topic, reader, advertisement });
    }
  });
  client.on('message', ({ subscriptionId, data }) => {
    const entry = bySubscription.get(subscriptionId);
    if (entry === undefined) return;
    entry.topic.count += 1;
    entry.topic.counts[entry.advertisement] += 1;
    if (entry.reader === null) return;
    try {
      const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      const message = plain(entry.reader.readMessage(bytes));
      if (entry.topic.first === null) entry.topic.first = message;
      entry.topic.last = message;
    } catch (err) {
      entry.topic.errors += 1;
      entry.topic.error = err.message;
    }
  });
}

connect();
