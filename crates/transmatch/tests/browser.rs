//! `report.html` in a real browser: headless Chromium loads an eval report without script or
//! console errors, sorts its table, and draws a 3D view that is not blank. Skipped (with a
//! message) where no Chromium is installed; CI installs Debian's `chromium`.
use std::path::{Path, PathBuf};
use std::process::Command;

use assert_cmd::cargo::CommandCargoExt;

fn browser() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("TRANSMATCH_BROWSER") {
        return Some(PathBuf::from(p));
    }
    ["chromium", "chromium-browser", "google-chrome", "google-chrome-stable"]
        .iter()
        .find_map(|name| std::env::var_os("PATH")?.to_str()?.split(':').map(|d| Path::new(d).join(name)).find(|p| p.is_file()))
}

/// Runs the browser headless on `url` with `extra` arguments; returns (stdout, stderr).
fn chromium(exe: &Path, profile: &Path, url: &str, extra: &[&str]) -> (String, String) {
    let out = Command::new(exe)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=10000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .output()
        .expect("the browser runs");
    (String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn run_ok(args: &[&str]) {
    let out = Command::cargo_bin("transmatch").unwrap().args(args).output().unwrap();
    assert!(out.status.success(), "transmatch {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn an_eval_report_loads_sorts_and_draws_in_headless_chromium() {
    let Some(exe) = browser() else {
        eprintln!("skipped: no Chromium found (install Debian's chromium package, or set TRANSMATCH_BROWSER)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_string_lossy().into_owned();
    run_ok(&["data", "generate", "--generator", "procedural", "--kind", "pairs", "--count", "4", "--points", "0", "--out", &p("pairs")]);
    run_ok(&["eval", "--set", &p("pairs"), "--method", "nn", "--renders", "3", "-o", &p("report")]);
    let page = tmp.path().join("report").join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(!html.contains("http://") && !html.contains("https://"), "the report fetches nothing");
    let url = format!("file://{}", page.display());

    // Loaded and sorted by the error column, descending, through its header's click handler.
    let (dom, log) = chromium(&exe, &tmp.path().join("profile-1"), &format!("{url}#sort=error-desc"), &["--dump-dom"]);
    assert!(dom.contains("data-errors=\"0\""), "script errors on the page: {}", dom.split("<pre id=\"errors\"").nth(1).unwrap_or(""));
    for bad in [":ERROR:CONSOLE", "Uncaught"] {
        assert!(!log.contains(bad), "console error: {}", log.lines().find(|l| l.contains(bad)).unwrap_or(""));
    }
    assert_eq!(dom.matches("data-drawn=\"webgl\"").count(), 3, "three views drawn with WebGL");
    assert!(dom.contains("data-key=\"error\" aria-sort=\"descending\""), "the error column is marked sorted");
    let errors: Vec<f64> = dom
        .split("<tbody>")
        .nth(2)
        .expect("the per-pair table")
        .split("<tr")
        .skip(1)
        .map(|row| row.split("data-v=\"").nth(1).unwrap().split('"').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(errors.len(), 4);
    assert!(errors.windows(2).all(|w| w[0] >= w[1]), "rows in descending error: {errors:?}");

    // The first pair's view alone, filling the window: a picture of shapes, not a blank canvas.
    assert_drawn(&exe, &tmp.path().join("profile-2"), &url, &tmp.path().join("view.png"));
    // Clouds (no faces) are drawn as coloured points.
    run_ok(&["data", "generate", "--generator", "procedural", "--kind", "pairs", "--count", "1", "--points", "400", "--out", &p("clouds")]);
    run_ok(&["eval", "--set", &p("clouds"), "--method", "nn", "--renders", "1", "-o", &p("cloud-report")]);
    let cloud_url = format!("file://{}", tmp.path().join("cloud-report").join("report.html").display());
    assert_drawn(&exe, &tmp.path().join("profile-3"), &cloud_url, &tmp.path().join("cloud-view.png"));
}

/// A screenshot of `url`'s first 3D view alone shows shapes in many colours.
fn assert_drawn(exe: &Path, profile: &Path, url: &str, shot: &Path) {
    let (_, log) = chromium(
        exe,
        profile,
        &format!("{url}#view=0"),
        &["--hide-scrollbars", "--window-size=900,600", &format!("--screenshot={}", shot.display())],
    );
    let image = image::open(shot).unwrap_or_else(|e| panic!("no screenshot ({e}): {log}")).to_rgb8();
    let background = image.get_pixel(2, 2).0;
    let drawn = image.pixels().filter(|p| p.0.iter().zip(&background).any(|(a, b)| a.abs_diff(*b) > 24)).count();
    let mut colours: Vec<[u8; 3]> = image.pixels().map(|p| p.0.map(|c| c & 0xf0)).collect();
    colours.sort_unstable();
    colours.dedup();
    let share = drawn as f64 / (image.width() * image.height()) as f64;
    assert!(share > 0.01 && colours.len() > 40, "{url}: {:.1} % of the screenshot drawn, {} colours", 100.0 * share, colours.len());
}
