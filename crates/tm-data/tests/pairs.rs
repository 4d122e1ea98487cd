//! Pair sets from the procedural stand-in (no assets): layout, ground truth, variants.
use tm_data::dataset::{generate_pairs, generate_train, PairOptions, TrainOptions};
use tm_data::procedural::ProceduralBody;

fn read_gt(path: &std::path::Path) -> Vec<i64> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| l.parse().unwrap()).collect()
}

#[test]
fn full_resolution_pairs_have_a_permutation_as_ground_truth() {
    let gen = ProceduralBody::new();
    let dir = tempfile::tempdir().unwrap();
    let opts = PairOptions { count: 3, identities: 2, poses: 2, seed: 1, ..Default::default() };
    assert_eq!(generate_pairs(&gen, dir.path(), &opts, tm_geom::shard::Shard::ALL, &|_| {}).unwrap(), 3);
    let p = dir.path().join("000");
    let a = tm_geom::io::read_shape(&p.join("A.off")).unwrap();
    let b = tm_geom::io::read_shape(&p.join("B.off")).unwrap();
    let gt = read_gt(&p.join("gt_matching_A_to_B.txt"));
    assert_eq!(gt.len(), a.len());
    let mut sorted = gt.clone();
    sorted.sort();
    assert_eq!(sorted, (0..b.len() as i64).collect::<Vec<_>>(), "a permutation");
    assert_ne!(gt, (0..b.len() as i64).collect::<Vec<_>>(), "not the identity");
    assert!(!b.faces.is_empty());
    assert!(dir.path().join("README.md").exists());
}

#[test]
fn subsampled_noisy_partial_and_outlier_variants() {
    let gen = ProceduralBody::new();
    for (noise, outliers, partial, resample) in
        [(0.0, 0.0, false, false), (0.01, 0.0, false, false), (0.0, 0.1, false, false), (0.0, 0.0, true, false), (0.0, 0.0, false, true)]
    {
        let dir = tempfile::tempdir().unwrap();
        let opts = PairOptions {
            count: 2,
            identities: 2,
            poses: 2,
            points: Some(300),
            noise,
            outliers,
            partial,
            resample,
            seed: 3,
            ..Default::default()
        };
        generate_pairs(&gen, dir.path(), &opts, tm_geom::shard::Shard::ALL, &|_| {}).unwrap();
        let p = dir.path().join("001");
        let a = tm_geom::io::read_shape(&p.join("A.off")).unwrap();
        let b = tm_geom::io::read_shape(&p.join("B.off")).unwrap();
        let gt = read_gt(&p.join("gt_matching_A_to_B.txt"));
        assert_eq!(gt.len(), a.len());
        assert!(gt.iter().all(|&g| g >= -1 && g < b.len() as i64));
        let b_vertex = read_gt(&p.join("B_vertex.txt"));
        assert_eq!(b_vertex.len(), b.len());
        let n_none = gt.iter().filter(|&&g| g < 0).count();
        if outliers > 0.0 {
            assert_eq!(n_none, 30, "10 % outliers appended to A");
        } else {
            assert_eq!(n_none, 0);
        }
        if partial {
            assert!(a.len() < 300 && a.len() > 100, "{}", a.len());
        }
        if resample {
            assert!(a.len() != 300 || b.len() != 300);
        }
        if !resample && !partial && outliers == 0.0 {
            assert_eq!(a.len(), 300);
        }
    }
}

#[test]
fn training_sets_are_repeatable_and_correspond_by_index() {
    let gen = ProceduralBody::new();
    let d1 = tempfile::tempdir().unwrap();
    let d2 = tempfile::tempdir().unwrap();
    let opts = TrainOptions { count: 5, pool: 200, max_yaw: 0.5, seed: 9, ..Default::default() };
    generate_train(&gen, d1.path(), &opts, &|_| {}).unwrap();
    generate_train(&gen, d2.path(), &opts, &|_| {}).unwrap();
    let a = std::fs::read(d1.path().join("points.npy")).unwrap();
    assert_eq!(a, std::fs::read(d2.path().join("points.npy")).unwrap());
    let other = TrainOptions { seed: 10, ..opts };
    generate_train(&gen, d2.path(), &other, &|_| {}).unwrap();
    assert_ne!(a, std::fs::read(d2.path().join("points.npy")).unwrap());
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(d1.path().join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["ids"].as_array().unwrap().len(), 200);
    assert_eq!(meta["pool"], 200);
}

#[test]
fn quadruped_pairs_are_connected_meshes_with_a_permutation_as_ground_truth() {
    let gen = tm_data::quadruped::Quadruped::new();
    let dir = tempfile::tempdir().unwrap();
    let opts = PairOptions { count: 2, identities: 3, poses: 3, seed: 4, ..Default::default() };
    assert_eq!(generate_pairs(&gen, dir.path(), &opts, tm_geom::shard::Shard::ALL, &|_| {}).unwrap(), 2);
    let p = dir.path().join("001");
    let a = tm_geom::io::read_shape(&p.join("A.off")).unwrap();
    let b = tm_geom::io::read_shape(&p.join("B.off")).unwrap();
    let gt = read_gt(&p.join("gt_matching_A_to_B.txt"));
    let mut sorted = gt.clone();
    sorted.sort();
    assert_eq!(sorted, (0..b.len() as i64).collect::<Vec<_>>(), "a permutation");
    // One connected surface: every vertex has a finite geodesic distance from the first.
    let graph = tm_geom::geodesic::Graph::from_mesh(&b).unwrap();
    let d = graph.dijkstra(0);
    assert!(d.iter().all(|x| x.is_finite()), "{} unreachable vertices", d.iter().filter(|x| !x.is_finite()).count());
    assert_eq!(a.len(), 10_242);
    let regions = std::fs::read_to_string(p.join("A_region.txt")).unwrap();
    assert_eq!(regions.lines().count(), a.len());
    assert!(regions.lines().any(|l| l == "tail"), "the tail is a region");
}

