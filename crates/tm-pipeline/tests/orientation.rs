//! The orientation search with the shipped model: a body turned about its up axis, or by any
//! 3D rotation, is matched as well as the same body facing forward (docs/method.md,
//! "Orientation").
use std::path::{Path, PathBuf};

use burn::prelude::*;
use tm_geom::linalg::{mul, ry};
use tm_geom::rigid::{apply, Axis, Mat3};
use tm_geom::Point;
use tm_pipeline::orient::rotation_angle_deg;
use tm_pipeline::{Orientation, Registrar, RegistrarOptions};

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel)
}

/// The shipped model searching as `orientation` says against the body template, whose `core`
/// (when given) refines the found turns.
fn registrar_on(orientation: Orientation, core: Option<&[bool]>) -> Registrar {
    let device = Device::flex();
    let (model, _) = tm_model::load_checkpoint(&repo("models/paper.safetensors"), None, &device).unwrap();
    let template = tm_geom::io::read_shape(&repo("models/template.ply")).unwrap();
    Registrar::new(model, device, RegistrarOptions { orientation, ..Default::default() })
        .with_reference_core(&template.points, Axis::Y, core)
        .unwrap()
}

fn registrar(orientation: Orientation) -> Registrar {
    registrar_on(orientation, None)
}

/// [`registrar`] with the template's trunk and head as the reference's core, as the CLI has it.
fn registrar_with_core(orientation: Orientation) -> Registrar {
    let labels = std::fs::read_to_string(repo("models/template_regions.txt")).unwrap();
    registrar_on(orientation, Some(&tm_pipeline::reference_core(&tm_geom::io::region_labels(&labels))))
}

/// The demo pair and its ground truth (row i: the B point matching A's point i).
fn demo() -> (Vec<Point>, Vec<Point>, Vec<usize>) {
    let read = |f: &str| tm_geom::io::read_shape(&repo(&format!("models/demo/{f}"))).unwrap().points;
    let gt =
        std::fs::read_to_string(repo("models/demo/gt_matching_A_to_B.txt")).unwrap().lines().map(|l| l.trim().parse().unwrap()).collect();
    (read("A.ply"), read("B.ply"), gt)
}

/// Mean Euclidean distance on B between each match and the truth.
fn error(b: &[Point], map: &[usize], gt: &[usize]) -> f32 {
    map.iter().zip(gt).map(|(&j, &g)| tm_geom::mesh::dist_sq(&b[j], &b[g]).sqrt()).sum::<f32>() / gt.len() as f32
}

fn turned(points: &[Point], r: &Mat3) -> Vec<Point> {
    points.iter().map(|p| apply(r, p)).collect()
}

#[test]
fn a_body_turned_about_its_up_axis_is_matched_as_if_it_faced_forward() {
    let (a, b, gt) = demo();
    let facing = registrar(Orientation::Facing);
    let as_given = registrar(Orientation::AsGiven);
    let base = error(&b, &as_given.match_pair(&a, &b, false).unwrap().a_to_b, &gt);
    for deg in [180.0f32, -100.0] {
        let turn = ry(deg.to_radians());
        let bt = turned(&b, &turn);
        let m = facing.match_pair(&a, &bt, false).unwrap();
        let e = error(&b, &m.a_to_b, &gt);
        assert!(e < 1.15 * base + 0.002, "turned {deg}°: {e} against {base} facing forward");
        // Without the search the same pair fails: the test can tell.
        let plain = error(&b, &as_given.match_pair(&a, &bt, false).unwrap().a_to_b, &gt);
        assert!(plain > 2.0 * e, "as given {plain}, searched {e}");
        // B's orientation undoes the turn (to within the body's own facing, ±45°).
        let undone = mul(&m.orientation.1.rotation, &turn);
        assert!(rotation_angle_deg(&undone, &tm_geom::linalg::identity()) < 45.0, "{:?}", m.orientation.1);
        assert!(m.orientation.1.hypotheses >= tm_pipeline::orient::FACING_HYPOTHESES);
    }
}

