//! The command-line contract of docs/cli.md: exit codes, error sentences, JSON, outputs.
use std::path::PathBuf;

use assert_cmd::Command;

fn golden(name: &str) -> PathBuf {
    let dir = std::env::var("TRANSMATCH_GOLDEN")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tm-pipeline/tests/golden"));
    dir.join(name)
}

fn tm() -> Command {
    Command::cargo_bin("transmatch").expect("binary built")
}

#[test]
fn help_and_version_exit_zero_bad_usage_exits_one() {
    tm().arg("--help").assert().code(0);
    tm().arg("--version").assert().code(0);
    for sub in
        ["convert", "register", "match", "fit", "transfer", "interpolate", "attention", "render", "eval", "data", "train", "demo", "bench"]
    {
        tm().args([sub, "--help"]).assert().code(0);
    }
    tm().arg("frobnicate").assert().code(1);
    tm().args(["register", "only-one.ply"]).assert().code(1);
    tm().args(["register", "a.ply", "b.ply", "-o", "c.ply", "--up", "w"]).assert().code(1);
    tm().args(["register", "a.ply", "b.ply", "-o", "c.ply", "--orient", "sideways"]).assert().code(1);
}

#[test]
fn register_reports_the_orientation_it_found() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| -> serde_json::Value {
        let out = dir.path().join("reg.ply");
        let assert = tm()
            .arg("register")
            .arg(golden("source.ply"))
            .arg(golden("target.ply"))
            .arg("-o")
            .arg(&out)
            .arg("--model")
            .arg(golden("weights_authors_naming.safetensors"))
            .args(extra)
            .arg("--json")
            .assert()
            .code(0);
        serde_json::from_str(String::from_utf8(assert.get_output().stdout.clone()).unwrap().trim()).unwrap()
    };
    let any = run(&["--up", "auto"]);
    assert_eq!(any["orientation"]["search"], "any", "{any}");
    let up = &any["orientation"]["b_up"];
    let norm: f64 = (0..3).map(|k| up[k].as_f64().unwrap().powi(2)).sum::<f64>().sqrt();
    assert!((norm - 1.0).abs() < 1e-2, "{up}");
    assert_eq!(run(&[])["orientation"]["search"], "facing");
    assert!(run(&["--orient", "as-given"]).get("orientation").is_none());
}

#[test]
fn register_golden_pair_with_json() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("reg.ply");
    let assert = tm()
        .args(["register"])
        .arg(golden("source.ply"))
        .arg(golden("target.ply"))
        .arg("-o")
        .arg(&out)
        .arg("--model")
        .arg(golden("weights_authors_naming.safetensors"))
        .args(["--no-normalize", "--json"])
        .assert()
        .code(0);
    let stdout = String::from_utf8(assert.get_output().stdout.clone()).unwrap();
    let j: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    assert_eq!(j["points_source"], 1000);
    assert!(j["chamfer"].as_f64().unwrap() > 0.0);
    let reg = tm_geom::io::read_shape(&out).unwrap();
    assert_eq!(reg.len(), 1000);
}

#[test]
fn match_writes_one_index_per_point_of_a() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map.txt");
    tm().arg("match")
        .arg(golden("source_b.ply"))
        .arg(golden("target_b.ply"))
        .arg("-o")
        .arg(&out)
        .arg("--model")
        .arg(golden("weights_authors_naming.safetensors"))
        .assert()
        .code(0);
    let map: Vec<usize> = std::fs::read_to_string(&out).unwrap().lines().map(|l| l.parse().unwrap()).collect();
    assert_eq!(map.len(), 700);
    assert!(map.iter().all(|&i| i < 1200));
}

