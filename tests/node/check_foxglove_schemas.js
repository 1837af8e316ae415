// Checks stereoflow's copies of Foxglove's message schemas (proto/foxglove/*.proto) against the
// published ones (@foxglove/schemas): for every message (and nested enum) of each file, the same
// fields with the same numbers, types and labels, and the same enum values.
//
//   node check_foxglove_schemas.js PROTO_DIR
"use strict";
const fs = require("fs");
const path = require("path");
const protobuf = require("protobufjs");
const { foxgloveMessageSchemas, foxgloveEnumSchemas } =
  require("@foxglove/schemas/dist/internal/schemas.js");
const { generateProto } = require("@foxglove/schemas/dist/internal/generateProto.js");

function fail(msg) {
  console.error(`check_foxglove_schemas: ${msg}`);
  process.exit(1);
}

// name -> { fields: {name: "id type rule"}, enums: {name: {value: number}} } of one proto text.
function shape(text, what) {
  const root = protobuf.parse(text, { keepCase: true }).root;
  const out = {};
  const walk = (ns) => {
    for (const obj of ns.nestedArray || []) {
      if (obj instanceof protobuf.Type) {
        const fields = {};
        for (const f of obj.fieldsArray) fields[f.name] = `${f.id} ${f.type} ${f.rule || ""}`;
        const enums = {};
        for (const e of obj.nestedArray || []) if (e instanceof protobuf.Enum) enums[e.name] = e.values;
        out[obj.fullName] = { fields, enums };
      }
      if (obj.nestedArray) walk(obj);
    }
  };
  walk(root);
  if (!Object.keys(out).length) fail(`${what}: no message`);
  return out;
}

const dir = process.argv[2];
if (!dir) fail("usage: node check_foxglove_schemas.js PROTO_DIR");
const files = fs.readdirSync(path.join(dir, "foxglove")).filter((f) => f.endsWith(".proto"));
if (!files.length) fail(`no .proto in ${dir}/foxglove`);
for (const file of files) {
  const name = path.basename(file, ".proto");
  const schema = foxgloveMessageSchemas[name];
  if (!schema) fail(`${file}: @foxglove/schemas has no message ${name}`);
  const enums = Object.values(foxgloveEnumSchemas).filter((e) => e.parentSchemaName === name);
  const published = shape(generateProto(schema, enums), `published ${name}`);
  const ours = shape(fs.readFileSync(path.join(dir, "foxglove", file), "utf8"), file);
  if (JSON.stringify(ours) !== JSON.stringify(published)) {
    fail(`${file} differs from the published schema:\n ours      ${JSON.stringify(ours)}\n published ${JSON.stringify(published)}`);
  }
}
console.log(`check_foxglove_schemas: ${files.length} schemas match the published ones`);