/// Generated shapes that one score alone reads the wrong way round, as the search samples them
/// (512 points, farthest first): a body lying on its front with its limbs posed at random, which
/// the uncovered tails alone read upside down (177° off); a remeshed body turned by −61° about
/// its up axis, which they read from behind (158° off); and a standing body with its limbs posed
/// at random, which the Chamfer distance alone reads from behind (180° off).
#[test]
fn bodies_one_score_alone_misreads_are_read_the_right_way_round() {
    let facing = registrar_with_core(Orientation::Facing);
    let lying_front = mul(&ry(-0.18326), &tm_geom::linalg::rx(-std::f32::consts::FRAC_PI_2));
    for (file, truth) in [("lying_front.off", lying_front), ("turned_away.off", ry(1.05923)), ("random_limbs.off", ry(-0.00165))] {
        let points = tm_geom::io::read_shape(&repo(&format!("crates/tm-pipeline/tests/orientation/{file}"))).unwrap().points;
        let found = facing.orientation_of(&points).unwrap();
        let off = rotation_angle_deg(&found.rotation, &truth);
        assert!(off < 30.0, "{file}: {off:.0}° from the truth ({found:?})");
    }
}

#[test]
fn with_the_up_axis_unknown_any_rotation_is_undone() {
    let (a, b, gt) = demo();
    let any = registrar(Orientation::Any);
    let base = error(&b, &registrar(Orientation::AsGiven).match_pair(&a, &b, false).unwrap().a_to_b, &gt);
    let turn = mul(&tm_geom::linalg::axis_angle(&[0.6, 0.0, 0.8], 2.0), &ry(0.7));
    let m = any.match_pair(&turned(&a, &tm_geom::linalg::rx(1.9)), &turned(&b, &turn), false).unwrap();
    let e = error(&b, &m.a_to_b, &gt);
    assert!(e < 1.2 * base + 0.002, "any rotation: {e} against {base}");
}

#[test]
fn a_search_without_a_reference_is_refused_with_a_sentence() {
    let device = Device::flex();
    let (model, _) = tm_model::load_checkpoint(&repo("models/paper.safetensors"), None, &device).unwrap();
    let r = Registrar::new(model, device, RegistrarOptions { orientation: Orientation::Facing, ..Default::default() });
    let (a, b, _) = demo();
    let e = r.match_pair(&a, &b, true).unwrap_err().to_string();
    assert!(e.contains("needs a reference"), "{e}");
}

#[test]
fn a_search_model_ranks_the_orientations_and_the_registration_model_registers() {
    let (_, b, _) = demo();
    let bt = turned(&b, &ry(150f32.to_radians()));
    let device = Device::flex();
    let load = |name: &str| tm_model::load_checkpoint(&repo(&format!("models/{name}.safetensors")), None, &device).unwrap().0;
    let template = tm_geom::io::read_shape(&repo("models/template.ply")).unwrap();
    let options = RegistrarOptions { orientation: Orientation::Facing, ..Default::default() };
    let with = |register: &str, search: &str| {
        Registrar::new(load(register), device.clone(), options.clone())
            .with_search_model(load(search))
            .with_reference(&template.points, Axis::Y)
            .unwrap()
    };
    let paper = registrar(Orientation::Facing).orientation_of(&bt).unwrap();
    // The search is the search model's alone: the registration network does not enter it.
    assert_eq!(with("small", "paper").orientation_of(&bt).unwrap(), paper);
    // Given after the reference too: the reference is encoded again by the search model.
    let later = Registrar::new(load("small"), device.clone(), options.clone())
        .with_reference(&template.points, Axis::Y)
        .unwrap()
        .with_search_model(load("paper"));
    assert_eq!(later.orientation_of(&bt).unwrap(), paper);
    let by_small = with("paper", "small").orientation_of(&bt).unwrap();
    assert_ne!(by_small.score, paper.score, "the small network scores the hypotheses its own way");
    // While registration is the registration model's.
    let (r_paper, r_small) = (registrar(Orientation::Facing), with("small", "paper"));
    let (m_paper, m_small) = (r_paper.register(&bt, &b).unwrap(), r_small.register(&bt, &b).unwrap());
    assert_eq!(m_paper.orientation.0, m_small.orientation.0);
    assert_ne!(m_paper.registered, m_small.registered);
}