#[test]
fn any_rotation_turns_each_shape_rigidly_and_says_so() {
    let gen = ProceduralBody::new();
    let (plain, turned) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let opts = PairOptions { count: 2, identities: 2, poses: 2, seed: 6, ..Default::default() };
    generate_pairs(&gen, plain.path(), &opts, tm_geom::shard::Shard::ALL, &|_| {}).unwrap();
    let any = PairOptions { any_rotation: true, ..opts };
    generate_pairs(&gen, turned.path(), &any, tm_geom::shard::Shard::ALL, &|_| {}).unwrap();
    let a = tm_geom::io::read_shape(&plain.path().join("000/A.off")).unwrap();
    let b = tm_geom::io::read_shape(&turned.path().join("000/A.off")).unwrap();
    assert_eq!(a.len(), b.len());
    // A keeps its vertex order: a rigid turn keeps every distance and moves the points.
    let d = |m: &tm_geom::Mesh, i: usize, j: usize| tm_geom::mesh::dist_sq(&m.points[i], &m.points[j]).sqrt();
    for (i, j) in [(0, 1), (5, 400), (17, a.len() - 1)] {
        assert!((d(&a, i, j) - d(&b, i, j)).abs() < 1e-4, "{i}-{j}");
    }
    let moved = a.points.iter().zip(&b.points).map(|(p, q)| tm_geom::mesh::dist_sq(p, q)).fold(0.0f32, f32::max);
    assert!(moved > 1e-2, "the shape was turned");
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(turned.path().join("000/pair.json")).unwrap()).unwrap();
    assert!(meta["A"]["rotation"].is_array() && meta["B"]["rotation"].is_array());
    let readme = std::fs::read_to_string(turned.path().join("README.md")).unwrap();
    assert!(readme.contains("random 3D rotation"), "{readme}");
}

#[test]
fn remeshed_pairs_are_meshed_apart_with_ground_truth_on_the_same_body_point() {
    let gen = ProceduralBody::new();
    let (full_dir, remeshed_dir) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let opts = PairOptions { count: 2, identities: 2, poses: 2, seed: 8, ..Default::default() };
    generate_pairs(&gen, full_dir.path(), &opts, tm_geom::shard::Shard::ALL, &|_| {}).unwrap();
    let full_a = tm_geom::io::read_shape(&full_dir.path().join("000/A.off")).unwrap();
    let target = full_a.len() / 2;
    let remeshed = PairOptions { vertices: Some(target), ..opts.clone() };
    generate_pairs(&gen, remeshed_dir.path(), &remeshed, tm_geom::shard::Shard::ALL, &|_| {}).unwrap();
    let read = |dir: &tempfile::TempDir, name: &str| tm_geom::io::read_shape(&dir.path().join("000").join(name)).unwrap();
    let (full_b, a, b) = (read(&full_dir, "B.off"), read(&remeshed_dir, "A.off"), read(&remeshed_dir, "B.off"));
    let (full_gt, gt) =
        (read_gt(&full_dir.path().join("000/gt_matching_A_to_B.txt")), read_gt(&remeshed_dir.path().join("000/gt_matching_A_to_B.txt")));
    for m in [&a, &b] {
        assert!(m.len().abs_diff(target) * 10 < target, "{} vertices for a target of {target}", m.len());
        assert!(!m.faces.is_empty() && m.faces.iter().flatten().all(|&v| (v as usize) < m.len()));
    }
    assert_eq!(gt.len(), a.len());
    // Each remeshed A vertex is a vertex of the generator's A; its match lies at (or, where B
    // did not keep that vertex, next to) the same body point on B.
    let full_index = tm_geom::spatial::PointIndex::new(&full_a.points);
    let (mut same, mut far) = (0, 0.0f32);
    for (i, p) in a.points.iter().enumerate() {
        let (u, d) = full_index.nearest(p);
        assert!(d < 1e-12, "A vertex {i} is not a vertex of the generator's mesh");
        let truth = full_b.points[full_gt[u] as usize];
        let got = b.points[gt[i] as usize];
        let dist = tm_geom::mesh::dist_sq(&truth, &got).sqrt();
        same += usize::from(dist == 0.0);
        far = far.max(dist);
    }
    assert!(same * 2 > a.len(), "B keeps most of A's vertices ({same} of {})", a.len());
    assert!(same < a.len(), "A and B are meshed differently");
    assert!(far < 0.1, "a match {far} m from the true body point");
}

#[test]
fn remeshing_is_refused_where_it_cannot_apply() {
    let gen = ProceduralBody::new();
    let dir = tempfile::tempdir().unwrap();
    let base = PairOptions { count: 1, identities: 2, poses: 2, seed: 8, vertices: Some(500), ..Default::default() };
    for opts in [
        PairOptions { points: Some(300), ..base.clone() },
        PairOptions { noise: 0.01, ..base.clone() },
        PairOptions { vertices: Some(10), ..base },
    ] {
        let err = generate_pairs(&gen, dir.path(), &opts, tm_geom::shard::Shard::ALL, &|_| {}).unwrap_err().to_string();
        assert!(err.contains("--vertices"), "{err}");
    }
}
