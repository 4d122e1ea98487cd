//! `transmatch compare`: several eval reports in one table and one plot.
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use tm_eval::report::Aggregate;
use tm_viz::curve::{plot, Series};

use crate::failure::CmdResult;

/// `transmatch compare`.
#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// Report directories written by `eval`.
    #[arg(required = true)]
    pub reports: Vec<PathBuf>,
    /// Output directory (compare.md, curves.png, report.html).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print the aggregates as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: CompareArgs) -> CmdResult {
    compare(&args.reports, &args.output, args.json)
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

/// One table and one plot over several reports.
fn compare(reports: &[PathBuf], output: &Path, json: bool) -> CmdResult {
    if reports.is_empty() {
        return Err(anyhow::anyhow!("give at least one report directory").into());
    }
    let mut series = Vec::new();
    let mut table = String::from("| report | method | set | pairs | refine | mean geodesic | area-weighted | Δ geodesic vs first | distance to first | Chamfer | Max EU | Mean EU | s/pair |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    let mut aggs: Vec<Aggregate> = Vec::new();
    let mut page_rows: Vec<(String, Aggregate, Vec<f32>)> = Vec::new();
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
        page_rows.push((r.display().to_string(), agg.clone(), errors.clone()));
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
    // Created only once every report has been read, so a bad report leaves no empty folder.
    std::fs::create_dir_all(output).with_context(|| format!("creating {}", output.display()))?;
    tm_geom::io::write_atomic(&output.join("compare.md"), format!("# Comparison\n\n{table}\n![curves](curves.png)\n").as_bytes())?;
    tm_viz::sheet::save_png(&plot(&series, 0.25, "cumulative geodesic error"), &output.join("curves.png"))?;
    let page = tm_viz::html::render(&crate::commands::report_page::compare_page(&page_rows));
    tm_geom::io::write_atomic(&output.join("report.html"), page.as_bytes())?;
    if json {
        writeln!(std::io::stdout(), "{}", serde_json::to_string(&aggs)?)?;
    } else {
        print!("{table}");
    }
    Ok(())
}
