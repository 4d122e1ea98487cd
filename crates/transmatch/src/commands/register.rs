//! `transmatch register SOURCE TARGET -o OUT`.
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use tm_geom::io;

use crate::cli::Globals;
use crate::commands::model::{describe, registrar, ModelArgs};
use crate::commands::output::{self, print_json, JsonArg};
use crate::failure::CmdResult;

/// `transmatch register`.
#[derive(clap::Args, Debug)]
pub struct RegisterArgs {
    /// Shape to move.
    pub source: PathBuf,
    /// Shape to reach.
    pub target: PathBuf,
    /// Output shape.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub zoomout: crate::commands::zoomout::ZoomOutArgs,
    /// Fit the source's surface onto the target's after the registration (and ZoomOut), as
    /// rigidly as possible, its ends such as fingertips pulled onto the target's (docs/method.md,
    /// "Surface fit"): the result lies on the target. Both must be meshes.
    #[arg(long)]
    pub surface_fit: bool,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub json: JsonArg,
}

/// What `register --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct RegisterReport {
    /// Symmetric Chamfer distance of the result to the target (target units).
    pub chamfer: f32,
    /// Wall time of the registration.
    pub seconds: f64,
    /// Points of the source.
    pub points_source: usize,
    /// Points of the target.
    pub points_target: usize,
    /// Latent refinement steps run.
    pub refine_steps: usize,
    /// Far outlier points of the source and of the target, set aside (stray scan points).
    pub far_outliers: [usize; 2],
    /// The orientations the source (`a_*`) and the target (`b_*`) were registered in (with an
    /// orientation search).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub orientation: Option<tm_eval::report::PairOrientation>,
    /// Seconds per stage, as `match --json` reports them.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub stages: std::collections::BTreeMap<String, f64>,
}

/// A progress bar over refinement steps (hidden when stderr is not a terminal).
pub fn progress_bar(steps: usize) -> indicatif::ProgressBar {
    if steps == 0 || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(steps as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("refine {bar:30} {pos}/{len} loss {msg} eta {eta}").expect("valid template"));
    bar
}

pub fn run(args: RegisterArgs, g: &Globals) -> CmdResult {
    let (source, target, output) = (args.source.as_path(), args.target.as_path(), args.output.as_path());
    output::check(output, &[source, target])?;
    io::Format::from_path(output)?;
    let source_mesh = io::read_shape(source)?;
    let target_mesh = io::read_shape(target)?;
    let registrar = registrar(&args.model, g)?;
    let bar = progress_bar(args.model.refine);
    tm_geom::profile::take();
    let (out, mut report) = register_shapes(
        &registrar,
        (&source_mesh, source),
        (&target_mesh, target),
        Refinements { zoomout: args.zoomout.options(), surface_fit: args.surface_fit },
        args.model.refine,
        &mut |_, loss| {
            bar.inc(1);
            bar.set_message(format!("{loss:.4}"));
        },
    )?;
    bar.finish_and_clear();
    report.stages = crate::commands::matching::stage_seconds();
    tracing::debug!("stages: {}", crate::commands::matching::stages_line(&report.stages));
    io::write_shape(output, &out).with_context(|| format!("writing {}", output.display()))?;
    if args.json.json {
        print_json(&report)?;
    } else {
        eprintln!(
            "registered {} ({} points) onto {} ({} points) in {:.2} s, chamfer {:.5} -> {}",
            source.display(),
            source_mesh.len(),
            target.display(),
            target_mesh.len(),
            report.seconds,
            report.chamfer,
            output.display()
        );
        note_outliers((report.far_outliers[0], report.far_outliers[1]), source, target);
    }
    Ok(())
}

/// What follows the network's registration in [`register_shapes`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Refinements {
    /// ZoomOut of the registration read as a nearest-point map.
    pub zoomout: Option<tm_spectral::ZoomOutOptions>,
    /// The source's surface fitted onto the target's ([`tm_spectral::deform::fit_onto`]).
    pub surface_fit: bool,
}

