//! `transmatch eval`: a method over a pair set → per-pair metrics, aggregates, curve, renders;
//! `transmatch compare`: several reports in one table and one plot.
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use tm_eval::cpd::CpdOptions;
use tm_eval::pairs::Pair;
use tm_eval::report::{evaluate, write_report, Aggregate, EvalOptions, Method, MethodKind};
use tm_viz::curve::{plot, Series};
use tm_viz::render::Camera;
use tm_viz::Sheet;

use crate::cli::ModelArgs;
use crate::commands::pictures::{colors_through, panels};
use crate::failure::CmdResult;

/// Builds a method by name (`transmatch` loads the model the flags name).
pub fn method(kind: MethodKind, model: &ModelArgs, seed: u64) -> anyhow::Result<Method> {
    Ok(match kind {
        MethodKind::TransMatch => Method::TransMatch(Box::new(crate::commands::model::registrar(model, seed)?)),
        MethodKind::Cpd => Method::Cpd(CpdOptions { seed, ..Default::default() }),
        MethodKind::Nn => Method::Nn,
    })
}

/// Evaluation options from the command line.
pub struct EvalArgs<'a> {
    /// Pair set.
    pub set: &'a Path,
    /// Report directory.
    pub output: &'a Path,
    /// Method.
    pub method: MethodKind,
    /// Network options.
    pub model: &'a ModelArgs,
    /// Evaluate only the first N pairs.
    pub limit: Option<usize>,
    /// Rendered pairs.
    pub renders: usize,
    /// Print the aggregate as JSON.
    pub json: bool,
    /// Seed.
    pub seed: u64,
}

