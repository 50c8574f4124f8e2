// Validate glTF/GLB files with the Khronos glTF validator (npm gltf-validator).
// Usage: node tools/gltf_validate.js FILE...   (after `npm install --prefix tools`)
// Prints one JSON report summary per file: {file, errors, warnings, infos, messages}
// and exits 1 when any file has an error.
const fs = require("fs");
const path = require("path");
const validator = require("gltf-validator");

async function main(files) {
  let failed = false;
  for (const file of files) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
      uri: path.basename(file),
      maxIssues: 200,
    });
    const issues = report.issues;
    const messages = issues.messages
      .filter((m) => m.severity <= 1)
      .map((m) => `${["error", "warning"][m.severity]} ${m.code} ${m.pointer || ""}: ${m.message}`);
    console.log(JSON.stringify({file, errors: issues.numErrors, warnings: issues.numWarnings,
                                infos: issues.numInfos, messages}));
    if (issues.numErrors > 0) failed = true;
  }
  process.exit(failed ? 1 : 0);
}

main(process.argv.slice(2)).catch((e) => { console.error(String(e)); process.exit(2); });
