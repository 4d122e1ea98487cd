//! How often the orientation search finds a shape's facing: each A and B of a pair set turned
//! by a known rotation, searched, and the found rotation compared with the truth.
//! `cargo run --release -p transmatch --example orient_check SET [PAIRS] [facing|any]`.
mod common;

use std::path::Path;

use rand::SeedableRng;
use tm_geom::linalg::mul;
use tm_pipeline::orient::{rotation_angle_deg, Orientation};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let set = Path::new(&args[1]);
    let limit: usize = args.get(2).map_or(Ok(10), |s| s.parse())?;
    let orientation = if args.get(3).map(String::as_str) == Some("any") { Orientation::Any } else { Orientation::Facing };
    let r = common::orienting_registrar(orientation)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let (mut wrong, mut total, mut seconds, mut residual) = (0, 0, 0.0, 0.0);
    for dir in tm_eval::pairs::list_pairs(set)?.iter().take(limit) {
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("pair.json"))?)?;
        for side in ["A", "B"] {
            let shape = tm_geom::io::read_shape(&dir.join(format!("{side}.off")))?;
            let turn = common::random_turn(orientation == Orientation::Any, &mut rng);
            let turned: Vec<_> = shape.points.iter().map(|p| tm_geom::rigid::apply(&turn, p)).collect();
            let t0 = std::time::Instant::now();
            let o = r.orientation_of(&turned)?;
            seconds += t0.elapsed().as_secs_f64();
            // Found ∘ turn should be the shape's own rotation into canonical facing.
            let err = rotation_angle_deg(&mul(&o.rotation, &turn), &common::canonical_rotation(&meta[side]));
            total += 1;
            residual += err as f64;
            if err > 45.0 {
                wrong += 1;
                let true_up = tm_geom::rigid::apply(&turn, &[0.0, 1.0, 0.0]);
                let up_err = tm_geom::linalg::dot(&true_up, &o.up_direction()).clamp(-1.0, 1.0).acos().to_degrees();
                println!(
                    "{} {side}: off by {err:.0}°, up off by {up_err:.0}° (margin {:.3}, score {:.4})",
                    dir.display(),
                    o.margin(),
                    o.score
                );
            }
        }
    }
    println!(
        "{wrong} of {total} shapes off by more than 45°; mean error {:.1}°; {:.3} s a search",
        residual / total as f64,
        seconds / total as f64
    );
    Ok(())
}
