//! The command-line contract of cli.md: exit codes, error sentences, JSON, outputs.
use std::path::PathBuf;

use assert_cmd::Command;

fn golden(name: &str) -> PathBuf {
    let dir = std::env::var("TRANSMATCH_GOLDEN").map(PathBuf::from).unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/golden"));
    dir.join(name)
}

fn tm() -> Command {
    Command::cargo_bin("transmatch").expect("binary built")
}

#[test]
fn help_and_version_exit_zero_bad_usage_exits_one() {
    tm().arg("--help").assert().code(0);
    tm().arg("--version").assert().code(0);
    for sub in ["convert", "register", "match", "fit", "transfer", "interpolate", "attention", "render", "eval", "data", "train", "demo", "bench"] {
        tm().args([sub, "--help"]).assert().code(0);
    }
    tm().arg("frobnicate").assert().code(1);
    tm().args(["register", "only-one.ply"]).assert().code(1);
    tm().args(["register", "a.ply", "b.ply", "-o", "c.ply", "--up", "w"]).assert().code(1);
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
    tm().arg("match").arg(golden("source_b.ply")).arg(golden("target_b.ply")).arg("-o").arg(&out).arg("--model").arg(golden("weights_authors_naming.safetensors")).assert().code(0);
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
    let a = tm().arg("register").arg(&tiny).arg(golden("target.ply")).arg("-o").arg(&out).arg("--model").arg(golden("weights_authors_naming.safetensors")).assert().code(1);
    let err = String::from_utf8(a.get_output().stderr.clone()).unwrap();
    assert!(err.contains("tiny.xyz") && err.contains("at least 16"), "{err}");
    // A checkpoint that is not one.
    let fake = dir.path().join("fake.safetensors");
    std::fs::write(&fake, b"not a checkpoint").unwrap();
    let a = tm().arg("register").arg(golden("source.ply")).arg(golden("target.ply")).arg("-o").arg(&out).arg("--model").arg(&fake).assert().code(1);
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

#[test]
fn unbuilt_subcommands_exit_two() {
    tm().arg("demo").assert().code(2);
}
