//! Where the hands go, stage by stage: `cargo run --release -p transmatch --example hand_stages
//! SET [PAIRS] [MODEL]` prints, for each of the first PAIRS pairs of SET, the hands' mean geodesic
//! error and where A's hand vertices are matched (the share on B's hands, on the same side's
//! hand, on the forearms, on the other side's) after the consistent map (as `match` reads the
//! pair), the landmarks' rematch, ZoomOut and each of the surface fit's two passes, per side
//! (the sign of x on the shipped template, whose vertices a generated A's are), and for each of
//! A's hand ends the B end it was matched to and how far that lies from the truth.
mod common;

use tm_geom::mesh::dist_sq;
use tm_spectral::deform::{deform_map, DeformOptions};
use tm_spectral::ZoomOutOptions;

/// Whether vertex `i` lies on the template's +x side.
fn template_left(i: usize) -> bool {
    static T: std::sync::OnceLock<tm_geom::Mesh> = std::sync::OnceLock::new();
    T.get_or_init(|| tm_geom::io::read_shape(std::path::Path::new("models/template.ply")).unwrap()).points[i][0] > 0.0
}

fn main() -> anyhow::Result<()> {
    let (_, _, pairs) = common::set_and_registrar()?;
    // The consistent matching `match` uses (the shared registrar reads the best direction).
    let device = burn::prelude::Device::flex();
    let path = std::env::args().nth(3).unwrap_or_else(|| "models/paper.safetensors".into());
    let (model, _) = tm_model::load_checkpoint(std::path::Path::new(&path), None, &device)?;
    let registrar = tm_pipeline::Registrar::new(model, device, tm_pipeline::RegistrarOptions::default());
    for lp in &pairs {
        let p = &lp.pair;
        let (a, b) = (&p.a.points, &p.b.points);
        let labels = p.regions.clone().unwrap_or_default();
        // B's labels and each B vertex's A counterpart through the truth.
        let mut b_of = vec![usize::MAX; b.len()];
        for (i, g) in p.gt.iter().enumerate() {
            if let Some(j) = g {
                b_of[*j] = i;
            }
        }
        let b_label = |j: usize| labels.get(b_of[j]).map_or("-", String::as_str);
        let hands: Vec<usize> = (0..a.len()).filter(|&i| labels[i] == "hands" && p.gt[i].is_some()).collect();
        let mesh = |m: &tm_geom::Mesh| tm_geom::Mesh { points: m.points.clone(), faces: m.faces.clone(), ..Default::default() };
        let (ma, mb) = (mesh(&p.a), mesh(&p.b));
        // As `match` and `eval` read the pair.
        let m = registrar.match_meshes(&ma, &mb, false)?;
        let (consistent, trusted) = (m.a_to_b.clone(), m.agreed().expect("both directions"));
        let zopts = ZoomOutOptions::default();
        let start = tm_spectral::landmarks::rematch(&ma, &mb, &consistent, &trusted, zopts.landmarks, zopts.samples)?;
        let zo = start.settle(&tm_spectral::refine_map(&ma, &mb, &start.map, &zopts)?);
        let ends = tm_spectral::extremities::match_ends(&ma, &mb, &zo)?;
        let ones = vec![1.0; a.len()];
        let (x, fitted) = deform_map(&ma, &mb, &zo, &ones, start.signatures.as_ref(), &ends, &DeformOptions::default())?;
        for side in [true, false] {
            let h: Vec<usize> = (0..a.len()).filter(|&i| labels[i] == "hands" && p.gt[i].is_some() && (template_left(i) == side)).collect();
            let off = h.iter().map(|&i| dist_sq(&x[i], &b[p.gt[i].unwrap()]).sqrt()).sum::<f32>() / h.len().max(1) as f32;
            let kept = h.iter().filter(|&&i| fitted[i] == zo[i]).count() as f32 / h.len().max(1) as f32;
            println!("  fitted hand {}: {off:.3} from the truth, {kept:.2} kept the map's match", if side { "+x" } else { "-x" });
        }
        // The side of each vertex: the sign of x on the template (A's vertices are the template's).
        let left = template_left;
        let errors = |m: &[usize]| -> anyhow::Result<String> {
            let e = lp.geo.errors(p, m)?;
            let rows: Vec<usize> = p.gt.iter().enumerate().filter_map(|(i, g)| g.map(|_| i)).collect();
            let mean = |side: Option<bool>| {
                let h: Vec<f32> = rows
                    .iter()
                    .zip(&e)
                    .filter(|(i, _)| labels[**i] == "hands" && side.is_none_or(|l| left(**i) == l))
                    .map(|(_, e)| *e)
                    .collect();
                h.iter().sum::<f32>() / h.len().max(1) as f32
            };
            Ok(format!("{:.3} (+x {:.3}, -x {:.3})", mean(None), mean(Some(true)), mean(Some(false))))
        };
        let shares = |m: &[usize]| {
            let n = hands.len() as f64;
            let on_hands = hands.iter().filter(|&&i| b_label(m[i]) == "hands").count() as f64 / n;
            let same = hands.iter().filter(|&&i| dist_sq(&b[m[i]], &b[p.gt[i].unwrap()]) < 0.25f32.powi(2)).count() as f64 / n;
            let forearms = hands.iter().filter(|&&i| b_label(m[i]) == "forearms").count() as f64 / n;
            let crossed = hands.iter().filter(|&&i| b_of[m[i]] != usize::MAX && left(b_of[m[i]]) != left(i)).count() as f64 / n;
            format!("on hands {on_hands:.2}, within 25 cm {same:.2}, on forearms {forearms:.2}, other side {crossed:.2}")
        };
        println!("pair {} ({} / {})", p.name, pose_family(&p.dir, "A"), pose_family(&p.dir, "B"));
        let ends2 = tm_spectral::extremities::match_ends(&ma, &mb, &fitted)?;
        let twice = deform_map(&ma, &mb, &fitted, &ones, start.signatures.as_ref(), &ends2, &DeformOptions::default())?.1;
        for (name, m) in [("consistent", &consistent), ("rematched", &start.map), ("zoomout", &zo), ("fitted", &fitted), ("twice", &twice)]
        {
            println!("  {name:10} hands {}  {}", errors(m)?, shares(m));
        }
        let trusted_hands = hands.iter().filter(|&&i| start.trusted[i]).count();
        println!("  trusted hand rows after the landmarks: {trusted_hands} of {}", hands.len());
        for &(i, j) in &ends {
            if labels[i] != "hands" {
                continue;
            }
            let truth = p.gt[i].map_or(f32::NAN, |g| dist_sq(&b[g], &b[j]).sqrt());
            let map_off = p.gt[i].map_or(f32::NAN, |g| dist_sq(&b[g], &b[zo[i]]).sqrt());
            let side = if left(i) { "+x" } else { "-x" };
            if let (Some(sig), Some(g)) = (&start.signatures, p.gt[i]) {
                println!("      landmark residual {:.3}, of the truth {:.3}", sig.residual(i, j), sig.residual(i, g));
            }
            println!("    end {i:5} {side} → {j:5} ({}): {truth:.3} from the truth (the map's match {map_off:.3})", b_label(j));
        }
        let a_ends: Vec<usize> = tm_spectral::extremities::ends(&ma)?.into_iter().filter(|&i| labels[i] == "hands").collect();
        let b_ends = tm_spectral::extremities::ends(&mb)?;
        // How far each hand end of A's true counterpart lies from B's nearest end.
        let off: Vec<String> = a_ends
            .iter()
            .filter_map(|&i| p.gt[i])
            .map(|g| format!("{:.3}", b_ends.iter().map(|&j| dist_sq(&b[g], &b[j]).sqrt()).fold(f32::INFINITY, f32::min)))
            .collect();
        println!(
            "  hand ends of A: {}, matched: {}; their truths' nearest B end: {}",
            a_ends.len(),
            ends.iter().filter(|e| labels[e.0] == "hands").count(),
            off.join(" ")
        );
    }
    Ok(())
}

/// The pose family of shape `which` in a pair's `pair.json`.
fn pose_family(dir: &std::path::Path, which: &str) -> String {
    let text = std::fs::read_to_string(dir.join("pair.json")).unwrap_or_default();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    json[which]["pose_params"]["family"].as_str().unwrap_or("?").to_string()
}
