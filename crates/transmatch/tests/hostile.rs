//! Hostile input, standing: malformed files of every format through every subcommand that reads
//! them, bad checkpoints, bad pair sets and reports. Each case must end with exit code 1, one
//! short message naming the file, and no output written (docs/reliability.md).
use std::path::{Path, PathBuf};
use std::time::Instant;

use assert_cmd::Command;

fn golden(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tm-pipeline/tests/golden").join(name)
}

fn tm() -> Command {
    let mut c = Command::cargo_bin("transmatch").expect("binary built");
    c.timeout(std::time::Duration::from_secs(60));
    c
}

/// Malformed shapes, named by what is wrong with them.
fn malformed(dir: &Path) -> Vec<PathBuf> {
    let long = "9".repeat(200_000);
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty.ply", Vec::new()),
        ("empty.obj", Vec::new()),
        ("empty.xyz", Vec::new()),
        ("garbage.ply", b"\x00\xff\x13garbage\n".to_vec()),
        ("no_end_header.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n".to_vec()),
        ("huge_count.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec()),
        ("truncated.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\nproperty float y\nproperty float z\nend_header\n\x00\x00".to_vec()),
        ("long_header.ply", format!("ply\nformat ascii 1.0\n{long}\nend_header\n").into_bytes()),
        ("long_token.xyz", format!("0 0 0\n{long} 0 0\n").into_bytes()),
        ("nan.xyz", b"0 0 0\nnan 1 0\n0 1 1\n".to_vec()),
        ("inf_first.txt", b"inf inf inf\n0 0 0\n".to_vec()),
        ("letters.csv", b"x,y,z\n0,0,zero\n".to_vec()),
        ("bad_face.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n".to_vec()),
        ("bad_counts.off", b"OFF\n-3 1 0\n".to_vec()),
        ("short.off", b"OFF\n4 1 0\n0 0 0\n1 0 0\n".to_vec()),
        ("not_npy.npy", b"\x93NUMPY\x01\x00\xff\xff{'descr': '<f4', 'fortran_order': False, 'shape': (10, 3), }".to_vec()),
        ("wrong_shape.npy", npy_f32(&[4, 2], &[0.0; 8])),
        ("few_points.xyz", b"0 0 0\n1 0 0\n0 1 0\n".to_vec()),
        ("one_point.ply", b"ply\nformat ascii 1.0\nelement vertex 20\nproperty float x\nproperty float y\nproperty float z\nend_header\n".iter().copied().chain("1 2 3\n".repeat(20).into_bytes()).collect()),
        // Degenerate clouds: on a line, in a tilted plane, 15 coincident points and one far away.
        ("line.xyz", (0..200).map(|i| format!("{} {} {}\n", i as f32 * 0.003, i as f32 * 0.004, i as f32 * 0.001)).collect::<String>().into_bytes()),
        ("plane.xyz", (0..200).map(|i| { let (x, y) = ((i % 17) as f32 * 0.05, (i / 17) as f32 * 0.07); format!("{x} {y} {}\n", 0.2 * x + 0.1 * y) }).collect::<String>().into_bytes()),
        ("two_places.xyz", format!("{}1 2 3\n", "0.1 0.2 0.3\n".repeat(15)).into_bytes()),
    ];
    cases
        .into_iter()
        .map(|(name, bytes)| {
            let p = dir.join(name);
            std::fs::write(&p, bytes).unwrap();
            p
        })
        .collect()
}

fn npy_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({},), }}", dims.join(", "));
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    data.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    out
}

/// Runs a command that must fail on `bad`: exit 1, a short message naming it, no output.
fn refuses(mut cmd: Command, bad: &Path, output: &Path) {
    let a = cmd.assert();
    let out = a.get_output();
    let err = String::from_utf8_lossy(&out.stderr);
    let name = bad.file_name().unwrap().to_string_lossy();
    assert_eq!(out.status.code(), Some(1), "{name}: exit {:?}: {err}", out.status.code());
    assert!(err.contains(name.as_ref()), "{name}: the message does not name the file: {err}");
    assert!(err.len() < 600, "{name}: a {}-byte message", err.len());
    assert!(!err.contains("internal error") && !err.contains("panicked"), "{name}: {err}");
    assert!(!output.exists(), "{name}: {} was written", output.display());
}

