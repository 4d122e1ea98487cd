//! Geodesic landmarks before ZoomOut, varied: `cargo run --release -p transmatch --example
//! landmark_variants SET [PAIRS] [MODEL]` scores, on the first PAIRS pairs of SET, the consistent
//! map and its refinement where the two registrations disagree by more than 6 cm
//! (`refine_disagreeing`, the rule of `--zoomout` without its surface fit) with 0, 16, 32 and 64
//! landmarks (mean geodesic error; hands, forearms, torso, feet, legs), the share of points the landmarks
//! rematch and of the agreed ones they distrust, and with 32 landmarks ZoomOut's map taken
//! without `Rematch::settle`. The costs are in the shapes' own frames (metres for bodies).
mod common;

use tm_spectral::ZoomOutOptions;

const REGIONS: [&str; 5] = ["hands", "forearms", "torso", "feet", "legs"];

fn main() -> anyhow::Result<()> {
    let (set, registrar, pairs) = common::set_and_registrar()?;
    let mut sums = common::Sums::new();
    for lp in &pairs {
        let p = &lp.pair;
        let a = &p.a.points;
        let (regs, _, consistent) = common::consistent(&registrar, lp)?;
        let (trusted, ma, mb) = common::agreed_and_meshes(lp, &regs, &consistent);
        let mut maps = vec![("consistent".to_string(), consistent.clone())];
        for landmarks in [0usize, 16, 32, 64] {
            let opts = ZoomOutOptions { landmarks, surface_fit: false, ..Default::default() };
            maps.push((
                format!("{landmarks:>2} landmarks, then ZoomOut"),
                tm_spectral::refine_disagreeing(&ma, &mb, &consistent, Some(&trusted), &opts)?,
            ));
            if landmarks > 0 {
                let rm = tm_spectral::landmarks::rematch(&ma, &mb, &consistent, &trusted, landmarks, opts.samples)?;
                let share = rm.map.iter().zip(&consistent).filter(|(x, y)| x != y).count() as f64 / a.len() as f64;
                sums.entry(format!("{landmarks:>2} landmarks: share rematched")).or_insert_with(|| vec![0.0])[0] += share;
                let distrusted = trusted.iter().zip(&rm.trusted).filter(|(t, s)| **t && !**s).count() as f64 / a.len() as f64;
                sums.entry(format!("{landmarks:>2} landmarks: share distrusted")).or_insert_with(|| vec![0.0])[0] += distrusted;
                if landmarks == tm_spectral::landmarks::DEFAULT_LANDMARKS {
                    // ZoomOut's map taken as it is, without the landmarks' last word.
                    let refined = tm_spectral::refine_map(&ma, &mb, &rm.map, &opts)?;
                    let unsettled = (0..a.len()).map(|i| if rm.trusted[i] { rm.map[i] } else { refined[i] }).collect();
                    maps.push((format!("{landmarks:>2} landmarks, then ZoomOut unsettled"), unsettled));
                }
            }
        }
        common::add_scores(&mut sums, lp, maps, &REGIONS)?;
    }
    common::print_means(&set, pairs.len(), &sums, &REGIONS);
    Ok(())
}
