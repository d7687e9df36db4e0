// The Khronos glTF validator (npm gltf-validator) on one .glb; prints its report as JSON.
//   NODE_PATH=third_party/npm/node_modules node tests/review/validate_gltf.js FILE.glb
"use strict";
const fs = require("fs");
const validator = require("gltf-validator");

const file = process.argv[2];
validator
  .validateBytes(new Uint8Array(fs.readFileSync(file)), { uri: file, maxIssues: 200 })
  .then((report) => process.stdout.write(JSON.stringify(report)))
  .catch((err) => {
    process.stderr.write(`validate_gltf: ${file}: ${err}\n`);
    process.exit(2);
  });
