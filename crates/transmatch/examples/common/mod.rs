//! What the matching examples share: the registrar, both registrations of a pair with the
//! consistent matching's global step, and the score of a map (mean geodesic error and per region).
use std::path::Path;

use burn::prelude::Device;
use tm_eval::report::LoadedPair;
use tm_geom::Point;
use tm_pipeline::registrar::{consistent_map, CONSISTENT_CANDIDATES};
use tm_pipeline::{Matching, Registrar, RegistrarOptions};

/// The model at `path` read with the best-direction rule (the examples build the consistent maps).
pub fn registrar(path: &Path) -> anyhow::Result<Registrar> {
    let device = Device::flex();
    let (model, _) = tm_model::load_checkpoint(path, None, &device)?;
    Ok(Registrar::new(model, device, RegistrarOptions { matching: Matching::BestDirection, ..Default::default() }))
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