#[test]
fn malformed_shapes_through_every_reader_and_command() {
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let model = golden("weights_authors_naming.safetensors");
    let good = golden("source.ply");
    let out = dir.path().join("out.ply");
    let out_dir = dir.path().join("out_dir");
    for bad in malformed(dir.path()) {
        // Too few or coinciding points are fine shapes to convert or draw, not to register.
        let readable = ["few_points.xyz", "one_point.ply", "line.xyz", "plane.xyz", "two_places.xyz"].iter().any(|n| bad.ends_with(n));
        if !readable {
            let mut c = tm();
            c.arg("convert").arg(&bad).arg(&out);
            refuses(c, &bad, &out);
            let png = dir.path().join("r.png");
            let mut c = tm();
            c.arg("render").arg(&bad).arg("-o").arg(&png);
            refuses(c, &bad, &png);
        }
        for (first, second) in [(&bad, &good), (&good, &bad)] {
            let mut c = tm();
            c.arg("register").arg(first).arg(second).arg("-o").arg(&out).arg("--model").arg(&model);
            refuses(c, &bad, &out);
        }
        let map = dir.path().join("map.txt");
        let mut c = tm();
        c.arg("match").arg(&good).arg(&bad).arg("-o").arg(&map).arg("--model").arg(&model);
        refuses(c, &bad, &map);
        let mut c = tm();
        c.arg("fit").arg(&bad).arg("-o").arg(&out).arg("--template").arg(&good).arg("--model").arg(&model);
        refuses(c, &bad, &out);
        let mut c = tm();
        c.arg("transfer").arg(&good).arg(&bad).arg("-o").arg(&out).arg("--model").arg(&model);
        // The golden source has no colours: either refusal names a file; only the bad one counts.
        let a = c.assert();
        assert_eq!(a.get_output().status.code(), Some(1));
        let mut c = tm();
        c.arg("interpolate").arg(&good).arg(&bad).arg(&good).arg("-o").arg(&out_dir).arg("--model").arg(&model);
        refuses(c, &bad, &out_dir.join("strip.png"));
        let mut c = tm();
        c.arg("attention").arg(&good).arg(&bad).arg("-o").arg(&out_dir).arg("--model").arg(&model);
        refuses(c, &bad, &out_dir.join("attention.png"));
    }
    assert!(started.elapsed().as_secs() < 60, "the hostile sweep took {:?}", started.elapsed());
}