#[test]
fn bad_inputs_exit_one_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.off");
    std::fs::write(&bad, "OFF\n3 0 0\n0 0 0\n1 nan 0\n0 1 0\n").unwrap();
    let out = dir.path().join("out.ply");
    let a = tm().arg("convert").arg(&bad).arg(&out).assert().code(1);
    let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(err.contains("bad.off") && err.contains("line 4"), "{err}");
    assert!(!out.exists(), "no partial output");
    // Too few points for the network.
    let tiny = dir.path().join("tiny.xyz");
    std::fs::write(&tiny, "0 0 0\n1 0 0\n0 1 0\n").unwrap();
    let a = tm()
        .arg("register")
        .arg(&tiny)
        .arg(golden("target.ply"))
        .arg("-o")
        .arg(&out)
        .arg("--model")
        .arg(golden("weights_authors_naming.safetensors"))
        .assert()
        .code(1);
    let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(err.contains("tiny.xyz") && err.contains("at least 16"), "{err}");
    // A checkpoint that is not one.
    let fake = dir.path().join("fake.safetensors");
    std::fs::write(&fake, b"not a checkpoint").unwrap();
    let a = tm()
        .arg("register")
        .arg(golden("source.ply"))
        .arg(golden("target.ply"))
        .arg("-o")
        .arg(&out)
        .arg("--model")
        .arg(&fake)
        .assert()
        .code(1);
    assert!(String::from_utf8(a.get_output().stderr.clone()).unwrap().contains("fake.safetensors"));
}

#[test]
fn convert_between_formats_and_resample() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("t.npy");
    tm().arg("convert").arg(golden("target.ply")).arg(&npy).args(["--points", "200"]).assert().code(0);
    assert_eq!(tm_geom::io::read_shape(&npy).unwrap().len(), 200);
    let obj = dir.path().join("t.obj");
    tm().arg("convert").arg(&npy).arg(&obj).assert().code(0);
    assert_eq!(tm_geom::io::read_shape(&obj).unwrap().points, tm_geom::io::read_shape(&npy).unwrap().points);
}

