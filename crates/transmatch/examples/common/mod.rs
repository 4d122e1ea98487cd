//! What the matching examples share: the registrar, both registrations of a pair with the
//! consistent matching's global step, and the score of a map (mean geodesic error and per region).
// Each example compiles this module on its own and uses only part of it.
#![allow(dead_code)]
use std::collections::BTreeMap;
use std::path::Path;

use burn::prelude::Device;
use tm_eval::report::load_pairs;
use tm_eval::report::LoadedPair;
use tm_geom::mesh::vertex_normals;
use tm_geom::Point;
use tm_pipeline::registrar::{consistent_map, local_consistent_map, CONSISTENT_CANDIDATES, CONSISTENT_NEIGHBOURHOOD};
use tm_pipeline::{Matching, Registrar, RegistrarOptions, SurfaceNormals};

/// The model at `path` read with the best-direction rule (the examples build the consistent maps).
pub fn registrar(path: &Path) -> anyhow::Result<Registrar> {
    let device = Device::flex();
    let (model, _) = tm_model::load_checkpoint(path, None, &device)?;
    Ok(Registrar::new(model, device, RegistrarOptions { matching: Matching::BestDirection, ..Default::default() }))
}

/// The default model searching orientations as `orientation` says, against the body template.
pub fn orienting_registrar(orientation: tm_pipeline::Orientation) -> anyhow::Result<Registrar> {
    let device = Device::flex();
    let (model, _) = tm_model::load_checkpoint(Path::new("models/paper.safetensors"), None, &device)?;
    let template = tm_geom::io::read_shape(Path::new("models/template.ply"))?;
    let labels = std::fs::read_to_string("models/template_regions.txt")?;
    let core = tm_pipeline::reference_core(&tm_geom::io::region_labels(&labels));
    Ok(Registrar::new(model, device, RegistrarOptions { orientation, ..Default::default() }).with_reference_core(
        &template.points,
        tm_geom::rigid::Axis::Y,
        Some(&core),
    )?)
}

/// The command line `SET [PAIRS] [MODEL]` (defaults: the wide full-resolution set, 10 pairs, the
/// default model): the registrar and the first PAIRS pairs of SET with their geodesics.
pub fn set_and_registrar() -> anyhow::Result<(std::path::PathBuf, Registrar, Vec<LoadedPair>)> {
    let args: Vec<String> = std::env::args().collect();
    let set = Path::new(args.get(1).map(String::as_str).unwrap_or("data/eval-wide-full")).to_path_buf();
    let limit = args.get(2).map_or(Ok(10), |s| s.parse())?;
    let registrar = registrar(Path::new(args.get(3).map(String::as_str).unwrap_or("models/paper.safetensors")))?;
    let pairs = load_pairs(&set, limit)?;
    Ok((set, registrar, pairs))
}

/// Both registrations of a pair, the meshes' surface normals (A, B and both registrations) and
/// the consistent map with both steps, as `match` reads it.
pub fn consistent(registrar: &Registrar, lp: &LoadedPair) -> anyhow::Result<(Registrations, SurfaceNormals, Vec<usize>)> {
    let p = &lp.pair;
    let (a, b) = (&p.a.points, &p.b.points);
    let regs = register_both(registrar, a, b)?;
    let normals = SurfaceNormals {
        a: vertex_normals(a, &p.a.faces),
        b: vertex_normals(b, &p.b.faces),
        a_on_b: vertex_normals(&regs.a_on_b, &p.a.faces),
        b_on_a: vertex_normals(&regs.b_on_a, &p.b.faces),
    };
    let map = local_consistent_map(a, b, &regs.a_on_b, &regs.b_on_a, Some(&normals), &regs.global, CONSISTENT_NEIGHBOURHOOD);
    Ok((regs, normals, map))
}

/// The rows of `map` both registrations agree on within 6 cm (the rule of `--zoomout`), and the
/// pair's two meshes.
pub fn agreed_and_meshes(lp: &LoadedPair, regs: &Registrations, map: &[usize]) -> (Vec<bool>, tm_geom::Mesh, tm_geom::Mesh) {
    let p = &lp.pair;
    let (a, b) = (&p.a.points, &p.b.points);
    let d = tm_geom::mesh::dist_sq;
    let trusted = (0..a.len()).map(|i| d(&regs.a_on_b[i], &b[map[i]]) + d(&a[i], &regs.b_on_a[map[i]]) <= 0.06f32.powi(2)).collect();
    let mesh = |m: &tm_geom::Mesh| tm_geom::Mesh { points: m.points.clone(), faces: m.faces.clone(), ..Default::default() };
    (trusted, mesh(&p.a), mesh(&p.b))
}

