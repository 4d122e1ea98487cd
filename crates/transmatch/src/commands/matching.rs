//! `transmatch match A B -o MAP.txt`.
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use tm_geom::io;

use crate::cli::Globals;
use crate::commands::model::{describe, registrar, ModelArgs};
use crate::commands::output::{self, print_json, JsonArg};
use crate::failure::CmdResult;

/// `transmatch match`.
#[derive(clap::Args, Debug)]
pub struct MatchArgs {
    /// First shape (every point gets an index).
    pub a: PathBuf,
    /// Second shape.
    pub b: PathBuf,
    /// Output map, one integer a line.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Register B onto A only (default: both ways, keep the better).
    #[arg(long)]
    pub one_way: bool,
    /// Ground truth (row i = index in B): report the mean geodesic error as `eval` does
    /// (geodesics on B, or on `B_full.off` beside B when present).
    #[arg(long)]
    pub gt: Option<PathBuf>,
    #[command(flatten)]
    pub zoomout: crate::commands::zoomout::ZoomOutArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

/// What `match --json` prints.
#[derive(Debug, Serialize)]
pub struct MatchReport {
    /// Chamfer distance of the kept registration.
    pub chamfer: f32,
    /// Wall time of the matching.
    pub seconds: f64,
    /// Points of A.
    pub points_a: usize,
    /// Points of B.
    pub points_b: usize,
    /// The registration kept: "B onto A" or "A onto B".
    pub direction: &'static str,
    /// Mean geodesic error against `--gt`, when given.
    pub mean_geodesic_error: Option<f32>,
    /// Far outlier points of A and of B, set aside (stray scan points).
    pub far_outliers: [usize; 2],
}

pub fn run(args: MatchArgs, g: &Globals) -> CmdResult {
    let (a, b, output) = (args.a.as_path(), args.b.as_path(), args.output.as_path());
    output::check(output, &[a, b])?;
    output::text_only(output)?;
    let a_mesh = io::read_shape(a)?;
    let b_mesh = io::read_shape(b)?;
    // Load the ground truth first, so a bad file fails before the network runs.
    let truth = match &args.gt {
        Some(gt) => {
            let pair = tm_eval::pairs::Pair::from_files(a, b, gt)?;
            let geo = tm_eval::pairs::PairGeodesics::for_pair(&pair, true)?;
            Some((pair, geo))
        }
        None => None,
    };
    let registrar = registrar(&args.model, g)?;
    if args.model.refine > 0 {
        eprintln!("refining {} steps per direction", args.model.refine);
    }
    let start = Instant::now();
    let mut result = registrar.match_pair(&a_mesh.points, &b_mesh.points, args.one_way).map_err(|e| describe(e, a, b))?;
    if let Some(opts) = args.zoomout.options() {
        result.a_to_b = tm_spectral::refine_map(&a_mesh, &b_mesh, &result.a_to_b, &opts)
            .map_err(|e| anyhow::anyhow!("{} and {}: ZoomOut: {e}", a.display(), b.display()))?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let mut text = String::with_capacity(result.a_to_b.len() * 6);
    for i in &result.a_to_b {
        text.push_str(&i.to_string());
        text.push('\n');
    }
    io::write_atomic(output, text.as_bytes()).with_context(|| format!("writing {}", output.display()))?;
    let geodesic = match &truth {
        Some((pair, geo)) => Some(tm_eval::mean(&geo.errors(pair, &result.a_to_b)?)),
        None => None,
    };
    let direction = if result.used_b_onto_a { "B onto A" } else { "A onto B" };
    if args.json.json {
        print_json(&MatchReport {
            chamfer: result.chamfer,
            seconds,
            points_a: a_mesh.len(),
            points_b: b_mesh.len(),
            direction,
            mean_geodesic_error: geodesic,
            far_outliers: [result.far_outliers.0, result.far_outliers.1],
        })?;
    } else {
        eprintln!(
            "matched {} -> {} in {seconds:.2} s (registration {direction}, chamfer {:.5}) -> {}",
            a.display(),
            b.display(),
            result.chamfer,
            output.display()
        );
        if let Some(g) = geodesic {
            eprintln!("mean geodesic error {g:.6}");
        }
        crate::commands::register::note_outliers(result.far_outliers, a, b);
    }
    Ok(())
}
