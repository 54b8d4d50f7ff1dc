// Opens a live polyarm stack in a real viewer, Lichtblick (built from its
// sources: build-lichtblick.sh), in headless Chromium from the system's
// packages, and writes a screenshot of it (tests/viewer_screenshot.rs).
//
//   node shot.mjs --app DIR --url ws://HOST:PORT --layout FILE --out PNG [--states N] [--seconds S]
//   node shot.mjs --app DIR --file run.mcap --layout FILE --out PNG [--seconds S]
//
// With --file it opens a recording instead (served beside the app,
// Lichtblick's remote-file source) and photographs the page S seconds
// after it was opened.
// It photographs the page once its /live/stats panel shows at least N
// states (default 1000), and fails (exit 1) if that takes more than S
// seconds (default 60).
// The app and the layout are served on 127.0.0.1 at a free port; the page
// opens the WebSocket source and the layout through Lichtblick's own URL
// parameters (ds, ds.url, layoutUrl). Prints one JSON line: the page's
// title, the numbers the /live/stats panel showed, and the page's errors.
import fs from "node:fs";
import http from "node:http";
import path from "node:path";
import puppeteer from "puppeteer-core";

function args(argv) {
  const out = { seconds: "60", states: "1000" };
  for (let i = 0; i < argv.length; i += 2) {
    const key = argv[i].replace(/^--/, "");
    if (!["app", "url", "file", "layout", "out", "seconds", "states"].includes(key) || argv[i + 1] === undefined) {
      console.error(`shot.mjs: unexpected argument ${argv[i]}`);
      process.exit(2);
    }
    out[key] = argv[i + 1];
  }
  for (const need of ["app", "layout", "out"]) {
    if (!out[need]) {
      console.error(`shot.mjs: --${need} is needed`);
      process.exit(2);
    }
  }
  if (!out.url === !out.file) {
    console.error("shot.mjs: give --url (a live stack) or --file (a recording)");
    process.exit(2);
  }
  return out;
}

const opt = args(process.argv.slice(2));
const appDir = path.resolve(opt.app);
if (!fs.existsSync(path.join(appDir, "index.html"))) {
  console.error(`shot.mjs: ${appDir} has no index.html: build Lichtblick first (build-lichtblick.sh)`);
  process.exit(2);
}
const TYPES = {
  ".html": "text/html", ".js": "text/javascript", ".json": "application/json",
  ".wasm": "application/wasm", ".css": "text/css", ".svg": "image/svg+xml",
  ".png": "image/png", ".woff2": "font/woff2", ".ttf": "font/ttf",
};

const server = http.createServer((req, res) => {
  const pathname = decodeURIComponent(new URL(req.url, "http://x").pathname);
  const served = { "/layout.json": opt.layout, "/run.mcap": opt.file };
  let file = served[pathname] ?? path.join(appDir, pathname);
  if (served[pathname] === undefined && !file.startsWith(appDir)) {
    res.writeHead(403);
    return res.end();
  }
  if (fs.existsSync(file) && fs.statSync(file).isDirectory()) file = path.join(file, "index.html");
  fs.readFile(file, (err, data) => {
    if (err) {
      res.writeHead(404);
      return res.end();
    }
    const type = TYPES[path.extname(file)] ?? "application/octet-stream";
    // A recording is read in ranges (HTTP Range, as a remote file is).
    const range = /^bytes=(\d*)-(\d*)$/.exec(req.headers.range ?? "");
    if (range) {
      const start = range[1] === "" ? Math.max(0, data.length - Number(range[2])) : Number(range[1]);
      const end = range[1] !== "" && range[2] !== "" ? Math.min(Number(range[2]), data.length - 1) : data.length - 1;
      res.writeHead(206, { "content-type": type, "accept-ranges": "bytes",
        "content-range": `bytes ${start}-${end}/${data.length}`, "content-length": end - start + 1 });
      return res.end(req.method === "HEAD" ? undefined : data.subarray(start, end + 1));
    }
    res.writeHead(200, { "content-type": type, "accept-ranges": "bytes", "content-length": data.length });
    res.end(req.method === "HEAD" ? undefined : data);
  });
});
await new Promise((resolve) => server.listen(0, "127.0.0.1", resolve));
const base = `http://127.0.0.1:${server.address().port}`;
const source = opt.file
  ? `ds=remote-file&ds.url=${encodeURIComponent(`${base}/run.mcap`)}`
  : `ds=foxglove-websocket&ds.url=${encodeURIComponent(opt.url)}`;
const pageUrl = `${base}/?${source}&layoutUrl=${encodeURIComponent(`${base}/layout.json`)}`;

const browser = await puppeteer.launch({
  executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
  headless: true,
  // No GPU here: WebGL (the 3D panel) through SwiftShader.
  args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-dev-shm-usage", "--window-size=1600,1000"],
  defaultViewport: { width: 1600, height: 1000 },
});
const errors = [];
try {
  const page = await browser.newPage();
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text().slice(0, 200)); });
  page.on("pageerror", (e) => errors.push(String(e).slice(0, 200)));
  await page.goto(pageUrl, { waitUntil: "domcontentloaded", timeout: 60000 });
  // The raw-message panel of /live/stats: "states 18044", "clients 1", ...
  const stat = (text, name) => {
    const m = text.match(new RegExp(`(?:^|\\n)\\s*${name}\\s+(\\d+)`));
    return m ? Number(m[1]) : null;
  };
  let shown = true;
  if (opt.file) {
    await new Promise((resolve) => setTimeout(resolve, Number(opt.seconds) * 1000));
  } else try {
    await page.waitForFunction(
      (want) => {
        const m = document.body.innerText.match(/(?:^|\n)\s*states\s+(\d+)/);
        return m !== null && Number(m[1]) >= want;
      },
      { timeout: Number(opt.seconds) * 1000, polling: 250 },
      Number(opt.states),
    );
  } catch {
    shown = false;
  }
  await page.screenshot({ path: opt.out });
  const text = await page.evaluate(() => document.body.innerText);
  console.log(JSON.stringify({
    page: pageUrl,
    title: await page.title(),
    shown,
    stats: { states: stat(text, "states"), state_gaps: stat(text, "state_gaps"), clients: stat(text, "clients") },
    errors: errors.slice(0, 10),
  }));
  if (!shown) {
    console.error(`shot.mjs: the page did not show ${opt.states} states within ${opt.seconds} s`);
    process.exitCode = 1;
  }
} finally {
  await browser.close();
  server.close();
}
