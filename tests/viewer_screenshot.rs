//! A real viewer on the live view: Lichtblick (Foxglove Studio's open-source
//! fork), built from its sources, in headless Chromium from the system's
//! packages, opens `polyarm run --task bottle --live ADDR` with the layout
//! of `tools/foxglove/`, and `tools/viewer-shot` takes a screenshot. The test
//! holds the page against the run: the viewer's own stats panel decoded the
//! states, and the 3D panel drew the arm (pixels of the links' colour).
//!
//! Ignored by default: the viewer is not on the package registries (npm's
//! `@lichtblick/suite` is only its extension API), so a clean machine cannot
//! build it. To run it: build the app once
//! (`tools/viewer-shot/build-lichtblick.sh SRC`), install the pinned
//! puppeteer-core (`npm ci --prefix tools/viewer-shot`) and Chromium
//! (Debian's `chromium`), then
//! `POLYARM_VIEWER_APP=SRC/web/.webpack cargo test --test viewer_screenshot -- --ignored`.
//! `POLYARM_VIEWER_SHOT=FILE` also copies the screenshot there.
//!
//! Network: only inside a network namespace this test makes (root).

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::netns::{find_tool, wait_until, NetNs};
use common::*;
use serde_json::Value;

/// The address inside the test's network namespace.
const ADDR: &str = "127.0.0.1:8765";
const LIMIT: Duration = Duration::from_secs(300);
/// The page is photographed once its stats panel shows this many states
/// (12 s of the bottle at 1 kHz: the arm is in the bottle's neck)...
const MIN_STATES: &str = "12000";
/// ... or, at the latest, this long after it was opened (then it fails).
const SHOT_WITHIN_S: &str = "90";
/// Task time: the bottle's 18 s, then the arm holds at its inspection
/// point, so that the stream is still up when the screenshot is taken
/// (the page waits for 12 000 states; the stream lasts 45 000, so a page
/// slow to load on a busy machine still sees it).
const DURATION_S: &str = "45";
/// The links' colour in the scene (`observe::draw`'s LINK, 0.15, 0.4, 0.85;
/// the tip's sphere has it too).
const LINK_RGB: [u8; 3] = [38, 102, 217];
/// Per channel, for the page's antialiasing of a line.
const COLOUR_TOLERANCE: u8 = 12;
/// The 3D panel: the layout's left column, right of the app's side bar,
/// in the 1600 × 1000 screenshot.
const PANEL_X: std::ops::Range<usize> = 330..890;
const PANEL_Y: std::ops::Range<usize> = 80..990;
/// Six links of 1 m drawn as 5-px lines at this zoom came to 2680 pixels of
/// their colour in the first run; fewer than this means the arm is not there.
const MIN_ARM_PIXELS: usize = 500;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// What the test needs; a missing piece fails it with how to get it.
fn requirements() -> (PathBuf, PathBuf) {
    let app = std::env::var_os("POLYARM_VIEWER_APP")
        .map(PathBuf::from)
        .expect(
            "POLYARM_VIEWER_APP: the built Lichtblick app (tools/viewer-shot/build-lichtblick.sh)",
        );
    assert!(
        app.join("index.html").is_file(),
        "{}: no index.html",
        app.display()
    );
    let shot = repo().join("tools/viewer-shot");
    assert!(
        shot.join("node_modules/puppeteer-core").is_dir(),
        "npm ci --prefix tools/viewer-shot"
    );
    assert!(find_tool("node").is_some(), "node is not installed");
    let chromium = std::env::var_os("CHROMIUM")
        .map(PathBuf::from)
        .or_else(|| find_tool("chromium"))
        .expect("Chromium is not installed (Debian: apt-get install chromium)");
    assert!(chromium.is_file(), "{}", chromium.display());
    (app, chromium)
}

/// Pixels of `rgb` (within the tolerance) inside the 3D panel.
fn arm_pixels(png_path: &Path) -> usize {
    let decoder = png::Decoder::new(std::fs::File::open(png_path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{:?}", info.color_type);
    let (w, h) = (info.width as usize, info.height as usize);
    let mut count = 0;
    for y in PANEL_Y.start.min(h)..PANEL_Y.end.min(h) {
        for x in PANEL_X.start.min(w)..PANEL_X.end.min(w) {
            let p = &buf[(y * w + x) * channels..][..3];
            if p.iter()
                .zip(LINK_RGB)
                .all(|(&a, b)| a.abs_diff(b) <= COLOUR_TOLERANCE)
            {
                count += 1;
            }
        }
    }
    count
}

#[test]
#[ignore = "needs a Lichtblick build, which is not on the package registries (see the file's doc)"]
fn lichtblick_shows_the_bottle_run_live() {
    let (app, chromium) = requirements();
    let net = NetNs::new("vw").expect("a network namespace of the test's own");
    let _serial = serial();
    let ns = namespace("viewer");
    let dir = scratch(&ns);
    let summary = dir.join("summary.json");
    let png_path = dir.join("lichtblick.png");
    let mut run = net
        .command(POLYARM)
        .args(["run", "--task", "bottle", "--live", ADDR, "--no-figures"])
        .args(["--duration", DURATION_S])
        .args(["--set", &format!("namespace=\"{ns}\"")])
        .arg("--out")
        .arg(&dir)
        .arg("--summary")
        .arg(&summary)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("run.log")).unwrap())
        .spawn()
        .unwrap();
    let page_json = dir.join("page.json");
    let mut shot = net
        .command("node")
        .arg(repo().join("tools/viewer-shot/shot.mjs"))
        .arg("--app")
        .arg(&app)
        .args(["--url", &format!("ws://{ADDR}")])
        .arg("--layout")
        .arg(repo().join("tools/foxglove/polyarm-live.json"))
        .arg("--out")
        .arg(&png_path)
        .args(["--states", MIN_STATES, "--seconds", SHOT_WITHIN_S])
        .env("CHROMIUM", &chromium)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&page_json).unwrap())
        .stderr(std::fs::File::create(dir.join("shot.log")).unwrap())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + LIMIT;
    let shot_code = wait_until(&mut shot, "shot.mjs", deadline);
    let code = wait_until(&mut run, "polyarm run --live", deadline);
    let log = std::fs::read_to_string(dir.join("shot.log")).unwrap_or_default();
    assert_eq!(shot_code, 0, "shot.mjs: {log}");
    let page: Value =
        serde_json::from_slice(&std::fs::read(&page_json).unwrap()).expect("shot.mjs's JSON line");
    let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(code, 0, "run not ok: {}", s["problems"]);
    // The viewer named the server: polyarm's, of this namespace.
    let title = page["title"].as_str().unwrap_or_default();
    assert!(title.contains(&format!("polyarm {ns}")), "{page}");
    // Its raw-message panel decoded the viewer's stats: states came, one client.
    let states = page["stats"]["states"].as_u64().unwrap_or(0);
    let published = s["cycles"].as_u64().unwrap();
    assert!(
        states > 1000 && states <= published,
        "{page} of {published}"
    );
    assert_eq!(page["stats"]["clients"].as_u64(), Some(1), "{page}");
    // The 3D panel drew the arm.
    let pixels = arm_pixels(&png_path);
    assert!(
        pixels >= MIN_ARM_PIXELS,
        "{pixels} pixels of the links' colour in the 3D panel ({})",
        png_path.display()
    );
    eprintln!("viewer: {states} states on the page, {pixels} arm pixels, {page}");
    if let Some(out) = std::env::var_os("POLYARM_VIEWER_SHOT") {
        std::fs::copy(&png_path, out).unwrap();
    }
    drop(net);
    assert_no_leftovers(&ns);
}
