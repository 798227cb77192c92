// Decode every message of an MCAP run log with Foxglove's TypeScript reader (@mcap/core),
// protobuf messages with the schema the file itself carries (a FileDescriptorSet, read by
// protobufjs as Foxglove's app does), JSON messages with JSON.parse.
//
//   node decode.mjs RUN.mcap  ->  JSON on stdout: per topic its schema, encodings, message
//                                 count, and the first and last messages decoded
// Exits 1 if a record or a message does not decode.
import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const reader = new McapStreamReader({
  validateCrcs: true,
  decompressHandlers: { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) },
});
reader.append(readFileSync(process.argv[2]));

const schemas = new Map();
const channels = new Map();
const decoders = new Map();
const topics = {};
let footer = false;

function decoderFor(schema, encoding) {
  if (encoding === "json") {
    return (data) => JSON.parse(new TextDecoder().decode(data));
  }
  if (encoding !== "protobuf" || schema.encoding !== "protobuf") {
    throw new Error(`no decoder for ${encoding} / ${schema.encoding}`);
  }
  const set = descriptor.FileDescriptorSet.decode(schema.data);
  const type = protobuf.Root.fromDescriptor(set).lookupType(schema.name);
  return (data) => type.toObject(type.decode(data), { longs: Number, enums: String, defaults: true,
                                                      bytes: Array });
}

function summarise(value) { // big byte arrays (images) as their length only
  if (Array.isArray(value) && value.length > 64 && typeof value[0] === "number") {
    return { bytes: value.length };
  }
  if (Array.isArray(value)) return value.map(summarise);
  if (value && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, summarise(v)]));
  }
  return value;
}

for (let record; (record = reader.nextRecord()); ) {
  if (record.type === "Schema") {
    schemas.set(record.id, record);
  } else if (record.type === "Channel") {
    const schema = schemas.get(record.schemaId);
    channels.set(record.id, record);
    decoders.set(record.id, decoderFor(schema, record.messageEncoding));
    topics[record.topic] ??= { schema: schema.name, schemaEncoding: schema.encoding, // the summary
                               messageEncoding: record.messageEncoding, count: 0 };  // repeats it
  } else if (record.type === "Message") {
    const channel = channels.get(record.channelId);
    const entry = topics[channel.topic];
    const decoded = decoders.get(record.channelId)(record.data);
    entry.count += 1;
    entry.last = { sequence: record.sequence, logTime: Number(record.logTime), message: summarise(decoded) };
    entry.first ??= entry.last;
  } else if (record.type === "Footer") {
    footer = true;
  }
}
if (!reader.done()) {
  throw new Error("the file ends inside a record");
}
process.stdout.write(JSON.stringify({ footer, topics }));