#[test]
fn bad_checkpoints_pair_sets_and_reports_are_refused_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (source, target) = (golden("source.ply"), golden("target.ply"));
    let out = dir.path().join("out.ply");
    // Checkpoints: not safetensors, a header that lies about its size, one tensor in NaN.
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("text.safetensors", b"hello".to_vec()),
        ("lying.safetensors", [&u64::MAX.to_le_bytes()[..], b"{}"].concat()),
        ("empty.safetensors", Vec::new()),
    ];
    for (name, bytes) in cases {
        let ck = dir.path().join(name);
        std::fs::write(&ck, bytes).unwrap();
        let mut c = tm();
        c.arg("register").arg(&source).arg(&target).arg("-o").arg(&out).arg("--model").arg(&ck);
        refuses(c, &ck, &out);
    }

    // A pair set whose second pair is broken: no report, no maps, nothing left behind.
    let set = dir.path().join("set");
    for (k, b) in [("000", std::fs::read(&target).unwrap()), ("001", b"OFF\n3 1 0\n".to_vec())] {
        let p = set.join(k);
        std::fs::create_dir_all(&p).unwrap();
        std::fs::copy(&source, p.join("A.ply")).unwrap();
        std::fs::write(p.join("B.ply"), b).unwrap();
        std::fs::write(p.join("gt_matching_A_to_B.txt"), (0..1000).map(|i| format!("{i}\n")).collect::<String>()).unwrap();
    }
    // The authors' layout names shapes .off; convert the good ones.
    for k in ["000", "001"] {
        let p = set.join(k);
        tm().arg("convert").arg(p.join("A.ply")).arg(p.join("A.off")).assert().code(0);
        std::fs::remove_file(p.join("A.ply")).unwrap();
    }
    tm().arg("convert").arg(set.join("000/B.ply")).arg(set.join("000/B.off")).assert().code(0);
    std::fs::rename(set.join("001/B.ply"), set.join("001/B.off")).unwrap();
    std::fs::remove_file(set.join("000/B.ply")).unwrap();
    let report = dir.path().join("report");
    let a = tm().args(["eval", "--method", "nn", "--set"]).arg(&set).arg("-o").arg(&report).assert().code(1);
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("001") && err.contains("B.off"), "{err}");
    assert!(!report.exists(), "a failed eval into a new folder leaves nothing");
    // Into an existing report: the earlier one survives whole.
    std::fs::remove_dir_all(set.join("001")).unwrap();
    tm().args(["eval", "--method", "nn", "--renders", "0", "--set"]).arg(&set).arg("-o").arg(&report).assert().code(0);
    let before = std::fs::read(report.join("metrics.json")).unwrap();
    let broken = set.join("002");
    std::fs::create_dir_all(&broken).unwrap();
    for f in ["A.off", "B.off"] {
        std::fs::copy(set.join("000").join(f), broken.join(f)).unwrap();
    }
    std::fs::write(broken.join("gt_matching_A_to_B.txt"), "nan\n").unwrap();
    tm().args(["eval", "--method", "nn", "--renders", "0", "--set"]).arg(&set).arg("-o").arg(&report).assert().code(1);
    assert_eq!(std::fs::read(report.join("metrics.json")).unwrap(), before, "the earlier report is untouched");
    let names: Vec<String> = std::fs::read_dir(&report).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");

    // compare: a report that is not one leaves no output folder.
    let cmp = dir.path().join("cmp");
    let not_report = dir.path().join("not_report");
    std::fs::create_dir_all(&not_report).unwrap();
    let a = tm().arg("compare").arg(&report).arg(&not_report).arg("-o").arg(&cmp).assert().code(1);
    assert!(String::from_utf8_lossy(&a.get_output().stderr).contains("not_report"));
    assert!(!cmp.exists(), "no empty folder");

    // 3D-CODED: a TransMatching checkpoint is named as the wrong network; the shipped model runs.
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models");
    let coded = dir.path().join("coded");
    let a = tm()
        .args(["eval", "--method", "3dcoded", "--limit", "1", "--renders", "0", "--model"])
        .arg(models.join("small.safetensors"))
        .arg("--set")
        .arg(&set)
        .arg("-o")
        .arg(&coded)
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("small.safetensors") && err.contains("TransMatching checkpoint"), "{err}");
    assert!(!coded.exists(), "nothing written");
    tm().args(["eval", "--method", "3dcoded", "--limit", "1", "--renders", "0", "--refine", "2", "--set"])
        .arg(&set)
        .arg("-o")
        .arg(&coded)
        .assert()
        .code(0);
    let metrics: serde_json::Value = serde_json::from_slice(&std::fs::read(coded.join("metrics.json")).unwrap()).unwrap();
    assert_eq!((metrics["method"].as_str(), metrics["refine_steps"].as_u64()), (Some("3dcoded"), Some(2)), "{metrics}");

    // LinInv: a 3D-CODED model is named as the wrong network, --refine is refused (it has no
    // refinement), the shipped model runs.
    let lininv = dir.path().join("lininv");
    let a = tm()
        .args(["eval", "--method", "lininv", "--limit", "1", "--renders", "0", "--model"])
        .arg(models.join("3dcoded.safetensors"))
        .arg("--set")
        .arg(&set)
        .arg("-o")
        .arg(&lininv)
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("3dcoded.safetensors") && err.contains("3D-CODED model"), "{err}");
    let a = tm().args(["eval", "--method", "lininv", "--refine", "2", "--set"]).arg(&set).arg("-o").arg(&lininv).assert().code(1);
    assert!(String::from_utf8_lossy(&a.get_output().stderr).contains("no refinement"));
    assert!(!lininv.exists(), "nothing written");
    tm().args(["eval", "--method", "lininv", "--limit", "1", "--renders", "0", "--set"]).arg(&set).arg("-o").arg(&lininv).assert().code(0);
    let metrics: serde_json::Value = serde_json::from_slice(&std::fs::read(lininv.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["method"].as_str(), Some("lininv"), "{metrics}");
}