/// `--surface-fit` needs two meshes: an error naming the one without faces.
pub fn check_meshes_for_fit(first: (&tm_geom::Mesh, &Path), second: (&tm_geom::Mesh, &Path)) -> anyhow::Result<()> {
    match [first, second].into_iter().find(|(m, _)| m.faces.is_empty()) {
        Some((_, path)) => anyhow::bail!("{}: no faces; --surface-fit needs both shapes as meshes", path.display()),
        None => Ok(()),
    }
}

/// Registers `source` onto `target` (each with the path its errors name), ZoomOut and the
/// surface fit after it if asked: the source mesh with its points moved (faces kept, normals
/// dropped) and the report.
///
/// # Errors
/// A shape without faces for the surface fit, the registrar's, ZoomOut's or the fit's
/// failures, naming the files.
pub fn register_shapes(
    registrar: &tm_pipeline::Registrar,
    (source_mesh, source): (&tm_geom::Mesh, &Path),
    (target_mesh, target): (&tm_geom::Mesh, &Path),
    refinements: Refinements,
    refine_steps: usize,
    progress: &mut dyn FnMut(usize, f32),
) -> anyhow::Result<(tm_geom::Mesh, RegisterReport)> {
    if refinements.surface_fit {
        check_meshes_for_fit((source_mesh, source), (target_mesh, target))?;
    }
    let start = Instant::now();
    let mut reg =
        registrar.register_with_progress(&source_mesh.points, &target_mesh.points, progress).map_err(|e| describe(e, source, target))?;
    if let Some(opts) = refinements.zoomout {
        // The registration read as a map (each source point to its nearest target point),
        // sharpened, and turned back into positions on the target.
        let map = tm_geom::spatial::PointIndex::new(&target_mesh.points).nearest_map(&reg.registered);
        let map = tm_spectral::refine_map(source_mesh, target_mesh, &map, &opts)
            .map_err(|e| anyhow::anyhow!("{} and {}: ZoomOut: {e}", source.display(), target.display()))?;
        reg.registered = map.iter().map(|&j| target_mesh.points[j]).collect();
        reg.chamfer = tm_geom::chamfer::chamfer_distance(&reg.registered, &target_mesh.points);
    }
    if refinements.surface_fit {
        reg.registered = tm_spectral::deform::fit_onto(source_mesh, target_mesh, &reg.registered, &Default::default())
            .map_err(|e| anyhow::anyhow!("{} onto {}: surface fit: {e}", source.display(), target.display()))?;
        reg.chamfer = tm_geom::chamfer::chamfer_distance(&reg.registered, &target_mesh.points);
    }
    let report = RegisterReport {
        chamfer: reg.chamfer,
        seconds: start.elapsed().as_secs_f64(),
        points_source: source_mesh.len(),
        points_target: target_mesh.len(),
        refine_steps,
        far_outliers: [reg.far_outliers.0, reg.far_outliers.1],
        orientation: {
            let o = registrar.options();
            tm_eval::report::PairOrientation::of(o.orientation, o.up, &reg.orientation.0, &reg.orientation.1)
        },
        stages: Default::default(),
    };
    let mut out = source_mesh.clone();
    out.points = reg.registered;
    out.normals = None;
    // The registration lies in the target's coordinates (relative to its origin, if it has one).
    out.origin = target_mesh.origin;
    Ok((out, report))
}

/// Says how many far outlier points of each input were set aside, when there were any.
pub fn note_outliers((first, second): (usize, usize), a: &std::path::Path, b: &std::path::Path) {
    for (n, path) in [(first, a), (second, b)] {
        if n > 0 {
            eprintln!(
                "{}: {n} far outlier point(s) set aside (more than a shape size from the rest; they follow their nearest point)",
                path.display()
            );
        }
    }
}
