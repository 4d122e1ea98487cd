//! The consistent matching's local step, varied: `cargo run --release -p transmatch --example
//! matching_variants SET [PAIRS] [K:W,...]` scores, on the first PAIRS pairs of SET with the
//! default model, the global step alone and then its local step over the K nearest points with
//! normal weight W (0: positions only), as `eval` would (mean geodesic error, hands, torso). The
//! steps run on the shapes' own coordinates rather than the model frame: on bodies in metres the
//! two differ by the scale to a 1.7-unit height, so the scores are within noise of `eval`'s.
mod common;

use std::collections::BTreeMap;
use std::path::Path;

use tm_eval::report::load_pairs;
use tm_geom::mesh::vertex_normals;
use tm_pipeline::registrar::{local_consistent_map, NORMAL_WEIGHT};
use tm_pipeline::SurfaceNormals;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let set = Path::new(args.get(1).map(String::as_str).unwrap_or("data/eval-wide-full"));
    let limit = args.get(2).map_or(Ok(10), |s| s.parse())?;
    let variants: Vec<(usize, f32)> = args
        .get(3)
        .map_or("16:0,48:0,96:0,48:0.03,48:0.06", String::as_str)
        .split(',')
        .map(|v| {
            let (k, w) = v.split_once(':').ok_or_else(|| anyhow::anyhow!("variant {v:?}: expected K:W"))?;
            Ok((k.parse()?, w.parse()?))
        })
        .collect::<anyhow::Result<_>>()?;
    let registrar = common::registrar(Path::new("models/paper.safetensors"))?;
    let pairs = load_pairs(set, limit)?;
    let mut sums: BTreeMap<String, [f64; 3]> = BTreeMap::new();
    for lp in &pairs {
        let p = &lp.pair;
        let (a, b) = (&p.a.points, &p.b.points);
        // Both registrations in the shapes' own frames; the best direction's map as the CLI reads it.
        let common::Registrations { a_on_b, b_on_a, global } = common::register_both(&registrar, a, b)?;
        let mut maps = vec![("global step".to_string(), global.clone())];
        for &(k, w) in &variants {
            // The step's normal term is NORMAL_WEIGHT² |Δn|²: normals scaled by w / NORMAL_WEIGHT weigh w.
            let scaled = |n: Vec<[f32; 3]>| n.into_iter().map(|v| v.map(|x| x * w / NORMAL_WEIGHT)).collect();
            let normals = (w > 0.0 && !p.a.faces.is_empty()).then(|| SurfaceNormals {
                a: scaled(vertex_normals(a, &p.a.faces)),
                b: scaled(vertex_normals(b, &p.b.faces)),
                a_on_b: scaled(vertex_normals(&a_on_b, &p.a.faces)),
                b_on_a: scaled(vertex_normals(&b_on_a, &p.b.faces)),
            });
            maps.push((format!("local {k} points, w {w}"), local_consistent_map(a, b, &a_on_b, &b_on_a, normals.as_ref(), &global, k)));
        }
        for (name, map) in maps {
            let scores = common::score(lp, &map, &["hands", "torso"])?;
            for (sum, v) in sums.entry(name).or_default().iter_mut().zip(scores) {
                *sum += v;
            }
        }
    }
    let n = pairs.len() as f64;
    println!("{} ({} pairs): mean geodesic error, hands, torso", set.display(), pairs.len());
    for (name, s) in &sums {
        println!("{name:28} {:.4}  {:.4}  {:.4}", s[0] / n, s[1] / n, s[2] / n);
    }
    Ok(())
}