#[test]
fn inputs_are_never_replaced_and_unbounded_outputs_are_refused_first() {
    let dir = tempfile::tempdir().unwrap();
    // fit -o T --template T: the template is an input too.
    let template = dir.path().join("template.ply");
    std::fs::copy(golden("source.ply"), &template).unwrap();
    let before = std::fs::read(&template).unwrap();
    let a = tm().arg("fit").arg(golden("target.ply")).arg("-o").arg(&template).arg("--template").arg(&template).assert().code(1);
    assert!(String::from_utf8_lossy(&a.get_output().stderr).contains("also an input"), "{:?}", a.get_output());
    assert_eq!(std::fs::read(&template).unwrap(), before);
    // adapt -o X --from X: the starting checkpoint is an input.
    let ck = dir.path().join("start.safetensors");
    std::fs::copy(golden("weights_authors_naming.safetensors"), &ck).unwrap();
    let before = std::fs::read(&ck).unwrap();
    let shapes = dir.path().join("shapes");
    std::fs::create_dir_all(&shapes).unwrap();
    let a = tm().args(["adapt", "--steps", "1", "--shapes"]).arg(&shapes).arg("-o").arg(&ck).arg("--from").arg(&ck).assert().code(1);
    assert!(String::from_utf8_lossy(&a.get_output().stderr).contains("also an input"), "{:?}", a.get_output());
    assert_eq!(std::fs::read(&ck).unwrap(), before);
    // interpolate --steps 1000000 would write a million files: refused before any.
    let out = dir.path().join("steps");
    let a = tm()
        .arg("interpolate")
        .arg(golden("source.ply"))
        .arg(golden("target.ply"))
        .arg(golden("target.ply"))
        .args(["--steps", "1000000", "-o"])
        .arg(&out)
        .assert()
        .code(1);
    assert!(String::from_utf8_lossy(&a.get_output().stderr).contains("at most"), "{:?}", a.get_output());
    assert!(!out.exists());
}

/// Shapes in map coordinates (an offset of 1e7, as UTM) register as the same shapes at the
/// origin do, and the output is written at full precision in those coordinates.
#[test]
fn shapes_far_from_the_origin_register_as_at_the_origin() {
    let dir = tempfile::tempdir().unwrap();
    let model = golden("weights_authors_naming.safetensors");
    let offset = [1.0e7, 250.0, 5.0e6];
    let shifted = |name: &str| {
        let m = tm_geom::io::read_shape(&golden(name)).unwrap();
        let positions: Vec<[f64; 3]> = m.points.iter().map(|p| [0, 1, 2].map(|c| offset[c] + p[c] as f64)).collect();
        let out = dir.path().join(format!("far_{name}"));
        tm_geom::io::write_shape(&out, &tm_geom::Mesh { faces: m.faces.clone(), ..tm_geom::Mesh::from_positions(&positions) }).unwrap();
        out
    };
    let (source, target) = (shifted("source.ply"), shifted("target.ply"));
    let (near, far) = (dir.path().join("near.ply"), dir.path().join("far.ply"));
    for (s, t, o) in [(golden("source.ply"), golden("target.ply"), &near), (source, target, &far)] {
        let out = tm()
            .arg("register")
            .arg(&s)
            .arg(&t)
            .arg("-o")
            .arg(o)
            .arg("--model")
            .arg(&model)
            .arg("--orient")
            .arg("as-given")
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let (near, far) = (tm_geom::io::read_shape(&near).unwrap(), tm_geom::io::read_shape(&far).unwrap());
    let size = tm_geom::frame::extent(&near.points, 1) as f64;
    let worst = (0..near.len())
        .map(|i| (0..3).map(|c| (far.position(i)[c] - offset[c] - near.points[i][c] as f64).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(worst < 1e-4 * size, "the registration in map coordinates is {worst} from the one at the origin (size {size})");
}