/// Both registrations of a pair in the shapes' own frames, and the global step's map.
pub struct Registrations {
    /// A registered onto B, `[n_A]`.
    pub a_on_b: Vec<Point>,
    /// B registered onto A, `[n_B]`.
    pub b_on_a: Vec<Point>,
    /// The consistent matching's global step from the best direction's map, `[n_A]`.
    pub global: Vec<usize>,
}

/// Registers `a` onto `b` and `b` onto `a`.
pub fn register_both(registrar: &Registrar, a: &[Point], b: &[Point]) -> anyhow::Result<Registrations> {
    let base = registrar.match_pair(a, b, false)?;
    let a_on_b = base.a_on_b.clone().expect("both directions");
    let b_on_a = registrar.register(b, a)?.registered;
    let global = consistent_map(a, b, &a_on_b, &b_on_a, &base.a_to_b, CONSISTENT_CANDIDATES);
    Ok(Registrations { a_on_b, b_on_a, global })
}

/// The mean geodesic error of `map`, then the mean over each of `regions`' points (as `eval`).
pub fn score(lp: &LoadedPair, map: &[usize], regions: &[&str]) -> anyhow::Result<Vec<f64>> {
    let p = &lp.pair;
    let errors = lp.geo.errors(p, map)?;
    let labels = p.regions.as_deref().unwrap_or(&[]);
    let rows: Vec<usize> = p.gt.iter().enumerate().filter_map(|(i, g)| g.map(|_| i)).collect();
    let region = |r: &str| {
        let e: Vec<f32> = rows.iter().zip(&errors).filter(|(i, _)| labels.get(**i).is_some_and(|l| l == r)).map(|(_, e)| *e).collect();
        e.iter().sum::<f32>() as f64 / e.len().max(1) as f64
    };
    Ok(std::iter::once(tm_eval::mean(&errors) as f64).chain(regions.iter().map(|r| region(r))).collect())
}

/// Per named map, the sums over pairs of its scores (as [`score`]: the mean, then each region).
pub type Sums = BTreeMap<String, Vec<f64>>;

/// Adds each of `maps`' scores on `lp` to `sums`.
pub fn add_scores(sums: &mut Sums, lp: &LoadedPair, maps: Vec<(String, Vec<usize>)>, regions: &[&str]) -> anyhow::Result<()> {
    for (name, map) in maps {
        let scores = score(lp, &map, regions)?;
        let sum = sums.entry(name).or_insert_with(|| vec![0.0; scores.len()]);
        for (s, v) in sum.iter_mut().zip(scores) {
            *s += v;
        }
    }
    Ok(())
}

/// Prints the table of means over `pairs` pairs of `set`.
pub fn print_means(set: &Path, pairs: usize, sums: &Sums, regions: &[&str]) {
    println!("{} ({pairs} pairs): mean geodesic error, {}", set.display(), regions.join(", "));
    for (name, s) in sums {
        println!("{name:32} {}", s.iter().map(|v| format!("{:.4}", v / pairs as f64)).collect::<Vec<_>>().join("  "));
    }
}

/// The rotation that brings one shape of a generated pair (`meta` its entry in `pair.json`) into
/// canonical facing: it undoes the set's own rotation (`--any-rotation`), a lying body's quarter
/// turn and the body's root yaw (about the generator's z up, our y), in that order.
pub fn canonical_rotation(meta: &serde_json::Value) -> tm_geom::rigid::Mat3 {
    use tm_geom::linalg::{identity, mul, ry, transpose};
    let lay = meta["lying"].as_str().and_then(tm_data::dataset::lying_turn).unwrap_or_else(identity);
    let recorded: tm_geom::rigid::Mat3 = serde_json::from_value(meta["rotation"].clone()).unwrap_or_else(|_| identity());
    let yaw = meta["pose_params"]["yaw"].as_f64().unwrap_or(0.0) as f32;
    // The shape is recorded · lay · ry(yaw) · canonical.
    mul(&ry(-yaw), &mul(&transpose(&lay), &transpose(&recorded)))
}

/// The turn a study example puts a shape under: a uniformly random 3D rotation with `any`, else
/// a random turn about the up axis (y).
pub fn random_turn(any: bool, rng: &mut impl rand::Rng) -> tm_geom::rigid::Mat3 {
    if any {
        tm_geom::rigid::random_rotation(rng)
    } else {
        tm_geom::linalg::ry(rng.random_range(-std::f32::consts::PI..std::f32::consts::PI))
    }
}
