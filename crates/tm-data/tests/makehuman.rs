//! The real body model, against the test vectors of docs/body-model.md §10. This is the one
//! test that fetches the assets (with pip, into `target/anny-assets`, once per checkout; or
//! `$TRANSMATCH_ASSETS` when set).
use std::path::PathBuf;

use tm_data::body::{BodyModel, PoseAngles, OUTPUT_TRIANGLES, OUTPUT_VERTICES};
use tm_data::dataset::{generate_train, Bodies, BodyGenerator, Draw, PoseWeights, TrainOptions};
use tm_data::pose::PoseFamily;
use tm_data::shape::ShapeParams;
use tm_geom::linalg;

fn assets() -> PathBuf {
    let dir = std::env::var_os(tm_data::assets::ASSETS_ENV)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/anny-assets"));
    tm_data::assets::fetch(&dir, &mut |m| eprintln!("{m}")).expect("fetching the anny wheel with pip (needs PyPI)");
    dir
}

/// Frame-B position of output vertex whose base index is `base`.
fn posed_b(model: &BodyModel, body: &[[f32; 3]], base: u32) -> [f64; 3] {
    let i = model.output_map.iter().position(|&b| b == base).expect("vertex is in notoes");
    let o = body[i];
    [o[0] as f64, -o[2] as f64, o[1] as f64]
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() <= tol)
}

#[test]
fn makehuman_body_matches_the_reference_vectors() {
    let dir = assets();
    let model = BodyModel::load(&dir).unwrap();
    assert_eq!(model.bones.len(), 163);
    assert_eq!(model.faces.len(), OUTPUT_TRIANGLES);
    assert_eq!(model.sample_ids.len(), 10_994);
    assert!(model.mirror.is_some());

    // Default body, rest pose (§10).
    let rest = model.rest_vertices(&ShapeParams::default()).unwrap();
    assert!(close(rest[0], [-0.03297, -0.13448, 0.73817], 1e-5), "{:?}", rest[0]);
    let z: Vec<f64> = rest[..tm_data::body::BODY_VERTICES].iter().map(|v| v[2]).collect();
    let (lo, hi) = (z.iter().copied().fold(f64::MAX, f64::min), z.iter().copied().fold(f64::MIN, f64::max));
    assert!((hi - lo - 1.65938).abs() < 1e-5 && (lo + 0.81776).abs() < 1e-5);
    let (heads, frames) = model.rest_frames(&rest);
    let b = model.bone("upperleg01.L").unwrap();
    assert!(close(heads[b], [0.10138, -0.00493, 0.04789], 1e-5));
    let x_col = [frames[b][0][0], frames[b][1][0], frames[b][2][0]];
    assert!(close(x_col, [0.9976, -0.0478, 0.0493], 1e-4), "{x_col:?}");

    // t-pose rotations (§10).
    let tpose: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("data/mpfb2/poses/default_fk/t-pose.json")).unwrap()).unwrap();
    let mut euler = vec![[0.0; 3]; model.bones.len()];
    for (k, v) in tpose["bone_rotations"].as_object().unwrap() {
        if let Some(i) = model.bone(k) {
            let a: Vec<f64> = v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            euler[i] = [a[0], a[1], a[2]];
        }
    }
    let body = model.generate(&ShapeParams::default(), &PoseAngles { euler, root: linalg::identity() }).unwrap();
    assert!(close(posed_b(&model, &body.vertices, 8787), [0.83318, -0.04358, 0.49240], 2e-5));

    // A shaped and posed body (§10).
    let shape = ShapeParams {
        gender: 1.0,
        age: 0.846,
        muscle: 0.7,
        weight: 0.3,
        height: 0.4,
        proportions: 0.8,
        race: [0.0, 0.0, 1.0],
        local: vec![],
    };
    assert_eq!(shape.target_weights().len(), 26);
    let mut euler = vec![[0.0; 3]; model.bones.len()];
    euler[model.bone("upperleg01.L").unwrap()] = [-1.0, 0.1, -0.2];
    euler[model.bone("lowerleg01.L").unwrap()] = [1.2, 0.0, 0.0];
    euler[model.bone("spine03").unwrap()] = [0.2, 0.1, -0.1];
    euler[model.bone("upperarm01.R").unwrap()] = [0.5, -0.2, -1.0];
    let body = model.generate(&shape, &PoseAngles { euler, root: linalg::rz(0.5) }).unwrap();
    assert!(close(posed_b(&model, &body.vertices, 100), [0.18867, -0.17168, 0.67914], 2e-5));
    assert_eq!(body.vertices.len(), OUTPUT_VERTICES);

    // A few random bodies: plausible statures, bit-for-bit repeatable.
    let out = tempfile::tempdir().unwrap();
    let opts = TrainOptions { count: 6, pool: 500, max_yaw: std::f64::consts::PI, seed: 5, ..Default::default() };
    generate_train(&model, out.path(), &opts, &|_| {}).unwrap();
    let first = std::fs::read(out.path().join("points.npy")).unwrap();
    generate_train(&model, out.path(), &opts, &|_| {}).unwrap();
    assert_eq!(first, std::fs::read(out.path().join("points.npy")).unwrap(), "same seed, same bytes");
    // A multiplier of 1 draws exactly the distribution's own mixture.
    let ones = TrainOptions { pose_weights: PoseWeights(vec![(PoseFamily::Walk, 1.0)]), ..opts.clone() };
    generate_train(&model, out.path(), &ones, &|_| {}).unwrap();
    assert_eq!(first, std::fs::read(out.path().join("points.npy")).unwrap(), "×1 weights, same bytes");
    // Every family but crossed arms at 0: every body has its arms crossed.
    let others: Vec<(PoseFamily, f64)> =
        tm_data::pose::WIDE_MIXTURE.iter().filter(|m| m.0 != PoseFamily::CrossedArms).map(|m| (m.0, 0.0)).collect();
    let crossed = TrainOptions { count: 12, pose_weights: PoseWeights(others), ..opts };
    generate_train(&model, out.path(), &crossed, &|_| {}).unwrap();
    let params = std::fs::read_to_string(out.path().join("params.jsonl")).unwrap();
    let families: Vec<String> =
        params.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["pose_params"]["family"].to_string()).collect();
    assert_eq!(families.len(), 12);
    assert!(families.iter().all(|f| f == "\"crossed-arms\""), "{families:?}");
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(out.path().join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["pose_weights"].as_array().map(Vec::len), Some(17), "multipliers recorded");
    for id in 1..6 {
        let s = model.body(id, id + 100, &Draw::new(Bodies::Wide, 0.0)).unwrap();
        let ext: Vec<f32> = (0..3).map(|k| tm_geom::frame::extent(&s.vertices, k)).collect();
        assert!(ext.iter().all(|&e| e < 2.6) && ext.iter().any(|&e| e > 0.9), "body {id}: extents {ext:?}");
    }
}
