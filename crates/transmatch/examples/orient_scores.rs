//! The orientation search's hypotheses for one shape, with their scores:
//! `cargo run --release -p transmatch --example orient_scores SHAPE [facing|any]`.
mod common;

use std::path::Path;

use tm_pipeline::orient::{rotation_angle_deg, Orientation};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let mut shape = tm_geom::io::read_shape(Path::new(&args[1]))?;
    let mut applied = tm_geom::linalg::identity();
    if let Some(seed) = args.get(3) {
        use rand::SeedableRng;
        let turn = tm_geom::rigid::random_rotation(&mut rand::rngs::StdRng::seed_from_u64(seed.parse()?));
        shape.points.iter_mut().for_each(|p| *p = tm_geom::rigid::apply(&turn, p));
        println!("turned by {turn:?}");
        applied = turn;
    }
    let orientation = if args.get(2).map(String::as_str) == Some("any") { Orientation::Any } else { Orientation::Facing };
    let r = common::orienting_registrar(orientation)?;
    let identity = tm_geom::linalg::identity::<f32>();
    for (rot, s, fine) in r.orientation_hypotheses(&shape.points, orientation)? {
        println!(
            "up {:?} yaw {:7.1}  off-truth {:6.1}°  ref→shape {:.4}  shape→ref {:.4}  cycle {:.4}  tails {:.4} {:.4}  total {:.4} (at 512 points {:.4})",
            rot[1].map(|c| (c * 100.0).round() / 100.0),
            rot[0][2].atan2(rot[0][0]).to_degrees(),
            rotation_angle_deg(&tm_geom::linalg::mul(&rot, &applied), &identity),
            s.reference_on_shape,
            s.shape_on_reference,
            s.cycle,
            s.shape_uncovered,
            s.reference_uncovered,
            s.total(),
            fine.total()
        );
    }
    let o = r.orientation_of(&shape.points)?;
    println!("kept: off-truth {:.1}°", rotation_angle_deg(&tm_geom::linalg::mul(&o.rotation, &applied), &identity));
    println!(
        "kept: yaw {:.1}, score {:.4}, runner-up {:.4}, {} hypotheses",
        o.yaw_deg(tm_geom::rigid::Axis::Y),
        o.score,
        o.runner_up,
        o.hypotheses
    );
    Ok(())
}
