//! The surface fit after ZoomOut, varied: `cargo run --release -p transmatch --example
//! deform_variants SET [PAIRS] [MODEL]` scores, on the first PAIRS pairs of SET, the map
//! `--zoomout` had before the fit (landmarks, then ZoomOut where the registrations disagree), the
//! fit without the matched ends, and the fit with them (`tm_spectral::deform`,
//! `tm_spectral::extremities`) under several schedules (mean geodesic error; hands, forearms,
//! torso, feet, legs), each over [`FIT_PASSES`] passes as `--zoomout` runs it unless named
//! otherwise, with the seconds each took, the ends matched and the share of them within 2 cm of
//! the truth (next to the share the map had right), and the fit from the ground truth.
mod common;

use std::time::Instant;

use tm_geom::mesh::dist_sq;
use tm_spectral::deform::{deform_map, deform_map_on, DeformOptions, FIT_PASSES};
use tm_spectral::landmarks::Signatures;
use tm_spectral::{Surface, ZoomOutOptions};

const REGIONS: [&str; 5] = ["hands", "forearms", "torso", "feet", "legs"];

fn main() -> anyhow::Result<()> {
    let (set, registrar, pairs) = common::set_and_registrar()?;
    let mut sums = common::Sums::new();
    let d = DeformOptions::default();
    let variants = [
        ("default", d, FIT_PASSES, false),
        ("no frame readout", DeformOptions { frame_reach: 0.0, ..d }, FIT_PASSES, false),
        ("no rematch", DeformOptions { rematch_reach: 0.0, ..d }, FIT_PASSES, false),
        ("rematch within 0.3", DeformOptions { rematch_reach: 0.3, ..d }, FIT_PASSES, false),
        ("rematch within 0.5", DeformOptions { rematch_reach: 0.5, ..d }, FIT_PASSES, false),
        ("one pass", d, 1, false),
        ("three passes", d, 3, false),
        ("passes re-match only the ends", d, FIT_PASSES, true),
        ("end weight 0.3", DeformOptions { end_weight: 0.3, ..d }, FIT_PASSES, false),
        ("first surface 100", DeformOptions { first_surface_weight: 100.0, ..d }, FIT_PASSES, false),
        ("surface 1000 → 10000, 16 rounds", DeformOptions { surface_weight: 10000.0, rounds: 16, ..d }, FIT_PASSES, false),
    ];
    let mut count = |name: &str, v: f64| sums.entry(name.to_string()).or_insert_with(|| vec![0.0])[0] += v;
    let mut scored = Vec::new();
    for lp in &pairs {
        let p = &lp.pair;
        let (a, b) = (&p.a.points, &p.b.points);
        let (regs, _, consistent) = common::consistent(&registrar, lp)?;
        let (trusted, ma, mb) = common::agreed_and_meshes(lp, &regs, &consistent);
        // `refine_disagreeing` without its fit.
        let zopts = ZoomOutOptions::default();
        let start = tm_spectral::landmarks::rematch(&ma, &mb, &consistent, &trusted, zopts.landmarks, zopts.samples)?;
        let zo = start.settle(&tm_spectral::refine_map(&ma, &mb, &start.map, &zopts)?);
        let judge = start.signatures.as_ref();
        let ones = vec![1.0; a.len()];
        let t = Instant::now();
        let ends = tm_spectral::extremities::match_ends(&ma, &mb, &zo)?;
        count("s matching the ends: seconds", t.elapsed().as_secs_f64());
        let within = |i: usize, j: usize| p.gt[i].is_some_and(|g| dist_sq(&b[g], &b[j]) < 0.02f32.powi(2));
        count("t ends matched", ends.len() as f64);
        count("t share of them right", ends.iter().filter(|&&(i, j)| within(i, j)).count() as f64 / ends.len().max(1) as f64);
        count("t share the map had right", ends.iter().filter(|&&(i, _)| within(i, zo[i])).count() as f64 / ends.len().max(1) as f64);
        let mut maps = vec![("a zoomout, no fit".to_string(), zo.clone())];
        maps.push(("b fit without the ends".into(), deform_map(&ma, &mb, &zo, &ones, judge, &[], &d)?.1));
        let (sa, sb) = (Surface::new(&ma)?, Surface::new(&mb)?);
        for (name, o, passes, ends_only) in &variants {
            let t = Instant::now();
            let m = fit_passes(&sa, &sb, &zo, judge, o, *passes, *ends_only)?;
            count(&format!("s fit {name}: seconds"), t.elapsed().as_secs_f64());
            maps.push((format!("c fit {name}"), m));
        }
        if p.gt.iter().all(Option::is_some) {
            let truth: Vec<usize> = p.gt.iter().map(|g| g.unwrap_or(0)).collect();
            maps.push(("g fit from the truth".into(), deform_map(&ma, &mb, &truth, &ones, None, &[], &d)?.1));
        }
        scored.push((lp, maps));
    }
    for (lp, maps) in scored {
        common::add_scores(&mut sums, lp, maps, &REGIONS)?;
    }
    common::print_means(&set, pairs.len(), &sums, &REGIONS);
    Ok(())
}

/// The surface fit of `map` run `passes` times, its ends matched anew each time from the last
/// pass's map (as `refine_disagreeing`), and the fit from that map or (`ends_only`) from `map`.
fn fit_passes(
    sa: &Surface<'_>,
    sb: &Surface<'_>,
    map: &[usize],
    judge: Option<&Signatures>,
    opts: &DeformOptions,
    passes: usize,
    ends_only: bool,
) -> anyhow::Result<Vec<usize>> {
    let ones = vec![1.0; map.len()];
    let mut last = map.to_vec();
    for _ in 0..passes {
        let ends = tm_spectral::extremities::match_ends_on(sa, sb, &last)?;
        let from = if ends_only { map } else { &last };
        last = deform_map_on(sa, sb, from, &ones, judge, &ends, opts)?.1;
    }
    Ok(last)
}
