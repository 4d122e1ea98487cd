//! The real body model, against the test vectors of docs/body-model.md §10. This is the one
//! test that fetches the assets (with pip, into `target/anny-assets`, once per checkout; or
//! `$TRANSMATCH_ASSETS` when set).
use std::path::PathBuf;

use tm_data::body::{BodyModel, PoseAngles, OUTPUT_TRIANGLES, OUTPUT_VERTICES};
use tm_data::dataset::{generate_train, Bodies, BodyGenerator, Draw, PoseWeights, TrainOptions};
use tm_data::pose::PoseFamily;
use tm_data::shape::ShapeParams;
use tm_geom::linalg;

/// The asset directory, fetched once per test binary: the tests run in parallel threads of one
/// process, and two fetches at once would share one staging folder.
fn assets() -> PathBuf {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::var_os(tm_data::assets::ASSETS_ENV)
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/anny-assets"));
        tm_data::assets::fetch(&dir, &mut |m| eprintln!("{m}")).expect("fetching the anny wheel with pip (needs PyPI)");
        dir
    })
    .clone()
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

/// The contact families put the hands where their names say, touching the body without
/// entering it: measured over bodies of the wide shape range (both hands, so the asymmetric
/// draws, where the other arm does something else, count against it).
#[test]
fn contact_poses_touch_the_body() {
    use rand::SeedableRng;
    use tm_data::pose::PoseParams;
    use tm_data::region::Region;
    use tm_data::shape::Build;
    let model = BodyModel::load(&assets()).unwrap();
    let regions = model.regions();
    let ids = |r: Region| -> Vec<usize> { (0..regions.len()).filter(|&i| regions[i] == r).collect() };
    let rest = model
        .generate(
            &ShapeParams::default(),
            &PoseParams::sample(PoseFamily::Rest, 0.0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).angles(&model),
        )
        .unwrap();
    let (hands, torso, head) = (ids(Region::Hands), ids(Region::Torso), ids(Region::Head));
    let left = |i: &usize| rest.vertices[*i][0] > 0.0;
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for family in [PoseFamily::HandsOnHips, PoseFamily::HandsToFace, PoseFamily::BehindBack, PoseFamily::CrossedArms] {
        let (mut gaps, mut depths, mut depth_z, mut crossed) = (Vec::new(), Vec::new(), Vec::new(), 0);
        for k in 0..24u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(500 + k);
            let shape = ShapeParams::random_adult_wide(Build::Any, &mut rng);
            let pose = PoseParams::sample(family, 0.0, &mut rng);
            let body = model.generate(&shape, &pose.angles(&model)).unwrap();
            let v: Vec<[f64; 3]> = body.vertices.iter().map(|p| p.map(f64::from)).collect();
            let normals = tm_geom::mesh::vertex_normals(&v, &model.faces);
            let centre = |ids: &[usize]| (0..3).map(|a| ids.iter().map(|&i| v[i][a]).sum::<f64>() / ids.len() as f64).collect::<Vec<_>>();
            let torso_c = centre(&torso);
            let target = if family == PoseFamily::HandsToFace { &head } else { &torso };
            let body_ids: Vec<usize> = torso.iter().chain(&head).copied().collect();
            for side in [true, false] {
                let hand: Vec<usize> = hands.iter().copied().filter(|i| left(i) == side).collect();
                // Only body vertices within 5 cm of the hand's box can be nearest within 5 cm.
                let (lo, hi) = (0..3).fold(([f64::MAX; 3], [f64::MIN; 3]), |(mut lo, mut hi), a| {
                    for &i in &hand {
                        lo[a] = lo[a].min(v[i][a] - 0.05);
                        hi[a] = hi[a].max(v[i][a] + 0.05);
                    }
                    (lo, hi)
                });
                let near = |set: &[usize]| -> Vec<usize> {
                    set.iter().copied().filter(|&j| (0..3).all(|a| v[j][a] >= lo[a] && v[j][a] <= hi[a])).collect()
                };
                let (target, body_ids) = (near(target), near(&body_ids));
                let nearest = |i: usize, set: &[usize]| {
                    let d = |j: &usize| (0..3).map(|a| (v[i][a] - v[*j][a]).powi(2)).sum::<f64>();
                    set.iter().copied().min_by(|a, b| d(a).total_cmp(&d(b)))
                };
                gaps.push(
                    hand.iter().filter_map(|&i| nearest(i, &target).map(|j| linalg::norm(&linalg::sub(&v[i], &v[j])))).fold(0.05, f64::min),
                );
                depths.push(
                    hand.iter()
                        .filter_map(|&i| nearest(i, &body_ids).map(|j| linalg::dot(&linalg::sub(&v[i], &v[j]), &normals[j])))
                        .fold(0.0, f64::min),
                );
                let c = centre(&hand);
                depth_z.push(c[2] - torso_c[2]);
                crossed += ((c[0] - torso_c[0] > 0.0) != side) as usize;
            }
        }
        let (gap, depth, z) = (median(gaps), median(depths), median(depth_z));
        match family {
            PoseFamily::CrossedArms => {
                assert!(crossed >= 36 && z > 0.05, "crossed arms: {crossed} of 48 hands across the mid-plane, {z:.3} in front")
            }
            _ => {
                assert!(gap < 0.03, "{}: median gap {gap:.3} m between the hand and the body", family.name());
                assert!(depth > -0.025, "{}: median depth {depth:.3} m of the hand inside the body", family.name());
            }
        }
        match family {
            PoseFamily::HandsOnHips => assert!(z.abs() < 0.06, "hands on the hips {z:.3} m in front of the torso's centre"),
            PoseFamily::BehindBack => assert!(z < -0.03, "hands behind the back {z:.3} m in front of the torso's centre"),
            PoseFamily::HandsToFace => assert!(z > 0.0, "hands to the face {z:.3} m in front of the torso's centre"),
            _ => {}
        }
    }
}