fn run_ok(args: &[&str]) -> String {
    let out = tm().args(args).output().unwrap();
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

fn fails_with(args: &[&str], code: i32, needle: &str) {
    let out = tm().args(args).env("TRANSMATCH_ASSETS", "/nonexistent/assets").output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: `{needle}` not in {err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// Every subcommand end to end on procedural bodies, with a network trained for a few steps.
#[test]
fn whole_workflow_on_procedural_bodies() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).to_string_lossy().into_owned();
    let (train, pairs, run) = (p("train"), p("pairs"), p("run"));
    run_ok(&["data", "generate", "--generator", "procedural", "--kind", "train", "--count", "12", "--points", "100", "--out", &train]);
    run_ok(&[
        "data",
        "generate",
        "--generator",
        "procedural",
        "--kind",
        "pairs",
        "--count",
        "3",
        "--points",
        "150",
        "--out",
        &pairs,
        "--identities",
        "2",
        "--poses",
        "2",
    ]);
    run_ok(&["data", "preview", &pairs, "-o", &p("sheet.png")]);
    run_ok(&["data", "preview", &train, "-o", &p("sheet_train.png"), "--count", "2"]);
    let tiny = [
        "--steps",
        "3",
        "--points",
        "64",
        "--batch-size",
        "4",
        "--latents",
        "4",
        "--width",
        "16",
        "--layers",
        "1",
        "--heads",
        "2",
        "--ff",
        "32",
        "--validate-every",
        "3",
    ];
    let mut args = vec!["train", "--data", &train, "--run-dir", &run, "--validation-set", &pairs];
    args.extend(tiny);
    run_ok(&args);
    let model = p("run/last.safetensors");
    assert!(std::path::Path::new(&p("run/loss.png")).is_file());

    let nn: serde_json::Value =
        serde_json::from_str(&run_ok(&["eval", "--set", &pairs, "--method", "nn", "-o", &p("rep_nn"), "--json"])).unwrap();
    for key in ["method", "pairs", "mean_geodesic_error", "chamfer", "max_eu", "mean_eu", "seconds_per_pair", "refine_steps"] {
        assert!(nn.get(key).is_some(), "{key} missing from {nn}");
    }
    assert_eq!(nn["pairs"], 3);
    run_ok(&["eval", "--set", &pairs, "--method", "transmatch", "--model", &model, "-o", &p("rep_tm"), "--renders", "1"]);
    for f in ["metrics.json", "summary.md", "curve.png", "pair_000.png", "pairs.json", "report.html"] {
        assert!(tmp.path().join("rep_tm").join(f).is_file(), "{f}");
    }
    // The page's table has a row per pair, with the confidence column; one 3D view.
    let page = std::fs::read_to_string(tmp.path().join("rep_tm/report.html")).unwrap();
    assert_eq!(page.split("<tbody>").nth(2).unwrap().matches("<tr").count(), 3);
    assert!(page.contains("data-key=\"confidence\"") && page.matches("<canvas data-view=").count() == 1);
    // Each pair records the orientations found and its confidence.
    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(tmp.path().join("rep_tm/pairs.json")).unwrap()).unwrap();
    for row in rows.as_array().unwrap() {
        assert_eq!(row["orientation"]["search"], "facing", "{row}");
        let c = row["confidence"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c), "{row}");
    }
    run_ok(&["compare", &p("rep_nn"), &p("rep_tm"), "-o", &p("cmp")]);
    let page = std::fs::read_to_string(tmp.path().join("cmp/report.html")).unwrap();
    assert_eq!(page.matches("<polyline").count(), 2, "a curve per report");

    // `match --gt` gives eval's per-pair geodesic error exactly.
    let per_pair: serde_json::Value = serde_json::from_slice(&std::fs::read(p("rep_tm/pairs.json")).unwrap()).unwrap();
    let m: serde_json::Value = serde_json::from_str(&run_ok(&[
        "match",
        &p("pairs/001/A.off"),
        &p("pairs/001/B.off"),
        "-o",
        &p("map.txt"),
        "--gt",
        &p("pairs/001/gt_matching_A_to_B.txt"),
        "--model",
        &model,
        "--json",
    ]))
    .unwrap();
    assert_eq!(m["mean_geodesic_error"].as_f64().unwrap() as f32, per_pair[1]["mean_geodesic_error"].as_f64().unwrap() as f32);

    // Template fitting keeps the template's faces and colours.
    let mut template = tm_geom::io::read_shape(&tmp.path().join("pairs/000/B_full.off")).unwrap();
    template.colors = Some(template.points.iter().map(|q| [(q[1] * 100.0) as u8, 50, 200]).collect());
    tm_geom::io::write_shape(&tmp.path().join("template.ply"), &template).unwrap();
    run_ok(&["fit", &p("pairs/001/B.off"), "-o", &p("fit.ply"), "--template", &p("template.ply"), "--model", &model]);
    let fitted = tm_geom::io::read_shape(&tmp.path().join("fit.ply")).unwrap();
    assert_eq!(fitted.faces, template.faces);
    assert_eq!(fitted.colors, template.colors);
    // The surface fit puts the fitted template on the scan: a lower Chamfer distance; a scan
    // without faces is refused.
    let (scan, fit_out, tmpl) = (p("pairs/001/B_full.off"), p("fit.ply"), p("template.ply"));
    let chamfer = |extra: &[&str]| {
        let mut args = vec!["fit", &scan, "-o", &fit_out, "--template", &tmpl, "--model", &model, "--json"];
        args.extend(extra);
        let j: serde_json::Value = serde_json::from_str(&run_ok(&args)).unwrap();
        j["chamfer"].as_f64().unwrap()
    };
    let (plain, surface) = (chamfer(&[]), chamfer(&["--surface-fit"]));
    assert!(surface < 0.75 * plain, "Chamfer {plain} → {surface} with --surface-fit");
    assert_eq!(tm_geom::io::read_shape(&tmp.path().join("fit.ply")).unwrap().faces, template.faces);
    let cloud = tm_geom::Mesh::from_points(tm_geom::io::read_shape(&tmp.path().join("pairs/001/B_full.off")).unwrap().points);
    tm_geom::io::write_shape(&tmp.path().join("cloud.ply"), &cloud).unwrap();
    fails_with(
        &["fit", &p("cloud.ply"), "-o", &p("fit2.ply"), "--template", &p("template.ply"), "--model", &model, "--surface-fit"],
        1,
        "no faces",
    );
    assert!(!tmp.path().join("fit2.ply").exists());
    // `register --surface-fit` of the template onto the scan is the same fit, and refuses a cloud too.
    run_ok(&["register", &tmpl, &scan, "-o", &p("reg_fit.ply"), "--model", &model, "--surface-fit"]);
    assert_eq!(
        tm_geom::io::read_shape(&tmp.path().join("reg_fit.ply")).unwrap().points,
        tm_geom::io::read_shape(&tmp.path().join("fit.ply")).unwrap().points
    );
    fails_with(&["register", &tmpl, &p("cloud.ply"), "-o", &p("reg2.ply"), "--model", &model, "--surface-fit"], 1, "no faces");
    assert!(!tmp.path().join("reg2.ply").exists());
    // `batch register --surface-fit` gives the same fit; its cloud row fails alone, named.
    let cloud_path = p("cloud.ply");
    std::fs::write(
        tmp.path().join("fits.csv"),
        format!("source,target,output\n{tmpl},{scan},fitted.ply\n{tmpl},{cloud_path},cloud_fit.ply\n"),
    )
    .unwrap();
    fails_with(&["batch", "register", "--pairs", &p("fits.csv"), "-o", &p("batch"), "--model", &model, "--surface-fit"], 1, "cloud.ply");
    assert_eq!(
        tm_geom::io::read_shape(&tmp.path().join("batch/fitted.ply")).unwrap().points,
        tm_geom::io::read_shape(&tmp.path().join("reg_fit.ply")).unwrap().points
    );
    assert!(!tmp.path().join("batch/cloud_fit.ply").exists());
    run_ok(&["transfer", &p("template.ply"), &p("pairs/002/A.off"), "-o", &p("transfer.ply"), "--model", &model]);
    assert_eq!(tm_geom::io::read_shape(&tmp.path().join("transfer.ply")).unwrap().colors.unwrap().len(), 150);
    run_ok(&[
        "interpolate",
        &p("pairs/000/A.off"),
        &p("pairs/001/A.off"),
        &p("pairs/002/A.off"),
        "--steps",
        "3",
        "-o",
        &p("interp"),
        "--keep",
        "0",
        "--model",
        &model,
    ]);
    assert!(tmp.path().join("interp/strip.png").is_file() && tmp.path().join("interp/step_02.off").is_file());
    run_ok(&["attention", &p("pairs/000/A.off"), &p("pairs/000/B.off"), "-o", &p("att"), "--layer", "first", "--model", &model]);
    assert!(tmp.path().join("att/latent_03.ply").is_file() && tmp.path().join("att/attention.png").is_file());
    run_ok(&[
        "render",
        &p("pairs/000/A.off"),
        "-o",
        &p("r.png"),
        "--colors-from",
        &p("rep_tm/maps/000.txt"),
        "--reference",
        &p("pairs/000/B.off"),
    ]);
    run_ok(&["demo", "-o", &p("demo"), "--model", &model]);
    assert!(tmp.path().join("demo/demo.png").is_file() && tmp.path().join("demo/metrics.json").is_file());

    // Adaptation on an unlabelled folder: a model, its architecture and a before / after report.
    std::fs::create_dir(tmp.path().join("mine")).unwrap();
    for k in 0..3 {
        std::fs::copy(tmp.path().join(format!("pairs/00{k}/A.off")), tmp.path().join(format!("mine/{k}.off"))).unwrap();
    }
    let adapted = p("adapted.safetensors");
    let said =
        run_ok(&["adapt", "--shapes", &p("mine"), "-o", &adapted, "--from", &model, "--steps", "2", "--points", "64", "--batch-size", "4"]);
    assert!(said.contains("adapted in 2 steps"), "{said}");
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(p("adapted.adapt.json")).unwrap()).unwrap();
    for key in ["before", "after"] {
        assert!(report[key]["chamfer"].as_f64().is_some_and(f64::is_finite) && report[key]["cycle"].as_f64().is_some(), "{report}");
    }
    assert!(std::path::Path::new(&p("adapted.json")).is_file());
    run_ok(&["register", &p("pairs/000/A.off"), &p("pairs/001/B.off"), "-o", &p("adapted_reg.off"), "--model", &adapted]);
    fails_with(&["adapt", "--shapes", &p("mine"), "-o", &p("adapted.ply"), "--from", &model, "--steps", "1"], 1, ".safetensors");
    // Sizes and weights that cannot run are refused before any work; a resume takes the run's flags.
    let mine = p("mine");
    let adapt = |extra: &[&'static str], needle: &str| {
        let mut a = vec!["adapt", "--shapes", &mine, "-o", &adapted, "--from", &model];
        a.extend_from_slice(extra);
        fails_with(&a, 1, needle);
    };
    adapt(&["--steps", "1", "--batch-size", "100000000"], "needs about");
    adapt(&["--steps", "1", "--cycle", "1e30"], "--cycle");
    adapt(&["--steps", "3", "--points", "64", "--batch-size", "4", "--lr", "0.5", "--resume"], "lr 0.5 (the run has 0.0001)");
    let coded = format!("{}/../../models/3dcoded.safetensors", env!("CARGO_MANIFEST_DIR"));
    fails_with(&["register", &p("pairs/000/A.off"), &p("pairs/001/B.off"), "-o", &p("coded.ply"), "--model", &coded], 1, "3D-CODED model");

    // Bad inputs: one sentence, exit 1, no panic.
    fails_with(
        &["transfer", &p("pairs/000/A.off"), &p("pairs/001/A.off"), "-o", &p("x.ply"), "--model", &model],
        1,
        "no per-vertex colours",
    );
    fails_with(&["eval", "--set", &p("nothing"), "--method", "nn", "-o", &p("rep_x")], 1, "nothing");
    fails_with(&["data", "generate", "--out", &p("mh"), "--count", "2"], 1, "fetch-assets");
    fails_with(&["data", "generate", "--generator", "quadruped", "--out", &p("q"), "--count", "2", "--max-yaw", "inf"], 1, "--max-yaw");
    fails_with(
        &["data", "generate", "--generator", "quadruped", "--out", &p("q"), "--count", "2", "--scenario", "heavy-slim"],
        1,
        "quadruped",
    );
    fails_with(&["data", "generate", "--generator", "procedural", "--out", &p("v"), "--count", "2", "--vertices", "500"], 1, "--vertices");
    fails_with(
        &["data", "generate", "--generator", "procedural", "--kind", "pairs", "--out", &p("v"), "--count", "2", "--vertices", "500"],
        1,
        "--points 0",
    );
    fails_with(
        &["match", &p("pairs/000/A.off"), &p("pairs/000/B.off"), "-o", &p("m.txt"), "--search-model", &p("none.safetensors")],
        1,
        "search model",
    );
    // Nothing existing is overwritten unasked: an input as the output, an older set.
    let a_copy = p("a_copy.off");
    std::fs::copy(tmp.path().join("pairs/000/A.off"), &a_copy).unwrap();
    let before = std::fs::read(&a_copy).unwrap();
    fails_with(&["register", &a_copy, &p("pairs/000/B.off"), "-o", &a_copy, "--model", &model], 1, "is also an input");
    fails_with(&["convert", &a_copy, &a_copy], 1, "is also an input");
    fails_with(&["bench", "--only", "nonsense"], 1, "no such figure");
    fails_with(&["match", &a_copy, &p("pairs/000/B.off"), "-o", &p("map.ply"), "--model", &model], 1, "text file");
    fails_with(&["render", &a_copy, "-o", &p("pic.ply")], 1, ".png");
    assert_eq!(std::fs::read(&a_copy).unwrap(), before);
    fails_with(&["register", &a_copy, &p("pairs/000/B.off"), "-o", &p("missing_dir/out.ply"), "--model", &model], 1, "does not exist");
    fails_with(
        &["data", "generate", "--generator", "procedural", "--kind", "pairs", "--count", "2", "--out", &p("pairs")],
        1,
        "already holds files",
    );
    fails_with(
        &["attention", &p("pairs/000/A.off"), &p("pairs/000/B.off"), "-o", &p("att2"), "--layer", "7", "--model", &model],
        1,
        "decoder layers",
    );
    fails_with(
        &[
            "interpolate",
            &p("pairs/000/A.off"),
            &p("pairs/001/A.off"),
            &p("pairs/002/A.off"),
            "-o",
            &p("i2"),
            "--keep",
            "99",
            "--model",
            &model,
        ],
        1,
        "latents",
    );
    std::fs::write(tmp.path().join("bad.toml"), "stepz = 3\n").unwrap();
    fails_with(&["train", "--config", &p("bad.toml")], 1, "stepz");
    let mut again = vec!["train", "--data", &train, "--run-dir", &run];
    again.extend(tiny);
    fails_with(&again, 1, "--resume");
}

