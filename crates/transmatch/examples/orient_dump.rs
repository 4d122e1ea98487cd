//! Every orientation hypothesis of each shape of a generated pair set, with its score parts and
//! its angle to the truth, one JSON line per shape, for studying how the search ranks them:
//! `cargo run --release -p transmatch --example orient_dump SET [PAIRS] [facing|any|none]
//! [facing|any|both]` (the last: which searches' hypotheses are scored, default both).
//!
//! Each shape is turned by a random turn about the up axis (`facing`), a random 3D rotation
//! (`any`) or not at all (`none`); the truth undoes that turn, the set's own rotation (an
//! `--any-rotation` set), a lying body's quarter turn and the body's root yaw.
mod common;

use std::path::Path;

use rand::SeedableRng;
use tm_geom::linalg::{mul, transpose};
use tm_geom::rigid::Mat3;
use tm_pipeline::orient::{rotation_angle_deg, Orientation};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let set = Path::new(&args[1]);
    let limit: usize = args.get(2).map_or(Ok(10), |s| s.parse())?;
    let mode = args.get(3).map_or("facing", String::as_str);
    let searches = args.get(4).map_or("both", String::as_str);
    let r = common::orienting_registrar(Orientation::Facing)?;
    let ra = common::orienting_registrar(Orientation::Any)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    for dir in tm_eval::pairs::list_pairs(set)?.iter().take(limit) {
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("pair.json"))?)?;
        for side in ["A", "B"] {
            let shape = tm_geom::io::read_shape(&dir.join(format!("{side}.off")))?;
            let m = &meta[side];
            let turn = if mode == "none" { tm_geom::linalg::identity() } else { common::random_turn(mode == "any", &mut rng) };
            let turned: Vec<_> = shape.points.iter().map(|p| tm_geom::rigid::apply(&turn, p)).collect();
            let truth = mul(&common::canonical_rotation(m), &transpose(&turn));
            let off = |h: &Mat3| rotation_angle_deg(h, &truth);
            let mut hyps = Vec::new();
            for (kind, reg, o) in [("facing", &r, Orientation::Facing), ("any", &ra, Orientation::Any)] {
                if searches != "both" && searches != kind {
                    continue;
                }
                for (rot, s, f) in reg.orientation_hypotheses(&turned, o)? {
                    let parts = |s: &tm_pipeline::orient::Scores| {
                        serde_json::json!({
                            "ros": s.reference_on_shape, "sor": s.shape_on_reference, "cycle": s.cycle,
                            "su": s.shape_uncovered, "ru": s.reference_uncovered, "uncovered": s.uncovered(), "total": s.total(),
                        })
                    };
                    let rows: Vec<Vec<f32>> = rot.iter().map(|r| r.to_vec()).collect();
                    hyps.push(serde_json::json!({
                        "kind": kind, "off": off(&rot), "up_y": rot[1][1], "rotation": rows, "coarse": parts(&s), "fine": parts(&f),
                    }));
                }
            }
            let kept_f = r.orientation_of(&turned)?;
            let kept_a = ra.orientation_of(&turned)?;
            let line = serde_json::json!({
                "pair": dir.file_name().map(|n| n.to_string_lossy().to_string()),
                "side": side,
                "family": m["pose_params"]["family"],
                "lying": m["lying"],
                "kept_facing_off": off(&kept_f.rotation), "kept_facing_margin": kept_f.margin(),
                "kept_any_off": off(&kept_a.rotation), "kept_any_margin": kept_a.margin(),
                "hypotheses": hyps,
            });
            println!("{line}");
        }
    }
    Ok(())
}
