//! `transmatch demo`: the shipped sample pair, matched with the shipped model, with pictures
//! and metrics.
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use tm_eval::pairs::{Pair, PairGeodesics};
use tm_eval::report::{pair_metrics, Method, MethodKind, PairMetrics};
use tm_viz::render::Camera;
use tm_viz::Sheet;

use serde::Serialize;

use crate::cli::Globals;
use crate::commands::eval::{method, render_pair};
use crate::commands::model::ModelArgs;
use crate::commands::output::{print_json, JsonArg};
use crate::commands::pictures::{colors_through, panels};
use crate::failure::CmdResult;

/// The shipped sample pair: `models/demo` here, in the repository the binary was built from, or
/// the copy compiled into the binary.
pub fn demo_dir() -> PathBuf {
    let local = PathBuf::from("models/demo");
    if local.join("A.ply").is_file() {
        return local;
    }
    let repository = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/demo");
    if repository.join("A.ply").is_file() {
        return repository;
    }
    crate::embedded::path("models/demo").unwrap_or(repository)
}

/// `transmatch demo`.
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Output directory.
    #[arg(short, long, default_value = "demo-out")]
    pub output: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

/// What the demo writes to `metrics.json` (and prints with `--json`).
#[derive(Debug, Serialize)]
pub struct DemoReport {
    /// The network's metrics on the sample pair.
    pub transmatch: PairMetrics,
    /// Nearest neighbour after normalisation, for reference.
    pub nearest_neighbour: PairMetrics,
    /// Points of body A.
    pub points_a: usize,
    /// Points of body B.
    pub points_b: usize,
    /// Wall time of the whole demo.
    pub total_seconds: f64,
}

pub fn run(args: DemoArgs, g: &Globals) -> CmdResult {
    Ok(demo(&args.output, &args.model, args.json.json, g)?)
}

fn demo(output: &Path, args: &ModelArgs, json: bool, g: &Globals) -> anyhow::Result<()> {
    let started = Instant::now();
    let dir = demo_dir();
    if !dir.join("A.ply").is_file() {
        bail!("the sample bodies are missing from {} (run the demo from a checkout of the repository)", dir.display());
    }
    let pair = Pair::from_files(&dir.join("A.ply"), &dir.join("B.ply"), &dir.join("gt_matching_A_to_B.txt"))?;
    let geo = PairGeodesics::for_pair(&pair, false)?;
    let network = method(MethodKind::TransMatch, args, g)?;
    let t0 = Instant::now();
    let out = network.run(&pair.a, &pair.b, args.up.axis()).map_err(anyhow::Error::msg)?;
    let seconds = t0.elapsed().as_secs_f64();
    let (metrics, errors) = pair_metrics(&pair, &geo, &out.a_to_b, &out.registered, seconds)?;
    let nn = Method::Nn.run(&pair.a, &pair.b, args.up.axis()).map_err(anyhow::Error::msg)?;
    let (nn_metrics, _) = pair_metrics(&pair, &geo, &nn.a_to_b, &nn.registered, 0.0)?;
    let (map, registered) = (out.a_to_b, out.registered);

    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let mut reg_mesh = pair.a.clone();
    reg_mesh.points = registered;
    tm_geom::io::write_shape(&output.join("registration.ply"), &reg_mesh)?;
    let map_text: String = map.iter().map(|i| format!("{i}\n")).collect();
    tm_geom::io::write_atomic(&output.join("matching.txt"), map_text.as_bytes())?;
    // Source / registration / target with correspondence colours from the target's coordinates.
    let b_colors = tm_viz::colors::reference_colors(&pair.b.points);
    let through: Vec<Option<usize>> = map.iter().map(|&j| Some(j)).collect();
    let a_colors = colors_through(&pair.b.points, &through);
    let shapes = [
        (&pair.a, Some(a_colors.as_slice()), "source A (matched colours)".to_string()),
        (&reg_mesh, Some(a_colors.as_slice()), "A registered onto B".to_string()),
        (&pair.b, Some(b_colors.as_slice()), "target B".to_string()),
    ];
    let [first, second] = Camera::widest_and_across(&[&pair.a.points, &pair.b.points]);
    let mut ps = panels(&shapes, first);
    ps.extend(panels(&shapes, second));
    Sheet { panels: ps, columns: 3 }.save(&output.join("demo.png"))?;
    render_pair(&pair, &map, &errors, &output.join("errors.png"), "transmatch")?;
    let report = DemoReport {
        transmatch: metrics,
        nearest_neighbour: nn_metrics,
        points_a: pair.a.len(),
        points_b: pair.b.len(),
        total_seconds: started.elapsed().as_secs_f64(),
    };
    tm_geom::io::write_atomic(&output.join("metrics.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    let (metrics, nn_metrics) = (&report.transmatch, &report.nearest_neighbour);
    if json {
        print_json(&report)?;
    } else {
        println!(
            "transmatch demo: matched {} points of body A to {} points of body B (different person and pose) in {:.2} s",
            pair.a.len(),
            pair.b.len(),
            seconds
        );
        println!(
            "mean geodesic error {:.4} (nearest neighbour: {:.4}), chamfer {:.4}",
            metrics.mean_geodesic_error, nn_metrics.mean_geodesic_error, metrics.chamfer
        );
        println!("wrote registration.ply, matching.txt, demo.png, errors.png, metrics.json to {}", output.display());
    }
    Ok(())
}