#[test]
fn zoomout_refines_match_and_register_and_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("map.txt");
    let model = golden("weights_authors_naming.safetensors");
    let a = tm()
        .arg("match")
        .arg(golden("source_b.ply"))
        .arg(golden("target_b.ply"))
        .arg("-o")
        .arg(&map)
        .arg("--model")
        .arg(&model)
        .args(["--zoomout", "30", "--json"])
        .assert()
        .code(0);
    let j: serde_json::Value = serde_json::from_slice(&a.get_output().stdout).unwrap();
    assert!(j["chamfer"].as_f64().unwrap().is_finite());
    // The stage profile: the network and ZoomOut's stages, within the whole command's time.
    let stages = j["stages"].as_object().unwrap_or_else(|| panic!("no stages in {j}"));
    for stage in ["network", "eigenbases", "ZoomOut rounds"] {
        assert!(stages.get(stage).and_then(|s| s.as_f64()).is_some_and(|s| s >= 0.0), "{stage} not in {stages:?}");
    }
    let total: f64 = stages.values().filter_map(|s| s.as_f64()).sum();
    assert!(total <= j["seconds"].as_f64().unwrap() * 2.0 + 0.01, "stages {total} s of {j}");
    let rows = std::fs::read_to_string(&map).unwrap().lines().count();
    assert_eq!(rows, tm_geom::io::read_shape(&golden("source_b.ply")).unwrap().len());
    let out = dir.path().join("reg.ply");
    tm().arg("register")
        .arg(golden("source.ply"))
        .arg(golden("target.ply"))
        .arg("-o")
        .arg(&out)
        .arg("--model")
        .arg(&model)
        .args(["--zoomout", "30"])
        .assert()
        .code(0);
    // Every registered point lies on a target point.
    let target = tm_geom::io::read_shape(&golden("target.ply")).unwrap();
    let reg = tm_geom::io::read_shape(&out).unwrap();
    assert!(reg.points.iter().all(|p| target.points.contains(p)));
    // The same registration as binary glTF: read back by the gltf crate, the same points.
    let glb = dir.path().join("reg.glb");
    tm().arg("register")
        .arg(golden("source.ply"))
        .arg(golden("target.ply"))
        .arg("-o")
        .arg(&glb)
        .arg("--model")
        .arg(&model)
        .args(["--zoomout", "30"])
        .assert()
        .code(0);
    let bytes = std::fs::read(&glb).unwrap();
    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    let prim = gltf.meshes().next().unwrap().primitives().next().unwrap();
    let positions: Vec<[f32; 3]> = prim.reader(|_| gltf.blob.as_deref()).read_positions().unwrap().collect();
    assert_eq!(positions, reg.points);
    tm().arg("match").arg(golden("source_b.ply")).arg(golden("target_b.ply")).arg("-o").arg(&map).args(["--zoomout", "0"]).assert().code(1);
    // The surface fit can be left out, only with ZoomOut.
    let pair = |extra: &[&str]| {
        let mut c = tm();
        c.arg("match").arg(golden("source_b.ply")).arg(golden("target_b.ply")).arg("-o").arg(&map).arg("--model").arg(&model);
        c.args(extra).assert()
    };
    pair(&["--zoomout", "30", "--no-surface-fit"]).code(0);
    assert_eq!(std::fs::read_to_string(&map).unwrap().lines().count(), rows);
    pair(&["--no-surface-fit"]).code(1);
}

