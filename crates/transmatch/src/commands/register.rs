//! `transmatch register` and `transmatch match`.
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use tm_geom::io;

use crate::cli::ModelArgs;
use crate::failure::CmdResult;

fn progress_bar(steps: usize) -> indicatif::ProgressBar {
    if steps == 0 || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(steps as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("refine {bar:30} {pos}/{len} loss {msg} eta {eta}").expect("valid template"));
    bar
}

pub fn register(source: &Path, target: &Path, output: &Path, args: &ModelArgs, json: bool, seed: u64) -> CmdResult {
    io::Format::from_path(output)?;
    let source_mesh = io::read_shape(source)?;
    let target_mesh = io::read_shape(target)?;
    let registrar = crate::commands::model::registrar(args, seed)?;
    let start = Instant::now();
    let bar = progress_bar(args.refine);
    let reg = registrar
        .register_with_progress(&source_mesh.points, &target_mesh.points, &mut |_, loss| {
            bar.inc(1);
            bar.set_message(format!("{loss:.4}"));
        })
        .map_err(|e| anyhow::anyhow!("{}", describe(&e, source, target)))?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    let mut out = source_mesh.clone();
    out.points = reg.registered;
    out.normals = None;
    io::write_shape(output, &out).with_context(|| format!("writing {}", output.display()))?;
    if json {
        let j = serde_json::json!({"chamfer": reg.chamfer, "seconds": seconds, "points_source": source_mesh.len(), "points_target": target_mesh.len(), "refine_steps": args.refine});
        writeln!(std::io::stdout(), "{j}")?;
    } else {
        eprintln!(
            "registered {} ({} points) onto {} ({} points) in {seconds:.2} s, chamfer {:.5} -> {}",
            source.display(),
            source_mesh.len(),
            target.display(),
            target_mesh.len(),
            reg.chamfer,
            output.display()
        );
    }
    Ok(())
}

/// Names the file behind a pipeline error ("source: …" → "path: …").
fn describe(e: &tm_pipeline::PipelineError, first: &Path, second: &Path) -> String {
    let tm_pipeline::PipelineError::Input { which, error } = e;
    let path = if matches!(*which, "source" | "A") { first } else { second };
    format!("{}: {error}", path.display())
}

#[allow(clippy::too_many_arguments)]
pub fn match_cmd(
    a: &Path,
    b: &Path,
    output: &Path,
    one_way: bool,
    gt: Option<&Path>,
    args: &ModelArgs,
    json: bool,
    seed: u64,
) -> CmdResult {
    let a_mesh = io::read_shape(a)?;
    let b_mesh = io::read_shape(b)?;
    // Load the ground truth first, so a bad file fails before the network runs.
    let truth = match gt {
        Some(g) => {
            let pair = tm_eval::pairs::Pair::from_files(a, b, g)?;
            let geo = tm_eval::pairs::PairGeodesics::for_pair(&pair, true)?;
            Some((pair, geo))
        }
        None => None,
    };
    let registrar = crate::commands::model::registrar(args, seed)?;
    if args.refine > 0 {
        eprintln!("refining {} steps per direction", args.refine);
    }
    let start = Instant::now();
    let result = registrar.match_pair(&a_mesh.points, &b_mesh.points, one_way).map_err(|e| anyhow::anyhow!("{}", describe(&e, a, b)))?;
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
    if json {
        let j = serde_json::json!({"chamfer": result.chamfer, "seconds": seconds, "points_a": a_mesh.len(), "points_b": b_mesh.len(), "direction": if result.used_b_onto_a { "B onto A" } else { "A onto B" }, "mean_geodesic_error": geodesic});
        writeln!(std::io::stdout(), "{j}")?;
    } else {
        eprintln!(
            "matched {} -> {} in {seconds:.2} s (registration {}, chamfer {:.5}) -> {}",
            a.display(),
            b.display(),
            if result.used_b_onto_a { "B onto A" } else { "A onto B" },
            result.chamfer,
            output.display()
        );
        if let Some(g) = geodesic {
            eprintln!("mean geodesic error {g:.6}");
        }
    }
    Ok(())
}
