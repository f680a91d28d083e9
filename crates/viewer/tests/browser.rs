//! End-to-end: the page in a real headless Chromium (Debian's), driven by playwright-core from
//! `e2e/e2e.mjs`, against a server over the built-in phantom. `.ci/run` installs Chromium and the npm
//! package; elsewhere the test skips with a reason when they are missing.

mod common;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn missing(what: &str) {
    brickcast_testing::skip(&format!(
        "{what} is missing; browser test skipped (.ci/run installs it)"
    ));
}

#[test]
fn issue4_page_rotates_switches_presets_and_edits_opacity_in_chromium() {
    let chromium = std::env::var_os("BRICKCAST_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    if !chromium.is_file() {
        return missing(&format!("Chromium ({})", chromium.display()));
    }
    let e2e = Path::new(env!("CARGO_MANIFEST_DIR")).join("e2e");
    if !e2e.join("node_modules/playwright-core").is_dir() {
        return missing("playwright-core (npm ci in crates/viewer/e2e)");
    }
    if Command::new("node").arg("--version").output().is_err() {
        return missing("node");
    }
    // A root holding a segmentation of the phantom on a coarser grid (placed by world coordinates) for the
    // page's labels.
    let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("viewer-e2e-root");
    std::fs::create_dir_all(&root).unwrap();
    common::write_phantom_labels(&root.join("phantom-labels.nrrd"));
    let addr = common::server("demo", Some(&root));
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("viewer-e2e");
    let mut child = Command::new("node")
        .arg(e2e.join("e2e.mjs"))
        .arg(format!("http://{addr}/"))
        .arg(&out)
        .env("BRICKCAST_CHROMIUM", &chromium)
        .spawn()
        .expect("node starts");
    // The script has its own timeouts; this one only guards against a hung browser.
    let t = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("the browser test ran over 300 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "e2e.mjs failed: {status}");
    let shot = std::fs::metadata(out.join("viewer.png")).expect("screenshot written");
    assert!(shot.len() > 10_000);
}
