// Validates one .glb/.gltf file with the Khronos glTF-Validator and prints the issue counts
// (and the issues themselves) as one JSON object on stdout.
// Usage: node tests/tools/validate_gltf.mjs FILE.glb
// Needs `npm ci` at the repository root (package.json pins gltf-validator).
import { readFile } from 'node:fs/promises';
import { createRequire } from 'node:module';
import { basename } from 'node:path';

const file = process.argv[2];
if (!file || process.argv.length > 3) {
  console.error('usage: node tests/tools/validate_gltf.mjs FILE.glb');
  process.exit(2);
}

let validator;
try {
  validator = createRequire(import.meta.url)('gltf-validator');
} catch (e) {
  console.error(`cannot load the npm package gltf-validator (${e.code ?? e.message}): run \`npm ci\` at the repository root`);
  process.exit(3);
}

const bytes = new Uint8Array(await readFile(file));
// maxIssues 0 = report every issue; writeTimestamp false keeps the report deterministic.
const report = await validator.validateBytes(bytes, { uri: basename(file), maxIssues: 0, writeTimestamp: false });
const issues = report.issues;
console.log(JSON.stringify({
  validatorVersion: report.validatorVersion,
  numErrors: issues.numErrors,
  numWarnings: issues.numWarnings,
  numInfos: issues.numInfos,
  numHints: issues.numHints,
  truncated: issues.truncated,
  messages: issues.messages.map(({ code, severity, pointer, message }) => ({ code, severity, pointer, message })),
  info: report.info,
}));
