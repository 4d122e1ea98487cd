//! Sharded and batch runs (docs/cluster.md): the shards of a run, merged, are the run; a batch
//! stopped half-way resumes to the same outputs; schedulers' variables pick the shard.
use std::collections::BTreeMap;
use std::path::Path;

use assert_cmd::Command;

fn tm() -> Command {
    Command::cargo_bin("transmatch").expect("binary built")
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{cmd:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Every file under `dir` (relative path → bytes).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// A report's JSON with the timing fields taken out (they are wall times, different every run).
fn without_times(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                for key in ["seconds", "seconds_per_pair", "overhead_seconds"] {
                    m.remove(key);
                }
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

#[test]
fn shards_merged_equal_the_whole_run() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).display().to_string();
    let generate = |out: &str, shard: Option<&str>| {
        let mut c = tm();
        c.args(["data", "generate", "--generator", "procedural", "--kind", "pairs", "--count", "7", "--points", "120", "--out", out]);
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        run_ok(&mut c);
    };
    generate(&p("set"), None);
    for i in 0..3 {
        generate(&p("sharded"), Some(&format!("{i}/3")));
    }
    assert_eq!(files(&tmp.path().join("set")), files(&tmp.path().join("sharded")), "3 shards of a pair set = the set, file for file");
    // A shard into a folder holding another set is refused.
    let out = tm()
        .args([
            "data",
            "generate",
            "--generator",
            "procedural",
            "--kind",
            "pairs",
            "--count",
            "7",
            "--points",
            "99",
            "--out",
            &p("set"),
            "--shard",
            "0/2",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("other options"));

    let eval = |out: &str, shard: Option<&str>| {
        let mut c = tm();
        c.args(["eval", "--set", &p("set"), "-o", out, "--method", "nn", "--renders", "1"]);
        if let Some(s) = shard {
            c.args(["--shard", s]);
        }
        run_ok(&mut c);
    };
    eval(&p("whole"), None);
    eval(&p("r0"), Some("0/2"));
    // The second shard picks its index from a Slurm array's variables.
    let mut c = tm();
    c.args(["eval", "--set", &p("set"), "-o", &p("r1"), "--method", "nn", "--renders", "1", "--shard", "auto"]);
    c.env("SLURM_ARRAY_TASK_ID", "2").env("SLURM_ARRAY_TASK_MIN", "1").env("SLURM_ARRAY_TASK_MAX", "2");
    run_ok(&mut c);
    run_ok(tm().args(["eval", "merge", &p("r1"), &p("r0"), "-o", &p("merged")]));
    let (whole, merged) = (files(&tmp.path().join("whole")), files(&tmp.path().join("merged")));
    for (name, bytes) in &whole {
        if name.starts_with("maps/") || name.starts_with("registered/") || name == "errors.txt" {
            assert_eq!(Some(bytes), merged.get(name), "{name}");
        }
    }
    assert_eq!(whole.keys().filter(|k| k.starts_with("maps/")).count(), 7);
    for name in ["pairs.json", "metrics.json"] {
        assert_eq!(without_times(&tmp.path().join("whole").join(name)), without_times(&tmp.path().join("merged").join(name)), "{name}");
    }
    // The merged report's page lists every pair and shows the shards' pictures.
    let page = String::from_utf8(merged["report.html"].clone()).unwrap();
    assert_eq!(page.split("<tbody>").nth(2).unwrap().matches("<tr").count(), 7);
    assert!(page.contains("src=\"pair_000.png\"") && whole.contains_key("report.html"));
    // Merging a shard twice is refused.
    let out = tm().args(["eval", "merge", &p("r0"), &p("r0"), "-o", &p("twice")]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("shard 0/2 is also in"), "{}", String::from_utf8_lossy(&out.stderr));
    // Shards that do not make one whole run are refused, each with a sentence naming the problem.
    let refused = |reports: &[&str], expect: &str| {
        let mut c = tm();
        c.args(["eval", "merge"]);
        for r in reports {
            c.arg(p(r));
        }
        let out = c.args(["-o", &p("bad-merge")]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(1), "{reports:?}: {err}");
        assert!(err.contains(expect), "{reports:?}: {err}");
        assert!(!tmp.path().join("bad-merge").join("metrics.json").exists());
    };
    refused(&["r0"], "shard 1/2 is missing");
    let shard_run = |out: &str, extra: &[&str]| {
        let mut c = tm();
        c.args(["eval", "--set", &p("set"), "-o", &p(out), "--method", "nn"]).args(extra);
        run_ok(&mut c);
    };
    shard_run("third", &["--shard", "1/3"]);
    refused(&["r0", "third"], "split");
    shard_run("limited", &["--shard", "1/2", "--limit", "5"]);
    refused(&["r0", "limited"], "covers");
    shard_run("raw", &["--shard", "1/2", "--no-normalize"]);
    refused(&["r0", "raw"], "not the same run");
    // A staging folder left by a killed evaluation is removed by the next one into that report.
    let stale = tmp.path().join("whole").join(".eval-4000000.tmp");
    std::fs::create_dir_all(stale.join("maps")).unwrap();
    eval(&p("whole"), None);
    assert!(!stale.exists(), "the dead process's staging folder is gone");
}

#[test]
fn a_stopped_batch_resumes_to_the_same_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let p = |s: &str| tmp.path().join(s).display().to_string();
    run_ok(tm().args([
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
        &p("set"),
    ]));
    // Two sources onto one target, one onto another; the list sits beside the set.
    std::fs::write(
        tmp.path().join("list.csv"),
        "source,target,output\nset/000/A.off,set/000/B.off,p0.ply\nset/001/A.off,set/000/B.off,sub/p1.obj\nset/002/A.off,set/002/B.off\n",
    )
    .unwrap();
    let batch = |out: &str, extra: &[&str]| {
        let mut c = tm();
        c.args(["batch", "register", "--pairs", &p("list.csv"), "-o", out, "--model", "small"]).args(extra);
        c
    };
    run_ok(&mut batch(&p("whole"), &[]));
    let whole = files(&tmp.path().join("whole"));
    for name in ["p0.ply", "sub/p1.obj", "A_on_B.ply", "summary.json"] {
        assert!(whole.contains_key(name), "{name} not in {:?}", whole.keys().collect::<Vec<_>>());
    }
    // Two Kubernetes pods of an Indexed Job, the second "killed" before its output was written.
    for index in ["0", "1"] {
        run_ok(batch(&p("sharded"), &["--shard", "auto/2"]).env("JOB_COMPLETION_INDEX", index));
    }
    let sharded = tmp.path().join("sharded");
    let outputs: Vec<String> = ["p0.ply", "sub/p1.obj", "A_on_B.ply"].map(String::from).to_vec();
    assert_eq!(outputs.len(), 3, "{outputs:?}");
    std::fs::remove_file(sharded.join(&outputs[1])).unwrap();
    let summary = run_ok(batch(&p("sharded"), &["--shard", "1/2", "--skip-existing", "--json"]).env_remove("JOB_COMPLETION_INDEX"));
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!((summary["done"].as_u64(), summary["skipped"].as_u64()), (Some(1), Some(0)), "{summary}");
    let mut again = run_ok(batch(&p("sharded"), &["--skip-existing", "--json"]).env_remove("JOB_COMPLETION_INDEX")).into_bytes();
    let summary: serde_json::Value = serde_json::from_slice(&std::mem::take(&mut again)).unwrap();
    assert_eq!((summary["done"].as_u64(), summary["skipped"].as_u64()), (Some(0), Some(3)), "{summary}");
    let resumed = files(&sharded);
    for o in &outputs {
        assert_eq!(whole.get(o), resumed.get(o), "{o}: sharded and resumed = one run");
    }
    // A run killed half-way leaves a summary listing the pairs it had not finished as pending:
    // `--skip-existing` redoes them even though an older run's output is there.
    let path = sharded.join("summary.json");
    let mut killed: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(killed["finished"], true);
    killed["finished"] = false.into();
    killed["entries"][2]["status"] = "pending".into();
    std::fs::write(&path, serde_json::to_vec(&killed).unwrap()).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&run_ok(batch(&p("sharded"), &["--skip-existing", "--json"]).env_remove("JOB_COMPLETION_INDEX"))).unwrap();
    assert_eq!((summary["done"].as_u64(), summary["skipped"].as_u64()), (Some(1), Some(2)), "{summary}");
    // Outputs of other settings are not kept by --skip-existing: refused before any pair runs.
    let out = batch(&p("sharded"), &["--skip-existing", "--no-normalize"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("other settings"), "{}", String::from_utf8_lossy(&out.stderr));
    // A bad row fails that pair only, the others are written, the exit code says so.
    std::fs::write(tmp.path().join("bad.csv"), "set/000/A.off,set/000/B.off\nset/missing.off,set/000/B.off\n").unwrap();
    let out = tm().args(["batch", "match", "--pairs", &p("bad.csv"), "-o", &p("maps"), "--model", "small"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing.off") && err.contains("1 of 2 pairs failed"), "{err}");
    assert!(tmp.path().join("maps/A_to_B.txt").is_file());
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(tmp.path().join("maps/summary.json")).unwrap()).unwrap();
    assert_eq!(summary["entries"][1]["status"], "failed");
}

#[test]
fn shell_completions() {
    for shell in ["bash", "zsh", "fish"] {
        let script = run_ok(tm().args(["completions", shell]));
        assert!(script.contains("transmatch") && script.contains("batch"), "{shell}");
    }
}
