#!/usr/bin/env bash
# Builds Lichtblick's web app from its sources, for tests/viewer_screenshot.rs:
#   tools/viewer-shot/build-lichtblick.sh SRC_DIR
# SRC_DIR is a checkout of github.com/lichtblick-suite/lichtblick (tried with
# 66adecb99, 2026-08-07; its e2e/ assets are not needed). The app is not on
# the npm registry (`@lichtblick/suite` there is only its extension API), so
# CI cannot build it from a clean machine. Five of the checkout's pinned
# dependencies (@lichtblick/rosbag2 1.0.7, rosbag2-web 1.0.5, tsconfig 1.1.2,
# eslint-plugin 2.0.7, and flatbuffers_reflection 1.3.0) were not on the
# registry this was tried against, so the script pins the versions it had
# (resolutions below); the WebSocket source and the 3D panel do not use them,
# and tsconfig 1.0.0 needs `ignoreDeprecations` under TypeScript 6.
# The app lands in SRC_DIR/web/.webpack: pass it as POLYARM_VIEWER_APP.
set -euo pipefail
src=${1:?usage: build-lichtblick.sh SRC_DIR}
cd "$src"
export COREPACK_ENABLE_DOWNLOAD_PROMPT=0 COREPACK_NPM_REGISTRY=${COREPACK_NPM_REGISTRY:-https://registry.npmjs.org}
export YARN_NPM_REGISTRY_SERVER=${YARN_NPM_REGISTRY_SERVER:-https://registry.npmjs.org}
export ELECTRON_SKIP_BINARY_DOWNLOAD=1 PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 PUPPETEER_SKIP_DOWNLOAD=1 HUSKY=0
corepack enable
node -e '
const fs = require("fs");
const p = JSON.parse(fs.readFileSync("package.json", "utf8"));
Object.assign(p.resolutions ??= {}, {
  "@lichtblick/rosbag2": "1.0.0", "@lichtblick/rosbag2-web": "1.0.0",
  "@lichtblick/tsconfig": "1.0.0", "@lichtblick/eslint-plugin": "1.0.4",
  "flatbuffers_reflection": "0.0.7",
});
fs.writeFileSync("package.json", JSON.stringify(p, null, 2));
'
yarn install
node -e '
const fs = require("fs");
const f = "node_modules/@lichtblick/tsconfig/base.json";
let s = fs.readFileSync(f, "utf8");
if (!s.includes("ignoreDeprecations")) {
  s = s.replace("\"compilerOptions\": {", "\"compilerOptions\": {\n    \"ignoreDeprecations\": \"6.0\",");
  fs.writeFileSync(f, s);
}
'
yarn web:build:prod
echo "build-lichtblick.sh: the app is in $src/web/.webpack" >&2
