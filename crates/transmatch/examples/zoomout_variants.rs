//! ZoomOut and the consistent matching combined, varied: `cargo run --release -p transmatch
//! --example zoomout_variants SET [PAIRS] [MODEL]` scores, on the first PAIRS pairs of SET, the
//! consistent map, ZoomOut of it, ZoomOut taken only where the two registrations disagree by
//! more than a distance (the rule `--zoomout` uses, at `AGREED_DISTANCE`), the cheaper of the
//! two maps per point, the local consistent step after ZoomOut, ZoomOut up to 200
//! eigenfunctions, and ZoomOut of the ground-truth map (what ZoomOut's own recovery loses
//! between bodies that are not isometric) (mean geodesic error; hands, forearms, torso, feet,
//! legs). The costs are in the shapes' own frames (metres for bodies).
mod common;

use tm_pipeline::registrar::{local_consistent_map, CONSISTENT_NEIGHBOURHOOD};
use tm_spectral::ZoomOutOptions;

const REGIONS: [&str; 5] = ["hands", "forearms", "torso", "feet", "legs"];

fn main() -> anyhow::Result<()> {
    let (set, registrar, pairs) = common::set_and_registrar()?;
    let mut sums = common::Sums::new();
    for lp in &pairs {
        let p = &lp.pair;
        let (a, b) = (&p.a.points, &p.b.points);
        let (common::Registrations { a_on_b, b_on_a, .. }, normals, consistent) = common::consistent(&registrar, lp)?;
        let local = |m: &[usize], k: usize| local_consistent_map(a, b, &a_on_b, &b_on_a, Some(&normals), m, k);
        let (ba, bb) =
            rayon::join(|| tm_spectral::zoomout::shape_basis(a, &p.a.faces, 200), || tm_spectral::zoomout::shape_basis(b, &p.b.faces, 200));
        let (ba, bb) = (ba?, bb?);
        let zo = |m: &[usize], o: ZoomOutOptions| tm_spectral::zoomout::zoomout(&ba, &bb, m, &o);
        let z = zo(&consistent, ZoomOutOptions::default())?;
        // Where both registrations agree on the consistent match, keep it; elsewhere take ZoomOut's.
        let cost = |i: usize, j: usize| tm_geom::mesh::dist_sq(&a_on_b[i], &b[j]) + tm_geom::mesh::dist_sq(&a[i], &b_on_a[j]);
        let mut maps = vec![("a consistent".to_string(), consistent.clone()), ("b zoomout".into(), z.clone())];
        for cm in [4.0f32, 6.0, 8.0, 12.0, 16.0, 24.0] {
            let t = (cm * 0.01).powi(2);
            let m: Vec<usize> = (0..a.len()).map(|i| if cost(i, consistent[i]) <= t { consistent[i] } else { z[i] }).collect();
            maps.push((format!("c keep agreed within {cm:>2} cm"), m));
        }
        let m: Vec<usize> = (0..a.len()).map(|i| if cost(i, consistent[i]) <= cost(i, z[i]) { consistent[i] } else { z[i] }).collect();
        maps.push(("d cheaper of the two".into(), m));
        maps.push(("e zoomout, then the local step".into(), local(&z, CONSISTENT_NEIGHBOURHOOD)));
        maps.push(("f zoomout up to 200".into(), zo(&consistent, ZoomOutOptions::up_to(200))?));
        if p.gt.iter().all(Option::is_some) {
            let truth: Vec<usize> = p.gt.iter().map(|g| g.unwrap_or(0)).collect();
            maps.push(("g zoomout of the ground truth".into(), zo(&truth, ZoomOutOptions::default())?));
        }
        common::add_scores(&mut sums, lp, maps, &REGIONS)?;
    }
    common::print_means(&set, pairs.len(), &sums, &REGIONS);
    Ok(())
}
