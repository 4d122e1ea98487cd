//! `transmatch match A B -o MAP.txt`.
use std::path::{Path, PathBuf};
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
#[derive(Debug, Clone, Serialize)]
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
    /// The orientations A and B were registered in (with an orientation search).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub orientation: Option<tm_eval::report::PairOrientation>,
    /// The fraction of A's points whose match both registrations agree on (bidirectional
    /// matching): below 0.1 the map is doubtful (docs/method.md, "Orientation").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f32>,
    /// Seconds per stage (`tm_geom::profile`: orientation search, network, consistent map, mesh
    /// repair, eigenbases, ZoomOut rounds, geodesic graphs and landmarks, matched ends, surface
    /// fit); the rest of `seconds` is reading the shapes' frames and areas and the end matching.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub stages: std::collections::BTreeMap<String, f64>,
}

/// The stages timed since the last call, in seconds ([`tm_geom::profile::take`]).
pub fn stage_seconds() -> std::collections::BTreeMap<String, f64> {
    tm_geom::profile::take().into_iter().map(|(s, t)| (s.to_string(), (t * 1e4).round() / 1e4)).collect()
}

/// `stage 1.23 s, …` in the order the stages ran, for `-v`.
pub fn stages_line(stages: &std::collections::BTreeMap<String, f64>) -> String {
    stages.iter().map(|(s, t)| format!("{s} {t:.2} s")).collect::<Vec<_>>().join(", ")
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
    tm_geom::profile::take();
    let (map, mut report) = match_shapes(&registrar, (&a_mesh, a), (&b_mesh, b), args.one_way, args.zoomout.options())?;
    report.stages = stage_seconds();
    tracing::debug!("stages: {}", stages_line(&report.stages));
    write_map(output, &map)?;
    if let Some((pair, geo)) = &truth {
        report.mean_geodesic_error = Some(tm_eval::mean(&geo.errors(pair, &map)?));
    }
    if args.json.json {
        print_json(&report)?;
    } else {
        eprintln!(
            "matched {} -> {} in {:.2} s (registration {}, chamfer {:.5}) -> {}",
            a.display(),
            b.display(),
            report.seconds,
            report.direction,
            report.chamfer,
            output.display()
        );
        if let Some(g) = report.mean_geodesic_error {
            eprintln!("mean geodesic error {g:.6}");
        }
        if let Some(c) = report.confidence.filter(|&c| c < tm_eval::report::DOUBTFUL_CONFIDENCE) {
            eprintln!(
                "doubtful: the two registrations agree on {:.0} % of the matches (below {:.0} %); look at this pair",
                c * 100.0,
                tm_eval::report::DOUBTFUL_CONFIDENCE * 100.0
            );
        }
        crate::commands::register::note_outliers((report.far_outliers[0], report.far_outliers[1]), a, b);
    }
    Ok(())
}

/// Writes a map, one index a line, atomically.
///
/// # Errors
/// An unwritable path.
pub fn write_map(output: &Path, map: &[usize]) -> anyhow::Result<()> {
    let mut text = String::with_capacity(map.len() * 6);
    for i in map {
        text.push_str(&i.to_string());
        text.push('\n');
    }
    io::write_atomic(output, text.as_bytes()).with_context(|| format!("writing {}", output.display()))
}

/// Matches `a` to `b` (each with the path its errors name), ZoomOut after it if asked: the map
/// (row i: the point of B matched to point i of A) and the report.
///
/// # Errors
/// The registrar's or ZoomOut's failures, naming the files.
pub fn match_shapes(
    registrar: &tm_pipeline::Registrar,
    (a_mesh, a): (&tm_geom::Mesh, &Path),
    (b_mesh, b): (&tm_geom::Mesh, &Path),
    one_way: bool,
    zoomout: Option<tm_spectral::ZoomOutOptions>,
) -> anyhow::Result<(Vec<usize>, MatchReport)> {
    let start = Instant::now();
    let (matched, spectral) =
        tm_spectral::SpectralPair::beside(a_mesh, b_mesh, zoomout.as_ref(), || registrar.match_meshes(a_mesh, b_mesh, one_way));
    let mut result = matched.map_err(|e| describe(e, a, b))?;
    if let (Some(opts), Some(spectral)) = (zoomout, spectral) {
        let zoomout_failed = |e| anyhow::anyhow!("{} and {}: ZoomOut: {e}", a.display(), b.display());
        result.a_to_b =
            spectral.map_err(zoomout_failed)?.refine(&result.a_to_b, result.agreed().as_deref(), &opts).map_err(zoomout_failed)?;
    }
    let report = MatchReport {
        chamfer: result.chamfer,
        seconds: start.elapsed().as_secs_f64(),
        points_a: a_mesh.len(),
        points_b: b_mesh.len(),
        direction: if result.used_b_onto_a { "B onto A" } else { "A onto B" },
        mean_geodesic_error: None,
        far_outliers: [result.far_outliers.0, result.far_outliers.1],
        orientation: {
            let o = registrar.options();
            tm_eval::report::PairOrientation::of(o.orientation, o.up, &result.orientation.0, &result.orientation.1)
        },
        confidence: result.agreed().map(|a| a.iter().filter(|&&x| x).count() as f32 / a.len().max(1) as f32),
        stages: Default::default(),
    };
    Ok((result.a_to_b, report))
}