/// Messages that cannot be printed neither abort nor lose the output: a closed stderr (its reader
/// gone, as in `2>&1 | head`) ends like a closed stdout, exit 0; a full one exits 1.
#[cfg(target_os = "linux")]
#[test]
fn unprintable_messages_end_cleanly_with_the_output_written() {
    let dir = tempfile::tempdir().unwrap();
    let run = |stderr: std::process::Stdio, out: &std::path::Path| {
        std::process::Command::new(assert_cmd::cargo::cargo_bin("transmatch"))
            .arg("register")
            .arg(golden("source.ply"))
            .arg(golden("target.ply"))
            .arg("-o")
            .arg(out)
            .arg("--model")
            .arg(golden("weights_authors_naming.safetensors"))
            .arg("--no-normalize")
            .stdout(std::process::Stdio::null())
            .stderr(stderr)
            .status()
            .unwrap()
    };
    let full = dir.path().join("full.ply");
    let status = run(std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap().into(), &full);
    assert_eq!(status.code(), Some(1), "{status:?}");
    assert_eq!(tm_geom::io::read_shape(&full).unwrap().len(), 1000);
    // A pipe whose reader has gone: the child gets EPIPE on its first message.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let closed = dir.path().join("closed.ply");
    let status = run(writer.into(), &closed);
    assert_eq!(status.code(), Some(0), "{status:?}");
    assert_eq!(tm_geom::io::read_shape(&closed).unwrap().len(), 1000);
}