pub fn run(args: EvalArgs) -> CmdResult {
    let method = method(args.method, args.model, args.seed)?;
    let name = args.method.name();
    std::fs::create_dir_all(args.output).with_context(|| format!("creating {}", args.output.display()))?;
    let n_pairs = tm_eval::pairs::list_pairs(args.set)?.len().min(args.limit.map_or(usize::MAX, |l| l.max(1)));
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(n_pairs as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut k = 0;
    let refine_steps = if args.method == MethodKind::TransMatch { args.model.refine } else { 0 };
    let opts = EvalOptions { set: args.set, limit: args.limit, up: args.model.up, refine_steps, output: Some(args.output) };
    let evaluation = evaluate(&method, &opts, &mut |o| {
        if k < args.renders {
            render_pair(o.pair, o.map, o.errors, &args.output.join(format!("pair_{}.png", o.pair.name)), name)
                .map_err(|e| tm_eval::pairs::EvalError::Invalid { path: args.output.to_path_buf(), reason: e.to_string() })?;
        }
        k += 1;
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    write_report(args.output, &evaluation)?;
    let curve =
        plot(&[Series { label: name.to_string(), errors: evaluation.errors.clone() }], 0.25, &format!("{name}: cumulative geodesic error"));
    tm_viz::sheet::save_png(&curve, &args.output.join("curve.png"))?;
    let agg = &evaluation.aggregate;
    if args.json {
        writeln!(std::io::stdout(), "{}", serde_json::to_string(agg)?)?;
    } else {
        let regions: Vec<String> = agg.regions.iter().map(|(r, e)| format!("{r} {e:.4}")).collect();
        eprintln!(
            "{}: {} pairs, mean geodesic error {:.4} (area-weighted {:.4}), chamfer {:.4}, {:.2} s/pair (+{:.1} s evaluation) -> {}",
            agg.method,
            agg.pairs,
            agg.mean_geodesic_error,
            agg.area_weighted_geodesic_error,
            agg.chamfer,
            agg.seconds_per_pair,
            agg.overhead_seconds,
            args.output.display()
        );
        if !regions.is_empty() {
            eprintln!("per region: {}", regions.join(", "));
        }
    }
    Ok(())
}

/// B with reference colours, A through the predicted map, A through the ground truth, A's error.
pub fn render_pair(pair: &Pair, map: &[usize], errors: &[f32], out: &Path, method: &str) -> anyhow::Result<()> {
    let b_ref = tm_viz::colors::reference_colors(&pair.b.points);
    let pred: Vec<Option<usize>> = map.iter().map(|&j| Some(j)).collect();
    let via_map = colors_through(&pair.b.points, &pred);
    let via_gt = colors_through(&pair.b.points, &pair.gt);
    let mut err = vec![f32::NAN; pair.a.len()];
    let mut k = 0;
    for (i, g) in pair.gt.iter().enumerate() {
        if g.is_some() {
            err[i] = errors[k];
            k += 1;
        }
    }
    let heat: Vec<[u8; 3]> = err.iter().map(|&e| if e.is_nan() { [160, 160, 160] } else { tm_viz::colors::error_color(e) }).collect();
    let shapes = [
        (&pair.b, Some(b_ref.as_slice()), "B (reference)".to_string()),
        (&pair.a, Some(via_map.as_slice()), format!("A via {method}")),
        (&pair.a, Some(via_gt.as_slice()), "A ground truth".to_string()),
        (&pair.a, Some(heat.as_slice()), "A error (0-0.25)".to_string()),
    ];
    let mut all = panels(&shapes, Camera::Front);
    all.extend(panels(&shapes, Camera::Back));
    Sheet { panels: all, columns: 4 }.save(out)?;
    Ok(())
}

/// Mean distance between the registrations of two reports (`registered/*.npy`, A onto B, in
/// B's units), over the points of the pairs both have; `None` when they share none.
fn registration_distance(first: &Path, other: &Path) -> Option<f32> {
    let entries = std::fs::read_dir(first.join("registered")).ok()?;
    let (mut total, mut count) = (0.0f64, 0usize);
    for entry in entries.flatten() {
        let (Ok(a), Ok(b)) =
            (tm_geom::io::read_shape(&entry.path()), tm_geom::io::read_shape(&other.join("registered").join(entry.file_name())))
        else {
            continue;
        };
        if a.points.len() != b.points.len() {
            continue;
        }
        total += a.points.iter().zip(&b.points).map(|(p, q)| tm_geom::mesh::dist_sq(p, q).sqrt() as f64).sum::<f64>();
        count += a.points.len();
    }
    (count > 0).then(|| (total / count as f64) as f32)
}

/// `transmatch compare`: one table and one plot over several reports.
pub fn compare(reports: &[PathBuf], output: &Path, json: bool) -> CmdResult {
    if reports.is_empty() {
        return Err(anyhow::anyhow!("give at least one report directory").into());
    }
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    let mut series = Vec::new();
    let mut table = String::from("| report | method | set | pairs | refine | mean geodesic | area-weighted | Δ geodesic vs first | distance to first | Chamfer | Max EU | Mean EU | s/pair |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    let mut aggs: Vec<Aggregate> = Vec::new();
    for r in reports {
        let path = r.join("metrics.json");
        let agg: Aggregate = serde_json::from_slice(&std::fs::read(&path).with_context(|| format!("{}: not an eval report", r.display()))?)
            .with_context(|| format!("{}: malformed", path.display()))?;
        if !(agg.mean_geodesic_error.is_finite() && agg.pairs > 0) {
            return Err(
                anyhow::anyhow!("{}: no finite mean geodesic error over at least one pair; not a finished report", path.display()).into()
            );
        }
        let errors: Vec<f32> =
            std::fs::read_to_string(r.join("errors.txt")).unwrap_or_default().lines().filter_map(|l| l.parse().ok()).collect();
        let label = format!("{} {}", agg.method, r.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
        // Against the first report (itself the reference: dashes).
        let (delta, distance) = match aggs.first() {
            None => ("—".to_string(), "—".to_string()),
            Some(first) => (
                format!("{:+.4}", agg.mean_geodesic_error - first.mean_geodesic_error),
                registration_distance(&reports[0], r).map_or("n/a".to_string(), |d| format!("{d:.4}")),
            ),
        };
        table.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.4} | {:.4} | {} | {} | {:.4} | {:.4} | {:.4} | {:.3} |\n",
            r.display(),
            agg.method,
            agg.set,
            agg.pairs,
            agg.refine_steps,
            agg.mean_geodesic_error,
            agg.area_weighted_geodesic_error,
            delta,
            distance,
            agg.chamfer,
            agg.max_eu,
            agg.mean_eu,
            agg.seconds_per_pair
        ));
        series.push(Series { label, errors });
        aggs.push(agg);
    }
    // Per-region errors of the reports whose sets label regions.
    let regions: Vec<String> = ["head", "torso", "upper-arms", "forearms", "hands", "legs", "feet"]
        .iter()
        .filter(|r| aggs.iter().any(|a| a.regions.contains_key(**r)))
        .map(|r| r.to_string())
        .collect();
    if !regions.is_empty() {
        table.push_str(&format!("\n| report | {} |\n|---|{}\n", regions.join(" | "), "---|".repeat(regions.len())));
        for (r, agg) in reports.iter().zip(&aggs) {
            let cells: Vec<String> = regions.iter().map(|g| agg.regions.get(g).map_or("—".into(), |v| format!("{v:.4}"))).collect();
            table.push_str(&format!("| {} | {} |\n", r.display(), cells.join(" | ")));
        }
    }
    tm_geom::io::write_atomic(&output.join("compare.md"), format!("# Comparison\n\n{table}\n![curves](curves.png)\n").as_bytes())?;
    tm_viz::sheet::save_png(&plot(&series, 0.25, "cumulative geodesic error"), &output.join("curves.png"))?;
    if json {
        writeln!(std::io::stdout(), "{}", serde_json::to_string(&aggs)?)?;
    } else {
        print!("{table}");
    }
    Ok(())
}
